"""Processor in the loop on QEMU mps2-an386: the board's SLCAN over its UART, python-can's slcan, the bridge
over the broker, ``--firmware-impl qemu`` == ``rover eval``, QEMU's lifetime (no orphans, its death: exit 3)."""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from bus.spec import open_bus
from firmware import pil_protocol, vectors
from firmware.board import QEMU, QemuBoard, board_missing
from firmware.pil import QemuControlStep, SlcanBridge
from firmware_model import genome, perceptron
from firmware_model.perceptron import SensorWords

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(board_missing() is not None, reason=str(board_missing()))
WAIT_S = 60.0  #: bounded waits on a loaded 2-core box


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ROVER_HIL_CACHE", str(tmp_path_factory.getbasetemp() / "rover-hil-cache"))


def _genome(seed: int) -> tuple[int, ...]:
    return tuple(int(g) for g in genome.quantize(genome.random_genes(np.random.default_rng(seed))))


def _vector_words(seed: int, count: int) -> tuple[list[SensorWords], np.ndarray]:
    batch, genomes = vectors.vectors(seed, 0, count)
    words = [
        SensorWords(
            tuple(int(x) for x in batch.ground[i]),
            tuple(int(x) for x in batch.lateral[i]),
            int(batch.speed[i]),
            int(batch.wheel[i]),
        )
        for i in range(count)
    ]
    return words, genomes


def _recv_until(bus: can.BusABC, accept, timeout_s: float = WAIT_S) -> can.Message:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = bus.recv(0.5)
        if msg is not None and accept(msg):
            return msg
    raise AssertionError(f"no answer in {timeout_s} s")


def test_pil_header_constants_are_read_once():
    c = pil_protocol.header_constants()
    names = {"GENOME_ID", "GENOME_FRAMES", "GENOME_ACK_ID", "WORDS_ID", "WORDS_FRAMES", "WORDS_BYTES", "MOTOR_ID"}
    assert names <= set(c)
    assert len(pil_protocol.genome_frames(_genome(0))) == c["GENOME_FRAMES"]


def test_qemu_control_step_equals_the_model_on_vectors():
    """Every cycle's words through python-can's slcan to the board and back == perceptron.controller_step."""
    words, genomes = _vector_words(7, 60)
    step = QemuControlStep()
    try:
        for i, w in enumerate(words):
            g = tuple(int(x) for x in genomes[i])
            step.activate(g)
            assert step.step(w) == perceptron.controller_step(w, g, perceptron.threshold_counts(g[-1])), i
    finally:
        step.close()
    assert not step.board.alive


def test_board_over_the_bridge_on_the_broker(broker):
    """A broker client talks to the board through SlcanBridge: genome, then 40 cycles of words."""
    g = _genome(3)
    words, _ = _vector_words(9, 40)
    thr = perceptron.threshold_counts(g[-1])
    with QemuBoard(app="control") as board:
        side = open_bus(broker.url("pil"))
        client = open_bus(broker.url("pil"))
        try:
            with SlcanBridge(board, side) as bridge:
                for msg in pil_protocol.genome_frames(g):
                    client.send(msg)
                ack = _recv_until(client, pil_protocol.is_genome_ack)
                assert pil_protocol.unpack_genome_ack(ack) == (len(g), thr)
                for i, w in enumerate(words):
                    for msg in pil_protocol.words_frames(w):
                        client.send(msg)
                    motor = _recv_until(client, pil_protocol.is_motor)
                    assert pil_protocol.unpack_motor(motor) == (*perceptron.controller_step(w, g, thr), i & 0xFF)
                assert bridge.stats["to_board"] == len(g) // 4 + 1 + 3 * len(words)
                assert not bridge.lost.is_set()
        finally:
            client.shutdown()
            side.shutdown()


