"""A disturbed HIL run never reports success: ``rover hil`` through a broker, disturbed
from outside while it runs -- the plant stopped until the ECU's watchdog trips, a forged E2E-valid sensor
set (cycle + 10), an ECUReset from another client -- prints its JSON with ``clean: false`` and exits 1 with
one line saying why; ``--allow-faults`` makes it exit 0 (issue 16, point 1)."""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from pathlib import Path

import pytest
from hil_disturbances import (
    DEADLINE_S,
    finish,
    foreign_reset,
    forged_set,
    motor_cmd,
    plant_pid,
    start_hil,
    stop_plant_until_safe_stop,
    wait_for,
)

from bus.broker import Broker
from bus.spec import open_bus
from firmware_model.errors import EXIT_CHECK_FAILED, EXIT_OK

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
