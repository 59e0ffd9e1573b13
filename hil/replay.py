"""Trace replay: a fresh ECU on a recorded trace's sensor frames, every recorded MOTOR_CMD checked.

:func:`replay` feeds recorded frames in order to a fresh :class:`firmware_model.ecu.Ecu`
holding the genome and compares each recorded ``MOTOR_CMD`` with what the fresh ECU answers
for that cycle. The watchdog's wall-clock decisions are not re-derived from the trace's timestamps
(a gap near the K-period limit in the recorder's time comes out differently from the live ECU's own
clock): the live ECU announces each trip with an ``ECU_STATUS`` (SAFE_STOP, the last cycle it
accepted before the trip: :mod:`hil.ecu_node`), and the fresh ECU trips after that same cycle. Trips
by a gap in the cycle counters the fresh ECU finds itself.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from bus import dbc
from bus.e2e import E2EReceiver, E2EStatus
from bus.messages import EcuStatus, MotorCommandReceiver, SensorAssembler, decode_status
from bus.trace import read_trace
from firmware_model import genome as genome_image
from firmware_model.ecu import Ecu, EcuState
from firmware_model.spec import CYCLE_COUNTER_MOD, CYCLE_PERIOD_S
from hil.ecu_node import CountingReceiver


def watchdog_trips(messages: Iterable[can.Message]) -> list[int]:
    """The cycles after which the recorded ECU's watchdog tripped, in trace order: for each run of
    E2E-valid SAFE_STOP ``ECU_STATUS`` frames after one in another state, the lowest last cycle in it (the
    trip's own announcement; a cyclic heartbeat sent meanwhile may already carry a later cycle)."""
    rx, status_id = E2EReceiver(), dbc.frame_id(dbc.STATUS_FRAMES[0])
    trips: list[int] = []
    stopped = False
    for msg in messages:
        if msg.arbitration_id != status_id or msg.is_extended_id:
            continue
        st = decode_status(msg, rx)
        if not isinstance(st, EcuStatus):
            continue
        if st.state != EcuState.SAFE_STOP:
            stopped = False
        elif not stopped:
            trips.append(st.last_cycle)
            stopped = True
        elif st.last_cycle < trips[-1]:  # modular order is not needed: one trip's cycles are close together
            trips[-1] = st.last_cycle
    return trips


@dataclass
class ReplayReport:
    """What :func:`replay` found: every recorded MOTOR_CMD against a fresh ECU's answer."""

    frames: int = 0
    sensor_sets: int = 0
    commands_checked: int = 0
    matched: int = 0
    mismatches: list[dict[str, Any]] = field(default_factory=list)  #: cycle, expected, got (trace order)
    unanswered_sets: int = 0  #: sets the fresh ECU answered but the trace has no command for (e.g. ECU killed)
    ecu_state: str = ""
    ecu_faults: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary(self) -> str:
        verdict = "OK" if not self.mismatches and self.commands_checked else "MISMATCH"
        return (
            f"replay {verdict}: {self.commands_checked} motor commands checked, {self.matched} match, "
            f"{len(self.mismatches)} mismatch; {self.sensor_sets} sensor sets, {self.unanswered_sets} "
            f"unanswered; fresh ECU ends {self.ecu_state}, faults {self.ecu_faults}"
        )


def replay(
    messages: Iterable[can.Message], genome_q14: np.ndarray, cycle_period_s: float = CYCLE_PERIOD_S
) -> ReplayReport:
    """Feed recorded frames in order to a fresh ECU holding ``genome_q14``; check every recorded MOTOR_CMD.

    The watchdog trips where the recorded ECU announced it did (:func:`watchdog_trips`): before the fresh
    ECU uses a set after that cycle, or at the announcement if it comes first (``cycle_period_s`` is kept
    for callers; the trace's timestamps are not used). Expected = what the fresh ECU answers for that
    cycle (``None`` when it would discard the set); got = the recorded command's (speed, steer) words. A
    recorded command that fails its E2E check (CRC, alive counter) is a mismatch too.
    """
    ecu = Ecu()
    ecu.stage(genome_image.pack(genome_q14))
    ecu.activate_staged()
    assembler = SensorAssembler(CountingReceiver(ecu.count_e2e_failure))
    commands = MotorCommandReceiver()
    sensor_ids = frozenset(dbc.frame_id(n) for n in dbc.SENSOR_FRAMES)
    motor_codec = dbc.codec(dbc.MOTOR_FRAME)
    motor_id = motor_codec.frame_id
    status_id = dbc.frame_id(dbc.STATUS_FRAMES[0])
    expected: dict[int, tuple[int, int] | None] = {}
    rep = ReplayReport()
    frames = [m for m in messages if not (m.is_error_frame or m.is_remote_frame or m.is_extended_id)]
    trips = watchdog_trips(frames)

    def trip_if_announced() -> None:
        # the live ECU tripped after accepting trips[0] and before the next set: so does the fresh one
        last = ecu.ram.last_cycle
        while trips and last >= 0 and 0 < (last - trips[0]) % CYCLE_COUNTER_MOD < CYCLE_COUNTER_MOD // 2:
            trips.pop(0)  # passed without being there (a set the fresh ECU refused too): nothing to do
        if trips and last == trips[0]:
            if ecu.state is EcuState.RUNNING:
                ecu.tick(ecu.watchdog_cycles)
            trips.pop(0)

    for msg in frames:
        rep.frames += 1
        aid = msg.arbitration_id
        if aid == status_id:
            trip_if_announced()
        elif aid in sensor_ids:
            done = assembler.feed(msg)
            if done is not None:
                rep.sensor_sets += 1
                trip_if_announced()
                expected[done[0]] = ecu.step(done[0], done[1])
        elif aid == motor_id:
            data = bytes(msg.data)
            status = commands.e2e.check(dbc.MOTOR_FRAME, data)
            if status is E2EStatus.MALFORMED:
                rep.mismatches.append({"cycle": None, "expected": None, "got": data.hex(), "e2e": str(status)})
                continue
            _, _, cycle, speed, steer = motor_codec.unpack(data)
            rep.commands_checked += 1
            want = expected.pop(cycle, None)
            got = (speed, steer)
            if want == got and status.usable:
                rep.matched += 1
            else:  # a wrong answer, an answer to a set the ECU must discard, or a frame failing its E2E check
                rep.mismatches.append(
                    {
                        "cycle": cycle,
                        "expected": None if want is None else list(want),
                        "got": list(got),
                        "e2e": str(status),
                    }
                )
    rep.unanswered_sets = sum(1 for v in expected.values() if v is not None)
    rep.ecu_state = ecu.state.name
    rep.ecu_faults = ecu.faults.as_dict()
    return rep


def replay_trace(path: str | Path, genome_q14: np.ndarray) -> ReplayReport:
    """:func:`replay` of the trace file at ``path``."""
    return replay(read_trace(path), genome_q14)


__all__ = ["ReplayReport", "replay", "replay_trace", "watchdog_trips"]
