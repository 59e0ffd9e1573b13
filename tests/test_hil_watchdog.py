"""The ECU's wall-clock watchdog on the bench (issue 20): a trip during a run is never a clean result, the
cycle clock restarts at every accepted set, and replay trips exactly where the live ECU did.

Time is controlled, never slept: the ECU node runs on a clock the test sets (or shifts), the trace's
timestamps are written by the test."""

from __future__ import annotations

import threading

import can
import numpy as np

from bus.e2e import E2ESender
from bus.messages import encode_sensor_frames
from firmware_model import genome
from firmware_model.ecu import Ecu, EcuState
from firmware_model.perceptron import SensorWords
from firmware_model.spec import CYCLE_PERIOD_S
from hil.bench import HilBench, run_on_bench
from hil.bench_outcome import BenchOutcome
from hil.ecu_node import EcuNode
from hil.replay import replay
from plant.evaluate import TrialSpec, evaluate

G = genome.quantize(genome.random_genes(np.random.default_rng(10)))
WORDS = SensorWords((900, 0, 4095, 1200) * 3, (1, 0, 0, 1, 0, 1), 2100, 1900)
P = CYCLE_PERIOD_S


def _ecu() -> Ecu:
    ecu = Ecu()
    ecu.stage(genome.pack(G))
    ecu.activate_staged()
    return ecu


def test_a_trip_in_the_last_cycle_of_a_run_is_reported_disturbed() -> None:
    """The ECU's receive path sees 3.5 periods pass before the plant's last set (as if its process had been
    stopped there): it trips and answers that set with neutral words. The plant ends with that answer, before
    any SAFE_STOP heartbeat, and the trip looks like the one expected after the run: only the ECU's own count
    of sets answered in SAFE_STOP tells -- the run must not be clean."""
    spec = TrialSpec("original", 1, 30, 13)
    last = int(evaluate(G[None], "original", 1, 30, 13).cycles_run.sum()) - 1  # the plant's last cycle counter
    with HilBench("virtual:stall-at-end") as bench:
        node = bench.node
        assert node is not None and node._timer is not None
        timer, real = node._timer, node.clock

        def stalled_receive_path() -> float:  # the timer thread keeps the real clock: no heartbeat says it
            late = threading.current_thread() is not timer and node.ecu.ram.last_cycle >= last - 1
            return real() + (3.5 * P if late and node.ecu.ram.last_cycle < last else 0.0)

        node.clock = stalled_receive_path
        outcome = run_on_bench(bench, G, spec)
    assert node.stats["safe_stop_answers"] == 1 and outcome.safe_stop_answers == 1
    reasons = outcome.disturbances()
    assert any("answered 1 sensor sets in SAFE_STOP" in r for r in reasons), reasons
    assert outcome.to_json(spec)["clean"] is False


def test_answers_in_safe_stop_alone_make_a_run_disturbed() -> None:
    """Even when the plant saw nothing (no SAFE_STOP heartbeat, every command in time) and the ECU's counters
    look like the trip after a run."""
    spec = TrialSpec("original", 1, 5, 1)
    base = {
        "result": evaluate(G[None], "original", 1, 5, 1),
        "loop": {"faults": {}, "safe_stop_seen": False},
        "upload": {},
        "ecu": {"state": "SAFE_STOP", "faults": {"watchdog_trips": 1}, "history": {}},
        "foreign_uds": {},
    }
    assert BenchOutcome(**base, safe_stop_answers=0).disturbances() == []  # type: ignore[arg-type]
    assert BenchOutcome(**base, safe_stop_answers=2).disturbances()  # type: ignore[arg-type]
    unknown = BenchOutcome(**base, safe_stop_answers=None)  # type: ignore[arg-type]
    assert unknown.disturbances() and unknown.to_json(spec)["clean"] is False


def test_the_cycle_clock_restarts_at_every_accepted_set() -> None:
    """Sets one period apart, then one 2.9 periods late (a paced plant descheduled): never 3 whole periods
    without a set, so no SAFE_STOP -- a free-running period boundary would have counted 3 ends in that gap."""
    t = [0.0]
    ebus, pbus = (
        can.Bus(interface="virtual", channel="wd-retrigger"),
        can.Bus(interface="virtual", channel="wd-retrigger"),
    )
    ecu = _ecu()
    node = EcuNode(ebus, ecu, clock=lambda: t[0])  # not started: the test is the clock
    try:
        tx = E2ESender()
        node.timer_step(0.0)
        for k, at in enumerate((0.01, 0.11, 0.21, 0.21 + 2.9 * P)):
            t[0] = at
            node.timer_step(at)
            for f in encode_sensor_frames(k, WORDS, tx):
                node.on_frame(f)
        assert ecu.state is EcuState.RUNNING and ecu.faults.watchdog_trips == 0
        node.timer_step(t[0] + 3 * P + 1e-6)  # 3 whole periods after the last set: SAFE_STOP
        assert ecu.state is EcuState.SAFE_STOP and node.stats["trip_announcements"] == 1
    finally:
        ebus.shutdown()
        pbus.shutdown()


def _live_trace(ecu_time: list[float], trace_time: list[float]) -> tuple[list[can.Message], Ecu]:
    """Sets 0..n-1 given to a live ECU node at ``ecu_time[k]`` (its clock) and recorded at ``trace_time[k]``
    with every frame the node sent in answer (heartbeats and trip announcements included)."""
    t = [0.0]
    ebus, pbus = can.Bus(interface="virtual", channel="wd-trace"), can.Bus(interface="virtual", channel="wd-trace")
    ecu = _ecu()
    node = EcuNode(ebus, ecu, clock=lambda: t[0])
    trace: list[can.Message] = []

    def record(msg: can.Message, at: float) -> None:
        trace.append(
            can.Message(timestamp=at, arbitration_id=msg.arbitration_id, data=bytes(msg.data), is_extended_id=False)
        )

    try:
        tx = E2ESender()
        node.timer_step(0.0)
        for k, (at, rec) in enumerate(zip(ecu_time, trace_time, strict=True)):
            t[0] = at
            for f in encode_sensor_frames(k, WORDS, tx):
                record(f, rec)
                node.on_frame(f)
            node.timer_step(at)
            while (m := pbus.recv(0)) is not None:
                record(m, rec + 0.001)
    finally:
        ebus.shutdown()
        pbus.shutdown()
    return trace, ecu


def test_replay_trips_where_the_live_ecu_did_not_where_the_trace_timestamps_say() -> None:
    n = 12
    on_time = [0.05 + k * P for k in range(n)]
    gap = [x + (3.5 * P if k >= 6 else 0.0) for k, x in enumerate(on_time)]
    # the recorder saw a 4.5-period gap before cycle 6 (it was descheduled), the ECU did not: no trip
    trace, live = _live_trace(on_time, gap)
    assert live.faults.watchdog_trips == 0
    rep = replay(trace, G)
    assert rep.mismatches == [] and rep.commands_checked == n and rep.ecu_state == "RUNNING"
    # the ECU's own clock ran 3.5 periods on before cycle 6 (its process stalled), the trace shows no gap:
    # it tripped and answered 6.. with neutral words, and so does replay
    trace, live = _live_trace(gap, on_time)
    assert live.state is EcuState.SAFE_STOP and live.faults.watchdog_trips == 1
    rep = replay(trace, G)
    assert rep.mismatches == [] and rep.commands_checked == n and rep.ecu_state == "SAFE_STOP"
    assert rep.ecu_faults == live.faults.as_dict()
