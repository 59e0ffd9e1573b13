"""The paper's analyses as computations: threshold swap (Fig. 6), fitness by generation (Fig. 4), the
paper's figures and the controller loaders they share with robustness (Fig. 5, :mod:`ga_host.robustness`).

They return the result types of :mod:`ga_host.results` (``to_json()``: the JSON the commands print)
and build their tables as markdown and CSV text; the figures are drawn by :mod:`ga_host.plots`.
Controllers are given as genome files or run directories, resolved by :mod:`ga_host.genome_source` as on every
command (a run directory stands for its hall-of-fame best; ``LAST_BEST`` asks for its last generation's best,
the paper's "best controller from the last generation of each run").
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np
import numpy.typing as npt

from firmware_model.genome import quantize
from firmware_model.spec import THRESHOLD_GENE
from ga_host.evaluators import Evaluator, PartsProgress
from ga_host.genome_source import HALL_OF_FAME, GenomeSource, resolve_genome
from ga_host.results import (
    CURVE_KEYS,
    Band,
    CurvesAggregate,
    CurvesResult,
    GenomeSummary,
    Json,
    MeanStd,
    RunCurve,
    SwapCase,
    SwapResult,
)
from ga_host.rundir import RunDir
from plant.terrain import ARENA_SEED

if TYPE_CHECKING:
    from plant.evaluate import EvalResult

#: ``rover analyze robustness``'s arenas: the named terrains' fixed arena first, then the next four seeds
ROBUSTNESS_ARENA_SEEDS = tuple(ARENA_SEED + i for i in range(5))


#: the paper's figures (III, IV) that our results are set beside
class PaperFigures(TypedDict):
    """The paper's figures the reproduction is compared with."""

    best_fitness_final: tuple[float, float]
    threshold_by_gen50: float
    robustness_fitness: dict[str, float]
    exploration_pct: dict[str, float]
    obstacle_squares: dict[str, int]


PAPER: PaperFigures = {
    "best_fitness_final": (0.69, 0.79),
    "threshold_by_gen50": 0.3,
    "robustness_fitness": {"original": 0.5, "rough": 0.5, "obstacles": 0.38},
    "exploration_pct": {"original": 41.8, "rough": 42.4, "obstacles": 38.3},
    "obstacle_squares": {"original": 37, "rough": 37, "obstacles": 91},
}


def termination_names() -> tuple[str, ...]:
    from plant import TERMINATION_NAMES

    return TERMINATION_NAMES


def load_controllers(paths: list[str], run_genome: str = HALL_OF_FAME) -> list[GenomeSource]:
    """Every controller named on the command line (:func:`ga_host.genome_source.resolve_genome`, the one
    resolver: a run directory is its hall-of-fame best, or with ``run_genome=LAST_BEST`` its last generation's
    best); GenomeError / RunDirError with a clear line on a bad one."""
    return [resolve_genome(path, run_genome) for path in paths]


def per_genome(result: EvalResult, names: tuple[str, ...]) -> list[GenomeSummary]:
    """Per-genome summaries of an EvalResult: fitness (eq. 2), its std over trials, exploration % (footprint
    and centre), causes."""
    fit_trials = np.asarray(result.fitness, dtype=np.float64)
    expl = np.asarray(result.exploration, dtype=np.float64)
    centre = np.asarray(result.exploration_centre, dtype=np.float64)
    term = np.asarray(result.termination)
    out = []
    for i in range(fit_trials.shape[0]):
        counts = {n: int(np.sum(term[i] == k)) for k, n in enumerate(names)}
        out.append(
            GenomeSummary(
                float(fit_trials[i].mean()),
                float(fit_trials[i].std()),
                100.0 * float(expl[i].mean()),
                100.0 * float(centre[i].mean()),
                counts,
            )
        )
    return out


def with_threshold(genes: npt.NDArray[np.float64], threshold: float) -> npt.NDArray[np.float64]:
    """A copy of ``genes`` with gene 43 (the ground-sensor threshold) replaced."""
    g = np.array(genes, dtype=np.float64)
    g[THRESHOLD_GENE] = threshold
    return g


