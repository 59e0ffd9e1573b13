"""The evolution and analysis CLI: error cases (one line, exit 2, no traceback), JSON on stdout, outputs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--population", "10", "--trials", "2", "--cycles", "60", "--workers", "1", "--progress", "none"]


def _rover(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ga_host.cli.main", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _user_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rover: error:"), r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "run"
    r = _rover("evolve", "--out", out, "--generations", "3", "--seed", "5", *TINY, "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)  # exactly one JSON object on stdout
    assert summary["generations"] == 3 and summary["out"] == str(out)
    assert summary["best_genome"].endswith("best_gen_002.json")
    return out


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--population", "7"], "multiple of offspring"),
        (["--population", "0"], "population must be"),
        (["--trials", "0"], "trials must be"),
        (["--cycles", "-5"], "cycles must be"),
        (["--mutation-rate", "2"], "mutation rate"),
        (["--terrain", "moon"], "unknown terrain"),
        (["--workers", "0"], "--workers"),
        (["--evaluator", "nope"], "unknown evaluator"),
    ],
)
def test_bad_parameters(tmp_path: Path, args, needle):
    _user_error(_rover("evolve", "--out", tmp_path / "r", *args), needle)
    assert not (tmp_path / "r").exists()


def test_existing_dir_without_resume(tmp_path: Path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "something").write_text("x")
    _user_error(_rover("evolve", "--out", tmp_path / "r", *TINY), "already exists", "--resume")
    assert (tmp_path / "r" / "something").read_text() == "x"


def test_resume_of_a_non_run(tmp_path: Path):
    _user_error(_rover("evolve", "--out", tmp_path / "nothing", "--resume"), "not a run directory")


def test_resume_with_other_parameters(small_run: Path):
    _user_error(_rover("evolve", "--out", small_run, "--resume", "--trials", "3"), "trials", "cannot change")
    _user_error(_rover("evolve", "--out", small_run, "--resume", "--generations", "2"), "shrink")


def test_checkpoint_from_another_config(small_run: Path, tmp_path: Path):
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(small_run, run)
    cp = json.loads((run / "checkpoint.json").read_text())
    cp["params"]["cycles"] = 999
    (run / "checkpoint.json").write_text(json.dumps(cp))
    before = (run / "generations.csv").read_text()
    _user_error(
        _rover("evolve", "--out", run, "--resume", "--generations", "4", "--progress", "none"),
        "another config",
        "cycles",
    )
    assert (run / "generations.csv").read_text() == before
    (run / "checkpoint.json").write_text("{not json")
    _user_error(_rover("evolve", "--out", run, "--resume", "--generations", "4"), "corrupt")


def test_resume_of_a_finished_run_is_a_no_op(small_run: Path):
    before = (small_run / "generations.csv").read_text()
    r = _rover("evolve", "--out", small_run, "--resume", "--json", "--progress", "none")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["generations_run"] == 0
    assert (small_run / "generations.csv").read_text() == before


def test_progress_goes_to_stderr(tmp_path: Path):
    r = _rover("evolve", "--out", tmp_path / "r", "--generations", "2", *TINY[:-2], "--progress", "log")
    assert r.returncode == 0, r.stderr
    assert "evolve gen 1 (2/2) best" in r.stderr and "eta" in r.stderr
    assert "evolve gen" not in r.stdout


def test_plot_and_analyses_write_png_and_tables(small_run: Path, tmp_path: Path):
    r = _rover("plot", small_run, small_run, "--out", tmp_path / "fig4.png", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["generations"] == 3 and len(res["runs"]) == 2
    for ext in ("png", "md", "csv", "json"):
        assert (tmp_path / f"fig4.{ext}").stat().st_size > 0
    assert (tmp_path / "fig4.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    r = _rover(
        "analyze",
        "robustness",
        small_run,
        small_run / "genomes" / "best_gen_000.json",
        "--trials",
        "2",
        "--cycles",
        "50",
        "--workers",
        "1",
        "--out",
        tmp_path / "fig5.png",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    rob = json.loads(r.stdout)
    assert set(rob["terrains"]) == {"original", "rough", "obstacles"}
    for t in rob["terrains"].values():
        assert 0.0 <= t["fitness_mean"] <= 1.0 and 0.0 <= t["exploration_pct_mean"] <= 100.0
        assert len(t["controllers"]) == 2
        for c in t["controllers"].values():  # over the default five arenas: 2 trials in each
            assert sum(c["terminations"].values()) == 2 * len(rob["arena_seeds"]) == 10
        for a in t["arenas"].values():
            assert all(sum(c["terminations"].values()) == 2 for c in a["controllers"].values())
    assert "| original |" in (tmp_path / "fig5.md").read_text()

    r = _rover(
        "analyze",
        "threshold-swap",
        small_run,
        "--gen",
        "2",
        "--threshold-of",
        "0",
        "--trials",
        "2",
        "--workers",
        "1",
        "--out",
        tmp_path / "fig6.png",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    swap = json.loads(r.stdout)
    assert [c["individual_of"] for c in swap["cases"]] == [2, 2, 0, 0]
    own, other = swap["cases"][0]["threshold"], swap["cases"][1]["threshold"]
    assert swap["cases"][2]["threshold"] == other and swap["cases"][3]["threshold"] == own
    assert swap["cycles"] == 60  # the run's own cycles by default
    assert (tmp_path / "fig6.png").stat().st_size > 0


def test_analysis_errors(small_run: Path, tmp_path: Path):
    _user_error(_rover("analyze", "threshold-swap", small_run, "--gen", "9", "--threshold-of", "0"), "--gen 9")
    _user_error(_rover("analyze", "robustness", tmp_path / "missing.json"), "no such file")
    _user_error(_rover("analyze", "robustness", small_run, "--terrains", "original,moon"), "moon")
    _user_error(_rover("analyze", "robustness", small_run, "--trials", "0"), "--trials")
    _user_error(_rover("plot", tmp_path), "not a run directory")
