"""Trace replay: a fresh ECU on a recorded trace's sensor frames, every recorded MOTOR_CMD checked.

:func:`replay` feeds recorded frames in order to a fresh :class:`firmware_model.ecu.Ecu`
holding the genome and compares each recorded ``MOTOR_CMD`` with what the fresh ECU answers
for that cycle. The watchdog's wall-clock decisions are not re-derived from the trace's timestamps
(a gap near the K-period limit in the recorder's time comes out differently from the live ECU's own
clock): the live ECU announces each trip with an ``ECU_STATUS`` (SAFE_STOP, the last cycle it
accepted before the trip: :mod:`hil.ecu_node`), and the fresh ECU trips after that same cycle. Trips
by a gap in the cycle counters the fresh ECU finds itself.

A replay that matches is not yet a clean run: :attr:`ReplayReport.disturbances` lists what the trace shows of a
disturbed one, as ``rover hil`` would judge it -- every frame an E2E receiver refuses (per message: wrong CRC,
repeated or out-of-sequence alive counter, wrong length) or counts as lost, sensor sets with a repeated or old
cycle counter and gaps in the cycle counters (the fresh ECU's own counts), sets answered in SAFE_STOP (the
watchdog tripped during the run), and E2E errors or stale cycles the recorded ECU announced in ``ECU_FAULTS``
during the trace. Each mismatch says why (:data:`ReplayReport.mismatches`' ``why``: the E2E status with its
alive counter, a command for a set the ECU discarded or never got, other motor words).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from bus import dbc
from bus.e2e import COUNTER_KEYS, E2EReceiver, E2EStatus
from bus.messages import EcuFaults, EcuStatus, MotorCommandReceiver, SensorAssembler, decode_status
from bus.trace import read_trace
from firmware_model import genome as genome_image
from firmware_model.ecu import Ecu, EcuState, counters_text
from firmware_model.spec import CYCLE_COUNTER_MOD, CYCLE_PERIOD_S, MOTOR_SAFE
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
    #: cycle, expected, got, e2e, why (trace order)
    mismatches: list[dict[str, Any]] = field(default_factory=list)
    unanswered_sets: int = 0  #: sets the fresh ECU answered but the trace has no command for (e.g. ECU killed)
    ecu_state: str = ""
    ecu_faults: dict[str, int] = field(default_factory=dict)
    disturbances: list[str] = field(default_factory=list)  #: why the recorded run was not clean (empty: clean)
    e2e: dict[str, dict[str, int]] = field(default_factory=dict)  #: per message: the E2E receivers' counters

    @property
    def clean(self) -> bool:
        return not self.disturbances

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "clean": self.clean}

    def summary(self) -> str:
        if self.mismatches or not self.commands_checked:
            verdict = "MISMATCH"
        else:
            verdict = "OK" if self.clean else "DISTURBED"
        line = (
            f"replay {verdict}: {self.commands_checked} motor commands checked, {self.matched} match, "
            f"{len(self.mismatches)} mismatch; {self.sensor_sets} sensor sets, {self.unanswered_sets} "
            f"unanswered; fresh ECU ends {self.ecu_state}, faults {counters_text(self.ecu_faults)}"
        )
        return line + (f"\ndisturbances: {'; '.join(self.disturbances)}" if self.disturbances else "")


#: the E2E receiver counters that are findings (a refused frame, or a lost one) -- all but ``ok``
E2E_FINDINGS = tuple(k for k in COUNTER_KEYS if k != "ok")
#: what the recorded ECU announces in ECU_FAULTS that counts when it grows during the trace (the watchdog's trip
#: after the plant's last set is by design: a trip during the run shows as sets answered in SAFE_STOP)
ANNOUNCED_FINDINGS = {"e2e_errors": "E2E errors", "stale_cycles": "stale cycles"}


def _motor_e2e_why(status: E2EStatus, data: bytes, last_counter: int | None) -> str:
    """Why a recorded MOTOR_CMD failed its E2E check, with its alive counter."""
    if status is E2EStatus.MALFORMED:
        return f"MOTOR_CMD E2E malformed ({len(data)} bytes)"
    counter = data[1] & 0x0F
    if status is E2EStatus.WRONG_CRC:
        return f"MOTOR_CMD E2E wrong_crc (CRC 0x{data[0]:02X} wrong, alive counter {counter})"
    if status is E2EStatus.REPEATED:
        return f"MOTOR_CMD E2E repeated (alive counter {counter} again)"
    return f"MOTOR_CMD E2E wrong_sequence (alive counter {counter} after {last_counter})"


class _Findings:
    """What :func:`replay` sees of a disturbed run besides the motor commands (see the module docstring)."""

    def __init__(self) -> None:
        self.status_e2e = E2EReceiver()
        self.first_faults: EcuFaults | None = None
        self.last_faults: EcuFaults | None = None
        self.safe_stop_sets = 0

    def status_frame(self, msg: can.Message) -> None:
        st = decode_status(msg, self.status_e2e)
        if isinstance(st, EcuFaults):
            self.first_faults = self.first_faults or st
            self.last_faults = st

    def report(self, receivers: Iterable[E2EReceiver], ecu: Ecu) -> tuple[dict[str, dict[str, int]], list[str]]:
        """(per-message E2E counters, the findings as lines)."""
        counters: dict[str, dict[str, int]] = {}
        for rx in (*receivers, self.status_e2e):
            counters.update(rx.counters)
        out = [
            f"{name} E2E {key} {cnt[key]}" for name, cnt in sorted(counters.items()) for key in E2E_FINDINGS if cnt[key]
        ]
        faults = ecu.faults
        if faults.stale_cycles:
            out.append(f"sensor sets with a repeated or old cycle counter {faults.stale_cycles}")
        if faults.missed_cycles:
            out.append(f"cycles missing from the sensor sets' cycle counters {faults.missed_cycles}")
        if self.safe_stop_sets:
            out.append(f"sensor sets answered in SAFE_STOP {self.safe_stop_sets} (the watchdog tripped during the run)")
        if self.first_faults is not None and self.last_faults is not None:
            for key, what in ANNOUNCED_FINDINGS.items():
                grown = getattr(self.last_faults, key) - getattr(self.first_faults, key)
                if grown > 0:
                    out.append(f"the ECU announced {grown} more {what} in ECU_FAULTS during the trace")
        return counters, out


#: how often :func:`replay`'s ``progress`` hears of the frames done
REPLAY_PROGRESS_FRAMES = 4096


def replay(
    messages: Iterable[can.Message],
    genome_q14: np.ndarray,
    cycle_period_s: float = CYCLE_PERIOD_S,
    progress: Callable[[int, int], None] | None = None,
) -> ReplayReport:
    """Feed recorded frames in order to a fresh ECU holding ``genome_q14``; check every recorded MOTOR_CMD.

    The watchdog trips where the recorded ECU announced it did (:func:`watchdog_trips`): before the fresh
    ECU uses a set after that cycle, or at the announcement if it comes first (``cycle_period_s`` is kept
    for callers; the trace's timestamps are not used). Expected = what the fresh ECU answers for that
    cycle (``None`` when it would discard the set); got = the recorded command's (speed, steer) words. A
    recorded command that fails its E2E check (CRC, alive counter) is a mismatch too. The report's
    ``disturbances`` are the module docstring's findings. ``progress(done, total)`` hears of the frames
    replayed every ``REPLAY_PROGRESS_FRAMES`` and at the end.
    """
    ecu = Ecu()
    ecu.stage(genome_image.pack(genome_q14))
    ecu.activate_staged()
    assembler = SensorAssembler(CountingReceiver(ecu.count_e2e_failure))
    commands = MotorCommandReceiver()
    findings = _Findings()
    sensor_ids = frozenset(dbc.frame_id(n) for n in dbc.SENSOR_FRAMES)
    motor_codec = dbc.codec(dbc.MOTOR_FRAME)
    motor_id = motor_codec.frame_id
    status_ids = frozenset(dbc.frame_id(n) for n in dbc.STATUS_FRAMES)
    status_id = dbc.frame_id(dbc.STATUS_FRAMES[0])
    expected: dict[int, tuple[int, int] | None] = {}
    answered: set[int] = set()  #: cycles whose set a recorded command has already answered
    last_motor_counter: int | None = None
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

    def why_unexpected(cycle: int) -> str:
        if cycle in answered:
            return f"a second MOTOR_CMD for cycle {cycle}"
        return f"no sensor set of cycle {cycle} the ECU would answer (refused, discarded or never sent)"

    for msg in frames:
        rep.frames += 1
        if progress is not None and rep.frames % REPLAY_PROGRESS_FRAMES == 0:
            progress(rep.frames, len(frames))
        aid = msg.arbitration_id
        if aid in status_ids:
            findings.status_frame(msg)
            if aid == status_id:
                trip_if_announced()
        elif aid in sensor_ids:
            done = assembler.feed(msg)
            if done is not None:
                rep.sensor_sets += 1
                trip_if_announced()
                if ecu.state is EcuState.SAFE_STOP:
                    findings.safe_stop_sets += 1
                expected[done[0]] = ecu.step(done[0], done[1])
                answered.discard(done[0])
        elif aid == motor_id:
            data = bytes(msg.data)
            status = commands.e2e.check(dbc.MOTOR_FRAME, data)
            if status is E2EStatus.MALFORMED:
                why = _motor_e2e_why(status, data, last_motor_counter)
                rep.mismatches.append(
                    {"cycle": None, "expected": None, "got": data.hex(), "e2e": str(status), "why": why}
                )
                continue
            _, counter, cycle, speed, steer = motor_codec.unpack(data)
            rep.commands_checked += 1
            want = expected.pop(cycle, None)
            got = (speed, steer)
            if status.usable:
                last_motor_counter = counter
            if want == got and status.usable:
                rep.matched += 1
            else:  # a wrong answer, an answer to a set the ECU must discard, or a frame failing its E2E check
                if not status.usable:
                    why = _motor_e2e_why(status, data, last_motor_counter)
                elif want is None:
                    why = why_unexpected(cycle)
                else:
                    why = "other motor words than the fresh ECU's"
                    if want == MOTOR_SAFE and ecu.state is EcuState.SAFE_STOP:
                        why += " (the fresh ECU is in SAFE_STOP, as the trace's ECU_STATUS announced)"
                rep.mismatches.append(
                    {
                        "cycle": cycle,
                        "expected": None if want is None else list(want),
                        "got": list(got),
                        "e2e": str(status),
                        "why": why,
                    }
                )
            answered.add(cycle)
    if progress is not None:
        progress(len(frames), len(frames))
    rep.unanswered_sets = sum(1 for v in expected.values() if v is not None)
    rep.ecu_state = ecu.state.name
    rep.ecu_faults = ecu.faults.as_dict()
    rep.e2e, rep.disturbances = findings.report((assembler.e2e, commands.e2e), ecu)
    return rep


def replay_trace(path: str | Path, genome_q14: np.ndarray) -> ReplayReport:
    """:func:`replay` of the trace file at ``path``."""
    return replay(read_trace(path), genome_q14)


__all__ = ["ReplayReport", "replay", "replay_trace", "watchdog_trips"]
