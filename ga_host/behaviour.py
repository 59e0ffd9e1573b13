"""``rover analyze behaviour``: how evolved controllers drive, and how and where their trials end.

The controllers' trials run on the fast path itself (:func:`plant.evaluate.run_batch` with a
:class:`ga_host.behaviour_record.BehaviourRecorder` as its observer), so the trajectories are the
ones ``rover eval`` and robustness score, bit for bit (a test holds the fitness to ``evaluate``'s).
:func:`behaviour` returns one :class:`ControllerBehaviour` per controller and one pooled over all
(``label`` "all"); :func:`behaviour_table` gives its markdown and CSV, :func:`plot_behaviour` the figure
(coverage over time, end causes, turn-direction bias).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from firmware_model.genome import quantize
from ga_host.behaviour_record import NEAR_BORDER_M, SIGHTING_WINDOW_CYCLES, TRIGGERS, BehaviourRecorder
from plant import TERMINATION_CODES
from plant.arena import load_terrain
from plant.evaluate import run_batch
from plant.rover import POINT_TURN_START_DEG, WHEEL_WIDTH_M
from plant.terrain import ARENA_SEED, Terrain, segment_distance
from plant.world import BatchPlant, TrialResults

END_CAUSES = ("survived", "cliff", "hole", "rock", "wall", "tipover")  #: cliff = the east/south edge
WHEEL_AXLES = ("front", "middle", "rear")  #: a drop's first wheel, by axle (``WHEEL_XY``: left f/m/r, right f/m/r)
FRONT_CORNER_DEG = (30.0, 90.0)  #: a rock crash at this bearing (either side) hit a front corner
NEAR_BOULDER_M = 2.0
COVERAGE_EVERY = 100  #: cycles between the coverage curve's points
_CRASH, _HOLE, _TIPOVER = (TERMINATION_CODES[k] for k in ("crash", "hole", "tipover"))


@dataclass
class ControllerBehaviour:
    """One controller's trials (or all controllers' pooled: label "all"), see the README's definitions."""

    label: str
    trials: int
    cycles: int
    ends: dict[str, int]  #: trials by how they ended (``END_CAUSES``)
    drop_axle: dict[str, int]  #: cliff + hole deaths by the axle of the first wheel over the drop
    drop_in_hard_turn: int  #: cliff + hole deaths while the corner wheels were beyond 48 deg
    rock_front_corner: int  #: rock crashes at 30-90 deg bearing (left or right)
    rock_in_hard_turn: int  #: rock crashes while the corner wheels were beyond 48 deg
    tipover_near_boulders: int  #: tip-overs within 2 m of a boulder field
    drop_seen: int  #: cliff + hole deaths with a genuine zero reading in the 300 cycles before
    lead_cliff_cycles: float | None  #: median lead of that sighting, cliff deaths
    lead_hole_cycles: float | None  #: median lead, interior-hole deaths
    end_speed_m_s: float | None  #: mean measured speed when a trial ended early
    speed_clear_m_s: float  #: mean commanded speed, alive cycles without a genuine zero reading
    speed_hazard_m_s: float | None  #: mean commanded speed with a hole or cliff in view
    reverse_share: float  #: alive cycles commanding a negative speed
    hard_turn_share: float  #: alive cycles commanding steering beyond 48 deg
    hard_left_share: float | None  #: of those, the share turning left
    distance_m: float  #: mean distance driven per trial
    squares_per_m: float  #: visited squares (footprint) per metre driven
    revisit_share: float  #: distance driven in squares the rover had left before
    near_border_share: float  #: alive cycles within 5 m of the arena's edge
    near_cliff_share: float  #: alive cycles within 5 m of the east or south cliff
    phantom_rate: float  #: alive cycles with a phantom zero reading
    false_rock_rate: float  #: alive cycles with a false-rock reading
    false_rock_cobble_share: float | None  #: of those, the share where the ray meets a cobble field
    hard_turn_triggers: dict[str, float]  #: what the cycle's words held when a hard turn began (shares)
    exploration_pct: float  #: eq. 3 (footprint), mean over trials
    coverage_pct: list[float] = field(default_factory=list)  #: mean exploration % after each COVERAGE_EVERY cycles

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class BehaviourRun:
    """A behaviour analysis: its trials, its controllers' summaries and the pooled one."""

    terrain: str
    arena_seed: int
    trials: int
    cycles: int
    seed: int
    controllers: list[ControllerBehaviour]
    pooled: ControllerBehaviour
    fitness: list[float]  #: each controller's eq. 2 fitness on these trials (the fast path's figure)

    def to_json(self) -> dict[str, Any]:
        return {
            "analysis": "behaviour",
            "terrain": self.terrain,
            "arena_seed": self.arena_seed,
            "trials": self.trials,
            "cycles": self.cycles,
            "seed": self.seed,
            "coverage_every": COVERAGE_EVERY,
            "fitness": self.fitness,
            "controllers": [c.to_json() for c in self.controllers],
            "all": self.pooled.to_json(),
        }


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den else 0.0


