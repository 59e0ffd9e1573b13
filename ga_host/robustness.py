"""Fig. 5 as a computation: the best controllers from random poses on each terrain, over several arenas.

``rover analyze robustness`` runs every controller ``trials`` times on every (terrain, arena seed)
pair; per terrain it reports each figure's mean over arena seeds (the figure set beside the paper's),
its spread over them (sd, min, max of the arenas' means over controllers), the default arena's
figures (``plant.terrain.ARENA_SEED``, each named terrain's fixed arena) and every arena's, so no
conclusion rests on one layout. Figures: fitness (eq. 2), exploration % (eq. 3, the squares the
rover's footprint touched) and the centre-square exploration % beside it. The result is a
:class:`ga_host.robustness_results.RobustnessResult`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from firmware_model.genome import quantize
from ga_host.analyses import PAPER, per_genome, termination_names
from ga_host.evaluators import Evaluator, PartsProgress
from ga_host.results import GenomeSummary
from ga_host.robustness_results import (
    ROBUST_KEYS,
    ArenaFigures,
    ControllerOverArenas,
    OverArenas,
    OverControllers,
    RobustnessResult,
    TerrainFigures,
)
from plant import TERRAIN_NAMES
from plant.terrain import ARENA_SEED

#: ``rover analyze robustness``'s arenas: the named terrains' fixed arena first, then the next four seeds
ROBUSTNESS_ARENA_SEEDS = tuple(ARENA_SEED + i for i in range(5))


def _over_controllers(values: list[float]) -> OverControllers:
    v = np.array(values, dtype=np.float64)
    return OverControllers(float(v.mean()), float(v.std()))


def _arena_summary(rows: list[GenomeSummary], labels: list[str]) -> ArenaFigures:
    """One arena of one terrain: the figures over controllers and the per-controller rows."""
    return ArenaFigures(
        _over_controllers([r.fitness for r in rows]),
        _over_controllers([r.exploration_pct for r in rows]),
        _over_controllers([r.exploration_centre_pct for r in rows]),
        dict(zip(labels, rows, strict=True)),
    )


def _controller_over_arenas(rows: list[GenomeSummary]) -> ControllerOverArenas:
    """One controller's figures' means over its arenas, its fitness sd over them, its endings summed."""
    return ControllerOverArenas(
        float(np.mean([r.fitness for r in rows])),
        float(np.mean([r.exploration_pct for r in rows])),
        float(np.mean([r.exploration_centre_pct for r in rows])),
        float(np.std([r.fitness for r in rows])),
        {n: sum(r.terminations[n] for r in rows) for n in rows[0].terminations},
    )


def _figure_over_arenas(arena_means: list[float], controller_means: list[float]) -> OverArenas:
    means = np.array(arena_means, dtype=np.float64)
    return OverArenas(
        float(means.mean()), float(np.std(controller_means)), float(means.std()), float(means.min()), float(means.max())
    )


def _over_arenas(arenas: dict[int, ArenaFigures], labels: list[str]) -> TerrainFigures:
    """One terrain over its arenas: each figure's mean over arena seeds (the headline) and its spread over
    them (sd, min, max of the per-arena means over controllers); the sd over controllers of the
    per-controller means over arenas; per controller its figures' means over arenas."""
    per_arena = list(arenas.values())
    controllers = {lab: _controller_over_arenas([a.controllers[lab] for a in per_arena]) for lab in labels}
    cs = list(controllers.values())
    return TerrainFigures(
        _figure_over_arenas([a.fitness.mean for a in per_arena], [c.fitness for c in cs]),
        _figure_over_arenas([a.exploration_pct.mean for a in per_arena], [c.exploration_pct for c in cs]),
        _figure_over_arenas([a.exploration_centre_pct.mean for a in per_arena], [c.exploration_centre_pct for c in cs]),
        controllers,
        default_arena=arenas.get(ARENA_SEED),
        arenas=arenas,
    )


