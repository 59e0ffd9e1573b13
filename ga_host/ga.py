"""The paper's genetic algorithm (II.B): parameters, ranking, truncation selection, elitism, mutation.

One generation, for a population of ``P = parents * offspring`` genomes:

1. rank by fitness, best first (stable: ties keep the lower index first);
2. the best ``parents`` (paper: 20) each produce ``offspring`` (paper: 5) children,
   children of rank ``r`` fill rows ``r*offspring .. r*offspring+offspring-1``;
3. every gene of every child mutates with probability ``mutation_rate`` (10 %) by adding
   ``U[-mutation_size, +mutation_size]`` (``[-1, 1]``), then is held to its range
   (weights and biases ``[-1, 1]``, threshold ``[0, 1]``);
4. the first child of the best (row 0) is an unmutated copy (elitism);
5. every child is snapped to the firmware's Q14 grid, ``dequantize(quantize(g))``, so the
   float population is exactly the set of images that are evaluated and uploaded.

The random draws of one generation are always two full ``(P, 43)`` arrays (uniform for
"does it mutate", uniform for "by how much"), whatever is kept, so the stream consumed
per generation is fixed and a run is reproducible from the generator state alone.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from firmware_model.genome import dequantize, quantize, random_genes
from firmware_model.spec import N_GENES, THRESHOLD_GENE, THRESHOLD_RANGE, WEIGHT_RANGE
from plant import check_terrain
from plant.terrain import ARENA_SEED

#: an arena seed is a 32-bit word (``rover ... --arena-seed N``)
MAX_ARENA_SEED = 2**32 - 1

#: lower and upper bound of every gene (float): weights/biases [-1, 1], threshold [0, 1]
GENE_LOW = np.where(np.arange(N_GENES) == THRESHOLD_GENE, THRESHOLD_RANGE[0], WEIGHT_RANGE[0])
GENE_HIGH = np.where(np.arange(N_GENES) == THRESHOLD_GENE, THRESHOLD_RANGE[1], WEIGHT_RANGE[1])


@dataclass(frozen=True)
class GAParams:
    """Every parameter that decides a run's result (defaults: the paper's values)."""

    population: int = 100
    offspring: int = 5  #: children per selected parent; parents = population / offspring (paper: 20)
    mutation_rate: float = 0.10  #: per-gene mutation probability
    mutation_size: float = 1.0  #: a mutation adds U[-size, +size]
    generations: int = 100
    trials: int = 10
    cycles: int = 3000
    terrain: str = "original"
    seed: int = 0
    arena_seed: int = ARENA_SEED  #: which arena of the terrain (default: its fixed arena)

    @property
    def parents(self) -> int:
        """How many of the best individuals reproduce (paper: 20)."""
        return self.population // self.offspring

    def validate(self) -> None:
        """Raise ``ValueError`` with one clear sentence for the first bad parameter."""
        if self.population < 1:
            raise ValueError(f"population must be >= 1, got {self.population}")
        if self.offspring < 1:
            raise ValueError(f"offspring must be >= 1, got {self.offspring}")
        if self.population % self.offspring:
            raise ValueError(
                f"population ({self.population}) must be a multiple of offspring per parent ({self.offspring})"
            )
        if not 0.0 <= self.mutation_rate <= 1.0:
            raise ValueError(f"mutation rate must be in [0, 1], got {self.mutation_rate}")
        if not (self.mutation_size >= 0.0 and np.isfinite(self.mutation_size)):
            raise ValueError(f"mutation size must be a finite number >= 0, got {self.mutation_size}")
        for name in ("generations", "trials", "cycles"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        check_terrain(self.terrain)
        if not 0 <= self.seed < 2**63:
            raise ValueError(f"seed must be in [0, 2**63), got {self.seed}")
        if not 0 <= self.arena_seed <= MAX_ARENA_SEED:
            raise ValueError(f"--arena-seed must be in 0..{MAX_ARENA_SEED}, got {self.arena_seed}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def snap_to_q14(genes: np.ndarray) -> np.ndarray:
    """Float genes -> the float values of their Q14 images (what the firmware actually runs)."""
    return dequantize(quantize(genes))


def make_generators(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The run's two independent generators: (GA: initial population and mutations, trial seeds)."""
    ga_seq, trial_seq = np.random.SeedSequence(seed).spawn(2)
    return np.random.Generator(np.random.PCG64(ga_seq)), np.random.Generator(np.random.PCG64(trial_seq))


def initial_population(rng: np.random.Generator, population: int) -> np.ndarray:
    """Random initial population in the paper's ranges, on the Q14 grid: (population, 43) float64."""
    return snap_to_q14(random_genes(rng, population))


def next_trial_seed(rng: np.random.Generator) -> int:
    """The trial seed of the next generation: every individual of a generation faces the same trials."""
    return int(rng.integers(0, 2**31 - 1))


def rank(fitness: np.ndarray) -> np.ndarray:
    """Indices best first: sorted by descending fitness, ties by ascending index (deterministic)."""
    f = np.asarray(fitness, dtype=np.float64)
    if f.ndim != 1 or not np.all(np.isfinite(f)):
        raise ValueError("fitness must be a 1-D array of finite numbers")
    return np.lexsort((np.arange(f.size), -f))


def mutate(genes: np.ndarray, rng: np.random.Generator, rate: float, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Mutate every gene with probability ``rate`` by U[-size, size], held to range -> (genes, mask).

    Always draws two full arrays of ``genes.shape`` (mask draw, then delta draw).
    """
    mask = rng.random(genes.shape) < rate
    delta = rng.uniform(-size, size, genes.shape)
    out = np.where(mask, genes + delta, genes)
    return np.clip(out, GENE_LOW, GENE_HIGH), mask


def next_generation(
    population: np.ndarray, fitness: np.ndarray, rng: np.random.Generator, params: GAParams
) -> np.ndarray:
    """One GA step: select the best ``parents``, ``offspring`` children each, mutate, keep the elite."""
    if population.shape != (params.population, N_GENES):
        raise ValueError(f"population must be ({params.population}, {N_GENES}), got {population.shape}")
    order = rank(fitness)
    parents = order[: params.parents]
    children = np.repeat(population[parents], params.offspring, axis=0)
    mutated, _ = mutate(children, rng, params.mutation_rate, params.mutation_size)
    mutated[0] = children[0]  # elitism: the first offspring of the best is copied unmutated
    return snap_to_q14(mutated)


@dataclass(frozen=True)
class GenerationStats:
    """One row of generations.csv (without the timing)."""

    generation: int
    best: float
    mean: float
    std: float
    best_threshold: float
    mean_threshold: float
    best_index: int


def generation_stats(generation: int, population: np.ndarray, fitness: np.ndarray) -> GenerationStats:
    """Best, mean and std (population, ddof 0) fitness; the best individual's and the mean threshold."""
    best = int(rank(fitness)[0])
    thr = population[:, THRESHOLD_GENE]
    return GenerationStats(
        generation=generation,
        best=float(fitness[best]),
        mean=float(np.mean(fitness)),
        std=float(np.std(fitness)),
        best_threshold=float(thr[best]),
        mean_threshold=float(np.mean(thr)),
        best_index=best,
    )
