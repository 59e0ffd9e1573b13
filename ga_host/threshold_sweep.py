"""The threshold landscape: evolved controllers' fitness as their threshold gene alone is swept, weights fixed.

``rover analyze threshold-sweep`` answers "why does evolution settle the threshold where it does?":
every controller is evaluated with each threshold of a list (its 42 weights unchanged) on the same
trials, and per threshold the table gives the mean fitness over controllers, its sd, and how the
trials ended (a threshold too high misses rocks: crashes; too low sees rough ground as rocks:
turning and slowing). The controllers' own thresholds and the argmax per controller are beside.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from firmware_model.genome import quantize
from firmware_model.spec import THRESHOLD_GENE
from ga_host.analyses import per_genome, termination_names, with_threshold
from ga_host.evaluators import Evaluator, PartsProgress
from ga_host.results import SweepController, SweepResult, SweepRow
from plant.terrain import ARENA_SEED

#: the thresholds swept by default: dense around the paper's ~0.3 and ours
SWEEP_THRESHOLDS = (0.15, 0.20, 0.22, 0.24, 0.26, 0.28, 0.30, 0.33, 0.36, 0.40, 0.50, 0.70)


def threshold_sweep(
    controllers: list[tuple[str, npt.NDArray[np.float64]]],
    evaluator: Evaluator,
    *,
    thresholds: tuple[float, ...] = SWEEP_THRESHOLDS,
    trials: int = 100,
    cycles: int = 3000,
    seed: int = 1000,
    terrain: str = "original",
    arena_seed: int = ARENA_SEED,
    progress: PartsProgress | None = None,
) -> SweepResult:
    """Every controller with every threshold (weights fixed), ``trials`` trials of ``cycles`` cycles each."""
    if not thresholds or any(not 0.0 <= t <= 1.0 for t in thresholds):
        raise ValueError(f"thresholds must be in [0, 1], got {list(thresholds)}")
    genomes = np.stack([with_threshold(g, t) for _, g in controllers for t in thresholds])
    from plant.evaluate import TrialSpec  # the plant's heavy modules: where trials run

    result = evaluator.evaluate(quantize(genomes), TrialSpec(terrain, trials, cycles, seed, arena_seed), progress)
    rows = per_genome(result, termination_names())
    k = len(thresholds)
    per_controller: list[SweepController] = []
    for i, (label, genes) in enumerate(controllers):
        mine = rows[i * k : (i + 1) * k]
        fit_c = [r.fitness for r in mine]
        per_controller.append(
            SweepController(
                label,
                float(genes[THRESHOLD_GENE]),
                float(thresholds[int(np.argmax(fit_c))]),
                fit_c,
                [r.terminations for r in mine],
            )
        )
    summary = []
    names = termination_names()
    for j, t in enumerate(thresholds):
        fit = np.array([c.fitness[j] for c in per_controller])
        ends = {n: sum(c.terminations[j][n] for c in per_controller) for n in names}
        total = max(1, sum(ends.values()))
        summary.append(SweepRow(float(t), float(fit.mean()), float(fit.std()), {n: ends[n] / total for n in names}))
    return SweepResult(
        terrain,
        arena_seed,
        trials,
        cycles,
        seed,
        [float(t) for t in thresholds],
        summary,
        per_controller,
        float(np.mean([c.own_threshold for c in per_controller])),
        float(np.mean([c.best_threshold for c in per_controller])),
    )


def threshold_sweep_table(res: SweepResult) -> tuple[str, str]:
    """(markdown, csv) of a threshold sweep: one row per threshold."""
    names = termination_names()
    head = " | ".join(f"{n} %" for n in names)
    md = [
        f"| threshold | fitness (mean ± sd over controllers) | {head} |",
        "|---|---|" + "---|" * len(names),
    ]
    csv = ["threshold,fitness_mean,fitness_std," + ",".join(f"{n}_fraction" for n in names)]
    for row in res.summary:
        ends = " | ".join(f"{100 * row.fractions[n]:.0f}" for n in names)
        md.append(f"| {row.threshold:.2f} | {row.fitness_mean:.3f} ± {row.fitness_std:.3f} | {ends} |")
        fr = ",".join(repr(row.fractions[n]) for n in names)
        csv.append(f"{row.threshold!r},{row.fitness_mean!r},{row.fitness_std!r},{fr}")
    md.append("")
    md.append(
        f"{len(res.controllers)} controller(s), {res.trials} trials x {res.cycles} cycles on "
        f"`{res.terrain}` (arena {res.arena_seed}); their own thresholds average "
        f"{res.own_threshold_mean:.3f}, the best of the swept ones {res.best_threshold_mean:.3f}."
    )
    return "\n".join(md) + "\n", "\n".join(csv) + "\n"
