"""The evaluator base class and the plug-in registry: what ``Evaluator`` gives a subclass that implements only
its one hook, and evaluator kinds found through entry points (``importlib.metadata``) (issue 20, point 2)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from ga_host.evaluators import (
    ENTRY_POINT_GROUP,
    Evaluator,
    InProcessEvaluator,
    Job,
    PartsProgress,
    evaluator_names,
    make_evaluator,
    register_evaluator,
    unregister_evaluator,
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


def _plugin_distribution(root: Path, module: str, kind: str) -> None:
    """A distribution as an installer leaves it: ``<name>.dist-info`` (METADATA, entry_points.txt) and its module."""
    info = root / f"{module}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{kind} = {module}:make\n")
    (root / f"{module}.py").write_text(
        "from ga_host.evaluators import InProcessEvaluator\n\n"
        "OPTIONS = {}\n\n\n"
        "def make(**options):\n"
        "    OPTIONS.update(options)\n"
        "    return InProcessEvaluator()\n"
    )


def test_a_plug_in_is_found_through_its_entry_point(tmp_path, monkeypatch):
    module, kind = "rover_test_plugin_ep", "test-entry-point"
    _plugin_distribution(tmp_path, module, kind)
    assert kind not in evaluator_names()
    monkeypatch.syspath_prepend(str(tmp_path))  # the distribution is installed (and the import caches refreshed)
    try:
        assert kind in evaluator_names()
        assert module not in sys.modules  # listed from the metadata alone: imported when the kind is made
        with make_evaluator(kind, workers=2, bus="virtual:x") as ev:
            assert isinstance(ev, InProcessEvaluator)
        assert sys.modules[module].OPTIONS == {"workers": 2, "bus": "virtual:x"}
    finally:
        sys.modules.pop(module, None)


def test_the_project_declares_the_hil_plug_in():
    from importlib import metadata

    (ep,) = [e for e in metadata.entry_points(group=ENTRY_POINT_GROUP) if e.name == "hil"]
    assert ep.value == "ga_host.evaluator_hil:hil_evaluator"
    assert evaluator_names()[:1] == ("fast",) and "hil" in evaluator_names()


def test_a_registered_kind_hides_a_plug_in_and_unknown_kinds_are_refused():
    register_evaluator("hil", lambda **_: Recording())
    try:
        assert isinstance(make_evaluator("hil"), Recording) and evaluator_names().count("hil") == 1
    finally:
        unregister_evaluator("hil")
    with pytest.raises(ValueError, match=r"unknown evaluator 'nope' \(available: fast, .*hil"):
        make_evaluator("nope")


def test_a_broken_plug_in_is_a_clear_error(tmp_path, monkeypatch):
    info = tmp_path / "rover_broken_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: rover_broken_plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\nbroken = rover_no_such_module:make\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=r"evaluator plug-in 'broken' .* cannot be loaded"):
        make_evaluator("broken")
