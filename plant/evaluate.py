"""The fast evaluation path: G genomes x T trials as one plant batch + the firmware's batch controller.

``evaluate(genomes_q14, terrain, trials, cycles, seed, arena_seed=ARENA_SEED)`` runs rover ``g * T + t``
= genome g on trial t (trial t of seed S: the same start pose and noise for every genome, batch size
and process) in arena ``arena_seed`` of the named terrain (default: the terrain's fixed arena), and
loops ``sense -> controller_step_batch -> step`` until every rover is done or ``cycles`` have run.
``max_batch`` splits the rovers into several plants (same results, bit for bit: nothing couples
rovers). The genomes are the integer images a rover would run
(``firmware_model.genome.quantize`` output).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from firmware_model.perceptron import (
    SensorWordsBatch,
    controller_step_batch,
    threshold_counts_batch,
    weights_with_bias_q14,
)
from firmware_model.spec import N_GENES
from plant import TERMINATION_CODES, TERMINATION_NAMES
from plant.arena import load_terrain
from plant.terrain import ARENA_SEED
from plant.world import BatchPlant, TrialResults

DEFAULT_MAX_BATCH = 4000

#: a value of a JSON document the commands print
JsonValue = Any


@dataclass(frozen=True)
class TrialSpec:
    """Which trials: trial i of seed S on a terrain is the same trial in every command and process."""

    terrain: str
    trials: int
    cycles: int
    seed: int
    arena_seed: int = ARENA_SEED  #: which arena of the named terrain (default: its fixed arena)

    def to_json(self) -> dict[str, JsonValue]:
        """The keys ``rover eval``, ``rover hil`` and ``rover plant run`` print around the results."""
        return {
            "terrain": self.terrain,
            "arena_seed": self.arena_seed,
            "seed": self.seed,
            "cycles": self.cycles,
            "n_trials": self.trials,
            "obstacle_squares": load_terrain(self.terrain, self.arena_seed).n_obstacle_squares,
        }


def run_json(result: EvalResult, spec: TrialSpec, g: int = 0, **extra: JsonValue) -> dict[str, JsonValue]:
    """The one JSON object of a run of genome g: results, trial spec, then ``extra`` (genome, threshold, ...)."""
    return {**result.to_json(g), **spec.to_json(), **extra}


def _per_trial(dtype: type[np.generic], *tail: int) -> dict[str, Any]:
    """The metadata of a field of :class:`EvalResult`: a (G, T, *tail) array of ``dtype``."""
    return {"dtype": dtype, "tail": tail}


@dataclass
class EvalResult:
    """Per-genome, per-trial outcome; every field's first axis is the genome (G), its second the trial (T).

    The fields are the plant's per-rover results (:class:`plant.world.TrialResults`) of the same names, rover
    ``g * T + t`` at genome g, trial t: :meth:`zeros` and :meth:`set_rovers` are the one way from one to the
    other (the fast path and the HIL plant node both fill a result so)."""

    #: (G, T) float64: sum over cycles of Sp*St / S; paper eq. 2 F = fitness.mean(axis=1)
    fitness: np.ndarray = field(metadata=_per_trial(np.float64))
    termination: np.ndarray = field(metadata=_per_trial(np.int8))  #: (G, T) int8 codes into ``plant.TERMINATION_NAMES``
    #: (G, T) float64 eq. 3 fraction: squares the rover's footprint touched
    exploration: np.ndarray = field(metadata=_per_trial(np.float64))
    #: (G, T) float64 the same with the square under the rover's centre
    exploration_centre: np.ndarray = field(metadata=_per_trial(np.float64))
    final_pose: np.ndarray = field(metadata=_per_trial(np.float64, 3))  #: (G, T, 3) float64 x, y, heading
    cycles_run: np.ndarray = field(metadata=_per_trial(np.int32))  #: (G, T) int32

    @classmethod
    def zeros(cls, n_genomes: int, trials: int) -> EvalResult:
        """A result of ``n_genomes`` x ``trials`` zeros (each field its dtype), to fill with :meth:`set_rovers`."""
        return cls(
            **{f.name: np.zeros((n_genomes, trials, *f.metadata["tail"]), f.metadata["dtype"]) for f in fields(cls)}
        )

    def set_rovers(self, rovers: slice, results: TrialResults) -> None:
        """Rows ``rovers`` of the flat rover order (rover ``g * T + t``: genome g, trial t) from a plant's
        per-rover ``results`` (one row per rover of the slice; numpy's assignment casts to the field's dtype)."""
        for f in fields(self):
            flat = getattr(self, f.name).view()
            flat.shape = (-1, *f.metadata["tail"])  # a view, never a copy (raises if it would have to be one)
            flat[rovers] = getattr(results, f.name)

    @property
    def mean_fitness(self) -> np.ndarray:
        """(G,) paper eq. 2 fitness: mean over trials."""
        return np.asarray(self.fitness, dtype=np.float64).mean(axis=1)

    def to_json(self, g: int = 0) -> dict[str, JsonValue]:
        """Genome g's trials as the ``rover eval --json`` result keys (``rover hil`` and ``rover plant run``
        print the same; floats round-trip exactly through JSON, see :meth:`from_json`)."""
        return {
            "fitness": float(self.mean_fitness[g]),
            "trials": [float(x) for x in self.fitness[g]],
            "exploration": float(np.asarray(self.exploration[g], dtype=np.float64).mean()),
            "exploration_trials": [float(x) for x in self.exploration[g]],
            "exploration_centre": float(np.asarray(self.exploration_centre[g], dtype=np.float64).mean()),
            "exploration_centre_trials": [float(x) for x in self.exploration_centre[g]],
            "terminations": dict(self.termination_counts(g)),
            "causes": [TERMINATION_NAMES[int(c)] for c in self.termination[g]],
            "cycles_run": [int(c) for c in self.cycles_run[g]],
            "final_poses": [[float(v) for v in p] for p in self.final_pose[g]],
        }

    @classmethod
    def from_json(cls, obj: Mapping[str, Any]) -> EvalResult:
        """The one-genome EvalResult that :meth:`to_json` printed."""
        return cls(
            fitness=np.array([obj["trials"]], dtype=np.float64),
            termination=np.array([[TERMINATION_CODES[t] for t in obj["causes"]]], dtype=np.int8),
            exploration=np.array([obj["exploration_trials"]], dtype=np.float64),
            exploration_centre=np.array([obj["exploration_centre_trials"]], dtype=np.float64),
            final_pose=np.array([obj["final_poses"]], dtype=np.float64).reshape(1, -1, 3),
            cycles_run=np.array([obj["cycles_run"]], dtype=np.int32),
        )

    @classmethod
    def concat(cls, rows: Sequence[EvalResult]) -> EvalResult:
        """Several results as one, genomes in the order given."""
        return cls(**{f.name: np.concatenate([getattr(r, f.name) for r in rows]) for f in fields(cls)})

    def termination_counts(self, g: int) -> dict[str, int]:
        """Counts by cause over genome g's trials (every cause present, zeros included)."""
        counts = np.bincount(self.termination[g].astype(np.int64), minlength=len(TERMINATION_NAMES))
        return {name: int(counts[i]) for i, name in enumerate(TERMINATION_NAMES)}


