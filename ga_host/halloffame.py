"""The hall of fame of an evolution: the best-ever genome by re-evaluation on one fixed validation trial set.

A generation's reported best is the luckiest individual on that generation's trials. After every
generation its best individual is evaluated again on the *validation* trials -- the same trials for every
generation of the run (:func:`validation_seed`: a fixed function of the run seed, drawn from no
generator, so the GA's and the trials' random streams and every result of ``rover evolve`` are exactly
as without it) -- and the hall of fame keeps the best-ever of those. Files in the run directory::

    DIR/hall_of_fame.json          {"validation": {...}, "best": {...}, "history": [per generation]}
    DIR/hall_of_fame_genome.json   the hall of fame's genome (JSON genome file)

Written atomically after each generation (a resume continues from it). ``best["genome"]`` names the genome
file relative to the run directory (``hall_of_fame_genome.json``); files from before issue 23 hold the path
``evolve`` wrote it to (relative to *its* working directory, or absolute): whatever its directories, a name
ending in ``hall_of_fame_genome.json`` is read as the run directory's own file (:meth:`HallOfFame.genome_path`),
never where it points; any other name is refused. :func:`parse_hall_of_fame` validates the whole file when it is
read (as the checkpoint is), so a damaged one is one line (``RunDirError``, exit 2) before anything is written.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any

import numpy as np

from firmware_model.atomic_file import atomic_write_text
from firmware_model.genome import quantize, to_json_text
from ga_host.evaluators import Evaluator
from ga_host.ga import GAParams
from ga_host.rundir import RunDir, RunDirError, is_finite_number, is_int, read_json_file
from plant import TERRAIN_NAMES
from plant.terrain import ARENA_SEED

HOF_FILE = "hall_of_fame.json"
HOF_GENOME = "hall_of_fame_genome.json"
#: the validation trials' seed is the run seed plus this (far above any generation's trial seed draw space)
VALIDATION_SEED_OFFSET = 1 << 62
MAX_HOF_BYTES = 64 * 1024 * 1024  #: larger hall-of-fame files are refused before reading
HOF_KEYS = ("validation", "best", "history")
BEST_KEYS = {"generation": "int", "validation_fitness": "number", "generation_fitness": "number", "genome": "str"}
HISTORY_KEYS = {"generation": "int", "validation_fitness": "number", "hof_fitness": "number", "hof_generation": "int"}
VALIDATION_KEYS = {"seed": "int", "trials": "int", "cycles": "int", "terrain": "str"}


def validation_seed(params: GAParams) -> int:
    """The validation trial set's seed: fixed by the run seed alone (no generator consumed)."""
    return (VALIDATION_SEED_OFFSET + params.seed) % (1 << 63)


