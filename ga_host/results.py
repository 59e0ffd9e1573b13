"""The analyses' results as types: frozen dataclasses with typed fields, and the one place their JSON is built.

The analyses return :class:`CurvesResult` (Fig. 4), :class:`SwapResult` (Fig. 6), :class:`SweepResult`
(the threshold landscape) and :class:`ga_host.robustness_results.RobustnessResult` (Fig. 5, its own
module); :class:`GenomeSummary` is the per-genome figure set they share. ``to_json()`` gives the object
the commands print (``--json``) and write beside their figures, key for key; keys built from a name
(``<termination>_fraction``) are spelled only in ``to_json`` / ``from_json``. ``from_json()`` reads the
object back (what :mod:`ga_host.report` does with the files). Nothing here computes a figure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

#: a JSON object as ``json`` reads and writes it
Json = dict[str, Any]

#: the generations.csv columns Fig. 4 draws, in their JSON order
CURVE_KEYS = ("best", "mean", "best_threshold", "mean_threshold")


class AnalysisResult(Protocol):
    """What the analysis commands write and print."""

    def to_json(self) -> Json: ...


@dataclass(frozen=True)
class GenomeSummary:
    """One genome over its trials: fitness (eq. 2), its sd over trials, exploration % (footprint and centre
    square), how the trials ended (termination name -> count)."""

    fitness: float
    fitness_trial_std: float
    exploration_pct: float
    exploration_centre_pct: float
    terminations: dict[str, int]

    def to_json(self) -> Json:
        return {
            "fitness": self.fitness,
            "fitness_trial_std": self.fitness_trial_std,
            "exploration_pct": self.exploration_pct,
            "exploration_centre_pct": self.exploration_centre_pct,
            "terminations": dict(self.terminations),
        }

    @classmethod
    def from_json(cls, obj: Json) -> GenomeSummary:
        return cls(
            obj["fitness"],
            obj["fitness_trial_std"],
            obj["exploration_pct"],
            obj["exploration_centre_pct"],
            dict(obj["terminations"]),
        )


# --- Fig. 4: fitness by generation ------------------------------------------------------------------------


@dataclass(frozen=True)
class Band:
    """One column of generations.csv over runs, by generation."""

    mean: list[float]
    std: list[float]
    min: list[float]
    max: list[float]

    def to_json(self) -> Json:
        return {"mean": self.mean, "std": self.std, "min": self.min, "max": self.max}


@dataclass(frozen=True)
class MeanStd:
    """Mean and sd over runs, by generation (the hall of fame's validation fitness)."""

    mean: list[float]
    std: list[float]

    def to_json(self) -> Json:
        return {"mean": self.mean, "std": self.std}


@dataclass(frozen=True)
class CurvesAggregate:
    """Fig. 4's curves over runs; ``hall_of_fame`` only when every run has one as long as the others."""

    generation: list[int]
    best: Band
    mean: Band
    best_threshold: Band
    mean_threshold: Band
    hall_of_fame: MeanStd | None = None

    def to_json(self) -> Json:
        out: Json = {
            "generation": self.generation,
            "best": self.best.to_json(),
            "mean": self.mean.to_json(),
            "best_threshold": self.best_threshold.to_json(),
            "mean_threshold": self.mean_threshold.to_json(),
        }
        if self.hall_of_fame is not None:
            out["hall_of_fame"] = self.hall_of_fame.to_json()
        return out


@dataclass(frozen=True)
class RunCurve:
    """One run's generations.csv columns (every generation it has)."""

    best: list[float]
    mean: list[float]
    best_threshold: list[float]
    mean_threshold: list[float]

    def to_json(self) -> Json:
        return {
            "best": self.best,
            "mean": self.mean,
            "best_threshold": self.best_threshold,
            "mean_threshold": self.mean_threshold,
        }


@dataclass(frozen=True)
class CurvesResult:
    """Fig. 4: the runs, the generations they all have, the curves over them, each run's curves, and each
    run's hall-of-fame best (``ga_host.halloffame.HallOfFame.best``; None unless every run has a hall of fame)."""

    ANALYSIS: ClassVar[str] = "fitness-by-generation"
    runs: list[str]
    generations: int
    aggregate: CurvesAggregate
    per_run: dict[str, RunCurve]
    hall_of_fame: dict[str, dict[str, Any] | None] | None
    #: what ``--allow-mixed`` let through (``ga_host.analyses.run_differences``); empty for alike runs
    mixed: list[str] = field(default_factory=list)

    def to_json(self) -> Json:
        obj: Json = {
            "analysis": self.ANALYSIS,
            "runs": self.runs,
            "generations": self.generations,
            "aggregate": self.aggregate.to_json(),
            "per_run": {d: c.to_json() for d, c in self.per_run.items()},
            "hall_of_fame": self.hall_of_fame,
        }
        if self.mixed:  # alike runs keep their JSON as it was
            obj["mixed"] = list(self.mixed)
        return obj

    @classmethod
    def from_json(cls, obj: Json) -> CurvesResult:
        a = obj["aggregate"]
        hof = a.get("hall_of_fame")
        bands = {k: Band(a[k]["mean"], a[k]["std"], a[k]["min"], a[k]["max"]) for k in CURVE_KEYS}
        agg = CurvesAggregate(list(a["generation"]), **bands, hall_of_fame=None if hof is None else MeanStd(**hof))
        per_run = {d: RunCurve(**c) for d, c in obj["per_run"].items()}
        return cls(list(obj["runs"]), obj["generations"], agg, per_run, obj["hall_of_fame"], list(obj.get("mixed", [])))


# --- Fig. 6: threshold swap -------------------------------------------------------------------------------


@dataclass(frozen=True)
class SwapCase:
    """One case of the swap test: which generation's individual, with which threshold, and its figures."""

    label: str
    individual_of: int
    threshold: float
    figures: GenomeSummary

    def to_json(self) -> Json:
        return {
            "label": self.label,
            "individual_of": self.individual_of,
            "threshold": self.threshold,
            **self.figures.to_json(),
        }

    @classmethod
    def from_json(cls, obj: Json) -> SwapCase:
        return cls(obj["label"], obj["individual_of"], obj["threshold"], GenomeSummary.from_json(obj))


@dataclass(frozen=True)
class SwapResult:
    """Fig. 6: the best of ``gen`` and of ``threshold_of``, each with its own and the other's threshold."""

    ANALYSIS: ClassVar[str] = "threshold-swap"
    run: str
    gen: int
    threshold_of: int
    trials: int
    cycles: int
    seed: int
    terrain: str
    arena_seed: int
    cases: list[SwapCase]

    def to_json(self) -> Json:
        return {
            "analysis": self.ANALYSIS,
            "run": self.run,
            "gen": self.gen,
            "threshold_of": self.threshold_of,
            "trials": self.trials,
            "cycles": self.cycles,
            "seed": self.seed,
            "terrain": self.terrain,
            "arena_seed": self.arena_seed,
            "cases": [c.to_json() for c in self.cases],
        }

    @classmethod
    def from_json(cls, obj: Json) -> SwapResult:
        keys = ("run", "gen", "threshold_of", "trials", "cycles", "seed", "terrain", "arena_seed")
        return cls(**{k: obj[k] for k in keys}, cases=[SwapCase.from_json(c) for c in obj["cases"]])


# --- the threshold landscape ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepRow:
    """One swept threshold: fitness mean and sd over controllers, the fraction of trials per ending."""

    threshold: float
    fitness_mean: float
    fitness_std: float
    fractions: dict[str, float]  #: termination name -> fraction of all the threshold's trials

    def to_json(self) -> Json:
        return {
            "threshold": self.threshold,
            "fitness_mean": self.fitness_mean,
            "fitness_std": self.fitness_std,
            **{f"{n}_fraction": f for n, f in self.fractions.items()},
        }

    @classmethod
    def from_json(cls, obj: Json) -> SweepRow:
        fractions = {k.removesuffix("_fraction"): v for k, v in obj.items() if k.endswith("_fraction")}
        return cls(obj["threshold"], obj["fitness_mean"], obj["fitness_std"], fractions)


@dataclass(frozen=True)
class SweepController:
    """One controller over the swept thresholds: its own, the best swept one, fitness and endings per threshold."""

    label: str
    own_threshold: float
    best_threshold: float
    fitness: list[float]
    terminations: list[dict[str, int]]

    def to_json(self) -> Json:
        return {
            "label": self.label,
            "own_threshold": self.own_threshold,
            "best_threshold": self.best_threshold,
            "fitness": self.fitness,
            "terminations": self.terminations,
        }


@dataclass(frozen=True)
class SweepResult:
    """The threshold landscape: per threshold the figures over controllers, per controller its curve."""

    ANALYSIS: ClassVar[str] = "threshold-sweep"
    terrain: str
    arena_seed: int
    trials: int
    cycles: int
    seed: int
    thresholds: list[float]
    summary: list[SweepRow]
    controllers: list[SweepController]
    own_threshold_mean: float
    best_threshold_mean: float

    def to_json(self) -> Json:
        return {
            "analysis": self.ANALYSIS,
            "terrain": self.terrain,
            "arena_seed": self.arena_seed,
            "trials": self.trials,
            "cycles": self.cycles,
            "seed": self.seed,
            "thresholds": self.thresholds,
            "summary": [r.to_json() for r in self.summary],
            "controllers": [c.to_json() for c in self.controllers],
            "own_threshold_mean": self.own_threshold_mean,
            "best_threshold_mean": self.best_threshold_mean,
        }

    @classmethod
    def from_json(cls, obj: Json) -> SweepResult:
        return cls(
            **{k: obj[k] for k in ("terrain", "arena_seed", "trials", "cycles", "seed", "thresholds")},
            summary=[SweepRow.from_json(r) for r in obj["summary"]],
            controllers=[SweepController(**c) for c in obj["controllers"]],
            own_threshold_mean=obj["own_threshold_mean"],
            best_threshold_mean=obj["best_threshold_mean"],
        )
