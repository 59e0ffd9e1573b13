"""GA operators exactly as the paper specifies: ranking, truncation selection, elitism, mutation, ranges."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.genome import dequantize, quantize
from firmware_model.spec import N_GENES, THRESHOLD_GENE
from ga_host.evaluator_pool import merge_results, split_strided
from ga_host.ga import (
    GENE_HIGH,
    GENE_LOW,
    GAParams,
    generation_stats,
    initial_population,
    make_generators,
    mutate,
    next_generation,
    rank,
    snap_to_q14,
)

PAPER = GAParams()


def _population(rng: np.random.Generator, n: int = 100) -> np.ndarray:
    return initial_population(rng, n)


def test_paper_defaults():
    assert (PAPER.population, PAPER.parents, PAPER.offspring) == (100, 20, 5)
    assert (PAPER.mutation_rate, PAPER.mutation_size, PAPER.generations) == (0.10, 1.0, 100)
    assert (PAPER.trials, PAPER.cycles, PAPER.terrain) == (10, 3000, "original")


def test_rank_descending_ties_by_index():
    f = np.array([0.2, 0.5, 0.5, 0.1, 0.5, 0.9])
    assert rank(f).tolist() == [5, 1, 2, 4, 0, 3]
    with pytest.raises(ValueError):
        rank(np.array([0.1, np.nan]))


def test_selection_best_parents_five_children_each_in_rank_order():
    rng_pop, _ = make_generators(1)
    pop = _population(rng_pop)
    fitness = np.random.default_rng(2).permutation(100) / 100.0
    params = dataclasses.replace(PAPER, mutation_rate=0.0)
    nxt = next_generation(pop, fitness, np.random.default_rng(3), params)
    order = rank(fitness)
    for r in range(20):
        for k in range(5):
            np.testing.assert_array_equal(nxt[r * 5 + k], pop[order[r]])
    # nothing from outside the best 20 survives
    survivors = {tuple(row) for row in nxt}
    assert survivors == {tuple(pop[i]) for i in order[:20]}


def test_elitism_first_offspring_of_best_unmutated_even_at_rate_one():
    rng_pop, _ = make_generators(5)
    pop = _population(rng_pop)
    fitness = np.linspace(0, 1, 100)[::-1].copy()
    fitness[37] = 2.0
    params = dataclasses.replace(PAPER, mutation_rate=1.0)
    nxt = next_generation(pop, fitness, np.random.default_rng(0), params)
    np.testing.assert_array_equal(nxt[0], pop[37])
    # every other child of the best is mutated in (almost) every gene
    assert np.mean(nxt[1:5] != pop[37]) > 0.95


def test_mutation_rate_and_size_measured_over_many_draws():
    # genes at 0 (threshold 0.5): a mutation is never clipped, so "changed" == "mutated" up to 2**-15
    genes = np.zeros((100, N_GENES))
    genes[:, THRESHOLD_GENE] = 0.5
    rng = np.random.default_rng(11)
    changed, deltas = 0, []
    draws = 200
    for _ in range(draws):
        out, mask = mutate(genes, rng, 0.10, 1.0)
        diff = out - genes
        changed += int(np.count_nonzero(mask))
        deltas.append(diff[mask])
    n = draws * genes.size
    p_hat = changed / n
    sigma = np.sqrt(0.1 * 0.9 / n)
    assert abs(p_hat - 0.10) < 4 * sigma, p_hat
    d = np.concatenate(deltas)
    assert d.min() >= -1.0 and d.max() <= 1.0
    assert abs(d.mean()) < 0.02  # U[-1, 1]: mean 0, sd 1/sqrt(3)
    assert abs(d.std() - 1 / np.sqrt(3)) < 0.01
    hist, _ = np.histogram(d, bins=10, range=(-1, 1))
    assert hist.min() > 0.9 * hist.mean() and hist.max() < 1.1 * hist.mean()  # flat


def test_mutation_rate_through_next_generation():
    pop = np.zeros((100, N_GENES))
    pop[:, THRESHOLD_GENE] = 0.5
    fitness = np.arange(100, dtype=float)
    rng = np.random.default_rng(4)
    changed = 0
    draws = 60
    for _ in range(draws):
        nxt = next_generation(pop, fitness, rng, PAPER)
        assert np.all(nxt[0] == pop[0])  # elite row
        changed += int(np.count_nonzero(nxt[1:] != pop[1:]))
    n = draws * 99 * N_GENES
    assert abs(changed / n - 0.10) < 4 * np.sqrt(0.09 / n) + 1e-3  # 1e-3: a |delta| < 2**-15 snaps back


def test_mutation_holds_genes_to_their_ranges_and_q14_grid():
    rng = np.random.default_rng(8)
    pop = np.ones((100, N_GENES))
    pop[::2] = -1.0
    pop[:, THRESHOLD_GENE] = np.where(np.arange(100) % 2, 0.0, 1.0)
    fitness = np.zeros(100)
    for _ in range(20):
        pop = next_generation(pop, fitness, rng, dataclasses.replace(PAPER, mutation_rate=0.5))
        assert pop[:, :THRESHOLD_GENE].min() >= -1.0 and pop[:, :THRESHOLD_GENE].max() <= 1.0
        assert pop[:, THRESHOLD_GENE].min() >= 0.0 and pop[:, THRESHOLD_GENE].max() <= 1.0
        np.testing.assert_array_equal(dequantize(quantize(pop)), pop)  # the evaluated genome is the population


def test_initial_population_ranges_and_grid():
    rng, _ = make_generators(0)
    pop = initial_population(rng, 100)
    assert pop.shape == (100, N_GENES)
    np.testing.assert_array_equal(snap_to_q14(pop), pop)
    w, t = pop[:, :THRESHOLD_GENE], pop[:, THRESHOLD_GENE]
    assert w.min() >= -1 and w.max() <= 1 and w.min() < -0.9 and w.max() > 0.9
    assert t.min() >= 0 and t.max() <= 1


def test_same_seed_same_populations_different_seed_different():
    def run(seed: int) -> np.ndarray:
        rng, _ = make_generators(seed)
        pop = initial_population(rng, 100)
        for _ in range(5):
            fit = -np.abs(pop).sum(axis=1)
            pop = next_generation(pop, fit, rng, PAPER)
        return pop

    np.testing.assert_array_equal(run(9), run(9))
    assert not np.array_equal(run(9), run(10))


def test_selection_climbs_a_synthetic_fitness():
    target = np.linspace(-0.8, 0.8, N_GENES)
    target[THRESHOLD_GENE] = 0.3
    rng, _ = make_generators(2)
    pop = initial_population(rng, 100)
    first = None
    for _ in range(40):
        fit = 1.0 - np.abs(pop - target).mean(axis=1)
        first = fit.max() if first is None else first
        pop = next_generation(pop, fit, rng, PAPER)
    fit = 1.0 - np.abs(pop - target).mean(axis=1)
    assert fit.max() > first + 0.2
    assert abs(pop[rank(fit)[0], THRESHOLD_GENE] - 0.3) < 0.2


def test_generation_stats():
    pop = np.zeros((4, N_GENES))
    pop[:, THRESHOLD_GENE] = [0.1, 0.2, 0.3, 0.4]
    s = generation_stats(7, pop, np.array([0.5, 0.7, 0.7, 0.1]))
    assert (s.generation, s.best_index, s.best, s.best_threshold) == (7, 1, 0.7, 0.2)
    assert s.mean == pytest.approx(0.5) and s.mean_threshold == pytest.approx(0.25)
    assert s.std == pytest.approx(np.std([0.5, 0.7, 0.7, 0.1]))


@pytest.mark.parametrize(
    "bad",
    [
        dict(population=0),
        dict(population=12),
        dict(offspring=0),
        dict(mutation_rate=1.5),
        dict(mutation_size=-1.0),
        dict(trials=0),
        dict(cycles=0),
        dict(generations=0),
        dict(terrain="moon"),
        dict(seed=-1),
    ],
)
def test_bad_params_rejected(bad):
    with pytest.raises(ValueError):
        dataclasses.replace(PAPER, **bad).validate()


@dataclasses.dataclass
class _Rows:
    a: np.ndarray
    b: np.ndarray


@pytest.mark.parametrize("n,chunks", [(100, 2), (10, 3), (3, 8), (1, 1)])
def test_strided_split_and_merge_restore_genome_order(n, chunks):
    full = _Rows(a=np.arange(n * 2).reshape(n, 2), b=np.arange(n * 6, dtype=np.float64).reshape(n, 2, 3))
    idx = split_strided(n, chunks)
    assert sorted(np.concatenate(idx).tolist()) == list(range(n))
    parts = [_Rows(a=full.a[i], b=full.b[i]) for i in idx]
    merged = merge_results(parts, idx, n)
    np.testing.assert_array_equal(merged.a, full.a)
    np.testing.assert_array_equal(merged.b, full.b)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    offspring=st.sampled_from([1, 2, 5]),
    parents=st.integers(1, 8),
    rate=st.floats(0.0, 1.0),
    ties=st.booleans(),
)
def test_generation_invariants(seed, offspring, parents, rate, ties):
    """Any population/fitness: row 0 is the best unmutated; row r*K+k descends from rank r; ranges and grid hold."""
    params = dataclasses.replace(PAPER, population=parents * offspring, offspring=offspring, mutation_rate=rate)
    rng = np.random.default_rng(seed)
    pop = initial_population(rng, params.population)
    fitness = rng.integers(0, 3, params.population).astype(float) if ties else rng.random(params.population)
    nxt = next_generation(pop, fitness, np.random.default_rng(seed + 1), params)
    order = rank(fitness)
    np.testing.assert_array_equal(nxt[0], pop[order[0]])
    assert nxt.shape == pop.shape
    np.testing.assert_array_equal(snap_to_q14(nxt), nxt)
    assert np.all(nxt >= GENE_LOW) and np.all(nxt <= GENE_HIGH)
    if rate == 0.0:
        np.testing.assert_array_equal(nxt, np.repeat(pop[order[:parents]], offspring, axis=0))
