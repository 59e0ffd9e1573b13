"""The hall of fame: the best-ever genome by re-evaluation on one fixed validation trial set, kept in the run
directory; it changes nothing else of an evolution (no random stream consumed) and survives a resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware_model.genome import load_file, quantize
from ga_host import halloffame
from ga_host.evaluators import InProcessEvaluator
from ga_host.evolution import evolve
from ga_host.ga import GAParams
from ga_host.halloffame import HOF_FILE, HOF_GENOME, HallOfFame, validation_seed
from ga_host.rundir import RunDir
from plant.evaluate import evaluate

P = GAParams(population=6, offspring=3, generations=4, trials=2, cycles=80, seed=11)


def _strip_seconds(path: Path) -> list[list[str]]:
    rows = [ln.split(",") for ln in (path / "generations.csv").read_text().splitlines()]
    return [r[:6] for r in rows]  # the "seconds" column is wall time


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("hof") / "run"
    evolve(RunDir(out), P, InProcessEvaluator())
    return out


def test_hall_of_fame_is_the_best_validation_fitness_and_reproducible(run: Path) -> None:
    hof = HallOfFame.read(run)
    assert hof is not None and hof.best is not None
    history = hof.history
    assert [h["generation"] for h in history] == list(range(P.generations))
    best = max(history, key=lambda h: h["validation_fitness"])
    assert (
        hof.best["generation"] == history.index(best) and hof.best["validation_fitness"] == best["validation_fitness"]
    )
    assert [h["hof_fitness"] for h in history] == list(
        np.maximum.accumulate([h["validation_fitness"] for h in history])
    )
    genes = load_file(run / HOF_GENOME)
    np.testing.assert_array_equal(genes, RunDir(run).load_best_genome(hof.best["generation"]))
    again = evaluate(quantize(genes.reshape(1, -1)), P.terrain, P.trials, P.cycles, validation_seed(P))
    assert float(again.mean_fitness[0]) == hof.best["validation_fitness"]  # fixed trials, bit for bit


def test_the_hall_of_fame_changes_nothing_else(run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(halloffame.HallOfFame, "consider", lambda *a, **k: 0.0)
    bare = tmp_path / "bare"
    evolve(RunDir(bare), P, InProcessEvaluator())
    assert _strip_seconds(bare) == _strip_seconds(run)
    for g in range(P.generations):
        name = f"genomes/best_gen_{g:03d}.json"
        assert (bare / name).read_text() == (run / name).read_text()
    cp_a, cp_b = (json.loads((d / "checkpoint.json").read_text()) for d in (bare, run))
    assert cp_a["population_q14"] == cp_b["population_q14"] and cp_a["rng_ga"] == cp_b["rng_ga"]


def test_a_resumed_run_has_the_unbroken_runs_hall_of_fame(run: Path, tmp_path: Path) -> None:
    part = tmp_path / "part"
    evolve(RunDir(part), GAParams(**{**P.to_dict(), "generations": 2}), InProcessEvaluator())
    evolve(RunDir(part), P, InProcessEvaluator(), resume=True)
    a, b = (json.loads((d / HOF_FILE).read_text()) for d in (part, run))
    for obj in (a, b):
        obj["best"].pop("genome")
    assert a == b


def test_evolve_json_and_plot_show_the_hall_of_fame(run: Path, tmp_path: Path, capsys) -> None:
    from ga_host.cli.main import main

    out = tmp_path / "fig.png"
    assert main(["plot", str(run), "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["aggregate"]["hall_of_fame"]["mean"][-1] == HallOfFame.read(run).best["validation_fitness"]
    md = (tmp_path / "fig.md").read_text()
    assert "hall of fame" in md and "±" not in md  # one run: no spread to show
    e = tmp_path / "e"
    argv = ["evolve", "--out", str(e), "--generations", "2", "--population", "4", "--offspring", "2"]
    argv += ["--trials", "1", "--cycles", "30", "--workers", "1", "--progress", "none", "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["hall_of_fame"]["generation"] in (0, 1) and "validation_fitness" in summary["hall_of_fame"]
    assert main([*argv[:-1], "--force"]) == 0  # the same command again, replacing the run
    assert "removed the old run" in capsys.readouterr().err
    assert main(argv[:-1]) == 2  # without --force: refused, one line
