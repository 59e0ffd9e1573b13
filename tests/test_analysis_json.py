"""The analyses' JSON pinned on a tiny real run: the keys ``rover plot`` / ``rover analyze ... --json`` print
(and write beside the PNG) are the result types' ``to_json()``, key for key, and ``from_json`` reads them back."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from ga_host.cli.main import main
from ga_host.results import CurvesResult, SwapResult, SweepResult
from ga_host.robustness_results import RobustnessResult

SUMMARY = ["fitness", "fitness_trial_std", "exploration_pct", "exploration_centre_pct", "terminations"]
ENDINGS = ["timeout", "crash", "hole", "tipover"]
FIGURES = ["fitness", "exploration_pct", "exploration_centre_pct"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("json") / "run"
    argv = ["evolve", "--out", str(run), "--generations", "2", "--population", "5", "--offspring", "5",
            "--trials", "1", "--cycles", "40", "--workers", "1", "--progress", "none"]  # fmt: skip
    assert main(argv) == 0
    return run


def _json(capsys: pytest.CaptureFixture[str], argv: list[str], out: Path) -> dict[str, Any]:
    assert main([*argv, "--json", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed.pop("outputs")["json"] == str(out.with_suffix(".json"))
    assert printed == json.loads(out.with_suffix(".json").read_text())  # stdout = the file beside the PNG
    return printed


def test_fig4_keys(tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    obj = _json(capsys, ["plot", str(tiny_run)], tmp_path / "fig4.png")
    res = CurvesResult.from_json(obj)
    assert list(res.to_json()) == ["analysis", "runs", "generations", "aggregate", "per_run", "hall_of_fame"]
    assert res.to_json() == obj and obj["analysis"] == "fitness-by-generation"
    curves = ["best", "mean", "best_threshold", "mean_threshold"]
    assert list(res.to_json()["aggregate"]) == ["generation", *curves, "hall_of_fame"]
    assert list(obj["aggregate"]["best"]) == ["max", "mean", "min", "std"]  # sorted on disk
    assert list(obj["aggregate"]["hall_of_fame"]) == ["mean", "std"]
    assert sorted(obj["per_run"][str(tiny_run)]) == sorted(curves)
    assert sorted(obj["hall_of_fame"][str(tiny_run)]) == [
        "generation", "generation_fitness", "genome", "validation_fitness"]  # fmt: skip


def test_fig5_keys(tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["analyze", "robustness", str(tiny_run), "--trials", "1", "--cycles", "30", "--terrains", "original",
            "--arena-seeds", "2011,5", "--workers", "1", "-q"]  # fmt: skip
    obj = _json(capsys, argv, tmp_path / "fig5.png")
    res = RobustnessResult.from_json(obj)
    assert res.to_json() == obj and obj["analysis"] == "robustness"
    assert list(res.to_json()) == ["analysis", "trials", "cycles", "seed", "arena_seeds", "default_arena_seed",
                                   "controllers", "terrains", "paper"]  # fmt: skip
    t = res.to_json()["terrains"]["original"]
    flat = [f"{k}_{s}" for k in FIGURES for s in ("mean", "std", "arena_std", "arena_min", "arena_max")]
    assert list(t) == [*flat, "controllers", "default_arena", "arenas"]
    assert list(t["arenas"]) == ["2011", "5"] and t["default_arena"] == t["arenas"]["2011"]
    assert list(t["arenas"]["5"]) == [*(f"{k}_{s}" for k in FIGURES for s in ("mean", "std")), "controllers"]
    (c,) = t["arenas"]["5"]["controllers"].values()
    assert list(c) == SUMMARY and sorted(c["terminations"]) == sorted(ENDINGS)
    (c,) = t["controllers"].values()
    assert list(c) == [*FIGURES, "fitness_arena_std", "terminations"]
    assert list(obj["paper"]) == ["exploration_pct", "fitness"]


def test_fig6_keys(tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["analyze", "threshold-swap", str(tiny_run), "--gen", "1", "--threshold-of", "0", "--trials", "1",
            "--cycles", "30", "--workers", "1", "-q"]  # fmt: skip
    obj = _json(capsys, argv, tmp_path / "fig6.png")
    res = SwapResult.from_json(obj)
    assert res.to_json() == obj and obj["analysis"] == "threshold-swap"
    assert list(res.to_json()) == ["analysis", "run", "gen", "threshold_of", "trials", "cycles", "seed", "terrain",
                                   "arena_seed", "cases"]  # fmt: skip
    assert len(obj["cases"]) == 4
    assert list(res.to_json()["cases"][0]) == ["label", "individual_of", "threshold", *SUMMARY]


def test_fig7_keys(tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["analyze", "threshold-sweep", str(tiny_run), "--thresholds", "0.2,0.4", "--trials", "1", "--cycles",
            "30", "--workers", "1", "-q"]  # fmt: skip
    obj = _json(capsys, argv, tmp_path / "fig7.png")
    res = SweepResult.from_json(obj)
    assert res.to_json() == obj and obj["analysis"] == "threshold-sweep"
    assert list(res.to_json()) == ["analysis", "terrain", "arena_seed", "trials", "cycles", "seed", "thresholds",
                                   "summary", "controllers", "own_threshold_mean", "best_threshold_mean"]  # fmt: skip
    row = res.to_json()["summary"][0]
    assert list(row)[:3] == ["threshold", "fitness_mean", "fitness_std"]
    assert sorted(list(row)[3:]) == sorted(f"{n}_fraction" for n in ENDINGS)
    assert list(obj["controllers"][0]) == ["best_threshold", "fitness", "label", "own_threshold", "terminations"]