def threshold_swap(
    run: RunDir,
    gen: int,
    threshold_of: int,
    evaluator: Evaluator,
    *,
    trials: int = 100,
    cycles: int | None = None,
    seed: int = 1000,
    terrain: str | None = None,
    arena_seed: int | None = None,
    progress: PartsProgress | None = None,
) -> SwapResult:
    """Fig. 6: best of ``gen`` with its own threshold and with the best threshold of ``threshold_of``, and
    reverse; on the run's terrain and arena unless ``terrain`` / ``arena_seed`` say otherwise."""
    params = run.params()
    cycles = params.cycles if cycles is None else cycles
    terrain = params.terrain if terrain is None else terrain
    arena_seed = params.arena_seed if arena_seed is None else arena_seed
    a, b = run.load_best_genome(gen), run.load_best_genome(threshold_of)
    ta, tb = float(a[THRESHOLD_GENE]), float(b[THRESHOLD_GENE])
    cases = [
        (f"gen {gen}, own threshold", gen, ta),
        (f"gen {gen}, threshold of gen {threshold_of}", gen, tb),
        (f"gen {threshold_of}, own threshold", threshold_of, tb),
        (f"gen {threshold_of}, threshold of gen {gen}", threshold_of, ta),
    ]
    genomes = np.stack([with_threshold(a if g == gen else b, t) for _, g, t in cases])
    from plant.evaluate import TrialSpec  # the plant's heavy modules: where trials run

    result = evaluator.evaluate(quantize(genomes), TrialSpec(terrain, trials, cycles, seed, arena_seed), progress)
    rows = per_genome(result, termination_names())
    out_cases = [SwapCase(lab, g, t, r) for (lab, g, t), r in zip(cases, rows, strict=True)]
    return SwapResult(str(run.path), gen, threshold_of, trials, cycles, seed, terrain, arena_seed, out_cases)


def threshold_swap_table(res: SwapResult) -> tuple[str, str]:
    """(markdown, csv) of a threshold-swap result."""
    md = [
        "| individual | threshold | fitness | sd over trials | exploration % (footprint) | centre-square % |",
        "|---|---|---|---|---|---|",
    ]
    csv = ["label,individual_of,threshold,fitness,fitness_trial_std,exploration_pct,exploration_centre_pct"]
    for c in res.cases:
        f = c.figures
        md.append(
            f"| {c.label} | {c.threshold:.3f} | {f.fitness:.3f} | {f.fitness_trial_std:.3f} | "
            f"{f.exploration_pct:.1f} | {f.exploration_centre_pct:.1f} |"
        )
        csv.append(
            f'"{c.label}",{c.individual_of},{c.threshold!r},{f.fitness!r},'
            f"{f.fitness_trial_std!r},{f.exploration_pct!r},{f.exploration_centre_pct!r}"
        )
    return "\n".join(md) + "\n", "\n".join(csv) + "\n"


def _band(arr: npt.NDArray[np.float64]) -> Band:
    return Band(arr.mean(axis=0).tolist(), arr.std(axis=0).tolist(), arr.min(axis=0).tolist(), arr.max(axis=0).tolist())


#: the run parameters that make runs alike enough to average (the seed is what is meant to differ)
ALIKE_PARAMS = (
    "population",
    "offspring",
    "mutation_rate",
    "mutation_size",
    "trials",
    "cycles",
    "terrain",
    "arena_seed",
)


def run_differences(dirs: list[str], rows: list[int], params: list[dict[str, Any]]) -> list[str]:
    """What makes these runs unlike (one phrase each; empty: alike): a parameter of :data:`ALIKE_PARAMS` that
    differs, or a different number of generations done (averaging would cut every run to the shortest)."""
    found = []
    for key in ALIKE_PARAMS:
        values = [p.get(key) for p in params]
        if len(set(map(repr, values))) > 1:
            found.append(f"{key} differs: " + ", ".join(f"{d} {v}" for d, v in zip(dirs, values, strict=True)))
    if len(set(rows)) > 1:
        found.append(
            f"generations done differ ({', '.join(f'{d} {n}' for d, n in zip(dirs, rows, strict=True))}): "
            f"averaged over the first {min(rows)}"
        )
    return found


