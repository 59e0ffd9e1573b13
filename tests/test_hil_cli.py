"""The HIL commands' edges: bad input (one line, exit 2), no ECU (exit 3), the broker going away under the
firmware (exit 1), and ``rover hil`` stopped by SIGTERM / SIGINT mid-run leaving no process behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import free_port

from bus.broker import Broker
from bus.dbc import frame_id
from bus.spec import open_bus
from firmware_model import genome
from ga_host.cli.main import main
from hil.processes import spawn, stop_process

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]


@pytest.fixture(scope="module")
def gfile(tmp_path_factory):
    p = tmp_path_factory.mktemp("cli") / "g.json"
    genome.save_file(p, genome.random_genes(np.random.default_rng(0)))
    return p


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["hil", "/no/such/genome.json", "--bus", "virtual:c"], "no such file"),
        (["hil", "{g}", "--bus", "bogus:x", "--cycles", "10"], "unknown bus interface"),
        (["hil", "{g}", "--bus", "virtual:c", "--terrain", "moon"], "unknown terrain"),
        (["hil", "{g}", "--bus", "virtual:c", "--drop-rate", "1.5"], "--drop-rate"),
        (["hil", "{g}", "--bus", "virtual:c", "--trace", "x.txt"], "--trace"),
        (["plant", "run", "--bus", "virtual:c", "--cycles", "0"], "--cycles"),
        (["plant", "run", "--bus", "virtual:c", "--timeout", "0"], "--timeout"),
        (["firmware", "run", "--bus", "socketcand://127.0.0.1:9/x"], "unreachable"),
        (["trace", "replay", "/no/trace.log", "--genome", "{g}"], "no such trace file"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, needle, gfile, capsys):
    rc = main([a.replace("{g}", str(gfile)) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0] and err[0].startswith("rover: error:")


def test_plant_without_ecu_exits_3_with_one_line():
    with Broker("127.0.0.1", 0) as broker:
        p = subprocess.run(
            [*ROVER, "plant", "run", "--bus", broker.url("none"), "--cycles", "10", "--wait-ecu", "0.5"],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
    assert p.returncode == 3
    assert p.stderr.strip().splitlines() == [
        "rover: error: no ECU heartbeat within 0.5 s (is 'rover firmware run' up on this bus?)"
    ]


def test_plant_refuses_an_ecu_without_genome():
    with Broker("127.0.0.1", 0) as broker:
        url = broker.url("nogenome")
        fw = spawn([*ROVER, "firmware", "run", "--bus", url], stderr=subprocess.DEVNULL)
        try:
            p = subprocess.run(
                [*ROVER, "plant", "run", "--bus", url, "--cycles", "10", "--wait-ecu", "20"],
                capture_output=True,
                text=True,
                timeout=60,
                cwd=ROOT,
            )
        finally:
            stop_process(fw)
    assert p.returncode == 3 and "WAIT_GENOME: no active genome" in p.stderr


def test_firmware_exits_when_the_broker_goes_away():
    broker = Broker("127.0.0.1", 0).start()
    fw = spawn([*ROVER, "firmware", "run", "--bus", broker.url("gone")], stderr=subprocess.PIPE, text=True)
    try:
        assert "rover firmware: ECU on" in fw.stderr.readline()
        broker.stop()
        assert fw.wait(10) == 3  # the loop could not go on (exit-code table)
        assert "rover: error: bus failed under the ECU" in fw.stderr.read()
    finally:
        stop_process(fw)
        broker.stop()


def _descendants(pid: int) -> set[int]:
    """All live descendants of ``pid`` (from /proc, no psutil)."""
    parent: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z":
                parent[int(d)] = int(fields[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, p in parent.items() if p in frontier} - out
        out |= frontier
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_rover_hil_interrupted_stops_everything_it_started(sig, tmp_path):
    port = free_port()
    trace = tmp_path / "cut.log"
    still = tmp_path / "still.json"  # zero weights: the rover stands still, every trial runs all its cycles,
    genome.save_file(still, np.zeros(43))  # so the run (realtime: 900 s) is surely under way when interrupted
    hil = spawn(
        [
            *ROVER,
            "hil",
            str(still),
            "--bus",
            f"socketcand://127.0.0.1:{port}/int",
            "--trials",
            "3",
            "--cycles",
            "3000",
            "--seed",
            "1",
            "--realtime",
            "--trace",
            str(trace),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        kids: set[int] = set()
        seen = 0  # MOTOR_CMD frames in the trace before the signal: the recorder must keep them all
        while time.monotonic() < deadline:  # broker, firmware and plant up, and the run under way
            kids = _descendants(hil.pid)
            seen = _motor_commands(trace)
            if len(kids) >= 3 and seen > 10:
                break
            time.sleep(0.1)
        assert len(kids) >= 3 and seen > 10, (kids, seen)
        os.kill(hil.pid, sig)
        rc = hil.wait(30)
        assert rc == 130 and "interrupted" in hil.stderr.read()
        end = time.monotonic() + 5
        while any(_alive(k) for k in kids) and time.monotonic() < end:
            time.sleep(0.05)
        assert not [k for k in kids if _alive(k)]
    finally:
        stop_process(hil)
    assert _motor_commands(trace) >= seen  # the recorder was stopped cleanly: nothing written before was lost


def _motor_commands(trace: Path) -> int:
    """MOTOR_CMD frames in a candump trace, also while it is being written (a cut last line is not counted)."""
    if not trace.exists():
        return 0
    token = f" {frame_id('MOTOR_CMD'):03X}#"
    return sum(1 for line in trace.read_text().splitlines() if token in line)


def test_rover_hil_firmware_dies_mid_run_one_line_and_nothing_left(gfile):
    """The bench fails (its firmware process is killed mid-run): exit 3, one 'ECU lost' line, broker and plant
    stopped. "Mid-run" is a condition (motor commands seen on the bus), not a guessed delay."""
    port = free_port()
    hil = spawn(
        [
            *ROVER,
            "hil",
            str(gfile),
            "--bus",
            f"socketcand://127.0.0.1:{port}/fail",
            "--trials",
            "3",
            "--cycles",
            "3000",
            "--seed",
            "1",
            "--realtime",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline, firmware, kids = time.monotonic() + 60, None, set()
        while time.monotonic() < deadline and firmware is None:
            kids = _descendants(hil.pid)
            for k in kids:
                try:
                    cmd = Path(f"/proc/{k}/cmdline").read_bytes().split(b"\0")
                except OSError:
                    continue
                if b"plant" in cmd and len(kids) >= 3:
                    firmware = next((j for j in kids if b"firmware" in Path(f"/proc/{j}/cmdline").read_bytes()), None)
            time.sleep(0.2)
        assert firmware is not None, kids
        with open_bus(f"socketcand://127.0.0.1:{port}/fail") as spy:  # the bench's own broker
            motor_id, seen, end = frame_id("MOTOR_CMD"), 0, time.monotonic() + 60
            while seen < 5 and time.monotonic() < end:
                m = spy.recv(0.5)
                seen += m is not None and m.arbitration_id == motor_id
            assert seen >= 5, "the loop never ran"
        os.kill(firmware, signal.SIGKILL)
        out, err = hil.communicate(timeout=30)
        assert hil.returncode == 3 and out == ""  # ECU lost: the loop could not go on
        errors = [line for line in err.splitlines() if line.startswith("rover: error:")]
        assert len(errors) == 1 and "ECU lost" in errors[0]
        assert not [k for k in kids if _alive(k)]
    finally:
        stop_process(hil)


def test_hil_starts_a_broker_only_on_loopback():
    """Off loopback ``rover hil`` never starts a server (checked without sending anything anywhere)."""
    from hil.processes import is_loopback

    assert all(is_loopback(h) for h in ("127.0.0.1", "127.3.4.5", "localhost", "::1"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "192.0.2.1", "example.invalid", "::", "10.0.0.1"))