def robustness(
    controllers: list[tuple[str, npt.NDArray[np.float64]]],
    evaluator: Evaluator,
    *,
    trials: int = 100,
    cycles: int = 10_000,
    seed: int = 1000,
    terrains: tuple[str, ...] = TERRAIN_NAMES,
    arena_seeds: tuple[int, ...] = ROBUSTNESS_ARENA_SEEDS,
    progress: PartsProgress | None = None,
) -> RobustnessResult:
    """Fig. 5: every controller ``trials`` times from random poses on each terrain, in each of its arenas
    ``arena_seeds``; per terrain the figures' mean over arena seeds, their spread over them, the default
    arena's figures (``default_arena``, None when ``ARENA_SEED`` is not among them) and every arena's."""
    if not arena_seeds or len(set(arena_seeds)) != len(arena_seeds):
        raise ValueError(f"arena seeds must be distinct and at least one, got {list(arena_seeds)}")
    labels = [c[0] for c in controllers]
    genomes_q14 = quantize(np.stack([c[1] for c in controllers]))
    names = termination_names()
    plan = [(t, a) for t in terrains for a in arena_seeds]
    from plant.evaluate import TrialSpec  # the plant's heavy modules: where trials run

    jobs = [(genomes_q14, TrialSpec(t, trials, cycles, seed, a)) for t, a in plan]
    results = dict(zip(plan, evaluator.evaluate_many(jobs, progress), strict=True))
    per_terrain = {}
    for terrain in terrains:
        arenas = {a: _arena_summary(per_genome(results[terrain, a], names), labels) for a in arena_seeds}
        per_terrain[terrain] = _over_arenas(arenas, labels)
    return RobustnessResult(
        trials,
        cycles,
        seed,
        list(arena_seeds),
        ARENA_SEED,
        labels,
        per_terrain,
        PAPER["robustness_fitness"],
        PAPER["exploration_pct"],
    )


def _spread(f: OverArenas, n_arenas: int, fmt: str) -> str:
    """``mean (sd s over arenas; min–max)`` of a terrain's figure, or just the mean for one arena."""
    m = format(f.mean, fmt)
    if n_arenas == 1:
        return m
    lo, hi = format(f.arena_min, fmt), format(f.arena_max, fmt)
    return f"{m} (sd {format(f.arena_std, fmt)}; {lo}–{hi})"


ROBUST_CSV_COLUMNS = (
    "terrain,arena_seed,"
    + ",".join(f"{k}_mean,{k}_std,{k}_arena_std,{k}_arena_min,{k}_arena_max" for k in ROBUST_KEYS)
    + ",paper_fitness,paper_exploration_pct"
)


def robustness_table(res: RobustnessResult) -> tuple[str, str]:
    """(markdown, csv) of a robustness result: per terrain the mean over arena seeds with its spread, the
    default arena beside it and the paper's figure; then every arena. CSV: one ``arena_seed=all`` row per
    terrain (over arenas) and one row per arena."""
    seeds = res.arena_seeds
    default = res.default_arena_seed
    md = [
        "| terrain | fitness: mean over arenas (sd over arenas; min–max) | default arena | paper "
        "| exploration % (footprint) over arenas | default arena | centre-square % over arenas | paper |",
        "|---|---|---|---|---|---|---|---|",
    ]
    csv = [ROBUST_CSV_COLUMNS]
    arena_rows = [
        "| terrain | arena seed | fitness | exploration % (footprint) | centre-square % |",
        "|---|---|---|---|---|",
    ]
    for t, r in res.terrains.items():
        pf, pe = res.paper_fitness.get(t, float("nan")), res.paper_exploration_pct.get(t, float("nan"))
        d, n = r.default_arena, len(r.arenas)
        df = "—" if d is None else f"{d.fitness.mean:.3f}"
        de = "—" if d is None else f"{d.exploration_pct.mean:.1f}"
        md.append(
            f"| {t} | {_spread(r.fitness, n, '.3f')} | {df} | {pf:.2f} | {_spread(r.exploration_pct, n, '.1f')} "
            f"| {de} | {_spread(r.exploration_centre_pct, n, '.1f')} | {pe:.1f} |"
        )
        figures = ",".join(
            f"{f.mean!r},{f.std!r},{f.arena_std!r},{f.arena_min!r},{f.arena_max!r}" for _, f in r.figures()
        )
        csv.append(f"{t},all,{figures},{pf},{pe}")
        for a, ar in r.arenas.items():
            figures = ",".join(f"{f.mean!r},{f.std!r},,," for _, f in ar.figures())
            csv.append(f"{t},{a},{figures},{pf},{pe}")
            arena_rows.append(
                f"| {t} | {a}{' (default)' if a == default else ''} | {ar.fitness.mean:.3f} ± "
                f"{ar.fitness.std:.3f} | {ar.exploration_pct.mean:.1f} ± {ar.exploration_pct.std:.1f} | "
                f"{ar.exploration_centre_pct.mean:.1f} ± {ar.exploration_centre_pct.std:.1f} |"
            )
    note = (
        f"\nFigures over {len(seeds)} arena seed(s) ({', '.join(map(str, seeds))}): the mean over arenas is the "
        "figure set beside the paper's; the spread is over the arenas' means over controllers. "
        f"'default arena' is arena {default}, each named terrain's fixed arena. Exploration (eq. 3) counts the "
        "squares the rover's footprint touched, obstacle squares excluded; 'centre-square' counts only the "
        "square under the rover's centre. Per arena (mean ± sd over controllers):\n"
    )
    return "\n".join(md) + "\n" + note + "\n" + "\n".join(arena_rows) + "\n", "\n".join(csv) + "\n"
