"""A disturbed HIL run never reports success: ``rover hil`` through a broker, disturbed
from outside while it runs -- the plant stopped until the ECU's watchdog trips, a forged E2E-valid sensor
set (cycle + 10), an ECUReset from another client -- prints its JSON with ``clean: false`` and exits 1 with
one line saying why; ``--allow-faults`` makes it exit 0 (issue 16, point 1)."""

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
import pytest

from bus import dbc
from bus.broker import Broker
from bus.e2e import E2EReceiver, E2ESender
from bus.messages import EcuStatus, decode_status
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.ecu import EcuState
from firmware_model.errors import EXIT_CHECK_FAILED, EXIT_OK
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


DISTURBANCES: dict[str, tuple[Callable[..., None], str]] = {
    "foreign ECUReset": (foreign_reset, "resets not made by the bench"),
    "forged sensor set": (forged_set, "cycle jumps"),
    "plant stopped": (stop_plant_until_safe_stop, "SAFE_STOP"),
}


@pytest.mark.parametrize("case", sorted(DISTURBANCES))
def test_disturbed_run_exits_check_failed(case: str, broker: Broker, tmp_path: Path) -> None:
    disturb, reason = DISTURBANCES[case]
    url = broker.url(f"d{abs(hash(case)) % 10000}")
    with open_bus(url) as bus:
        proc = start_hil(tmp_path, url)
        try:
            wait_for(bus, motor_cmd, "the loop to run")
            if disturb is stop_plant_until_safe_stop:
                disturb(bus, proc)
            else:
                disturb(bus)
            rc, out, err = finish(proc)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert rc == EXIT_CHECK_FAILED, err
    assert out["clean"] is False and out["disturbances"], out
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rover: error: the HIL run was not clean"), err
    assert reason in lines[0], lines[0]


def test_allow_faults_accepts_a_disturbed_run(broker: Broker, tmp_path: Path) -> None:
    url = broker.url("allowed")
    with open_bus(url) as bus:
        proc = start_hil(tmp_path, url, "--allow-faults")
        try:
            wait_for(bus, motor_cmd, "the loop to run")
            foreign_reset(bus)
            rc, out, err = finish(proc)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert rc == EXIT_OK, err
    assert out["clean"] is False and out["faults"]["foreign_uds"]["resets"] == 1


def test_broker_killed_mid_run_is_one_line_loop_lost(tmp_path: Path) -> None:
    """The broker the bench started is SIGKILLed under a running loop: one line, exit 3, no child traceback."""
    from support import free_port

    url = f"socketcand://127.0.0.1:{free_port()}/brokerkill"
    proc = start_hil(tmp_path, url)
    try:
        broker_pid = plant_pid(proc.pid, b"broker")
        plant_pid(proc.pid)  # the loop is under way once the plant process exists
        with open_bus(url) as bus:
            wait_for(bus, motor_cmd, "the loop to run")
        os.kill(broker_pid, signal.SIGKILL)
        _out, err = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 3, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rover: error: plant: the bus failed"), err