def _median(values: list[int]) -> float | None:
    return float(np.median(values)) if values else None


def classify_ends(rec: BehaviourRecorder, termination: np.ndarray, terrain: Terrain) -> np.ndarray:
    """(N,) index into ``END_CAUSES`` of every rover: crash -> rock or wall (the nearer), hole -> interior hole
    (a wheel over the drop lies in a hole's disk) or cliff, timeout -> survived."""
    out = np.zeros(termination.size, dtype=np.int64)
    for i in np.flatnonzero(termination == _CRASH):
        x, y = rec.end_pose[i, :2]
        rock = min((np.hypot(x - rx, y - ry) - rr for rx, ry, rr, _ in terrain.rocks), default=np.inf)
        wall = min(
            (float(segment_distance(np.array([x]), np.array([y]), *w[:4])[0]) - w[4] for w in terrain.walls),
            default=np.inf,
        )
        out[i] = END_CAUSES.index("rock" if rock <= wall else "wall")
    for i in np.flatnonzero(termination == _HOLE):
        wheels = rec.wheel_positions(np.array([i]))[0][rec.end_wheels[i]]
        inside = any(
            np.hypot(wx - hx, wy - hy) < hr + WHEEL_WIDTH_M for wx, wy in wheels for hx, hy, hr in terrain.holes
        )
        out[i] = END_CAUSES.index("hole" if inside else "cliff")
    out[termination == _TIPOVER] = END_CAUSES.index("tipover")
    return out


def crash_bearing_deg(rec: BehaviourRecorder, i: int, terrain: Terrain) -> float:
    """Bearing (deg, + left) from rover i's heading to the nearest rock's centre at its end."""
    x, y, h = rec.end_pose[i]
    j = int(np.argmin([np.hypot(x - rx, y - ry) - rr for rx, ry, rr, _ in terrain.rocks]))
    rx, ry = terrain.rocks[j, :2]
    return float(np.degrees((np.arctan2(ry - y, rx - x) - h + np.pi) % (2 * np.pi) - np.pi))


