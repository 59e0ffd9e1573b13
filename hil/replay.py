"""Trace replay: a fresh ECU on a recorded trace's sensor frames, every recorded MOTOR_CMD checked.

:func:`replay` feeds recorded frames in order to a fresh :class:`firmware_model.ecu.Ecu`
holding the genome, ticking its watchdog on the trace's timestamps, and compares each
recorded ``MOTOR_CMD`` with what the fresh ECU answers for that cycle.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from bus import dbc
from bus.e2e import E2EStatus
from bus.messages import MotorCommandReceiver, SensorAssembler
from bus.trace import read_trace
from firmware_model import genome as genome_image
from firmware_model.ecu import Ecu
from firmware_model.spec import CYCLE_PERIOD_S
from hil.ecu_node import CountingReceiver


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

    The watchdog ticks on the trace's timestamps (one per ``cycle_period_s`` from the first
    frame). Expected = what the fresh ECU answers for that cycle (``None`` when it would
    discard the set); got = the recorded command's (speed, steer) words. A recorded command
    that fails its E2E check (CRC, alive counter) is a mismatch too.
    """
    ecu = Ecu()
    ecu.stage(genome_image.pack(genome_q14))
    ecu.activate_staged()
    assembler = SensorAssembler(CountingReceiver(ecu.count_e2e_failure))
    commands = MotorCommandReceiver()
    sensor_ids = frozenset(dbc.frame_id(n) for n in dbc.SENSOR_FRAMES)
    motor_codec = dbc.codec(dbc.MOTOR_FRAME)
    motor_id = motor_codec.frame_id
    expected: dict[int, tuple[int, int] | None] = {}
    rep = ReplayReport()
    next_tick: float | None = None
    for msg in messages:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            continue
        rep.frames += 1
        t = float(msg.timestamp)
        if next_tick is None:
            next_tick = t + cycle_period_s
        elif t >= next_tick:
            n = int((t - next_tick) // cycle_period_s) + 1
            ecu.tick(n)
            next_tick += n * cycle_period_s
        aid = msg.arbitration_id
        if aid in sensor_ids:
            done = assembler.feed(msg)
            if done is not None:
                rep.sensor_sets += 1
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


__all__ = ["ReplayReport", "replay", "replay_trace"]
