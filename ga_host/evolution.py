"""The evolution loop: GA + evaluator + run directory, generation by generation, resumable.

Per generation ``g``: draw the generation's trial seed, evaluate the (quantized)
population, record the row and the best genome, breed the next population, write the
checkpoint. The next population is bred even after the last generation, so a finished
run can be extended with ``--resume --generations MORE`` exactly as if it had been
asked for more generations from the start.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from firmware_model.atomic_file import remove_stale_temps
from firmware_model.genome import quantize
from firmware_model.spec import N_GENES
from ga_host.evaluators import Evaluator
from ga_host.ga import (
    GAParams,
    generation_stats,
    initial_population,
    make_generators,
    next_generation,
    next_trial_seed,
    rank,
)
from ga_host.halloffame import HallOfFame
from ga_host.progress import NullProgress, Progress
from ga_host.rundir import Checkpoint, RunDir, RunDirError, population_from_q14


def mean_seconds_per_generation(rows: list[dict[str, float]]) -> float:
    """The run's "s/generation", the one statistic ``rover evolve`` and ``rover report`` print: the mean of its
    generations' ``seconds`` (generations.csv: evaluation and records of each generation, the first one's
    warm-up included; over every generation of the run, resumed sessions too); 0 without rows."""
    return float(sum(r["seconds"] for r in rows) / len(rows)) if rows else 0.0


@dataclass
class RunSummary:
    """What ``rover evolve --json`` reports."""

    out: str
    generations: int
    resumed_from: int | None
    generations_run: int
    best: float
    mean: float
    best_threshold: float
    mean_threshold: float
    best_genome: str
    seconds: float  #: wall time of this invocation
    seconds_per_generation: float  #: :func:`mean_seconds_per_generation` of the run
    hall_of_fame: dict[str, object] | None = None  #: best-ever by validation fitness (ga_host.halloffame)

    def to_dict(self) -> dict[str, object]:
        return dict(self.__dict__)


def _restore(
    run: RunDir, params: GAParams
) -> tuple[int, np.ndarray, np.random.Generator, np.random.Generator, list[dict[str, float]]]:
    """State to continue from: the checkpoint's, or a fresh start if none was written yet."""
    rng_ga, rng_trials = make_generators(params.seed)
    cp = run.read_checkpoint()
    if cp is None:
        return 0, initial_population(rng_ga, params.population), rng_ga, rng_trials, []
    mine = {k: v for k, v in params.to_dict().items() if k != "generations"}
    theirs = {k: v for k, v in cp.params.items() if k != "generations"}
    if mine != theirs:
        diff = sorted(k for k in mine if mine[k] != theirs.get(k))
        raise RunDirError(f"{run.checkpoint_path} is from another config (differs in {', '.join(diff)})")
    if cp.population_q14.shape != (params.population, N_GENES):
        raise RunDirError(f"{run.checkpoint_path}: population shape {cp.population_q14.shape} does not match")
    if cp.next_generation > params.generations:
        raise RunDirError(
            f"{run.path} has already run {cp.next_generation} generations; "
            f"--generations {params.generations} would shrink it"
        )
    rng_ga.bit_generator.state = cp.rng_ga_state
    rng_trials.bit_generator.state = cp.rng_trials_state
    return cp.next_generation, population_from_q14(cp.population_q14), rng_ga, rng_trials, list(cp.rows)


def evolve(
    run: RunDir,
    params: GAParams,
    evaluator: Evaluator,
    *,
    resume: bool = False,
    evaluator_name: str = "fast",
    progress: Progress | None = None,
) -> RunSummary:
    """Run (or continue) an evolution in ``run``; returns the final summary."""
    from plant.evaluate import TrialSpec  # the plant's heavy modules: where trials run

    progress = progress or NullProgress()
    rebuild: list[np.ndarray] = []  #: stored bests a run from before the hall of fame rebuilds it from
    if resume:  # everything read and validated before anything is written
        start, pop, rng_ga, rng_trials, rows = _restore(run, params)
        hof = HallOfFame.resume(run, params, start)
        if hof.best is None and start > 0:
            rebuild = [run.load_best_genome(g0) for g0 in range(start)]
        resumed_from: int | None = start
        for d in (run.path, run.genomes_dir, run.last_population_dir):  # a killed run's temporary files
            remove_stale_temps(d)
        changed = run.record_resume(params, evaluator_name, start)  # may extend generations
        if changed:
            print(
                f"rover: warning: {run.path} was created with other versions of {', '.join(changed)}; "
                "the resumed generations may differ from an unbroken run",
                file=sys.stderr,
            )
        run.write_rows(rows)
    else:
        run.create(params, evaluator_name)
        rng_ga, rng_trials = make_generators(params.seed)
        pop, start, rows, resumed_from = initial_population(rng_ga, params.population), 0, [], None
        hof = HallOfFame.new(params)
    for g0, genes in enumerate(rebuild):
        hof.consider(run, g0, genes, rows[g0]["best"], evaluator)
    t_run = time.perf_counter()
    progress.start(params.generations, min(start, params.generations))
    try:
        for g in range(start, params.generations):
            t0 = time.perf_counter()
            trial_seed = next_trial_seed(rng_trials)
            spec = TrialSpec(params.terrain, params.trials, params.cycles, trial_seed, params.arena_seed)
            result = evaluator.evaluate(quantize(pop), spec)
            fit = result.mean_fitness
            stats = generation_stats(g, pop, fit)
            nxt = next_generation(pop, fit, rng_ga, params)
            run.write_best_genome(g, pop[stats.best_index])
            hof.consider(run, g, pop[stats.best_index], stats.best, evaluator)  # consumes no random stream
            if g == params.generations - 1:
                run.write_last_population(pop, fit, rank(fit))
            row = {
                "generation": g,
                "best": stats.best,
                "mean": stats.mean,
                "std": stats.std,
                "best_threshold": stats.best_threshold,
                "mean_threshold": stats.mean_threshold,
                "seconds": time.perf_counter() - t0,
                "trial_seed": trial_seed,
                "best_index": stats.best_index,
            }
            rows.append(row)
            run.append_row(row)
            run.write_checkpoint(
                Checkpoint(
                    params=params.to_dict(),
                    next_generation=g + 1,
                    population_q14=quantize(nxt),
                    rng_ga_state=rng_ga.bit_generator.state,
                    rng_trials_state=rng_trials.bit_generator.state,
                    rows=rows,
                )
            )
            pop = nxt
            progress.update(row)
    finally:
        progress.close()
    if not rows:
        raise RunDirError(f"{run.path}: no generation was run")
    last = rows[-1]
    ran = params.generations - start if start < params.generations else 0
    elapsed = time.perf_counter() - t_run
    return RunSummary(
        out=str(run.path),
        generations=params.generations,
        resumed_from=resumed_from,
        generations_run=max(0, ran),
        best=last["best"],
        mean=last["mean"],
        best_threshold=last["best_threshold"],
        mean_threshold=last["mean_threshold"],
        best_genome=str(run.best_genome_path(int(last["generation"]))),
        seconds=elapsed,
        seconds_per_generation=mean_seconds_per_generation(rows),
        hall_of_fame=hof.best_in(run.path),
    )
