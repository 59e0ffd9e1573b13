"""The evaluator base class (issue 20, point 2): what ``Evaluator`` gives a subclass that implements only its one
hook."""

from __future__ import annotations

import numpy as np
import pytest

from ga_host.evaluators import (
    Evaluator,
    InProcessEvaluator,
    Job,
    PartsProgress,
)
from plant.evaluate import EvalResult, TrialSpec


class Recording(Evaluator):
    """A minimal evaluator: only the hook, answering every genome's fitness with its first gene."""

    name = "recording"

    def __init__(self) -> None:
        self.calls: list[list[Job]] = []
        self.closed = 0

    def _evaluate_jobs(self, jobs: list[Job], progress: PartsProgress | None) -> list[EvalResult]:
        self.calls.append(jobs)
        out = []
        for i, (genomes, spec) in enumerate(jobs):
            res = EvalResult.zeros(len(genomes), spec.trials)
            res.fitness[:] = genomes[:, :1]
            out.append(res)
            if progress is not None:
                progress(i + 1, len(jobs))
        return out

    def close(self) -> None:
        self.closed += 1


def test_a_subclass_with_only_the_hook_is_a_whole_evaluator():
    g = np.arange(2 * 43, dtype=np.int64).reshape(2, 43)
    spec = TrialSpec("original", 3, 10, 5)
    seen: list[tuple[int, int]] = []
    with Recording() as ev:
        one = ev.evaluate(g, spec)
        many = ev.evaluate_many([(g, spec), Job(g[1:], TrialSpec("rough", 1, 10, 6))], lambda d, t: seen.append((d, t)))
        assert ev.evaluate_many([]) == [] and len(ev.calls) == 2  # no jobs: the hook is not called
        assert ev.closed == 0
    assert ev.closed == 1  # the context manager closed it
    (job,) = ev.calls[0]
    assert isinstance(job, Job) and job.spec is spec and job.genomes_q14.dtype == np.int16  # genomes as int16
    assert one.fitness.tolist() == [[0, 0, 0], [43, 43, 43]]
    assert [r.fitness.shape for r in many] == [(2, 3), (1, 1)] and many[1].fitness[0, 0] == 43
    assert seen == [(1, 2), (2, 2)]
    with pytest.raises(TypeError):
        Evaluator()  # type: ignore[abstract]  # the hook is abstract


def test_the_context_manager_closes_on_an_error():
    with pytest.raises(RuntimeError), Recording() as ev:
        raise RuntimeError("boom")
    assert ev.closed == 1


def test_in_process_evaluate_is_the_fast_path():
    from firmware_model.genome import quantize, random_genes
    from plant.evaluate import evaluate

    g = quantize(random_genes(np.random.default_rng(1), 3))
    spec = TrialSpec("original", 2, 40, 3, arena_seed=11)
    with InProcessEvaluator() as ev:
        got = ev.evaluate(g, spec)
    want = evaluate(g, "original", 2, 40, 3, arena_seed=11)
    for name in want.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