def summarise(
    label: str, rows: np.ndarray, rec: BehaviourRecorder, termination: np.ndarray, ends: np.ndarray, trials: int
) -> ControllerBehaviour:
    """The :class:`ControllerBehaviour` of rovers ``rows`` of a recorded batch."""
    terrain = rec.terrain
    alive = int(rec.alive_cycles[rows].sum())
    hazard = int(rec.hazard_cycles[rows].sum())
    hard = int(rec.hard_cycles[rows].sum())
    counts = {c: int(np.sum(ends[rows] == k)) for k, c in enumerate(END_CAUSES)}
    drops = [i for i in rows if END_CAUSES[ends[i]] in ("cliff", "hole")]
    axle = dict.fromkeys(WHEEL_AXLES, 0)
    leads: dict[str, list[int]] = {"cliff": [], "hole": []}
    for i in drops:
        over = np.flatnonzero(rec.end_wheels[i])
        if over.size:
            axle[WHEEL_AXLES[int(over[0]) % 3]] += 1
        lead = rec.sighting_lead(int(i))
        if lead is not None:
            leads[END_CAUSES[ends[i]]].append(lead)
    rocks = [i for i in rows if END_CAUSES[ends[i]] == "rock"]
    bearings = [abs(crash_bearing_deg(rec, int(i), terrain)) for i in rocks]
    lo, hi = FRONT_CORNER_DEG
    boulders = terrain.boulder_fields
    tips = [i for i in rows if END_CAUSES[ends[i]] == "tipover"]
    near_boulder = sum(
        1
        for i in tips
        if boulders.size
        and np.min(np.hypot(boulders[:, 0] - rec.end_pose[i, 0], boulders[:, 1] - rec.end_pose[i, 1]) - boulders[:, 2])
        < NEAR_BOULDER_M
    )
    early = rows[termination[rows] != 0]
    hard_turn = np.abs(rec.end_delta_deg) > POINT_TURN_START_DEG
    trig = rec.triggers[rows].sum(axis=0)
    dist = float(rec.distance[rows].sum())
    false_rock = int(rec.false_rock_cycles[rows].sum())
    curve = [100.0 * float(c[rows].mean()) for c in rec.curve]
    return ControllerBehaviour(
        label=label,
        trials=trials,
        cycles=rec.cycles,
        ends=counts,
        drop_axle=axle,
        drop_in_hard_turn=int(sum(hard_turn[i] for i in drops)),
        rock_front_corner=int(sum(lo <= b <= hi for b in bearings)),
        rock_in_hard_turn=int(sum(hard_turn[i] for i in rocks)),
        tipover_near_boulders=int(near_boulder),
        drop_seen=len(leads["cliff"]) + len(leads["hole"]),
        lead_cliff_cycles=_median(leads["cliff"]),
        lead_hole_cycles=_median(leads["hole"]),
        end_speed_m_s=float(rec.end_speed[early].mean()) if early.size else None,
        speed_clear_m_s=_ratio(rec.speed_sum[rows].sum() - rec.hazard_speed_sum[rows].sum(), alive - hazard),
        speed_hazard_m_s=_ratio(rec.hazard_speed_sum[rows].sum(), hazard) if hazard else None,
        reverse_share=_ratio(rec.reverse_cycles[rows].sum(), alive),
        hard_turn_share=_ratio(hard, alive),
        hard_left_share=_ratio(rec.hard_left[rows].sum(), hard) if hard else None,
        distance_m=dist / max(1, rows.size),
        squares_per_m=_ratio(rec.visited_squares[rows].sum(), dist),
        revisit_share=_ratio(rec.revisit_distance[rows].sum(), dist),
        near_border_share=_ratio(rec.near_border[rows].sum(), alive),
        near_cliff_share=_ratio(rec.near_cliff[rows].sum(), alive),
        phantom_rate=_ratio(rec.phantom_cycles[rows].sum(), alive),
        false_rock_rate=_ratio(false_rock, alive),
        false_rock_cobble_share=_ratio(rec.false_rock_cobble[rows].sum(), false_rock) if false_rock else None,
        hard_turn_triggers={t: _ratio(trig[k], trig.sum()) for k, t in enumerate(TRIGGERS)},
        exploration_pct=100.0 * float(rec.exploration[rows].mean()),
        coverage_pct=curve,
    )


def record(
    plant: BatchPlant, genomes_q14: np.ndarray, cycles: int, progress: Callable[[int], None] | None = None
) -> tuple[BehaviourRecorder, TrialResults, np.ndarray]:
    """Run ``plant`` (one genome per rover, (N, 43) Q14) on the fast path with the recorder watching:
    (the recorder, the plant's results, each rover's ``END_CAUSES`` index)."""
    rec = BehaviourRecorder(plant, genomes_q14, cycles, COVERAGE_EVERY)
    res = run_batch(plant, genomes_q14, cycles, progress, observe=rec)
    rec.finish(res.visited.sum(axis=1), res.exploration)
    return rec, res, classify_ends(rec, res.termination, plant.terrain)


def behaviour(
    controllers: list[tuple[str, np.ndarray]],
    terrain: str = "original",
    trials: int = 100,
    cycles: int = 10_000,
    seed: int = 1000,
    arena_seed: int = ARENA_SEED,
    progress: Callable[[int], None] | None = None,
) -> BehaviourRun:
    """Run every controller's ``trials`` (trial t of ``seed``: the same start poses as robustness) in one batch
    and summarise them. ``controllers`` are (label, float genes) as :func:`ga_host.analyses.load_controllers`
    gives them; ``progress(n)`` is told the rover-cycles done (controllers x trials x cycles in all)."""
    terr = load_terrain(terrain, arena_seed)
    genomes = quantize(np.stack([np.asarray(g, dtype=np.float64).reshape(-1) for _, g in controllers]))
    n_ctl = genomes.shape[0]
    rover_genome = np.repeat(np.arange(n_ctl), trials)
    plant = BatchPlant(terr, seed, np.tile(np.arange(trials), n_ctl), cycles)
    rec, res, ends = record(plant, genomes[rover_genome], cycles, progress)
    summaries = [
        summarise(label, np.flatnonzero(rover_genome == g), rec, res.termination, ends, trials)
        for g, (label, _) in enumerate(controllers)
    ]
    pooled = summarise("all", np.arange(plant.n), rec, res.termination, ends, trials * n_ctl)
    fitness = [float(res.fitness[rover_genome == g].mean()) for g in range(n_ctl)]
    return BehaviourRun(terrain, arena_seed, trials, cycles, seed, summaries, pooled, fitness)


def _end_count(cause: str, c: ControllerBehaviour) -> str:
    return str(c.ends[cause])


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