@dataclass
class HallOfFame:
    """The best-ever genome by validation fitness, and each generation's best's validation fitness."""

    validation: dict[str, Any]
    best: dict[str, Any] | None = None  #: generation, validation_fitness, generation_fitness, genome
    history: list[dict[str, Any]] = field(default_factory=list)

    @classmethod
    def new(cls, params: GAParams) -> HallOfFame:
        v = {"seed": validation_seed(params), "trials": params.trials, "cycles": params.cycles}
        if params.arena_seed != ARENA_SEED:  # the fixed arena's validation stays as runs before arena seeds wrote it
            v["arena_seed"] = params.arena_seed
        return cls(validation={**v, "terrain": params.terrain})

    def consider(
        self, run: RunDir, generation: int, genes: np.ndarray, generation_fitness: float, evaluator: Evaluator
    ) -> float:
        """Evaluate a generation's best on the validation trials; keep it if it beats the hall of fame."""
        from plant.evaluate import TrialSpec  # the plant's heavy modules: where trials run

        v = self.validation
        spec = TrialSpec(v["terrain"], v["trials"], v["cycles"], v["seed"], v.get("arena_seed", ARENA_SEED))
        res = evaluator.evaluate(quantize(genes.reshape(1, -1)), spec)
        fit = float(res.mean_fitness[0])
        if self.best is None or fit > self.best["validation_fitness"]:
            self.best = {
                "generation": generation,
                "validation_fitness": fit,
                "generation_fitness": float(generation_fitness),
                "genome": HOF_GENOME,  #: relative to the run directory
            }
            atomic_write_text(run.path / HOF_GENOME, to_json_text(genes))
        self.history = [h for h in self.history if h["generation"] < generation]
        self.history.append(
            {
                "generation": generation,
                "validation_fitness": fit,
                "hof_fitness": self.best["validation_fitness"],
                "hof_generation": self.best["generation"],
            }
        )
        self.write(run)
        return fit

    def to_dict(self) -> dict[str, Any]:
        return {"validation": self.validation, "best": self.best, "history": self.history}

    def write(self, run: RunDir) -> None:
        atomic_write_text(run.path / HOF_FILE, json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n")

    @classmethod
    def read(cls, path: str | Path) -> HallOfFame | None:
        """The hall of fame of run directory ``path`` (validated in full: :func:`parse_hall_of_fame`), None when
        the run has none (older runs)."""
        p = Path(path) / HOF_FILE
        if not p.exists() and not p.is_symlink():
            return None
        return parse_hall_of_fame(read_json_file(p, MAX_HOF_BYTES, "a hall of fame"), str(p))

    @staticmethod
    def genome_path(run_dir: str | Path) -> Path:
        """The hall of fame's genome file of run directory ``run_dir`` (always the run's own file)."""
        return Path(run_dir) / HOF_GENOME

    def best_in(self, run_dir: str | Path) -> dict[str, Any] | None:
        """:attr:`best` with ``genome`` as the path of the run's own genome file (for summaries and tables)."""
        return None if self.best is None else {**self.best, "genome": str(self.genome_path(run_dir))}

    @classmethod
    def resume(cls, run: RunDir, params: GAParams, next_generation: int) -> HallOfFame:
        """The stored hall of fame cut to generations before ``next_generation`` (a fresh one if none)."""
        hof = cls.read(run.path)
        if hof is None or hof.validation != cls.new(params).validation:
            return cls.new(params)
        hof.history = [h for h in hof.history if h["generation"] < next_generation]
        if hof.best is not None and hof.best["generation"] >= next_generation:  # written past the checkpoint
            return cls.new(params)
        return hof


def _check_fields(obj: object, fields: dict[str, str], what: str, where: str) -> dict[str, Any]:
    """``obj`` as a dict holding every one of ``fields`` with its kind (int >= 0, finite number, str)."""
    if not isinstance(obj, dict):
        raise RunDirError(f"{where}: {what} is {type(obj).__name__}, not an object")
    for key, kind in fields.items():
        if key not in obj:
            raise RunDirError(f"{where}: {what} has no {key}")
        v = obj[key]
        ok = {"int": is_int(v) and v >= 0, "number": is_finite_number(v), "str": isinstance(v, str)}[kind]
        if not ok:
            want = {"int": "an integer >= 0", "number": "a finite number", "str": "a string"}[kind]
            raise RunDirError(f"{where}: {what}.{key} = {str(v)[:40]!r} is not {want}")
    return obj


def parse_hall_of_fame(obj: object, where: str) -> HallOfFame:
    """A hall-of-fame file's JSON value -> :class:`HallOfFame`, every field checked; RunDirError (one line naming
    ``where`` and the first bad field) otherwise."""
    if not isinstance(obj, dict):
        raise RunDirError(f"{where}: a hall of fame is a JSON object, got {type(obj).__name__}")
    missing = [k for k in HOF_KEYS if k not in obj]
    if missing:
        raise RunDirError(f"{where} is corrupt: missing {', '.join(missing)}")
    validation = _check_fields(obj["validation"], VALIDATION_KEYS, "validation", where)
    if validation["terrain"] not in TERRAIN_NAMES:
        raise RunDirError(f"{where}: validation.terrain {validation['terrain'][:40]!r} is not one of {TERRAIN_NAMES}")
    if validation["trials"] < 1 or validation["cycles"] < 1:
        raise RunDirError(f"{where}: validation has {validation['trials']} trials of {validation['cycles']} cycles")
    if "arena_seed" in validation and not is_int(validation["arena_seed"]):
        raise RunDirError(f"{where}: validation.arena_seed = {validation['arena_seed']!r} is not an integer")
    history = obj["history"]
    if not isinstance(history, list):
        raise RunDirError(f"{where}: history is {type(history).__name__}, not a list")
    for i, row in enumerate(history):
        _check_fields(row, HISTORY_KEYS, f"history[{i}]", where)
        if row["generation"] != i or row["hof_generation"] > i:
            raise RunDirError(
                f"{where}: history[{i}] is generation {row['generation']} (hall of fame of {row['hof_generation']}); "
                f"expected generation {i}"
            )
    best = obj["best"]
    if best is not None:
        best = _check_fields(best, BEST_KEYS, "best", where)
        if PurePath(best["genome"]).name != HOF_GENOME:
            raise RunDirError(f"{where}: best.genome {best['genome'][:80]!r} is not the run's {HOF_GENOME}")
        if history and best["generation"] >= len(history):
            raise RunDirError(f"{where}: best is generation {best['generation']}, past the history's {len(history)}")
    if (best is None) != (not history):
        raise RunDirError(f"{where}: {'no best' if best is None else 'a best'} with {len(history)} history rows")
    return HallOfFame(validation=validation, best=best, history=history)


__all__ = [
    "HOF_FILE",
    "HOF_GENOME",
    "MAX_HOF_BYTES",
    "VALIDATION_SEED_OFFSET",
    "HallOfFame",
    "parse_hall_of_fame",
    "validation_seed",
]
