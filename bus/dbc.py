"""The CAN matrix: loads ``bus/rover.dbc`` once and derives everything else from it.

The DBC is the only source of message ids, lengths, signal layouts, cycle times
and E2E Data IDs. cantools parses it; for the hot path (a HIL cycle encodes and
decodes five frames) this module also generates, FROM the same signal layout,
one straight-line pack and one unpack function per message (a 64-bit
little-endian integer built with shifts and masks). ``tests/test_bus_dbc.py``
checks that they agree with cantools for every signal.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from typing import Any

import cantools
import cantools.database

DBC_RESOURCE = "rover.dbc"

#: message names of the cyclic frames (as spelled in the DBC)
GROUND_FRAMES = ("SENS_GROUND_A", "SENS_GROUND_B", "SENS_GROUND_C")
BODY_FRAME = "SENS_BODY"
SENSOR_FRAMES = (*GROUND_FRAMES, BODY_FRAME)
MOTOR_FRAME = "MOTOR_CMD"
STATUS_FRAMES = ("ECU_STATUS", "ECU_FAULTS")
DIAG_REQUEST_FRAME = "DIAG_REQ"
DIAG_RESPONSE_FRAME = "DIAG_RESP"
DIAG_FUNCTIONAL_FRAME = "DIAG_FUNC_REQ"


def dbc_path() -> str:
    """Filesystem path of the packaged DBC (for ``cantools`` on the command line)."""
    return str(resources.files("bus") / DBC_RESOURCE)


@functools.cache
def load_db() -> cantools.database.can.Database:
    """The parsed DBC (loaded once per process)."""
    text = (resources.files("bus") / DBC_RESOURCE).read_text(encoding="ascii")
    db = cantools.database.load_string(text, database_format="dbc", strict=True)
    if not isinstance(db, cantools.database.can.Database):  # pragma: no cover - a DBC always parses as CAN
        raise TypeError(f"{DBC_RESOURCE}: not a CAN database")
    return db


def message(name: str) -> cantools.database.can.Message:
    """The DBC message called ``name``."""
    return load_db().get_message_by_name(name)


def cycle_time_s(name: str) -> float:
    """The DBC cycle time (``GenMsgCycleTime``) of a cyclic message, in seconds."""
    ms = message(name).cycle_time
    if not ms:
        raise ValueError(f"{name} has no cycle time in the DBC")
    return ms / 1000.0


def frame_id(name: str) -> int:
    """CAN id of the DBC message called ``name``."""
    return message(name).frame_id


def _attribute(msg: cantools.database.can.Message, name: str) -> Any:
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    return attrs[name].value if name in attrs else None


def e2e_data_id(name: str) -> int | None:
    """The E2E Profile 1 Data ID of message ``name`` (DBC attribute ``E2EDataID``), None if unprotected."""
    msg = message(name)
    if _attribute(msg, "E2EProfile") != "P01":
        return None
    return int(_attribute(msg, "E2EDataID"))


def diag_ids() -> tuple[int, int]:
    """(request id, response id) of UDS on ISO-TP: 0x7E0 / 0x7E8 as the DBC says."""
    return frame_id(DIAG_REQUEST_FRAME), frame_id(DIAG_RESPONSE_FRAME)


def diag_functional_id() -> int:
    """The functional UDS request id (all ECUs; single frames, answered on the response id): 0x7DF as the DBC says."""
    return frame_id(DIAG_FUNCTIONAL_FRAME)


@dataclass(frozen=True)
class SignalField:
    """One unsigned little-endian bit field of a frame; ``minimum``/``maximum`` are raw integer words (the
    DBC's physical factor and offset are cantools' business: the codec packs and unpacks the words)."""

    name: str
    start: int
    length: int
    minimum: int
    maximum: int

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


@dataclass(frozen=True)
class FrameCodec:
    """Fast pack/unpack of one message, generated from its DBC layout.

    ``pack(*values)`` takes every signal in DBC order (``names``) and returns the
    frame bytes, raising ValueError for a value outside the signal's DBC range;
    ``unpack(data)`` returns the raw signal values in the same order.
    """

    name: str
    frame_id: int
    length: int
    fields: tuple[SignalField, ...]
    pack: Callable[..., bytes]
    unpack: Callable[[bytes], tuple[int, ...]]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def index(self, signal: str) -> int:
        """Position of ``signal`` in ``names``."""
        return self.names.index(signal)


def _fields_of(msg: cantools.database.can.Message) -> tuple[SignalField, ...]:
    fields = []
    for s in msg.signals:
        if s.byte_order != "little_endian" or s.is_signed or s.is_multiplexer or s.multiplexer_ids:
            raise ValueError(f"{msg.name}.{s.name}: fast codec supports unsigned little-endian signals only")
        # the codec works on the raw integer words; the DBC's [min|max] are physical: back to raw
        lo = 0 if s.minimum is None else round((s.minimum - s.offset) / s.scale)
        hi = (1 << s.length) - 1 if s.maximum is None else round((s.maximum - s.offset) / s.scale)
        fields.append(SignalField(s.name, s.start, s.length, lo, hi))
    return tuple(fields)


def _generate(
    name: str, length: int, fields: tuple[SignalField, ...]
) -> tuple[Callable[..., bytes], Callable[[bytes], tuple[int, ...]]]:
    args = ", ".join(f.name for f in fields)
    checks = " and ".join(f"{f.minimum} <= {f.name} <= {f.maximum}" for f in fields) or "True"
    expr = " | ".join(f"({f.name} << {f.start})" if f.start else f.name for f in fields) or "0"
    names = tuple(f.name for f in fields)
    limits = tuple((f.minimum, f.maximum) for f in fields)
    src = (
        f"def pack({args}):\n"
        f"    if not ({checks}):\n"
        f"        _range_error({name!r}, {names!r}, {limits!r}, ({args}{',' if len(fields) == 1 else ''}))\n"
        f"    return ({expr}).to_bytes({length}, 'little')\n"
        f"def unpack(data):\n"
        f"    v = int.from_bytes(data, 'little')\n"
        f"    return ({', '.join(f'(v >> {f.start}) & {f.mask}' for f in fields)}{',' if len(fields) == 1 else ''})\n"
    )
    namespace: dict[str, Any] = {"_range_error": _range_error}
    exec(compile(src, f"<codec {name}>", "exec"), namespace)  # generated from the DBC layout above
    return namespace["pack"], namespace["unpack"]


def _range_error(
    msg: str, names: tuple[str, ...], limits: tuple[tuple[int, int], ...], values: tuple[object, ...]
) -> None:
    for n, (lo, hi), v in zip(names, limits, values, strict=True):
        if not (isinstance(v, int) and lo <= v <= hi):
            raise ValueError(f"{msg}.{n} = {v!r} outside [{lo}, {hi}]")
    raise ValueError(f"{msg}: bad values {values!r}")


@functools.cache
def codec(name: str) -> FrameCodec:
    """The generated :class:`FrameCodec` of DBC message ``name`` (built once)."""
    msg = message(name)
    fields = _fields_of(msg)
    pack, unpack = _generate(name, msg.length, fields)
    return FrameCodec(name, msg.frame_id, msg.length, fields, pack, unpack)


def state_names() -> dict[int, str]:
    """ECU state values and names as the DBC's VAL_ table of ECU_STATUS.State defines them."""
    sig = message("ECU_STATUS").get_signal_by_name("State")
    return {int(k): str(v) for k, v in (sig.choices or {}).items()}


__all__ = [
    "BODY_FRAME",
    "DIAG_FUNCTIONAL_FRAME",
    "DIAG_REQUEST_FRAME",
    "DIAG_RESPONSE_FRAME",
    "GROUND_FRAMES",
    "MOTOR_FRAME",
    "SENSOR_FRAMES",
    "STATUS_FRAMES",
    "FrameCodec",
    "SignalField",
    "codec",
    "dbc_path",
    "diag_functional_id",
    "diag_ids",
    "e2e_data_id",
    "frame_id",
    "load_db",
    "message",
    "state_names",
]