#: called with the number of rover-cycles just done (progress reporting only; never changes results)
ProgressFn = Callable[[int], None]
#: called after every cycle with the plant, the cycle's sensor words and motor words (analyses only)
ObserveFn = Callable[[BatchPlant, SensorWordsBatch, np.ndarray], None]


def run_batch(
    plant: BatchPlant,
    genomes_q14: np.ndarray,
    cycles: int,
    progress: ProgressFn | None = None,
    observe: ObserveFn | None = None,
) -> TrialResults:
    """Drive ``plant`` with one genome per rover (N, 43) for up to ``cycles`` cycles.

    ``progress(n)`` is told every 100 cycles how many rover-cycles (rovers x cycles) were done,
    the skipped ones of finished rovers included, so the total is rovers x ``cycles``.
    ``observe(plant, sensor_words, motor_words)`` is called after every cycle's step (it reads; it
    must not change the plant).
    """
    g = np.ascontiguousarray(genomes_q14, dtype=np.int16)
    prepared = (weights_with_bias_q14(g), threshold_counts_batch(g))
    n_rovers = g.shape[0]
    reported = 0
    for c in range(cycles):
        if plant.done.all():
            break
        if observe is None:
            plant.step(controller_step_batch(plant.sense(), g, prepared))
        else:
            words = plant.sense()
            motor = controller_step_batch(words, g, prepared)
            plant.step(motor)
            observe(plant, words, motor)
        if progress is not None and (c + 1) % 100 == 0:
            progress(n_rovers * (c + 1 - reported))
            reported = c + 1
    if progress is not None and reported < cycles:
        progress(n_rovers * (cycles - reported))
    return plant.results()


@functools.cache
def compile_kernels() -> None:
    """Compile every numba kernel of the cycle, or load them from numba's on-disk cache: a 2-rover, 2-cycle batch.

    A parent calls it before starting worker processes, so the workers load the cache
    instead of all compiling the same kernels at once (the first run on a fresh install);
    the HIL plant before the ECU's clock starts. Once per process (later calls return at once).
    """
    from plant.terrain import flat_terrain

    plant = BatchPlant(flat_terrain(name="compile"), 0, np.arange(2), 2)
    run_batch(plant, np.zeros((2, N_GENES), dtype=np.int16), 2)


def evaluate(
    genomes_q14: np.ndarray,
    terrain: str,
    trials: int,
    cycles: int,
    seed: int,
    max_batch: int = DEFAULT_MAX_BATCH,
    progress: ProgressFn | None = None,
    *,
    arena_seed: int = ARENA_SEED,
) -> EvalResult:
    """Evaluate G genomes on ``trials`` trials of ``cycles`` cycles each in arena ``arena_seed`` of
    ``terrain`` (see the module docstring).

    ``progress`` (see :func:`run_batch`) sees G x ``trials`` x ``cycles`` rover-cycles in all."""
    genomes = np.asarray(genomes_q14)
    if genomes.ndim != 2 or genomes.shape[1] != N_GENES:
        raise ValueError(f"genomes must be (G, {N_GENES}), got {genomes.shape}")
    if trials < 1 or cycles < 1:
        raise ValueError("trials and cycles must be >= 1")
    terr = load_terrain(terrain, arena_seed)
    n_gen = genomes.shape[0]
    n = n_gen * trials
    rover_genome = np.repeat(np.arange(n_gen), trials)
    rover_trial = np.tile(np.arange(trials), n_gen)
    out = EvalResult.zeros(n_gen, trials)
    step = max(1, int(max_batch))
    for lo in range(0, n, step):
        sl = slice(lo, min(n, lo + step))
        plant = BatchPlant(terr, seed, rover_trial[sl], cycles)
        out.set_rovers(sl, run_batch(plant, genomes[rover_genome[sl]], cycles, progress))
    return out


__all__ = [
    "ARENA_SEED",
    "EvalResult",
    "JsonValue",
    "ObserveFn",
    "ProgressFn",
    "TrialSpec",
    "compile_kernels",
    "evaluate",
    "run_batch",
    "run_json",
]
