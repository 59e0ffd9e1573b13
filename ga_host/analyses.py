"""The paper's analyses as computations: threshold swap (Fig. 6), fitness by generation (Fig. 4), the
paper's figures and the controller loaders they share with robustness (Fig. 5, :mod:`ga_host.robustness`).

They return plain dicts (JSON-ready) and build their tables as markdown and CSV text;
the figures are drawn by :mod:`ga_host.plots`. Controllers are given as genome files or
run directories (a run directory stands for the best genome of its last generation,
the paper's "best controller from the last generation of each run").
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, TypedDict

import numpy as np

from firmware_model.genome import GenomeError, dequantize, load_any_q14, quantize
from firmware_model.spec import THRESHOLD_GENE
from ga_host.evaluators import Evaluator, PartsProgress
from ga_host.rundir import RunDir, RunDirError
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


def load_controller(path: str | Path) -> tuple[str, np.ndarray]:
    """(label, float genes on the Q14 grid) of a genome file/image or a run directory's final best."""
    p = Path(path)
    if p.is_dir():
        run = RunDir(p)
        gen = run.last_generation()
        return f"{p.name}@{gen}", run.load_best_genome(gen)
    return p.stem, dequantize(load_any_q14(p))


def load_controllers(paths: list[str]) -> list[tuple[str, np.ndarray]]:
    """Every controller named on the command line; raises ValueError with a clear line on a bad one."""
    out = []
    for path in paths:
        try:
            out.append(load_controller(path))
        except (GenomeError, RunDirError) as exc:
            raise ValueError(f"{path}: {exc}") from exc
    return out


def per_genome(result: EvalResult, names: tuple[str, ...]) -> list[dict]:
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
            {
                "fitness": float(fit_trials[i].mean()),
                "fitness_trial_std": float(fit_trials[i].std()),
                "exploration_pct": 100.0 * float(expl[i].mean()),
                "exploration_centre_pct": 100.0 * float(centre[i].mean()),
                "terminations": counts,
            }
        )
    return out


def with_threshold(genes: np.ndarray, threshold: float) -> np.ndarray:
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
) -> dict:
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
    out_cases = [
        {"label": lab, "individual_of": g, "threshold": t, **r} for (lab, g, t), r in zip(cases, rows, strict=True)
    ]
    return {
        "analysis": "threshold-swap",
        "run": str(run.path),
        "gen": gen,
        "threshold_of": threshold_of,
        "trials": trials,
        "cycles": cycles,
        "seed": seed,
        "terrain": terrain,
        "arena_seed": arena_seed,
        "cases": out_cases,
    }


def threshold_swap_table(res: dict) -> tuple[str, str]:
    """(markdown, csv) of a threshold-swap result."""
    md = [
        "| individual | threshold | fitness | sd over trials | exploration % (footprint) | centre-square % |",
        "|---|---|---|---|---|---|",
    ]
    csv = ["label,individual_of,threshold,fitness,fitness_trial_std,exploration_pct,exploration_centre_pct"]
    for c in res["cases"]:
        md.append(
            f"| {c['label']} | {c['threshold']:.3f} | {c['fitness']:.3f} | {c['fitness_trial_std']:.3f} | "
            f"{c['exploration_pct']:.1f} | {c['exploration_centre_pct']:.1f} |"
        )
        csv.append(
            f'"{c["label"]}",{c["individual_of"]},{c["threshold"]!r},{c["fitness"]!r},'
            f"{c['fitness_trial_std']!r},{c['exploration_pct']!r},{c['exploration_centre_pct']!r}"
        )
    return "\n".join(md) + "\n", "\n".join(csv) + "\n"


def runs_curves(dirs: list[str]) -> dict:
    """Fig. 4 data: per-run rows of generations.csv, and the mean/min/max/std over runs by generation."""
    runs = []
    for d in dirs:
        run = RunDir(d)
        run.read_config()
        rows = run.read_rows()
        if not rows:
            raise ValueError(f"{d}: generations.csv has no rows yet")
        runs.append((str(d), rows))
    n = min(len(r) for _, r in runs)
    keys = ("best", "mean", "best_threshold", "mean_threshold")
    stacked = {k: np.array([[row[k] for row in rows[:n]] for _, rows in runs]) for k in keys}
    agg: dict[str, object] = {"generation": list(range(n))}
    for k, arr in stacked.items():
        agg[k] = {
            "mean": arr.mean(axis=0).tolist(),
            "std": arr.std(axis=0).tolist(),
            "min": arr.min(axis=0).tolist(),
            "max": arr.max(axis=0).tolist(),
        }
    from ga_host.halloffame import HallOfFame

    hofs = [HallOfFame.read(d) for d, _ in runs]
    hall_of_fame = None
    if all(h is not None and len(h.history) >= n for h in hofs):
        arr = np.array([[row["hof_fitness"] for row in h.history[:n]] for h in hofs if h is not None])
        agg["hall_of_fame"] = {"mean": arr.mean(axis=0).tolist(), "std": arr.std(axis=0).tolist()}
        hall_of_fame = {d: h.best for (d, _), h in zip(runs, hofs, strict=True) if h is not None}
    return {
        "analysis": "fitness-by-generation",
        "runs": [d for d, _ in runs],
        "generations": n,
        "aggregate": agg,
        "per_run": {d: {k: [row[k] for row in rows] for k in keys} for d, rows in runs},
        "hall_of_fame": hall_of_fame,
    }


def curves_table(res: dict) -> tuple[str, str]:
    """(markdown, csv) of Fig. 4's averaged curves (markdown: every 10th generation and the last)."""
    a = res["aggregate"]
    gens = a["generation"]
    csv = [
        "generation,best_mean,best_std,mean_mean,mean_std,best_threshold_mean,best_threshold_std,mean_threshold_mean"
    ]
    for i, g in enumerate(gens):
        csv.append(
            f"{g},{a['best']['mean'][i]!r},{a['best']['std'][i]!r},{a['mean']['mean'][i]!r},"
            f"{a['mean']['std'][i]!r},{a['best_threshold']['mean'][i]!r},{a['best_threshold']['std'][i]!r},"
            f"{a['mean_threshold']['mean'][i]!r}"
        )
    several = len(res["runs"]) > 1
    hof = a.get("hall_of_fame")

    def cell(key: str, i: int) -> str:  # "mean ± sd" over runs; one run has no spread to show
        m = a[key]["mean"][i]
        return f"{m:.3f} ± {a[key]['std'][i]:.3f}" if several else f"{m:.3f}"

    head = "| generation | best fitness | mean fitness | best's threshold | mean threshold |"
    rule = "|---|---|---|---|---|"
    if hof is not None:
        head, rule = head + " hall of fame (validation) |", rule + "---|"
    md = [head, rule]
    picks = sorted({*range(0, len(gens), 10), len(gens) - 1})
    for i in picks:
        line = (
            f"| {gens[i]} | {cell('best', i)} | {cell('mean', i)} | {cell('best_threshold', i)} | "
            f"{a['mean_threshold']['mean'][i]:.3f} |"
        )
        if hof is not None:
            line += f" {cell('hall_of_fame', i)} |"
        md.append(line)
    if res.get("hall_of_fame"):
        for d, b in res["hall_of_fame"].items():
            if b:
                md.append(
                    f"\nHall of fame of {d}: generation {b['generation']}, validation fitness "
                    f"{b['validation_fitness']:.3f} ({b['genome']})"
                )
    return "\n".join(md) + "\n", "\n".join(csv) + "\n"


def write_outputs(out_png: str | Path, obj: dict, md: str, csv: str) -> dict:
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
