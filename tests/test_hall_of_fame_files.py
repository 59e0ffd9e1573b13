"""A damaged ``hall_of_fame.json`` is one line and exit 2 for ``report``, ``plot`` and ``evolve --resume``, with
nothing written (issue 23, point 7); the hall of fame's genome is the run directory's own, whatever directory
``evolve`` ran in and ``report`` runs in (point 8)."""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_model.genome import load_file, quantize, random_genes, save_file
from ga_host.cli.main import main
from ga_host.evaluators import InProcessEvaluator
from ga_host.evolution import evolve
from ga_host.ga import GAParams
from ga_host.halloffame import HOF_FILE, HOF_GENOME, HallOfFame, parse_hall_of_fame
from ga_host.html_report import best_genome
from ga_host.rundir import RunDir, RunDirError

P = GAParams(population=4, offspring=2, generations=2, trials=1, cycles=30, seed=3)

Mutation = Callable[[dict[str, Any]], object]
#: malformations of a valid hall of fame: (name, what the file becomes)
MALFORMED: list[tuple[str, Mutation]] = [
    ("a string", lambda h: "hall of fame"),
    ("a list", lambda h: [h]),
    ("no best", lambda h: {k: v for k, v in h.items() if k != "best"}),
    ("no history", lambda h: {k: v for k, v in h.items() if k != "history"}),
    ("best a string", lambda h: {**h, "best": "generation 1"}),
    ("best without genome", lambda h: {**h, "best": {k: v for k, v in h["best"].items() if k != "genome"}}),
    ("best fitness a string", lambda h: {**h, "best": {**h["best"], "validation_fitness": "0.5"}}),
    ("best genome elsewhere", lambda h: {**h, "best": {**h["best"], "genome": "/etc/passwd"}}),
    ("best generation past history", lambda h: {**h, "best": {**h["best"], "generation": 7}}),
    ("history an object", lambda h: {**h, "history": {"0": h["history"][0]}}),
    ("history row a number", lambda h: {**h, "history": [1.5, *h["history"][1:]]}),
    ("history row renumbered", lambda h: {**h, "history": [{**r, "generation": 5} for r in h["history"]]}),
    ("history fitness NaN", lambda h: {**h, "history": [{**r, "hof_fitness": float("nan")} for r in h["history"]]}),
    ("validation a string", lambda h: {**h, "validation": "seed 1"}),
    ("validation trials bool", lambda h: {**h, "validation": {**h["validation"], "trials": True}}),
    ("validation terrain unknown", lambda h: {**h, "validation": {**h["validation"], "terrain": "mars"}}),
]


@pytest.fixture(scope="module")
def good_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("hof_files") / "run"
    evolve(RunDir(out), P, InProcessEvaluator())
    return out


@pytest.fixture()
def run(good_run: Path, tmp_path: Path) -> Path:
    """A fresh copy of the good run (each test damages its own)."""
    out = tmp_path / "run"
    out.mkdir()
    for f in good_run.rglob("*"):
        if f.is_file():
            (out / f.relative_to(good_run)).parent.mkdir(parents=True, exist_ok=True)
            (out / f.relative_to(good_run)).write_bytes(f.read_bytes())
    return out


def _good_obj(run: Path) -> dict[str, Any]:
    obj = json.loads((run / HOF_FILE).read_text())
    assert isinstance(obj, dict)
    return obj


def _damage(run: Path, mutate: Mutation) -> None:
    bad = mutate(copy.deepcopy(_good_obj(run)))
    (run / HOF_FILE).write_text(json.dumps(bad))  # NaN as JSON's NaN: Python reads it back


def _snapshot(d: Path) -> dict[str, tuple[bytes, int]]:
    return {str(f.relative_to(d)): (f.read_bytes(), f.stat().st_mtime_ns) for f in d.rglob("*") if f.is_file()}


def _one_line_exit_2(rc: int, err: str) -> None:
    assert rc == 2, err
    assert "Traceback" not in err and err.strip().count("\n") == 0, err
    assert HOF_FILE in err and err.startswith("rover: error: "), err


