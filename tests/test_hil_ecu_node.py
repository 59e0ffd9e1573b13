"""The ECU as a bus node (hil.ecu_node) on a virtual bus: one command per valid set, heartbeat periods,
watchdog ticks from the node's clock, malformed traffic survived, UDS served concurrently with the cycle."""

from __future__ import annotations

import random
import threading
import time

import can
import numpy as np
import pytest
from support import wait_until

from bus.dbc import frame_id
from bus.e2e import E2EReceiver, E2ESender
from bus.messages import EcuFaults, EcuStatus, MotorCommandReceiver, decode_status, encode_sensor_frames
from firmware_model import genome
from firmware_model.ecu import Ecu, EcuState
from firmware_model.perceptron import SensorWords, controller_step
from firmware_model.spec import DID_ECU_STATE, MOTOR_SAFE
from hil.ecu_node import FAULTS_PERIOD_S, STATUS_PERIOD_S, EcuNode
from hil.tester import open_client, upload_image

G = genome.quantize(genome.random_genes(np.random.default_rng(4)))
WORDS = SensorWords((900, 0, 4095, 1200) * 3, (1, 0, 0, 1, 0, 1), 2100, 1900)


@pytest.fixture()
def bench(request):
    ch = f"node-{request.node.name}"
    ecu = Ecu()
    ecu.stage(genome.pack(G))
    ecu.activate_staged()
    ebus, pbus = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    node = EcuNode(ebus, ecu).start()
    try:
        yield node, pbus, ch
    finally:
        node.stop()
        ebus.shutdown()
        pbus.shutdown()


def _commands(bus: can.BusABC, rx: MotorCommandReceiver, seconds: float, until: int = 10**9) -> list:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end and len(out) < until:
        m = bus.recv(0.02)
        if m is not None and (c := rx.feed(m)) is not None:
            out.append(c)
    return out


def test_one_command_per_valid_set_and_none_for_a_repeat(bench):
    node, pbus, _ = bench
    tx, rx = E2ESender(), MotorCommandReceiver()
    want = controller_step(WORDS, tuple(int(g) for g in G))
    for k in (5, 6, 7):
        for f in encode_sensor_frames(k, WORDS, tx):
            pbus.send(f)
    for f in encode_sensor_frames(6, WORDS, tx):  # an old cycle counter: stale, never answered
        pbus.send(f)
    got = _commands(pbus, rx, 0.2, until=3)
    assert [(c.cycle, c.speed_word, c.steer_word) for c in got] == [(k, *want) for k in (5, 6, 7)]
    assert _commands(pbus, rx, 0.05) == []
    assert node.ecu.faults.stale_cycles == 1 and node.ecu.state is EcuState.RUNNING


def test_malformed_traffic_is_survived(bench):
    node, pbus, _ = bench
    rnd = random.Random(1)
    sent = 0
    ids = [frame_id(n) for n in ("SENS_GROUND_A", "SENS_GROUND_B", "SENS_GROUND_C", "SENS_BODY", "MOTOR_CMD")]
    for _ in range(400):
        kind = rnd.randrange(4)
        sent += 2 if kind == 1 else 1
        if kind == 0:  # random payloads of any length on the sensor ids
            pbus.send(
                can.Message(
                    arbitration_id=rnd.choice(ids),
                    is_extended_id=False,
                    data=bytes(rnd.randrange(256) for _ in range(rnd.randrange(9))),
                )
            )
        elif kind == 1:  # extended / remote frames on the same ids
            pbus.send(can.Message(arbitration_id=rnd.choice(ids), is_extended_id=True, data=b"\0" * 8))
            pbus.send(can.Message(arbitration_id=rnd.choice(ids), is_extended_id=False, is_remote_frame=True, dlc=8))
        elif kind == 2:  # unknown ids
            pbus.send(can.Message(arbitration_id=rnd.randrange(0x7FF), is_extended_id=False, data=b"\x55" * 8))
        else:  # ISO-TP garbage at the diagnostic id
            pbus.send(
                can.Message(
                    arbitration_id=0x7E0, is_extended_id=False, data=bytes(rnd.randrange(256) for _ in range(8))
                )
            )
    wait_until(lambda: node.stats["frames"] >= sent, 10.0, "the node to read every frame")
    assert node.stats["listener_errors"] == 0 and not node.failed.is_set()
    assert node.ecu.faults.e2e_crc + node.ecu.faults.e2e_sequence > 0
    tx, rx = E2ESender(), MotorCommandReceiver()  # a fresh sender: a new alive-counter sequence
    for k in range(100, 104):
        for f in encode_sensor_frames(k, WORDS, tx):
            pbus.send(f)
    got = _commands(pbus, rx, 0.3)
    assert [c.cycle for c in got][-2:] == [102, 103]  # after re-synchronising, valid sets are answered again


