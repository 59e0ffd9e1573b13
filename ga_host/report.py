"""docs/results.md from real data: the run directories and the analyses' JSON, set beside the paper.

Every number in the page is read from the runs (config.json, generations.csv) and from
the JSON the analyses wrote next to their figures (read back as their result types,
``from_json``); nothing is typed in by hand except the paper's own figures
(:data:`ga_host.analyses.PAPER`) and optional notes.
"""

from __future__ import annotations

import json
import platform
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.spec import N_GRID_SQUARES
from ga_host.analyses import PAPER
from ga_host.results import SwapResult, SweepResult
from ga_host.robustness_results import OverArenas, RobustnessResult
from ga_host.rundir import RunDir
from plant import TERRAIN_NAMES


def _fmt_range(values: list[float], digits: int = 2) -> str:
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return f"{v[0]:.{digits}f}"
    return f"{v.mean():.{digits}f} (range {v.min():.{digits}f}–{v.max():.{digits}f}, n = {v.size})"


def _verdict(ours: float, lo: float, hi: float, tol: float = 0.0) -> str:
    if lo - tol <= ours <= hi + tol:
        return "within"
    return "below" if ours < lo else "above"


#: the generation whose best's threshold the paper reports (~0.3 by generation 50, Fig. 6)
PAPER_THRESHOLD_GENERATION = 50


def threshold_generation_label(gens: list[int]) -> str:
    """The run table's column of the best's threshold at the paper's generation (or a shorter run's last):
    named by the generation the cells hold, never a generation the runs did not reach."""
    if len(set(gens)) == 1:
        return f"best's threshold (gen {gens[0]})"
    return f"best's threshold (gen {PAPER_THRESHOLD_GENERATION}, or a shorter run's last)"


