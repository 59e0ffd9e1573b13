"""The hall of fame of an evolution: the best-ever genome by re-evaluation on one fixed validation trial set.

A generation's reported best is the luckiest individual on that generation's trials. After every
generation its best individual is evaluated again on the *validation* trials -- the same trials for every
generation of the run (:func:`validation_seed`: a fixed function of the run seed, drawn from no
generator, so the GA's and the trials' random streams and every result of ``rover evolve`` are exactly
as without it) -- and the hall of fame keeps the best-ever of those. Files in the run directory::

    DIR/hall_of_fame.json          {"validation": {...}, "best": {...}, "history": [per generation]}
    DIR/hall_of_fame_genome.json   the hall of fame's genome (JSON genome file)

Written atomically after each generation (a resume continues from it).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.atomic_file import atomic_write_text
from firmware_model.genome import quantize, to_json_text
from ga_host.evaluators import Evaluator
from ga_host.ga import GAParams
from ga_host.rundir import RunDir, RunDirError
from plant.terrain import ARENA_SEED

HOF_FILE = "hall_of_fame.json"
HOF_GENOME = "hall_of_fame_genome.json"
#: the validation trials' seed is the run seed plus this (far above any generation's trial seed draw space)
VALIDATION_SEED_OFFSET = 1 << 62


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
                "genome": str(run.path / HOF_GENOME),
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
        """The hall of fame of run directory ``path``, None when the run has none (older runs)."""
        p = Path(path) / HOF_FILE
        if not p.is_file():
            return None
        try:
            obj = json.loads(p.read_text())
            return cls(validation=obj["validation"], best=obj["best"], history=list(obj["history"]))
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise RunDirError(f"{p} is corrupt: {exc}") from exc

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


__all__ = ["HOF_FILE", "HOF_GENOME", "VALIDATION_SEED_OFFSET", "HallOfFame", "validation_seed"]
