"""The QEMU ECU disturbed as the Python ECU is in tests/test_hil_integrity.py: ``rover hil --firmware-impl qemu``
through a broker, with a forged E2E-valid sensor set, a foreign ECUReset, or QEMU stopped (SIGSTOP) under the
loop, never reports success -- exit 1 (the run was not clean) or 3 (the loop was lost), one line."""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from hil_disturbances import DEADLINE_S, foreign_reset, forged_set, motor_cmd, plant_pid, start_hil, wait_for

from bus import dbc
from bus.broker import Broker
from bus.spec import open_bus
from firmware.board import board_missing
from firmware_model.errors import EXIT_CHECK_FAILED, EXIT_LOOP_LOST

pytestmark = pytest.mark.skipif(board_missing() is not None, reason=str(board_missing()))
SETS_WITHOUT_COMMAND = 3  #: sensor sets the plant sends while QEMU is stopped before it is let go


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ROVER_HIL_CACHE", str(tmp_path_factory.getbasetemp() / "rover-hil-cache"))


def qemu_pid(hil_pid: int) -> int:
    """QEMU under the bench's firmware process (``hil.child firmware``) of the ``rover hil`` at ``hil_pid``."""
    firmware = plant_pid(hil_pid, b"firmware")
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        for d in filter(str.isdigit, os.listdir("/proc")):
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            if "(qemu-system-arm)" in stat and int(stat.rsplit(")", 1)[1].split()[1]) == firmware:
                return int(d)
        time.sleep(0.02)  # polling /proc for a process about to start, bounded
    raise AssertionError("no QEMU under the firmware process")


def stop_qemu(bus: can.BusABC, hil: object) -> None:
    """SIGSTOP the board's QEMU until the plant has sent SETS_WITHOUT_COMMAND sensor sets unanswered, then go on."""
    pid = qemu_pid(hil.pid)  # type: ignore[attr-defined]
    body = dbc.frame_id(dbc.BODY_FRAME)
    os.kill(pid, signal.SIGSTOP)
    try:
        unanswered = 0

        def set_unanswered(msg: can.Message) -> bool:
            nonlocal unanswered
            if motor_cmd(msg):  # a command already on its way when QEMU stopped
                unanswered = 0
            elif msg.arbitration_id == body:
                unanswered += 1
            return unanswered >= SETS_WITHOUT_COMMAND

        wait_for(bus, set_unanswered, "sensor sets the stopped QEMU does not answer")
    finally:
        os.kill(pid, signal.SIGCONT)


DISTURBANCES: dict[str, Callable[[can.BusABC, object], None]] = {
    "foreign ECUReset": lambda bus, _hil: foreign_reset(bus),
    "forged sensor set": lambda bus, _hil: forged_set(bus),
    "QEMU stopped": stop_qemu,
}


@pytest.mark.parametrize("case", sorted(DISTURBANCES))
def test_disturbed_qemu_run_never_reports_success(case: str, broker: Broker, tmp_path: Path) -> None:
    url = broker.url(f"q{abs(hash(case)) % 10000}")
    with open_bus(url) as bus:
        proc = start_hil(tmp_path, url, "--firmware-impl", "qemu")
        try:
            wait_for(bus, motor_cmd, "the loop to run")
            DISTURBANCES[case](bus, proc)
            stdout, err = proc.communicate(timeout=DEADLINE_S)
            rc = proc.returncode
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert rc in (EXIT_CHECK_FAILED, EXIT_LOOP_LOST), (case, rc, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rover: error: ") and "Traceback" not in err, err
    if rc == EXIT_CHECK_FAILED:
        out = json.loads(stdout)
        assert out["clean"] is False and out["disturbances"], out
