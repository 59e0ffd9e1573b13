"""Fig. 5's result as types: per terrain the figures over arena seeds, per arena over controllers.

:class:`RobustnessResult` is what :func:`ga_host.robustness.robustness` returns; its ``to_json()`` is the
JSON ``rover analyze robustness`` prints and writes, whose flat keys (``fitness_mean``,
``exploration_pct_arena_std``, ...) are spelled only here (``to_json`` / ``from_json``): readers use the
fields. Nothing here computes a figure.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from ga_host.results import GenomeSummary, Json

#: the per-controller figures a robustness summary averages, in their JSON order (the keys' prefixes)
ROBUST_KEYS = ("fitness", "exploration_pct", "exploration_centre_pct")


@dataclass(frozen=True)
class OverControllers:
    """One figure of one arena: mean and sd over controllers."""

    mean: float
    std: float


@dataclass(frozen=True)
class ArenaFigures:
    """One arena of one terrain: each figure over controllers, and every controller's own figures."""

    fitness: OverControllers
    exploration_pct: OverControllers
    exploration_centre_pct: OverControllers
    controllers: dict[str, GenomeSummary]

    def figures(self) -> tuple[tuple[str, OverControllers], ...]:
        """(name, figure) in :data:`ROBUST_KEYS` order."""
        return (("fitness", self.fitness), ("exploration_pct", self.exploration_pct),
                ("exploration_centre_pct", self.exploration_centre_pct))  # fmt: skip

    def to_json(self) -> Json:
        out: Json = {}
        for key, f in self.figures():
            out[f"{key}_mean"], out[f"{key}_std"] = f.mean, f.std
        out["controllers"] = {lab: c.to_json() for lab, c in self.controllers.items()}
        return out

    @classmethod
    def from_json(cls, obj: Json) -> ArenaFigures:
        figs = {k: OverControllers(obj[f"{k}_mean"], obj[f"{k}_std"]) for k in ROBUST_KEYS}
        return cls(**figs, controllers={lab: GenomeSummary.from_json(c) for lab, c in obj["controllers"].items()})


@dataclass(frozen=True)
class OverArenas:
    """One figure of one terrain: the mean over arena seeds (of the arenas' means over controllers), the sd
    over controllers of their means over arenas, and the spread of the arenas' means (sd, min, max)."""

    mean: float
    std: float
    arena_std: float
    arena_min: float
    arena_max: float


@dataclass(frozen=True)
class ControllerOverArenas:
    """One controller on one terrain: its figures' means over arenas, its fitness sd over them, its endings."""

    fitness: float
    exploration_pct: float
    exploration_centre_pct: float
    fitness_arena_std: float
    terminations: dict[str, int]

    def to_json(self) -> Json:
        return {
            "fitness": self.fitness,
            "exploration_pct": self.exploration_pct,
            "exploration_centre_pct": self.exploration_centre_pct,
            "fitness_arena_std": self.fitness_arena_std,
            "terminations": dict(self.terminations),
        }


@dataclass(frozen=True)
class TerrainFigures:
    """One terrain over its arenas (``arenas``: arena seed -> figures, in the order asked); ``default_arena``
    is ``arenas[plant.terrain.ARENA_SEED]``, None when that seed was not asked."""

    fitness: OverArenas
    exploration_pct: OverArenas
    exploration_centre_pct: OverArenas
    controllers: dict[str, ControllerOverArenas]
    default_arena: ArenaFigures | None
    arenas: dict[int, ArenaFigures]

    def figures(self) -> tuple[tuple[str, OverArenas], ...]:
        """(name, figure) in :data:`ROBUST_KEYS` order."""
        return (("fitness", self.fitness), ("exploration_pct", self.exploration_pct),
                ("exploration_centre_pct", self.exploration_centre_pct))  # fmt: skip

    def to_json(self) -> Json:
        out: Json = {}
        for key, f in self.figures():
            out[f"{key}_mean"], out[f"{key}_std"] = f.mean, f.std
            out[f"{key}_arena_std"] = f.arena_std
            out[f"{key}_arena_min"], out[f"{key}_arena_max"] = f.arena_min, f.arena_max
        out["controllers"] = {lab: c.to_json() for lab, c in self.controllers.items()}
        out["default_arena"] = None if self.default_arena is None else self.default_arena.to_json()
        out["arenas"] = {str(seed): a.to_json() for seed, a in self.arenas.items()}
        return out

    @classmethod
    def from_json(cls, obj: Json) -> TerrainFigures:
        stats = ("mean", "std", "arena_std", "arena_min", "arena_max")
        figs = {k: OverArenas(**{s: obj[f"{k}_{s}"] for s in stats}) for k in ROBUST_KEYS}
        d = obj["default_arena"]
        return cls(
            **figs,
            controllers={lab: ControllerOverArenas(**c) for lab, c in obj["controllers"].items()},
            default_arena=None if d is None else ArenaFigures.from_json(d),
            arenas={int(seed): ArenaFigures.from_json(a) for seed, a in obj["arenas"].items()},
        )


@dataclass(frozen=True)
class RobustnessResult:
    """Fig. 5: every controller on every terrain (``terrains``, in the order asked) in each arena seed; the
    paper's figures beside (terrain -> figure)."""

    ANALYSIS: ClassVar[str] = "robustness"
    trials: int
    cycles: int
    seed: int
    arena_seeds: list[int]
    default_arena_seed: int
    controllers: list[str]
    terrains: dict[str, TerrainFigures]
    paper_fitness: dict[str, float]
    paper_exploration_pct: dict[str, float]

    def to_json(self) -> Json:
        return {
            "analysis": self.ANALYSIS,
            "trials": self.trials,
            "cycles": self.cycles,
            "seed": self.seed,
            "arena_seeds": self.arena_seeds,
            "default_arena_seed": self.default_arena_seed,
            "controllers": self.controllers,
            "terrains": {t: r.to_json() for t, r in self.terrains.items()},
            "paper": {"fitness": self.paper_fitness, "exploration_pct": self.paper_exploration_pct},
        }

    @classmethod
    def from_json(cls, obj: Json) -> RobustnessResult:
        """The result back from its JSON; ValueError for one written before the arena seeds (issue 12)."""
        if "arena_seeds" not in obj:
            raise ValueError("a robustness result from before the arena seeds (issue 12): run the analysis again")
        return cls(
            **{k: obj[k] for k in ("trials", "cycles", "seed", "arena_seeds", "default_arena_seed", "controllers")},
            terrains={t: TerrainFigures.from_json(r) for t, r in obj["terrains"].items()},
            paper_fitness=obj["paper"]["fitness"],
            paper_exploration_pct=obj["paper"]["exploration_pct"],
        )