def runs_curves(dirs: list[str], allow_mixed: bool = False) -> CurvesResult:
    """Fig. 4 data: per-run rows of generations.csv, and the mean/min/max/std over runs by generation.

    Unlike runs (:func:`run_differences`) are a ValueError naming the difference unless ``allow_mixed``; then
    they are averaged over the generations all have and the result's ``mixed`` says what was cut or mixed."""
    runs, params = [], []
    for d in dirs:
        run = RunDir(d)
        params.append(run.read_config()["params"])
        rows = run.read_rows()
        if not rows:
            raise ValueError(f"{d}: generations.csv has no rows yet")
        runs.append((str(d), rows))
    mixed = run_differences([d for d, _ in runs], [len(r) for _, r in runs], params)
    if mixed and not allow_mixed:
        raise ValueError(
            f"runs unlike, not averaged: {mixed[0]}" + (f" (and {len(mixed) - 1} more)" if mixed[1:] else "")
        )
    n = min(len(r) for _, r in runs)
    stacked = {k: np.array([[row[k] for row in rows[:n]] for _, rows in runs]) for k in CURVE_KEYS}
    from ga_host.halloffame import HallOfFame

    hofs = [HallOfFame.read(d) for d, _ in runs]
    hof_curve, hall_of_fame = None, None
    if all(h is not None and len(h.history) >= n for h in hofs):
        arr = np.array([[row["hof_fitness"] for row in h.history[:n]] for h in hofs if h is not None])
        hof_curve = MeanStd(arr.mean(axis=0).tolist(), arr.std(axis=0).tolist())
        hall_of_fame = {d: h.best_in(d) for (d, _), h in zip(runs, hofs, strict=True) if h is not None}
    agg = CurvesAggregate(list(range(n)), **{k: _band(stacked[k]) for k in CURVE_KEYS}, hall_of_fame=hof_curve)
    per_run = {d: RunCurve(**{k: [row[k] for row in rows] for k in CURVE_KEYS}) for d, rows in runs}
    return CurvesResult([d for d, _ in runs], n, agg, per_run, hall_of_fame, mixed)


def curves_table(res: CurvesResult) -> tuple[str, str]:
    """(markdown, csv) of Fig. 4's averaged curves (markdown: every 10th generation and the last)."""
    a = res.aggregate
    gens = a.generation
    csv = [
        "generation,best_mean,best_std,mean_mean,mean_std,best_threshold_mean,best_threshold_std,mean_threshold_mean"
    ]
    for i, g in enumerate(gens):
        csv.append(
            f"{g},{a.best.mean[i]!r},{a.best.std[i]!r},{a.mean.mean[i]!r},"
            f"{a.mean.std[i]!r},{a.best_threshold.mean[i]!r},{a.best_threshold.std[i]!r},"
            f"{a.mean_threshold.mean[i]!r}"
        )
    several = len(res.runs) > 1
    hof = a.hall_of_fame

    def cell(curve: Band | MeanStd, i: int) -> str:  # "mean ± sd" over runs; one run has no spread to show
        m = curve.mean[i]
        return f"{m:.3f} ± {curve.std[i]:.3f}" if several else f"{m:.3f}"

    head = "| generation | best fitness | mean fitness | best's threshold | mean threshold |"
    rule = "|---|---|---|---|---|"
    if hof is not None:
        head, rule = head + " hall of fame (validation) |", rule + "---|"
    md = [head, rule]
    picks = sorted({*range(0, len(gens), 10), len(gens) - 1})
    for i in picks:
        line = (
            f"| {gens[i]} | {cell(a.best, i)} | {cell(a.mean, i)} | {cell(a.best_threshold, i)} | "
            f"{a.mean_threshold.mean[i]:.3f} |"
        )
        if hof is not None:
            line += f" {cell(hof, i)} |"
        md.append(line)
    if res.hall_of_fame:
        for d, b in res.hall_of_fame.items():
            if b:
                md.append(
                    f"\nHall of fame of {d}: generation {b['generation']}, validation fitness "
                    f"{b['validation_fitness']:.3f} ({b['genome']})"
                )
    return "\n".join(md) + "\n", "\n".join(csv) + "\n"


def write_outputs(out_png: str | Path, obj: Json, md: str, csv: str) -> dict[str, str]:
    """Beside the PNG: ``<stem>.md`` (table), ``<stem>.csv`` and ``<stem>.json`` (the full result)."""
    import json

    png = Path(out_png)
    png.parent.mkdir(parents=True, exist_ok=True)
    paths = {
        "png": str(png),
        "table_md": str(png.with_suffix(".md")),
        "table_csv": str(png.with_suffix(".csv")),
        "json": str(png.with_suffix(".json")),
    }
    Path(paths["table_md"]).write_text(md)
    Path(paths["table_csv"]).write_text(csv)
    Path(paths["json"]).write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n")
    return paths