def run_table(dirs: list[str]) -> tuple[str, dict[str, list[float]]]:
    """Per-run markdown table (seed, final best/mean, thresholds, best ever, mean seconds per generation -- the
    statistic ``rover evolve`` prints, :func:`ga_host.evolution.mean_seconds_per_generation`) and its data."""
    from ga_host.evolution import mean_seconds_per_generation

    lines: list[str] = []
    data: dict[str, list[float]] = {
        "final_best": [],
        "final_mean": [],
        "final_threshold": [],
        "threshold_gen50": [],
        "sec_per_gen": [],
        "gen50": [],
    }
    for d in dirs:
        run = RunDir(d)
        p = run.params()
        rows = run.read_rows()
        last = rows[-1]
        g50 = rows[min(PAPER_THRESHOLD_GENERATION, len(rows) - 1)]
        spg = mean_seconds_per_generation(rows)
        data["final_best"].append(last["best"])
        data["final_mean"].append(last["mean"])
        data["final_threshold"].append(last["best_threshold"])
        data["threshold_gen50"].append(g50["best_threshold"])
        data["gen50"].append(int(g50["generation"]))
        data["sec_per_gen"].append(spg)
        lines.append(
            f"| {Path(d).name} | {p.seed} | {len(rows)} | {last['best']:.3f} | {last['mean']:.3f} | "
            f"{last['best_threshold']:.3f} | {g50['best_threshold']:.3f} (gen {int(g50['generation'])}) | "
            f"{max(r['best'] for r in rows):.3f} | {spg:.2f} |"
        )
    head = [
        "| run | seed | generations | best (final gen) | mean (final gen) | best's threshold (final) | "
        f"{threshold_generation_label([int(g) for g in data['gen50']])} | best ever | "
        "mean s / generation (as `rover evolve`) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(head + lines) + "\n", data


def previous_ours(results_md: str) -> dict[str, str]:
    """The "ours" column of an earlier results.md's ours-vs-paper table, by quantity (its first column)."""
    out: dict[str, str] = {}
    in_table = False
    for ln in results_md.split("## Ours beside the paper", 1)[-1].splitlines():
        if not ln.startswith("|"):
            if in_table:
                break
            continue
        in_table = True
        cells = ln.strip().strip("|").split("|")
        if len(cells) >= 3 and not cells[0].strip().startswith("---") and cells[0].strip() != "quantity":
            out[cells[0].strip()] = cells[2].strip()
    return out


def _with_previous(rows: list[str], previous: dict[str, str] | None, label: str) -> list[str]:
    """The table's rows with a column of the previous figures inserted after "ours": the earlier page's figure
    of the same quantity (empty for a quantity it did not have)."""
    if previous is None:
        return rows
    out = []
    for i, ln in enumerate(rows):
        cells = ln.strip("|").split("|")
        extra = label if i == 0 else "---" if i == 1 else previous.get(cells[0].strip(), "")
        out.append("|" + "|".join([*cells[:3], f" {extra} ", *cells[3:]]) + "|")
    return out


def comparison_table(
    data: dict[str, list[float]],
    robust: RobustnessResult | None,
    obstacle_squares: dict[str, int] | None,
    previous: dict[str, str] | None = None,
    previous_label: str = "previous",
) -> str:
    """The side-by-side table: the paper's figures and ours (and an earlier reproduction's, when given)."""
    lo, hi = PAPER["best_fitness_final"]
    rows = ["| quantity | paper | ours | ours vs paper |", "|---|---|---|---|"]
    fb = float(np.mean(data["final_best"]))
    rows.append(
        f"| best fitness, final generation (mean of runs) | {lo:.2f}–{hi:.2f} | "
        f"{_fmt_range(data['final_best'])} | {_verdict(fb, lo, hi)} |"
    )
    t50 = float(np.mean(data["threshold_gen50"]))
    g50 = min(data["gen50"])
    rows.append(
        f"| best individual's threshold at generation {g50} | ~{PAPER['threshold_by_gen50']:.1f} | "
        f"{_fmt_range(data['threshold_gen50'])} | {_verdict(t50, 0.25, 0.35)} (±0.05) |"
    )
    tf = float(np.mean(data["final_threshold"]))
    rows.append(
        f"| best individual's threshold, final generation | ~0.3 (0.23–0.37 in Fig. 6) | "
        f"{_fmt_range(data['final_threshold'])} | {_verdict(tf, 0.23, 0.37)} |"
    )
    if robust is not None:
        for t in [t for t in TERRAIN_NAMES if t in robust.terrains]:
            rows += _robustness_rows(robust, t)
    if obstacle_squares:
        for t, n in obstacle_squares.items():
            rows.append(
                f"| obstacle squares of `{t}` (of {N_GRID_SQUARES}) | {PAPER['obstacle_squares'].get(t, '—')} | {n} | |"
            )
    return "\n".join(_with_previous(rows, previous, previous_label)) + "\n"


#: how close to the paper a robustness row must be (issue 12's goal: fitness within 0.07, exploration 5 points)
ROBUST_TOL = 0.07
EXPLORE_TOL = 5.0
#: how close the mean over arena seeds should be to the default arena's figure (issue 21's goal)
GENERALISE_FITNESS_TOL = 0.05
GENERALISE_EXPLORE_TOL = 5.0


def _robustness_rows(robust: RobustnessResult, t: str) -> list[str]:
    """Terrain t's rows: the paper's test on the paper's setting (its one arena: our default arena) beside the
    paper's figure, then the mean over arena seeds -- generalisation to new layouts, our own row (no paper
    figure) -- beside the default arena's. Without the default arena among the seeds, the mean over arenas
    stands beside the paper's figure."""
    r = robust.terrains[t]
    n_arenas = len(robust.arena_seeds) or 1
    size = f"{robust.trials} x {robust.cycles} cycles"
    over = f"mean over {n_arenas} arenas" if n_arenas > 1 else "one arena"
    pf, pe = PAPER["robustness_fitness"].get(t), PAPER["exploration_pct"].get(t)
    d = r.default_arena
    rows: list[str] = []
    if d is not None:
        seed = robust.default_arena_seed
        if pf is not None:
            rows.append(
                f"| robustness fitness on `{t}` ({size}, default arena {seed}: the paper's setting) | ~{pf:.2f} | "
                f"{d.fitness.mean:.3f} (sd {d.fitness.std:.3f} over controllers) | "
                f"{_verdict(d.fitness.mean, pf - ROBUST_TOL, pf + ROBUST_TOL)} (±{ROBUST_TOL:g}) |"
            )
        if pe is not None:
            rows.append(
                f"| exploration on `{t}` (eq. 3, footprint, default arena {seed}: the paper's setting) | "
                f"{pe:.1f} % | {d.exploration_pct.mean:.1f} % (sd {d.exploration_pct.std:.1f} over controllers); "
                f"centre square {d.exploration_centre_pct.mean:.1f} % | "
                f"{_verdict(d.exploration_pct.mean, pe - EXPLORE_TOL, pe + EXPLORE_TOL)} (±{EXPLORE_TOL:g} points) |"
            )
    if pf is not None:
        ours = f"{r.fitness.mean:.3f}{_arena_spread(r.fitness, len(r.arenas), '.3f')}"
        if d is None:
            cmp = f"~{pf:.2f} | {ours} | {_verdict(r.fitness.mean, pf - ROBUST_TOL, pf + ROBUST_TOL)} (±{ROBUST_TOL:g})"
        else:
            beside = _beside_default(r.fitness.mean, d.fitness.mean, GENERALISE_FITNESS_TOL)
            cmp = f"— (new layouts) | {ours} | {beside}"
        rows.append(f"| robustness fitness on `{t}` ({size}, {over}) | {cmp} |")
    if pe is not None:
        spread = _arena_spread(r.exploration_pct, len(r.arenas), ".1f")
        ours = f"{r.exploration_pct.mean:.1f} %{spread}; centre square {r.exploration_centre_pct.mean:.1f} %"
        if d is None:
            verdict = _verdict(r.exploration_pct.mean, pe - EXPLORE_TOL, pe + EXPLORE_TOL)
            cmp = f"{pe:.1f} % | {ours} | {verdict} (±{EXPLORE_TOL:g} points)"
        else:
            cmp = (
                f"— (new layouts) | {ours} | "
                f"{_beside_default(r.exploration_pct.mean, d.exploration_pct.mean, GENERALISE_EXPLORE_TOL)}"
            )
        rows.append(f"| exploration on `{t}` (eq. 3, footprint, {over}) | {cmp} |")
    return rows


def _beside_default(over: float, default: float, tol: float) -> str:
    """How the mean over arenas stands beside the default arena's figure (generalisation, no paper figure)."""
    diff = over - default
    return f"{'within' if abs(diff) <= tol else 'outside'} ±{tol:g} of the default arena ({diff:+.3g})"


def _arena_spread(f: OverArenas, n_arenas: int, fmt: str) -> str:
    """`` (sd s over arenas, min–max)`` of a robustness figure over ``n_arenas`` arenas; nothing for one."""
    if n_arenas <= 1:
        return ""
    lo, hi = format(f.arena_min, fmt), format(f.arena_max, fmt)
    return f" (sd {format(f.arena_std, fmt)} over arenas, {lo}–{hi})"


def _obstacle_squares() -> dict[str, int] | None:
    """Obstacle squares per terrain (paper eq. 3's S_obstacles) from the plant's arenas."""
    try:
        from plant.arena import load_terrain
    except ImportError:
        return None
    return {t: load_terrain(t).n_obstacle_squares for t in TERRAIN_NAMES}


def build_results_md(
    dirs: list[str], figures: Path, command: str, notes: str = "", previous: tuple[str, str] | None = None
) -> str:
    """The whole page; ``figures`` holds fig4_fitness.*, fig5_robustness.*, fig6_threshold_swap.*,
    fig7_threshold_sweep.*, fig8_behaviour.*; ``previous`` = (label, an earlier results.md) adds its figures
    beside ours (matched by quantity)."""
    figures = Path(figures)
    robust_json = _load(figures / "fig5_robustness.json")
    robust = None if robust_json is None else RobustnessResult.from_json(robust_json)
    swap_json = _load(figures / "fig6_threshold_swap.json")
    swap = None if swap_json is None else SwapResult.from_json(swap_json)
    sweep_json = _load(figures / "fig7_threshold_sweep.json")
    sweep = None if sweep_json is None else SweepResult.from_json(sweep_json)
    prev = None if previous is None else previous_ours(previous[1])
    runs_md, data = run_table(dirs)
    p0 = RunDir(dirs[0]).params()
    cfg = RunDir(dirs[0]).read_config()
    v = cfg.get("versions", {})
    out = [
        "# Results: the paper's experiment reproduced",
        "",
        f"Generated {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')} on {platform.node() or 'this host'} by",
        "",
        f"    {command}",
        "",
        f"from {len(dirs)} evolutionary run(s) of {p0.generations} generations, population {p0.population} "
        f"(best {p0.parents} x {p0.offspring} offspring, mutation {p0.mutation_rate:.0%} per gene, "
        f"U[-{p0.mutation_size:g}, {p0.mutation_size:g}]), {p0.trials} trials x {p0.cycles} cycles on "
        f"`{p0.terrain}`; versions: python {v.get('python')}, numpy {v.get('numpy')}, pymunk {v.get('pymunk')}, "
        f"rover-hil {v.get('rover-hil')}. Generations are numbered from 0 (the random initial population).",
        "",
        "## Ours beside the paper",
        "",
        comparison_table(data, robust, _obstacle_squares(), prev, previous[0] if previous else "previous"),
        "## Fig. 4: fitness and threshold by generation",
        "",
        "![Fig. 4](fig4_fitness.png)",
        "",
        _read(figures / "fig4_fitness.md"),
        "### Runs",
        "",
        runs_md,
    ]
    out += _analysis_sections(figures, robust, swap, sweep)
    if notes.strip():
        out += ["## Where ours differs, and why", "", notes.strip(), ""]
    return "\n".join(out).rstrip() + "\n"


def _analysis_sections(
    figures: Path, robust: RobustnessResult | None, swap: SwapResult | None, sweep: SweepResult | None
) -> list[str]:
    """The page's sections after Fig. 4: Fig. 5, Fig. 6, the threshold landscape, the behaviour analysis
    (each only when its JSON is there)."""
    out: list[str] = []
    if robust is not None:
        out += [
            "## Fig. 5: robustness and exploration on three terrains",
            "",
            f"The best controller of each run's last generation, {robust.trials} trials x {robust.cycles} "
            f"cycles from random poses (trial seed {robust.seed}) in each of the arena seeds "
            f"{', '.join(map(str, robust.arena_seeds)) or '(the fixed arena)'} of every terrain. The paper "
            "tested on its one arena, so the ours-vs-paper rows use the default arena "
            f"({robust.default_arena_seed}); the mean over arena seeds, with its spread, stands beside them as "
            "our own row (generalisation to new layouts; the paper has no such figure).",
            "",
            "![Fig. 5](fig5_robustness.png)",
            "",
            _read(figures / "fig5_robustness.md"),
        ]
    if swap is not None:
        out += [
            "## Fig. 6: threshold swap",
            "",
            f"Run `{Path(swap.run).name}`: the best of generation {swap.gen} with its own threshold and "
            f"with the best threshold of generation {swap.threshold_of}, and the reverse; "
            f"{swap.trials} trials x {swap.cycles} cycles on `{swap.terrain}`.",
            "",
            "![Fig. 6](fig6_threshold_swap.png)",
            "",
            _read(figures / "fig6_threshold_swap.md"),
        ]
    if sweep is not None:
        out += [
            "## The threshold landscape",
            "",
            f"The same controllers with their threshold gene alone swept (weights fixed), {sweep.trials} trials "
            f"x {sweep.cycles} cycles on `{sweep.terrain}` (arena {sweep.arena_seed}): where the fitness "
            "peaks, and how the trials end on either side of the peak.",
            "",
            "![threshold landscape](fig7_threshold_sweep.png)",
            "",
            _read(figures / "fig7_threshold_sweep.md"),
        ]
    behaviour = _load(figures / "fig8_behaviour.json")
    if behaviour is not None:
        out += [
            "## How the controllers drive, and how their trials end",
            "",
            f"`rover analyze behaviour`: the same controllers, {behaviour['trials']} trials x {behaviour['cycles']} "
            f"cycles on `{behaviour['terrain']}` (arena {behaviour['arena_seed']}, trial seed {behaviour['seed']}), "
            "observed cycle by cycle on the fast path's own trajectories (definitions in the README).",
            "",
            "![behaviour](fig8_behaviour.png)",
            "",
            _read(figures / "fig8_behaviour.md"),
        ]
    return out


def _load(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _read(path: Path) -> str:
    return path.read_text() + "\n" if path.is_file() else ""


def swap_choice(dirs: list[str]) -> tuple[str, int, int]:
    """Fig. 6's subject: the run and early generation H (<= half the run) whose best individual's threshold
    differs most from the final best's -- the co-evolution the swap test probes; ties to the first run."""
    best = (-1.0, dirs[0], 0, 0)
    for d in dirs:
        rows = RunDir(d).read_rows()
        last = int(rows[-1]["generation"])
        early = [r for r in rows if int(r["generation"]) <= last // 2]
        h = max(early, key=lambda r: abs(r["best_threshold"] - rows[-1]["best_threshold"]))
        gap = abs(h["best_threshold"] - rows[-1]["best_threshold"])
        if gap > best[0]:
            best = (gap, d, last, int(h["generation"]))
    return best[1], best[2], best[3]