def test_the_good_file_parses_and_every_malformation_is_refused(run: Path) -> None:
    good = _good_obj(run)
    assert parse_hall_of_fame(good, "x").best == good["best"]
    for name, mutate in MALFORMED:
        with pytest.raises(RunDirError, match=r"^x") as exc:
            parse_hall_of_fame(mutate(copy.deepcopy(good)), "x")
        assert "\n" not in str(exc.value), name


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    where=st.lists(st.sampled_from(["validation", "best", "history", 0, 1, "generation", "genome"]), max_size=3),
    value=JSON,
)
def test_any_value_anywhere_parses_or_is_one_line(good_run: Path, where: list[object], value: object) -> None:
    """A JSON value put anywhere in a good file: parsed, or RunDirError -- never another exception."""
    obj: Any = copy.deepcopy(_good_obj(good_run))
    node = obj
    for key in where[:-1]:
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            break
    try:
        if where:
            node[where[-1]] = value
        else:
            obj = value
    except (IndexError, TypeError):
        return
    try:
        parse_hall_of_fame(obj, "f")
    except RunDirError as exc:
        assert "\n" not in str(exc)


@pytest.mark.parametrize("name,mutate", MALFORMED[:8], ids=[m[0] for m in MALFORMED[:8]])
def test_plot_and_report_refuse_a_damaged_hall_of_fame(
    run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, mutate: Mutation
) -> None:
    _damage(run, mutate)
    png, html = tmp_path / "fig.png", tmp_path / "r.html"
    _one_line_exit_2(main(["plot", str(run), "--out", str(png)]), capsys.readouterr().err)
    _one_line_exit_2(main(["report", str(run), "--out", str(html), "--cycles", "5", "-q"]), capsys.readouterr().err)
    assert not png.exists() and not html.exists()


@pytest.mark.parametrize("name,mutate", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_resume_refuses_a_damaged_hall_of_fame_and_writes_nothing(
    run: Path, capsys: pytest.CaptureFixture[str], name: str, mutate: Mutation
) -> None:
    _damage(run, mutate)
    before = _snapshot(run)
    rc = main(["evolve", "--out", str(run), "--resume", "--generations", "3", "--workers", "1", "--progress", "none"])
    _one_line_exit_2(rc, capsys.readouterr().err)
    assert _snapshot(run) == before  # config.json, generations.csv, checkpoint: untouched


def test_a_directory_or_a_deeply_nested_file_at_the_hall_of_fames_name(
    run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (run / HOF_FILE).unlink()
    (run / HOF_FILE).mkdir()
    _one_line_exit_2(main(["plot", str(run), "--out", str(run / "f.png")]), capsys.readouterr().err)
    (run / HOF_FILE).rmdir()
    (run / HOF_FILE).write_text("[" * 100_000)
    _one_line_exit_2(main(["plot", str(run), "--out", str(run / "f.png")]), capsys.readouterr().err)


# --- point 8: the run's own genome ---------------------------------------------------------------------------


def test_report_shows_the_runs_own_genome_from_any_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """evolve in A with a relative --out, report from B where a decoy sits at the path relative to A."""
    a, b = tmp_path / "A", tmp_path / "B"
    a.mkdir()
    b.mkdir()
    monkeypatch.chdir(a)
    evolve(RunDir("run"), P, InProcessEvaluator())
    stored = HallOfFame.read(a / "run")
    assert stored is not None and stored.best is not None and stored.best["genome"] == HOF_GENOME
    own = quantize(load_file(a / "run" / HOF_GENOME))
    (b / "run").mkdir()
    decoy = random_genes(np.random.default_rng(99))
    save_file(b / "run" / HOF_GENOME, decoy)
    monkeypatch.chdir(b)
    genes, what = best_genome(os.path.relpath(a / "run"))
    np.testing.assert_array_equal(genes, own)
    assert not np.array_equal(genes, quantize(decoy)) and "hall-of-fame best" in what


def test_an_old_file_with_a_cwd_relative_path_reads_the_runs_own_genome(
    run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Files from before: ``best.genome`` = where evolve wrote it (relative to its cwd, or absolute)."""
    own = quantize(load_file(run / HOF_GENOME))
    decoy = tmp_path / "runs" / "quick" / HOF_GENOME
    decoy.parent.mkdir(parents=True)
    save_file(decoy, random_genes(np.random.default_rng(7)))
    monkeypatch.chdir(tmp_path)
    for old in ("runs/quick/" + HOF_GENOME, str(decoy)):
        _damage(run, lambda h, old=old: {**h, "best": {**h["best"], "genome": old}})
        genes, _ = best_genome(str(run))
        np.testing.assert_array_equal(genes, own)


def test_evolve_and_plot_name_the_genome_in_the_run_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["evolve", "--out", "r", "--generations", "2", "--population", "4", "--offspring", "2"]
    assert main([*argv, "--trials", "1", "--cycles", "20", "--workers", "1", "--progress", "none", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["hall_of_fame"]["genome"] == os.path.join("r", HOF_GENOME)
    assert main(["plot", "r", "--out", "f.png", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["hall_of_fame"]["r"]["genome"] == os.path.join("r", HOF_GENOME)
