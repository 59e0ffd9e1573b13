"""End to end with the real plant: determinism across workers and Dask, resume after SIGKILL, saved = evaluated."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from firmware_model.genome import load_file, quantize
from ga_host.evaluator_pool import PoolEvaluator
from ga_host.evaluators import InProcessEvaluator, Job, make_evaluator
from ga_host.evolution import evolve
from ga_host.ga import GAParams
from ga_host.rundir import RunDir
from plant.evaluate import TrialSpec
from plant.terrain import ARENA_SEED

ROOT = Path(__file__).resolve().parents[1]
SMALL = GAParams(population=10, offspring=5, generations=3, trials=2, cycles=120, seed=7)


def _rover(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ga_host.cli.main", *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


def _csv_without_seconds(run: Path) -> list[list[str]]:
    return [line.split(",")[:-1] for line in (run / "generations.csv").read_text().splitlines()]


def _same_run(a: Path, b: Path) -> None:
    assert _csv_without_seconds(a) == _csv_without_seconds(b)
    names = sorted(p.name for p in (a / "genomes").iterdir())
    assert names == sorted(p.name for p in (b / "genomes").iterdir())
    for n in names:
        assert (a / "genomes" / n).read_bytes() == (b / "genomes" / n).read_bytes(), n
    for p in sorted((a / "last_population").iterdir()):
        assert p.read_bytes() == (b / "last_population" / p.name).read_bytes(), p.name
    ca, cb = (json.loads((x / "checkpoint.json").read_text()) for x in (a, b))
    for ck in (ca, cb):
        for r in ck["rows"]:
            r.pop("seconds")
    assert ca == cb


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An unbroken in-process run of SMALL."""
    out = tmp_path_factory.mktemp("ref") / "run"
    evolve(RunDir(out), SMALL, InProcessEvaluator())
    return out


def test_run_directory_contents(reference: Path):
    cfg = json.loads((reference / "config.json").read_text())
    assert cfg["params"] == SMALL.to_dict()
    assert {"python", "numpy", "pymunk", "rover-hil"} <= set(cfg["versions"])
    lines = (reference / "generations.csv").read_text().splitlines()
    assert lines[0] == "generation,best,mean,std,best_threshold,mean_threshold,seconds"
    assert [line.split(",")[0] for line in lines[1:]] == ["0", "1", "2"]
    assert sorted(p.name for p in (reference / "genomes").iterdir()) == [f"best_gen_{g:03d}.json" for g in range(3)]
    assert len(list((reference / "last_population").glob("ind_*.json"))) == SMALL.population


def test_saved_best_genome_is_what_was_evaluated(reference: Path):
    """Re-evaluating each generation's saved best on that generation's trials gives the recorded best fitness."""
    rows = json.loads((reference / "checkpoint.json").read_text())["rows"]
    ev = InProcessEvaluator()
    for row in rows:
        genes = load_file(reference / "genomes" / f"best_gen_{row['generation']:03d}.json")
        res = ev.evaluate(
            quantize(genes)[None, :], TrialSpec(SMALL.terrain, SMALL.trials, SMALL.cycles, row["trial_seed"])
        )
        assert res.mean_fitness[0] == row["best"]


def test_pool_workers_give_identical_run(reference: Path, tmp_path: Path):
    with PoolEvaluator(2, terrains=(SMALL.terrain,)) as ev:
        evolve(RunDir(tmp_path / "run"), SMALL, ev)
    _same_run(reference, tmp_path / "run")


def test_dask_local_cluster_gives_identical_run(reference: Path, tmp_path: Path):
    import distributed

    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1", processes=True, dashboard_address=None
        ) as cluster,
        make_evaluator("fast", scheduler=cluster.scheduler_address, terrains=(SMALL.terrain,)) as ev,
    ):
        evolve(RunDir(tmp_path / "run"), SMALL, ev)
    _same_run(reference, tmp_path / "run")


