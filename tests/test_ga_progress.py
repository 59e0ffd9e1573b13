"""Progress reporting (tqdm bar / log lines on the given stream) and the evaluator plug-in registry."""

from __future__ import annotations

import io

import pytest

from ga_host.evaluators import (
    InProcessEvaluator,
    evaluator_names,
    make_evaluator,
    register_evaluator,
    unregister_evaluator,
)
from ga_host.progress import BarProgress, LogProgress, make_progress

ROW = {"generation": 4, "best": 0.61234, "mean": 0.3, "best_threshold": 0.3125, "mean_threshold": 0.4}


def test_bar_shows_generation_best_mean_threshold_rate_eta():
    buf = io.StringIO()
    bar = BarProgress(buf)
    bar.start(total=10, initial=4)
    bar.update(ROW)
    bar.close()
    out = buf.getvalue()
    assert "5/10" in out and "best 0.6123" in out and "mean 0.3000" in out and "thr 0.312" in out
    assert "gen/s" in out or "s/gen" in out  # rate
    assert "<" in out  # elapsed<remaining (ETA)


def test_log_lines_carry_rate_and_eta():
    buf = io.StringIO()
    log = LogProgress(buf)
    log.start(total=10, initial=4)
    log.update(ROW)
    line = buf.getvalue().strip()
    assert line.startswith("evolve gen 4 (5/10) best 0.6123 mean 0.3000 thr 0.312")
    assert "s/gen" in line and "eta" in line


def test_make_progress_modes():
    assert isinstance(make_progress("log"), LogProgress)
    assert isinstance(make_progress("bar"), BarProgress)
    assert isinstance(make_progress("auto"), (LogProgress, BarProgress))


def test_evaluator_registry_plugs_in_a_new_kind():
    seen = {}

    def factory(bus=None, **options):
        seen.update(bus=bus, **options)
        return InProcessEvaluator()

    register_evaluator("test-kind", factory)
    try:
        assert "fast" in evaluator_names() and "test-kind" in evaluator_names()
        ev = make_evaluator("test-kind", workers=3, bus="virtual:0")
        assert isinstance(ev, InProcessEvaluator) and seen == {"bus": "virtual:0", "workers": 3}
    finally:
        unregister_evaluator("test-kind")  # the registry is global: leave it as it was
    assert "test-kind" not in evaluator_names()
    with pytest.raises(ValueError, match="unknown evaluator"):
        make_evaluator("nope")
    with pytest.raises(ValueError, match="--bus"):
        make_evaluator("fast", bus="virtual")