#: the table's columns: (header, the value of a summary)
COLUMNS: tuple[tuple[str, Callable[[ControllerBehaviour], str]], ...] = (
    ("controller", lambda c: c.label),
    *((cause, functools.partial(_end_count, cause)) for cause in END_CAUSES),
    ("drops seen", lambda c: f"{c.drop_seen}/{c.ends['cliff'] + c.ends['hole']}"),
    ("lead cliff/hole", lambda c: f"{_fmt(c.lead_cliff_cycles, '.0f')}/{_fmt(c.lead_hole_cycles, '.0f')}"),
    ("v clear/hazard", lambda c: f"{c.speed_clear_m_s:.3f}/{_fmt(c.speed_hazard_m_s, '.3f')}"),
    ("hard turns %", lambda c: f"{100 * c.hard_turn_share:.1f}"),
    ("left %", lambda c: _fmt(None if c.hard_left_share is None else 100 * c.hard_left_share, ".0f")),
    ("m / trial", lambda c: f"{c.distance_m:.0f}"),
    ("squares/m", lambda c: f"{c.squares_per_m:.3f}"),
    ("revisit %", lambda c: f"{100 * c.revisit_share:.0f}"),
    (f"<{NEAR_BORDER_M:g} m of cliff %", lambda c: f"{100 * c.near_cliff_share:.0f}"),
    ("phantom %", lambda c: f"{100 * c.phantom_rate:.2f}"),
    ("false rock %", lambda c: f"{100 * c.false_rock_rate:.2f}"),
    ("explored %", lambda c: f"{c.exploration_pct:.1f}"),
)


def behaviour_table(run: BehaviourRun) -> tuple[str, str]:
    """(markdown, CSV) of the run: one row per controller and the pooled row."""
    head = [h for h, _ in COLUMNS]
    rows = [[fn(c) for _, fn in COLUMNS] for c in [*run.controllers, run.pooled]]
    md = [
        f"Behaviour on {run.terrain} (arena {run.arena_seed}), {run.trials} trials x {run.cycles} cycles, "
        f"seed {run.seed}; drops = cliff + hole deaths, seen = a genuine zero reading in the "
        f"{SIGHTING_WINDOW_CYCLES} cycles before (lead: median cycles); v: mean commanded speed (m/s)",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *("| " + " | ".join(r) + " |" for r in rows),
    ]
    csv = [",".join(head), *(",".join(x.replace(",", ";") for x in r) for r in rows)]
    return "\n".join(md) + "\n", "\n".join(csv) + "\n"


def plot_behaviour(run: BehaviourRun, out: str) -> None:
    """The figure: coverage over time, end causes per controller, the turn-direction bias histogram."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    t = np.arange(1, len(run.pooled.coverage_pct) + 1) * COVERAGE_EVERY
    for c in run.controllers:
        ax1.plot(t, c.coverage_pct, lw=0.8, alpha=0.6)
    ax1.plot(t, run.pooled.coverage_pct, "k-", lw=2.2, label="mean of all")
    ax1.set(xlabel="cycle", ylabel="explored squares % (eq. 3)", title="Coverage over time")
    ax1.legend(loc="upper left")
    labels = [c.label for c in run.controllers]
    bottom = np.zeros(len(labels))
    colours = ("#4c9f50", "#8c564b", "#1f77b4", "#d62728", "#7f7f7f", "#ff7f0e")
    for cause, colour in zip(END_CAUSES, colours, strict=True):
        vals = np.array([c.ends[cause] / c.trials for c in run.controllers])
        ax2.barh(labels, vals, left=bottom, color=colour, label=cause)
        bottom += vals
    ax2.set(xlabel="share of trials", title="How trials end", xlim=(0, 1))
    ax2.invert_yaxis()
    ax2.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, frameon=False)
    left = [100 * c.hard_left_share for c in run.controllers if c.hard_left_share is not None]
    ax3.hist(left, bins=np.linspace(0, 100, 11), color="#1f77b4", edgecolor="k")
    ax3.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax3.set(xlabel="hard turns to the left (%)", ylabel="controllers", title="Turn-direction bias")
    fig.suptitle(f"Behaviour on {run.terrain} (arena {run.arena_seed}), {run.trials} trials x {run.cycles} cycles")
    fig.savefig(out, dpi=110)
    plt.close(fig)


__all__ = [
    "COLUMNS",
    "END_CAUSES",
    "BehaviourRun",
    "ControllerBehaviour",
    "behaviour",
    "behaviour_table",
    "classify_ends",
    "plot_behaviour",
    "record",
    "summarise",
]
