"""``rover plot`` refuses to average unlike runs (issue 24, point 2): one line naming the difference, exit 2, no
figure; ``--allow-mixed`` averages them and says on stderr what it mixed and cut."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ga_host.cli.main import main

TINY = ["--population", "10", "--trials", "1", "--cycles", "30", "--progress", "none"]


def _evolve(out: Path, *extra: str) -> Path:
    assert main(["evolve", "--out", str(out), "--seed", "3", *TINY, *extra]) == 0
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("mixed")
    return {
        "a": _evolve(base / "a", "--generations", "3"),
        "b": _evolve(base / "b", "--generations", "3", "--seed", "4"),
        "long": _evolve(base / "long", "--generations", "5"),
        "rough": _evolve(base / "rough", "--generations", "3", "--terrain", "rough"),
    }


def _plot(capsys: pytest.CaptureFixture[str], tmp_path: Path, *argv: str) -> tuple[int, str, str, Path]:
    out = tmp_path / "fit.png"
    try:
        code = main(["plot", *argv, "--out", str(out), "--json"])
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err, out


def test_alike_runs_are_averaged_without_a_word(runs, tmp_path, capsys) -> None:
    code, out, err, png = _plot(capsys, tmp_path, str(runs["a"]), str(runs["b"]))
    assert code == 0 and png.is_file() and err == ""
    assert "mixed" not in json.loads(out)


@pytest.mark.parametrize(("other", "needle"), [("long", "generations done differ"), ("rough", "terrain differs")])
def test_unlike_runs_are_one_line_exit_2_and_nothing_written(runs, tmp_path, capsys, other, needle) -> None:
    code, out, err, png = _plot(capsys, tmp_path, str(runs["a"]), str(runs[other]))
    assert code == 2 and out == "" and not png.exists()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "--allow-mixed" in lines[0], err


def test_allow_mixed_says_what_it_cut(runs, tmp_path, capsys) -> None:
    code, out, err, png = _plot(capsys, tmp_path, str(runs["long"]), str(runs["a"]), "--allow-mixed")
    assert code == 0 and png.is_file()
    res = json.loads(out)
    assert res["generations"] == 3 and len(res["mixed"]) == 1
    lines = err.strip().splitlines()
    assert lines == [f"rover plot: --allow-mixed: {res['mixed'][0]}"] and "first 3" in lines[0]
