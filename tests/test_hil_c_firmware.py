"""The HIL loop with the C control step: ``rover hil --firmware-impl c`` == ``rover eval``, bit for bit.

Same frames, same UDS download, same ECU state machine; only the control step is the
host-built C firmware (firmware/c/) instead of the Python model. Over ``virtual``
(ECU in threads) and over the broker (firmware and plant as separate processes).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware.build import host_compiler
from firmware_model import genome
from hil.bench import HilBench, HilError, run_bench
from plant.evaluate import TrialSpec, evaluate

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(host_compiler() is None, reason="no host C compiler (cc/gcc or $CC) on PATH")


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ROVER_HIL_CACHE", str(tmp_path_factory.getbasetemp() / "rover-hil-cache"))


def _genome(seed: int) -> np.ndarray:
    return genome.quantize(genome.random_genes(np.random.default_rng(seed)))


@pytest.mark.parametrize(("gseed", "terrain", "seed"), [(0, "original", 11), (3, "rough", 12), (10, "obstacles", 13)])
def test_virtual_bus_with_c_firmware_equals_fast_path(gseed, terrain, seed):
    g = _genome(gseed)
    run = run_bench(g, f"virtual:c{gseed}", TrialSpec(terrain, 2, 150, seed), firmware_impl="c")
    want = evaluate(g[None], terrain, 2, 150, seed)
    for name in ("fitness", "termination", "final_pose", "exploration", "cycles_run"):
        assert np.array_equal(np.asarray(getattr(run.result, name))[0], np.asarray(getattr(want, name))[0]), name
    assert run.loop["clean"] is True and run.loop["safe_stop_seen"] is False
    # read after the plant's last cycle: the watchdog may have tripped by then on a loaded box (expected)
    assert run.ecu["state"] in ("RUNNING", "SAFE_STOP") and run.ecu["faults"]["watchdog_trips"] <= 1


def test_bench_runs_the_c_control_step():
    with HilBench("virtual:cbench", firmware_impl="c") as bench:
        bench.upload(genome.pack(_genome(1)))
        assert bench.node.ecu.control.name == "c"
        assert not bench.node.ecu.control.firmware.path.is_relative_to(ROOT)  # never built into the source tree


def test_the_firmware_process_gets_the_c_impl(tmp_path, monkeypatch, broker):
    """A firmware child that cannot build the C firmware exits 2: the flag reaches the separate process."""
    monkeypatch.setenv("CC", "false")
    monkeypatch.setenv("ROVER_HIL_CACHE", str(tmp_path / "empty"))
    bench = HilBench(broker.url("cfail"), firmware_impl="c", start_timeout_s=20)
    with pytest.raises(HilError, match="exited"), bench:
        pass


def _rover(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ga_host.cli.main", *args], capture_output=True, text=True, timeout=180, cwd=ROOT, **kw
    )


@pytest.mark.parametrize(("gseed", "terrain", "seed"), [(10, "rough", 4), (3, "obstacles", 6)])
def test_rover_hil_firmware_impl_c_over_the_broker_equals_rover_eval(tmp_path, broker, gseed, terrain, seed):
    gfile = tmp_path / "g.json"
    genome.save_file(gfile, genome.random_genes(np.random.default_rng(gseed)))
    common = ["--terrain", terrain, "--trials", "2", "--cycles", "120", "--seed", str(seed), "--json"]
    hil = _rover("hil", str(gfile), "--bus", broker.url("c"), "--firmware-impl", "c", *common)
    assert hil.returncode == 0, hil.stderr
    fast = _rover("eval", str(gfile), *common)
    a, b = json.loads(hil.stdout), json.loads(fast.stdout)
    assert {k: a[k] for k in b} == b
    # clean: no missed / stale command and no SAFE_STOP seen during the run (the ECU state read after it
    # may already be SAFE_STOP on a loaded machine: its watchdog runs on once the plant stops)
    assert a["faults"]["plant"]["missed_commands"] == 0 and a["hil"]["clean"] is True
    assert a["firmware_impl"] == "c"


def test_impl_c_without_a_working_compiler_is_one_line(tmp_path):
    import os

    env = {**os.environ, "CC": "false", "PATH": str(tmp_path), "ROVER_HIL_CACHE": str(tmp_path / "empty")}
    for args in (
        ["firmware", "run", "--impl", "c", "--bus", "virtual:x"],
        ["hil", str(tmp_path / "g.json"), "--firmware-impl", "c", "--trials", "1", "--cycles", "5"],
    ):
        if args[0] == "hil":
            genome.save_file(tmp_path / "g.json", genome.random_genes(np.random.default_rng(0)))
        r = _rover(*args, env=env)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "C compiler" in r.stderr and len(r.stderr.strip().splitlines()) == 1
