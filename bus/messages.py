"""The rover's cyclic frames: sensor set, motor command and ECU status, encoded and decoded with E2E.

One sensory-motor cycle puts four plant frames on the bus -- ``SENS_GROUND_A``,
``_B``, ``_C`` (4 ground counts each and the cycle counter mod 16) and then
``SENS_BODY`` (lateral bits, speed and wheel words, full 16-bit cycle counter)
-- and the ECU answers with one ``MOTOR_CMD`` carrying the cycle counter of the
set it answers. :class:`SensorAssembler` (ECU side) ties the four frames of a
cycle together again under reordering and loss; :class:`MotorCommandReceiver`
(plant side) checks commands. Frames that fail their E2E check are never used.
All layouts come from the DBC through :mod:`bus.dbc`'s generated codecs.
"""

from __future__ import annotations

from typing import NamedTuple

import can

from bus.dbc import BODY_FRAME, GROUND_FRAMES, MOTOR_FRAME, SENSOR_FRAMES, STATUS_FRAMES, codec
from bus.e2e import E2EReceiver, E2ESender, E2EStatus
from firmware_model.ecu import FAULT_COUNTER_MAX
from firmware_model.perceptron import SensorWords
from firmware_model.spec import CYCLE_COUNTER_MOD, N_GROUND, N_LATERAL

_GROUND_PER_FRAME = N_GROUND // len(GROUND_FRAMES)  # 4
NIBBLE_MASK = 0x0F
#: frames of the same cycle must arrive within this many sensor frames of each other (8 cycles of 4)
ASSEMBLY_WINDOW_FRAMES = 32


class MotorCommand(NamedTuple):
    """A decoded MOTOR_CMD: the cycle it answers and the two uint16 Q15 motor words."""

    cycle: int
    speed_word: int
    steer_word: int


class EcuFaults(NamedTuple):
    """The ECU's fault counters (sent saturated to 8 bit)."""

    e2e_errors: int = 0
    watchdog_trips: int = 0
    stale_cycles: int = 0


class EcuStatus(NamedTuple):
    """ECU heartbeat contents."""

    state: int
    genome_crc: int
    last_cycle: int