def test_bridge_reports_qemu_killed(broker):
    with QemuBoard() as board:
        side = open_bus(broker.url("pil-kill"))
        try:
            with SlcanBridge(board, side) as bridge:
                assert board.proc is not None
                board.proc.kill()
                assert bridge.lost.wait(WAIT_S)
                assert "QEMU" in (bridge.error or "") and "signal 9" in (bridge.error or "")
        finally:
            side.shutdown()


def _children_of(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            out |= {int(p) for p in (task / "children").read_text().split()}
    return out


def _comm(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return ""


def _wait_gone(pid: int, timeout_s: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not Path(f"/proc/{pid}").exists() or Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z":
            return True
        time.sleep(0.05)  # polling /proc for an exit, bounded
    return False


def _qemu_child(pid: int, timeout_s: float = WAIT_S) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = [c for c in _children_of(pid) if _comm(c).startswith(QEMU[:15])]
        if found:
            return found[0]
        time.sleep(0.05)  # polling /proc for the child, bounded
    raise AssertionError(f"no {QEMU} child of {pid}")


def test_no_orphan_qemu_after_the_parent_is_sigkilled():
    code = "from firmware.board import QemuBoard; b = QemuBoard().open(); print('up', flush=True); input()"
    parent = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert parent.stdout is not None and parent.stdout.readline().strip() == "up"
        qemu = _qemu_child(parent.pid)
        parent.kill()
        parent.wait(WAIT_S)
        assert _wait_gone(qemu), f"QEMU {qemu} outlived its SIGKILLed parent"
    finally:
        if parent.poll() is None:
            parent.kill()


def _rover(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ga_host.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        **kw,
    )


def test_firmware_run_impl_qemu_exits_3_when_qemu_is_killed(broker, tmp_path):
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ga_host.cli.main",
            "firmware",
            "run",
            "--impl",
            "qemu",
            "--bus",
            broker.url("q3"),
            "--flash",
            str(tmp_path / "flash.json"),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        assert "rover firmware: ECU on" in line and "the whole C ECU on the emulated board" in line, line
        os.kill(_qemu_child(proc.pid), signal.SIGKILL)
        _out, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 3, err
    errors = [ln for ln in err.splitlines() if ln.startswith("rover: ")]
    assert len(errors) == 1 and "QEMU (mps2-an386) killed by signal 9" in errors[0], err
    assert "Traceback" not in err


def test_a_virtual_bus_is_refused_for_the_board_ecu():
    from firmware_model.errors import BadInputError
    from hil.bench import HilBench

    with pytest.raises(BadInputError, match="virtual bus lives inside one process"):
        HilBench("virtual:qv", firmware_impl="qemu")


def test_missing_qemu_is_one_line_exit_2_naming_the_debian_packages(tmp_path):
    gfile = tmp_path / "g.json"
    genome.save_file(gfile, genome.random_genes(np.random.default_rng(1)))
    env = {**os.environ, "PATH": str(tmp_path)}  # nothing on PATH: no QEMU, no arm-none-eabi-gcc
    for args in (
        ("firmware", "run", "--impl", "qemu", "--bus", "virtual:nq"),
        ("hil", str(gfile), "--bus", "virtual:nq", "--firmware-impl", "qemu", "--trials", "1", "--cycles", "5"),
    ):
        run = _rover(*args, env=env, timeout=120)
        assert run.returncode == 2, run.stderr
        lines = run.stderr.strip().splitlines()
        assert len(lines) == 1 and "qemu-system-arm" in lines[0] and "gcc-arm-none-eabi" in lines[0], run.stderr


@pytest.mark.parametrize(("gseed", "terrain", "seed"), [(10, "rough", 4), (3, "obstacles", 6)])
def test_rover_hil_firmware_impl_qemu_over_the_broker_equals_rover_eval(tmp_path, broker, gseed, terrain, seed):
    """The whole C ECU (rfw_ecu: state machine, watchdog, E2E, frames; rfw_uds: the genome download over ISO-TP)
    on the emulated Cortex-M4, bridged to the broker: the same JSON as ``rover eval``, and a clean run (the
    board's own node counters, read over the link at the end, say no SAFE_STOP answer, no foreign frame)."""
    gfile = tmp_path / "g.json"
    genome.save_file(gfile, genome.random_genes(np.random.default_rng(gseed)))
    common = ["--terrain", terrain, "--trials", "2", "--cycles", "80", "--seed", str(seed), "--json"]
    hil = _rover("hil", str(gfile), "--bus", broker.url("q"), "--firmware-impl", "qemu", *common)
    assert hil.returncode == 0, hil.stderr
    fast = _rover("eval", str(gfile), *common)
    a, b = json.loads(hil.stdout), json.loads(fast.stdout)
    assert {k: a[k] for k in b} == b
    assert a["firmware_impl"] == "qemu" and a["clean"] is True and a["disturbances"] == []
    assert a["upload"]["ok"] is True and a["ecu_state"] in ("RUNNING", "SAFE_STOP")


def test_bench_children_start_without_pythoncan_mf4_support():
    """The cause of a ``no ECU heartbeat within 20 s`` under load: python-can's ``import can`` loads asammdf and
    pandas (3 to 8 s of the firmware child's start at nice 19); a bench child never uses .mf4, so it skips them."""
    if importlib.util.find_spec("asammdf") is None:
        pytest.skip("asammdf not installed: nothing to skip")
    code = "import sys, hil.child; print(sys.modules.get('asammdf') is None, 'pandas' in sys.modules)"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["True", "False"], run.stdout


def test_a_trace_of_a_qemu_run_replays_on_the_python_ecu(tmp_path, broker):
    """``rover hil --firmware-impl qemu --trace`` then ``rover trace replay``: the Python ECU answers the recorded
    sensor sets with the C ECU's motor commands, every one (C == Python on a recorded run)."""
    gfile, trace = tmp_path / "g.json", tmp_path / "q.log"
    genome.save_file(gfile, genome.random_genes(np.random.default_rng(10)))
    hil = _rover(
        "hil", str(gfile), "--bus", broker.url("qtrace"), "--firmware-impl", "qemu", "--trials", "1", "--cycles", "40",
        "--trace", str(trace), "--json",
    )  # fmt: skip
    assert hil.returncode == 0, hil.stderr
    replay = _rover("trace", "replay", str(trace))
    assert replay.returncode == 0, replay.stderr
    assert "replay OK: 40 motor commands checked, 40 match, 0 mismatch" in replay.stdout, replay.stdout


def test_rover_upload_into_the_qemu_ecu_then_a_plant_run_equals_rover_eval(tmp_path, broker):
    """``rover firmware run --impl qemu``, ``rover upload GENOME``, then ``rover plant run`` against that ECU: the
    trials' JSON equals ``rover eval``'s on every key they share."""
    gfile, url = tmp_path / "g.json", broker.url("qup")
    genome.save_file(gfile, genome.random_genes(np.random.default_rng(5)))
    cmd = [sys.executable, "-m", "ga_host.cli.main", "firmware", "run", "--impl", "qemu", "--bus", url]
    fw = subprocess.Popen([*cmd, "--flash", str(tmp_path / "flash.json")], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        assert fw.stderr is not None
        line = fw.stderr.readline()
        assert "the whole C ECU on the emulated board" in line, line
        up = _rover("upload", str(gfile), "--bus", url)
        assert up.returncode == 0 and "uploaded 98 bytes" in up.stdout, up.stdout + up.stderr
        common = ["--terrain", "rough", "--trials", "1", "--cycles", "40", "--seed", "3", "--json"]
        plant = _rover("plant", "run", "--bus", url, *common)
        assert plant.returncode == 0, plant.stderr
    finally:
        fw.terminate()
        fw.communicate(timeout=WAIT_S)
    fast = _rover("eval", str(gfile), *common)
    a, b = json.loads(plant.stdout), json.loads(fast.stdout)
    shared = set(a) & set(b)
    assert {"fitness", "trials", "final_poses"} <= shared and {k: a[k] for k in shared} == {k: b[k] for k in shared}
