"""Faults on the HIL bench: plant-side drop/corrupt injection, the firmware killed, the plant killed.

The kill tests run the real processes (``rover firmware run``, ``rover plant run``) through
a broker in this test process and stop every process they start in ``finally``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import wait_until

from bus import dbc
from bus.broker import Broker
from bus.e2e import E2EReceiver
from bus.messages import EcuStatus, decode_status
from bus.spec import open_bus
from bus.trace import decode_trace, record
from bus.trace_stats import trace_stats
from firmware_model import genome
from firmware_model.spec import DID_ECU_STATE, DID_FAULTS, MOTOR_SAFE
from hil.bench import run_bench
from hil.processes import spawn, stop_process
from hil.replay import replay_trace
from hil.tester import open_client, upload_image
from plant.evaluate import TrialSpec

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
G = genome.quantize(genome.random_genes(np.random.default_rng(0)))


def _wait_heartbeat(bus, want_state: int | None = None, timeout: float = 20.0) -> EcuStatus:
    rx = E2EReceiver()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = bus.recv(0.1)
        st = decode_status(msg, rx) if msg is not None else None
        if isinstance(st, EcuStatus) and (want_state is None or st.state == want_state):
            return st
    raise AssertionError(f"no heartbeat with state {want_state} within {timeout} s")


@pytest.fixture(scope="module")
def faulted(tmp_path_factory):
    trace = tmp_path_factory.mktemp("faults") / "faults.log"
    opts = {"drop_rate": 0.04, "corrupt_rate": 0.04, "fault_seed": 7}
    run = run_bench(G, "virtual:faults", TrialSpec("original", 1, 300, 3), trace=trace, plant_options=opts)
    return run, trace, opts


def test_injected_faults_are_counted_and_never_used(faulted):
    run, _, _ = faulted
    pf, ef = run.loop["faults"], run.ecu["faults"]
    assert pf["frames_dropped"] > 0 and pf["frames_corrupted"] > 0 and pf["faulted_cycles"] > 0
    assert pf["commands_for_faulted_cycles"] == 0  # no answer to a set with a refused frame
    assert ef["e2e_crc"] == pf["frames_corrupted"]  # every bit flip caught by the CRC
    assert ef["e2e_sequence"] > 0 and ef["missed_cycles"] > 0
    out = run.to_json(TrialSpec("original", 1, 300, 3))
    assert out["faults"]["plant"] == pf and out["faults"]["ecu"] == ef
    assert out["hil"]["clean"] is False


def test_consecutive_lost_sets_trip_the_watchdog_to_safe_stop(faulted):
    run, trace, _ = faulted
    assert run.ecu["state"] == "SAFE_STOP" and run.ecu["faults"]["watchdog_trips"] == 1
    assert run.loop["safe_stop_seen"]  # the heartbeat said so during the run
    motors = [r.signals for r in decode_trace(trace) if r.name == "MOTOR_CMD"]
    tail = motors[-20:]
    # decoded in physical units: the safe words (MOTOR_SAFE) are zero speed, straight wheels
    assert MOTOR_SAFE == (0, 16384) and all((m["Speed"], m["Steer"]) == (0.0, 0.0) for m in tail)


def test_faulted_trace_stats_and_replay(faulted):
    run, trace, _ = faulted
    st = trace_stats(trace)
    assert st["e2e"]["wrong_crc"] == run.loop["faults"]["frames_corrupted"]
    assert st["cycles"]["missing_sensor_cycles"] > 0 and st["cycles"]["unsolicited_commands"] == 0
    cli = subprocess.run(
        [*ROVER, "trace", "stats", str(trace), "--json"], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert cli.returncode == 0 and json.loads(cli.stdout)["e2e"] == st["e2e"]
    rep = replay_trace(trace, G)  # the fresh ECU refuses the same frames and trips at the same cycle
    assert rep.mismatches == [] and rep.ecu_state == "SAFE_STOP"
    assert rep.ecu_faults["e2e_crc"] == run.ecu["faults"]["e2e_crc"]
    # ... and says the run was disturbed, as the bench did: the corrupted frames, by message
    wrong_crc = sum(rep.e2e[n]["wrong_crc"] for n in dbc.SENSOR_FRAMES)
    assert wrong_crc == run.loop["faults"]["frames_corrupted"] and not rep.clean
    assert any(" E2E wrong_crc " in d for d in rep.disturbances)
    assert any("answered in SAFE_STOP" in d for d in rep.disturbances)


def test_faulted_runs_are_deterministic(faulted):
    run, _, opts = faulted
    again = run_bench(G, "virtual:faults2", TrialSpec("original", 1, 300, 3), plant_options=opts)
    assert np.array_equal(again.result.final_pose, run.result.final_pose)
    assert again.loop["faults"] == run.loop["faults"] and again.ecu == run.ecu


def _bench(broker_url: str, tmp_path: Path):
    """Firmware process on the broker, genome uploaded, recorder running; returns (firmware, recorder, rec_bus)."""
    fw = spawn([*ROVER, "firmware", "run", "--bus", broker_url], stderr=subprocess.DEVNULL)
    host = open_bus(broker_url)
    try:
        _wait_heartbeat(host)
        assert upload_image(host, genome.pack(G)).ok
    finally:
        host.shutdown()
    rec_bus = open_bus(broker_url)
    return fw, record(rec_bus, tmp_path / "run.log"), rec_bus


def test_firmware_killed_mid_run_plant_notices_within_three_cycles(tmp_path):
    with Broker("127.0.0.1", 0) as broker:
        url = broker.url("kill-fw")
        fw, rec, rec_bus = _bench(url, tmp_path)
        plant = None
        try:
            plant = spawn(
                [
                    *ROVER,
                    "plant",
                    "run",
                    "--bus",
                    url,
                    "--terrain",
                    "original",
                    "--trials",
                    "1",
                    "--cycles",
                    "300",
                    "--seed",
                    "2",
                    "--realtime",
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            # 15 answered cycles in the trace (counted by the recorder, not by the clock or by all frames: the
            # heartbeats before a slow plant start would make up most of any frame count); each set is on the
            # recorder's connection before the ECU could answer it, so the trace holds >= 15 sets
            motor = dbc.frame_id("MOTOR_CMD")
            wait_until(lambda: rec.by_id[motor] >= 15 or plant.poll() is not None, 60.0, "15 answered cycles")
            assert plant.poll() is None, plant.stderr.read() if plant.stderr else ""
            fw.send_signal(signal.SIGKILL)
            err = plant.stderr.readline()  # the plant's one line, flushed when it notices
            assert plant.wait(10) == 3
            assert "ECU lost" in err and "rover stopped" in err
            # how soon it noticed is checked in cycles, not seconds: the trace's unanswered sets below
            assert plant.stderr.read().strip() == ""  # one clear line, no traceback
        finally:
            stop_process(plant)
            stop_process(fw)
            rec.stop()
            rec_bus.shutdown()
    st = trace_stats(tmp_path / "run.log")  # complete and readable up to the kill
    c = st["cycles"]
    # unanswered: only the sets the plant sent after the kill, until it noticed (at most 3 periods, +1 in flight)
    assert c["sensor_sets"] >= 15 and c["unanswered_cycles"] <= 4 and c["missing_sensor_cycles"] == 0
    rep = replay_trace(tmp_path / "run.log", G)
    assert rep.mismatches == [] and rep.commands_checked == c["sensor_sets"] - c["unanswered_cycles"]


def test_plant_killed_mid_run_ecu_watchdog_safe_stop(tmp_path):
    with Broker("127.0.0.1", 0) as broker:
        url = broker.url("kill-plant")
        fw, rec, rec_bus = _bench(url, tmp_path)
        plant = None
        watch = open_bus(url)
        try:
            plant = spawn(
                [
                    *ROVER,
                    "plant",
                    "run",
                    "--bus",
                    url,
                    "--terrain",
                    "original",
                    "--trials",
                    "5",
                    "--cycles",
                    "3000",
                    "--seed",
                    "2",
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            _wait_heartbeat(watch, want_state=3)  # RUNNING
            plant.send_signal(signal.SIGKILL)
            plant.wait(5)
            st = _wait_heartbeat(watch, want_state=4, timeout=10.0)  # SAFE_STOP (3 periods; generous on a busy box)
            assert st.genome_crc == genome.image_crc(genome.pack(G))
        finally:
            watch.shutdown()
            stop_process(plant)
            rec.stop()
            rec_bus.shutdown()
            host = open_bus(url)
            try:
                with open_client(host) as client:
                    vals = client.read_data_by_identifier([DID_ECU_STATE, DID_FAULTS]).service_data.values
            finally:
                host.shutdown()
                stop_process(fw)
    state = vals[DID_ECU_STATE]
    assert (state[0] if isinstance(state, tuple) else state) == 4
    assert bytes(vals[DID_FAULTS])[4] == 1  # watchdog_trips (FaultCounters order)


def test_faulted_run_is_the_same_over_virtual_and_over_the_broker_processes(faulted, tmp_path):
    """``rover hil --drop-rate --corrupt-rate --fault-seed`` (plant and firmware as processes) reproduces the
    in-process faulted run: same injected faults, same ECU counters, same trajectory."""
    run, _, opts = faulted
    gfile = tmp_path / "g.json"
    genome.save_file(gfile, genome.dequantize(G))
    with Broker("127.0.0.1", 0) as broker:
        p = subprocess.run(
            [
                *ROVER,
                "hil",
                str(gfile),
                "--bus",
                broker.url("faults"),
                "--terrain",
                "original",
                "--trials",
                "1",
                "--cycles",
                "300",
                "--seed",
                "3",
                "--drop-rate",
                str(opts["drop_rate"]),
                "--corrupt-rate",
                str(opts["corrupt_rate"]),
                "--fault-seed",
                str(opts["fault_seed"]),
                "--allow-faults",
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=ROOT,
        )
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["faults"]["plant"] == run.loop["faults"] and out["faults"]["ecu"] == run.ecu["faults"]
    assert out["final_poses"] == run.result.final_pose[0].tolist() and out["ecu_state"] == "SAFE_STOP"
