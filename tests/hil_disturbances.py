"""Disturbing a running ``rover hil`` from outside, shared by the Python ECU's and the QEMU ECU's integrity tests
(tests/test_hil_integrity.py, tests/test_pil_disturbances.py): the run started as a process, the bench's child
processes found, a forged E2E-valid sensor set, a foreign ECUReset, a process stopped until the ECU's watchdog
trips."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np

from bus import dbc
from bus.e2e import E2EReceiver, E2ESender
from bus.messages import EcuStatus, decode_status
from firmware_model import genome
from firmware_model.ecu import EcuState
from hil.tester import open_client

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
RUN_CYCLES = 40  #: realtime: 4 s of loop, time enough to disturb it after it started
DEADLINE_S = 60.0


def wait_for(bus: can.BusABC, pred: Callable[[can.Message], bool], what: str) -> can.Message:
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        msg = bus.recv(0.1)
        if msg is not None and pred(msg):
            return msg
    raise AssertionError(f"timed out waiting for {what}")


def motor_cmd(msg: can.Message) -> bool:
    return msg.arbitration_id == dbc.frame_id("MOTOR_CMD")


def start_hil(tmp_path: Path, url: str, *extra: str) -> subprocess.Popen:
    g = tmp_path / "g.json"
    genome.save_file(g, genome.random_genes(np.random.default_rng(0)))
    return subprocess.Popen(
        [
            *ROVER,
            "hil",
            str(g),
            "--bus",
            url,
            "--trials",
            "1",
            "--cycles",
            str(RUN_CYCLES),
            "--realtime",
            "--quiet",
            "--json",
            *list(extra),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def finish(proc: subprocess.Popen) -> tuple[int, dict, str]:
    out, err = proc.communicate(timeout=DEADLINE_S)
    assert "Traceback" not in err, err
    return proc.returncode, json.loads(out), err


def plant_pid(parent: int, job: bytes = b"plant") -> int:
    """The bench's plant (or other ``job``) child process (``python -m hil.child JOB ...``) of ``parent``."""
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        for d in os.listdir("/proc"):
            if not d.isdigit():
                continue
            try:
                cmd = Path(f"/proc/{d}/cmdline").read_bytes().split(b"\0")
                ppid = int(Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == parent and b"hil.child" in cmd and job in cmd:
                return int(d)
        time.sleep(0.02)
    raise AssertionError("no plant process")


def foreign_reset(bus: can.BusABC) -> None:
    with open_client(bus) as client:
        client.ecu_reset(0x01)


def forged_set(bus: can.BusABC) -> None:
    """Wait for a whole sensor set, then send the next one E2E-valid (alive counters continued, CRC from the
    public Data IDs) for its cycle + 10: what any node on the bus can do (E2E is not authentication)."""
    from bus.messages import SensorWords, encode_sensor_frames

    ids = {dbc.frame_id(n): n for n in dbc.SENSOR_FRAMES}
    seen: dict[str, int] = {}  #: last alive counter of each sensor message (low nibble of byte 1)

    def set_complete(msg: can.Message) -> bool:
        name = ids.get(msg.arbitration_id)
        if name is not None:
            seen[name] = msg.data[1] & 0x0F
        return name == dbc.BODY_FRAME and len(seen) == len(ids)

    body = wait_for(bus, set_complete, "a whole sensor set")
    cycle = int.from_bytes(body.data[2:4], "little")  # SENS_BODY.Cycle: bits 16..31
    tx = E2ESender()
    for name, counter in seen.items():
        while tx.next_counter(name) != counter:
            pass
    for frame in encode_sensor_frames(cycle + 10, SensorWords((2000,) * 12, (0,) * 6, 2048, 2048), tx):
        bus.send(frame)


def stop_plant_until_safe_stop(bus: can.BusABC, proc: subprocess.Popen) -> None:
    pid = plant_pid(proc.pid)
    os.kill(pid, signal.SIGSTOP)
    try:
        rx = E2EReceiver()

        def safe_stop(msg: can.Message) -> bool:
            st = decode_status(msg, rx)
            return isinstance(st, EcuStatus) and st.state == EcuState.SAFE_STOP

        wait_for(bus, safe_stop, "the ECU's watchdog (SAFE_STOP)")
    finally:
        os.kill(pid, signal.SIGCONT)