def test_cli_resume_after_sigkill_equals_unbroken_run(tmp_path: Path):
    params = dict(population="10", trials="2", cycles="150", seed="3")
    flags = [x for k, v in params.items() for x in (f"--{k}", v)]
    gens = 8
    # unbroken reference, in process (same code path as the CLI)
    ref = tmp_path / "ref"
    evolve(RunDir(ref), GAParams(population=10, trials=2, cycles=150, seed=3, generations=gens), InProcessEvaluator())

    run = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ga_host.cli.main",
            "evolve",
            "--out",
            str(run),
            "--generations",
            str(gens),
            "--workers",
            "1",
            "--progress",
            "none",
            *flags,
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    cp = run / "checkpoint.json"
    deadline = time.monotonic() + 90
    done = 0
    while time.monotonic() < deadline and proc.poll() is None:
        if cp.is_file():
            try:
                done = json.loads(cp.read_text())["next_generation"]
            except (json.JSONDecodeError, OSError):  # cannot happen with os.replace, but do not flake on it
                done = 0
            if done >= 2:
                break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    assert 2 <= done < gens
    r = _rover("evolve", "--out", str(run), "--resume", "--workers", "2", "--json", "--progress", "none")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["resumed_from"] >= 2 and summary["generations"] == gens
    resumes = json.loads((run / "config.json").read_text())["resumes"]
    assert [r["at_generation"] for r in resumes] == [summary["resumed_from"]]
    _same_run(ref, run)


def test_extending_a_finished_run_equals_a_longer_run(reference: Path, tmp_path: Path):
    short = tmp_path / "short"
    evolve(RunDir(short), GAParams(**{**SMALL.to_dict(), "generations": 2}), InProcessEvaluator())
    evolve(RunDir(short), SMALL, InProcessEvaluator(), resume=True)
    _same_run(reference, short)


def test_evaluators_agree_on_a_batch_and_on_concurrent_jobs():
    from firmware_model.genome import random_genes

    genomes = quantize(random_genes(np.random.default_rng(0), 5))
    jobs = [
        (genomes, TrialSpec("original", 2, 80, 11)),
        (genomes[:1], TrialSpec("rough", 2, 60, 12)),
        Job(genomes[2:], TrialSpec("obstacles", 3, 50, 13)),
        (genomes[1:4], TrialSpec("original", 2, 70, 14, arena_seed=ARENA_SEED + 4)),  # another arena than the fixed one
    ]
    ref = [InProcessEvaluator().evaluate(*job) for job in jobs]
    with PoolEvaluator(2, terrains=("original", ("original", ARENA_SEED + 4))) as ev:  # workers warm both arenas
        got = [ev.evaluate(*jobs[0]), *ev.evaluate_many(jobs)]
    for a, b in zip([ref[0], *ref], got, strict=True):
        for name in a.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_hil_evaluator_plug_in_gives_the_fast_path_run(tmp_path: Path):
    """``--evaluator hil``: every genome uploaded by UDS and run over a (virtual) bus, same run bit for bit."""
    params = GAParams(population=5, offspring=5, generations=2, trials=1, cycles=30, seed=4)
    evolve(RunDir(tmp_path / "fast"), params, InProcessEvaluator())
    with make_evaluator("hil", bus="virtual:ga-test") as ev:  # the plug-in, found through its entry point
        evolve(RunDir(tmp_path / "hil"), params, ev, evaluator_name="hil")
    _same_run(tmp_path / "fast", tmp_path / "hil")


def test_evolve_with_workers_under_a_long_tmpdir(tmp_path: Path):
    """multiprocessing's forkserver puts its AF_UNIX socket under $TMPDIR (at most 107 bytes): a long
    $TMPDIR made ``evolve --workers 2`` fail ("AF_UNIX path too long"); the pool then spawns instead."""
    tmp = tmp_path / ("t" * 40) / ("m" * 40)
    tmp.mkdir(parents=True)
    assert len(str(tmp)) > 80
    argv = ["evolve", "--out", str(tmp_path / "run"), "--generations", "1", "--population", "4", "--offspring", "4",
            "--trials", "1", "--cycles", "20", "--workers", "2", "--progress", "none"]  # fmt: skip
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "ga_host.cli.main", *argv], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=240)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "AF_UNIX" not in run.stderr