def test_heartbeat_periods_and_watchdog_by_ticks():
    """The timer driven with explicit times (no timer thread, no wall clock): ECU_STATUS every 100 ms,
    ECU_FAULTS every 1 s, the watchdog's SAFE_STOP 3 cycle periods after the last set."""
    ecu = Ecu()
    ecu.stage(genome.pack(G))
    ecu.activate_staged()
    ebus, pbus = can.Bus(interface="virtual", channel="node-timer"), can.Bus(interface="virtual", channel="node-timer")
    node = EcuNode(ebus, ecu, clock=lambda: 0.0)  # not started: the test is the clock and the reader
    try:
        tx = E2ESender()
        for f in encode_sensor_frames(1, WORDS, tx):
            node.on_frame(f)
        assert node.ecu.state is EcuState.RUNNING
        rx = E2EReceiver()
        status_t, faults_t, states = [], [], []
        for step in range(0, 226):  # 0 .. 2.25 s in 10 ms steps: heartbeats at 0, 0.1, .. 2.2 s
            now = step * 0.01
            node.timer_step(now)
            while (m := pbus.recv(0)) is not None:
                st = decode_status(m, rx)
                if isinstance(st, EcuStatus):
                    status_t.append(now)
                    states.append(st.state)
                elif isinstance(st, EcuFaults):
                    faults_t.append(now)
        # the trip is announced at once by one ECU_STATUS more (SAFE_STOP, the last cycle before the trip: 1),
        # sent before that step's cyclic heartbeat
        first_stop = states.index(EcuState.SAFE_STOP)
        assert node.stats["trip_announcements"] == 1 and status_t[first_stop] == status_t[first_stop + 1]
        del status_t[first_stop], states[first_stop]
        # due times are sums of float periods: a heartbeat may land one 10 ms step late, never drift
        assert len(status_t) == 23 and np.abs(np.array(status_t) - STATUS_PERIOD_S * np.arange(23)).max() <= 0.0101
        assert len(faults_t) == 3 and np.abs(np.array(faults_t) - FAULTS_PERIOD_S * np.arange(3)).max() <= 0.0101
        # no sets after cycle 1: 3 ticks (0.3 s) later the watchdog trips; neutral words from then on
        trip = next(i for i, st in enumerate(states) if st == EcuState.SAFE_STOP)
        assert states[:trip] and all(st == EcuState.RUNNING for st in states[:trip])
        assert abs(status_t[trip] - 3 * STATUS_PERIOD_S) <= 0.0101 and states[-1] == EcuState.SAFE_STOP
        assert node.ecu.faults.watchdog_trips == 1
        rxm = MotorCommandReceiver()
        for f in encode_sensor_frames(2, WORDS, tx):
            node.on_frame(f)
        got = [c for m in iter(lambda: pbus.recv(0), None) if (c := rxm.feed(m)) is not None]
        assert [(c.speed_word, c.steer_word) for c in got] == [MOTOR_SAFE]
    finally:
        ebus.shutdown()
        pbus.shutdown()


def test_a_late_timer_does_not_lump_periods_with_sets_into_a_watchdog_trip():
    """The timer thread woken late (a loaded box): sets came every period meanwhile, so no SAFE_STOP; the
    periods that ended before a set are ticked before it is used, in order. A real silence still trips."""
    ecu = Ecu()
    ecu.stage(genome.pack(G))
    ecu.activate_staged()
    t = [0.0]
    ebus, pbus = can.Bus(interface="virtual", channel="node-late"), can.Bus(interface="virtual", channel="node-late")
    node = EcuNode(ebus, ecu, clock=lambda: t[0])  # not started: the test is the clock
    try:
        tx = E2ESender()
        node.timer_step(0.0)
        for k, at in enumerate((0.05, 0.15, 0.25, 0.32)):  # one set per period, the timer asleep throughout
            t[0] = at
            for f in encode_sensor_frames(k, WORDS, tx):
                node.on_frame(f)
        node.timer_step(0.35)  # 3 periods late: 0.1, 0.2 and 0.3 were ticked by the sets that followed them
        assert ecu.state is EcuState.RUNNING and ecu.faults.watchdog_trips == 0
        node.timer_step(0.65)  # no set since 0.32: its period restarted there, 0.42, 0.52, 0.62 idle -> SAFE_STOP
        assert ecu.state is EcuState.SAFE_STOP and ecu.faults.watchdog_trips == 1
    finally:
        ebus.shutdown()
        pbus.shutdown()


def test_uds_is_served_while_the_loop_runs(bench):
    node, pbus, ch = bench
    stop = threading.Event()

    def loop() -> None:
        tx, k = E2ESender(), 0
        while not stop.is_set():
            for f in encode_sensor_frames(k, WORDS, tx):
                pbus.send(f)
            k += 1
            time.sleep(0.002)

    t = threading.Thread(target=loop)
    t.start()
    host = can.Bus(interface="virtual", channel=ch)
    try:
        with open_client(host) as client:
            for _ in range(5):
                v = client.read_data_by_identifier([DID_ECU_STATE]).service_data.values[DID_ECU_STATE]
                assert (v[0] if isinstance(v, tuple) else v) == EcuState.RUNNING
        report = upload_image(host, genome.pack(G))
        assert not report.ok and report.nrc == 0x22  # download refused while the rover runs
    finally:
        stop.set()
        t.join()
        host.shutdown()
    assert node.stats["listener_errors"] == 0 and node.stats["commands"] > 10