def _message(frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


def _frame(sender: E2ESender, name: str, *values: int) -> can.Message:
    c = codec(name)
    counter = sender.next_counter(name)
    return _message(c.frame_id, sender.protect(name, c.pack(0, counter, *values)))


def encode_sensor_frames(cycle: int, words: SensorWords, sender: E2ESender) -> list[can.Message]:
    """The four E2E-protected sensor frames of one cycle, in send order (A, B, C, BODY)."""
    if len(words.ground) != N_GROUND or len(words.lateral) != N_LATERAL:
        raise ValueError(f"need {N_GROUND} ground counts and {N_LATERAL} lateral bits")
    cycle %= CYCLE_COUNTER_MOD
    nibble = cycle & NIBBLE_MASK
    g = words.ground
    out = [
        _frame(sender, name, nibble, *g[i * _GROUND_PER_FRAME : (i + 1) * _GROUND_PER_FRAME])
        for i, name in enumerate(GROUND_FRAMES)
    ]
    out.append(_frame(sender, BODY_FRAME, cycle, *words.lateral, words.speed, words.wheel))
    return out


def encode_motor_command(cycle: int, speed_word: int, steer_word: int, sender: E2ESender) -> can.Message:
    """The E2E-protected MOTOR_CMD answering ``cycle`` (motor words uint16 Q15, 0..32767)."""
    return _frame(sender, MOTOR_FRAME, cycle % CYCLE_COUNTER_MOD, speed_word, steer_word)


def encode_ecu_status(state: int, genome_crc: int, sender: E2ESender, last_cycle: int = 0) -> can.Message:
    """ECU_STATUS alone (sent every 100 ms): state, active genome CRC32, last cycle answered."""
    return _frame(sender, STATUS_FRAMES[0], int(state), genome_crc & 0xFFFFFFFF, last_cycle % CYCLE_COUNTER_MOD)


def encode_ecu_faults(faults: EcuFaults, sender: E2ESender) -> can.Message:
    """ECU_FAULTS alone (sent every 1000 ms): the fault counters saturated to 8 bit."""
    return _frame(sender, STATUS_FRAMES[1], *(min(max(int(v), 0), FAULT_COUNTER_MAX) for v in faults))


def encode_status(
    state: int, genome_crc: int, faults: EcuFaults, sender: E2ESender, last_cycle: int = 0
) -> list[can.Message]:
    """The whole heartbeat: [ECU_STATUS, ECU_FAULTS] (both E2E counters of ``sender`` advance)."""
    return [encode_ecu_status(state, genome_crc, sender, last_cycle), encode_ecu_faults(faults, sender)]


def decode_motor_command(msg: can.Message, receiver: E2EReceiver) -> MotorCommand | None:
    """A MOTOR_CMD's contents if its E2E check passes in ``receiver`` (which keeps the counter state), else None."""
    if not receiver.check(MOTOR_FRAME, msg.data).usable:
        return None
    _, _, cycle, speed, steer = codec(MOTOR_FRAME).unpack(msg.data)
    return MotorCommand(cycle, speed, steer)


def decode_status(msg: can.Message, receiver: E2EReceiver) -> EcuStatus | EcuFaults | None:
    """An ECU_STATUS or ECU_FAULTS frame's contents if it passes its E2E check, else None."""
    names = {codec(n).frame_id: n for n in STATUS_FRAMES}
    name = names.get(msg.arbitration_id)
    if name is None or not receiver.check(name, msg.data).usable:
        return None
    values = codec(name).unpack(msg.data)[2:]
    return EcuStatus(*values) if name == STATUS_FRAMES[0] else EcuFaults(*values)


class MotorCommandReceiver:
    """Plant side: feed every received frame, get the E2E-valid motor commands."""

    def __init__(self, receiver: E2EReceiver | None = None) -> None:
        self.e2e = receiver or E2EReceiver()
        self._id = codec(MOTOR_FRAME).frame_id

    def feed(self, msg: can.Message) -> MotorCommand | None:
        """The command carried by ``msg``, or None (another id, or failed E2E)."""
        if msg.arbitration_id != self._id or msg.is_extended_id:
            return None
        return decode_motor_command(msg, self.e2e)

    @property
    def counters(self) -> dict[str, int]:
        return dict(self.e2e.counters.get(MOTOR_FRAME, {}))


class SensorAssembler:
    """ECU side: feed received frames, get complete, E2E-valid sensor sets as (cycle, SensorWords).

    Ground frames carry only the cycle counter mod 16; a set is the three
    ground frames and the body frame with the same nibble that arrived within
    :data:`ASSEMBLY_WINDOW_FRAMES` sensor frames of each other (frames of
    cycles 16 apart are 64 frames apart). Sets come out in completion order;
    judging a set older than the last one as stale is the ECU's policy
    (:mod:`firmware_model.ecu`), not this one's. ``counters`` adds assembly
    counts (``sets``, ``incomplete_sets``) to the E2E counters.
    """

    def __init__(self, receiver: E2EReceiver | None = None) -> None:
        self.e2e = receiver or E2EReceiver()
        self._parts = {codec(n).frame_id: (i, n) for i, n in enumerate(SENSOR_FRAMES)}
        # per nibble: [A, B, C, BODY] entries of (arrival seq, values) or None
        self._pending: list[list[tuple[int, tuple[int, ...]] | None]] = [[None] * 4 for _ in range(16)]
        self._seq = 0
        self.assembly = {"sets": 0, "incomplete_sets": 0}

    @property
    def counters(self) -> dict[str, int]:
        """E2E totals over the sensor frames plus the assembly counts."""
        out = {k: 0 for k in ("ok", "wrong_crc", "repeated", "wrong_sequence", "malformed", "lost")}
        for name in SENSOR_FRAMES:
            for k, v in self.e2e.counters.get(name, {}).items():
                out[k] += v
        out.update(self.assembly)
        return out

    def feed(self, msg: can.Message) -> tuple[int, SensorWords] | None:
        """Take one frame; returns (cycle, words) when it completes a set, else None."""
        part = self._parts.get(msg.arbitration_id)
        if part is None or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            return None
        index, name = part
        data = msg.data
        if self.e2e.check(name, data) not in (E2EStatus.OK, E2EStatus.OK_SOME_LOST):
            return None
        values = codec(name).unpack(data)
        self._seq += 1
        seq = self._seq
        nibble = (values[2] & NIBBLE_MASK) if index == 3 else values[2]
        slot = self._pending[nibble]
        old = slot[index]
        if index == 3 and old is not None:
            self.assembly["incomplete_sets"] += 1  # an unmatched body frame is replaced: that cycle is lost
        slot[index] = (seq, values)
        if any(e is None or seq - e[0] >= ASSEMBLY_WINDOW_FRAMES for e in slot):
            return None
        a, b, c, body = (e[1] for e in slot)  # type: ignore[index]
        self._pending[nibble] = [None] * 4
        cycle = body[2]
        self.assembly["sets"] += 1
        words = SensorWords(
            ground=a[3:] + b[3:] + c[3:],
            lateral=body[3 : 3 + N_LATERAL],
            speed=body[3 + N_LATERAL],
            wheel=body[4 + N_LATERAL],
        )
        return cycle, words


__all__ = [
    "ASSEMBLY_WINDOW_FRAMES",
    "EcuFaults",
    "EcuStatus",
    "MotorCommand",
    "MotorCommandReceiver",
    "SensorAssembler",
    "decode_motor_command",
    "decode_status",
    "encode_ecu_faults",
    "encode_ecu_status",
    "encode_motor_command",
    "encode_sensor_frames",
    "encode_status",
]
