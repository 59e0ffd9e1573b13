"""Bus traces: recording every frame with python-can's Logger and decoding a trace with the DBC.

Formats by file extension, as python-can writes and reads them (:mod:`bus.trace_formats`: ``.log`` candump,
the default, ``cantools decode`` and ``can.player`` read it; ``.asc``, ``.blf``, ``.csv``, ``.db``, ``.mf4``,
``.trc``, and the text ones ``.gz``). :func:`record` attaches a Logger to a bus (through a
``can.Notifier``) or, with no bus, gives a recorder the caller feeds with
:meth:`TraceRecorder.write` -- for a loop that reads the bus itself, since a
Notifier would take its frames. A recorder on its own bus connection (a third
broker client, or another ``virtual`` bus on the channel) sees every frame the
others send. :func:`decode_trace` yields one :class:`TraceRecord` per frame:
time, id, DBC message name, decoded signals, E2E status (checked in trace order
with one receiver state per message): the decoding and E2E checks are the project's own, on top of the frames
python-can's readers give (:func:`bus.trace_read.read_trace`: streamed, bounded, one line per problem).
"""

from __future__ import annotations

import functools
import time
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import can
import cantools.database
from can.typechecking import CanFilter

from bus.dbc import load_db
from bus.e2e import E2EReceiver, protected_data_id
from bus.id_filter import filter_messages
from bus.trace_formats import DEFAULT_TRACE_SUFFIX, TRACE_SUFFIXES, TraceError, base_format, trace_format
from bus.trace_read import MAX_TRACE_LINE_CHARS, ProgressCallback, read_trace

#: how long stopping waits for a Notifier's reader thread to end (a bound: on a loaded box python-can's 5 s
#: default can pass with the thread still reading, which then fails on the bus closed under it)
NOTIFIER_STOP_S = 60.0


class TraceRecorder(can.Listener):
    """A python-can Logger writing one trace file; fed by a Notifier or by :meth:`write`."""

    def __init__(self, path: str | Path, source: can.BusABC | can.Notifier | None = None) -> None:
        self.path = Path(path)
        if base_format(trace_format(self.path)) == ".db" and self.path.is_file():
            self.path.unlink()  # python-can's SqliteWriter appends to a table it finds; every other format replaces
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._logger = can.Logger(str(self.path))
        self._own_notifier: can.Notifier | None = None
        self._notifier: can.Notifier | None = None
        self._stopped = False
        self.frames = 0  #: frames written so far
        self.by_id: Counter[int] = Counter()  #: frames written so far by arbitration id
        if isinstance(source, can.Notifier):
            self._notifier = source
            source.add_listener(self)
        elif source is not None:
            self._own_notifier = can.Notifier(source, [self], timeout=0.05)

    def on_message_received(self, msg: can.Message) -> None:
        """Listener side (called by the Notifier's thread)."""
        self.frames += 1
        self.by_id[msg.arbitration_id] += 1
        self._logger.on_message_received(msg)

    def write(self, msg: can.Message, is_rx: bool | None = None) -> None:
        """Log one frame (stamped with the wall clock if it has no timestamp)."""
        if not msg.timestamp or is_rx is not None:
            msg = can.Message(
                timestamp=msg.timestamp or time.time(),
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                channel=msg.channel,
                dlc=msg.dlc,
                data=msg.data,
                is_rx=msg.is_rx if is_rx is None else is_rx,
            )
        self.on_message_received(msg)

    def stop(self) -> None:
        """Detach and close the file (everything written is flushed); idempotent."""
        own, self._own_notifier = self._own_notifier, None
        if own is not None:
            own.stop(NOTIFIER_STOP_S)  # joins its thread, then calls this stop() again as its listener
        notifier, self._notifier = self._notifier, None
        if notifier is not None and not notifier.stopped:  # a stopping Notifier is iterating its listeners
            notifier.remove_listener(self)
        if not self._stopped:
            self._stopped = True
            self._logger.stop()

    def __enter__(self) -> TraceRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def record(source: can.BusABC | can.Notifier | None, path: str | Path) -> TraceRecorder:
    """Start recording ``source`` (a bus, a running Notifier, or None = feed it yourself) into ``path``."""
    return TraceRecorder(path, source)


@dataclass(frozen=True)
class TraceRecord:
    """One decoded frame of a trace."""

    timestamp: float
    arbitration_id: int
    is_extended_id: bool
    data: bytes
    name: str | None  #: DBC message name, None for an id the DBC does not know
    signals: dict[str, object]  #: decoded signals (choices as names), empty when undecodable
    e2e: str | None  #: E2E status of a protected message, None otherwise
    kind: str = "data"  #: one of ``FRAME_KINDS``: a classic data frame, or an error / remote / CAN FD frame

    def format(self) -> str:
        """One line: time, id, name, E2E status, signals (like ``cantools decode``)."""
        ident = f"{self.arbitration_id:08X}" if self.is_extended_id else f"{self.arbitration_id:03X}"
        units = signal_units(self.name) if self.name else {}
        sig = " ".join(_show(k, v, units.get(k)) for k, v in self.signals.items())
        if self.kind != "data":
            what = f"{self.kind.upper()} frame"
            return f"{self.timestamp:.6f}  {ident:>8}  {what:<13}  {'-':<14}  data={self.data.hex().upper()}"
        if self.name is None:
            sig = f"data={self.data.hex().upper()}"
        return f"{self.timestamp:.6f}  {ident:>8}  {self.name or '?':<13}  {self.e2e or '-':<14}  {sig}"


@functools.cache
def signal_units(message_name: str) -> dict[str, str]:
    """Signal -> DBC unit (``m/s``, ``deg``, ...) of a message; signals without a unit are left out."""
    msg = load_db().get_message_by_name(message_name)
    return {s.name: s.unit for s in msg.signals if s.unit}


def _show(name: str, value: object, unit: str | None) -> str:
    text = f"{value:.6g}" if isinstance(value, float) else str(value)
    return f"{name}={text} {unit}" if unit and unit != "count" else f"{name}={text}"


#: what a trace frame can be besides a classic data frame (the DBC describes data frames only)
FRAME_KINDS = ("data", "error", "remote", "fd")


def frame_kind(msg: can.Message) -> str:
    """``error``, ``remote``, ``fd`` or ``data`` (in that order of precedence)."""
    if msg.is_error_frame:
        return "error"
    if msg.is_remote_frame:
        return "remote"
    return "fd" if msg.is_fd else "data"


def decode_messages(messages: Iterable[can.Message]) -> Iterator[TraceRecord]:
    """Decode frames with the DBC and E2E-check the protected ones in order."""
    db = load_db()
    e2e = E2EReceiver()
    for msg in messages:
        data = bytes(msg.data)
        kind = frame_kind(msg)
        if kind != "data":  # shown and counted, never decoded with the classic-CAN DBC or E2E-checked
            yield TraceRecord(msg.timestamp, msg.arbitration_id, msg.is_extended_id, data, None, {}, None, kind)
            continue
        try:
            dbc_msg = db.get_message_by_frame_id(msg.arbitration_id) if not msg.is_extended_id else None
        except KeyError:
            dbc_msg = None
        if dbc_msg is None:
            yield TraceRecord(msg.timestamp, msg.arbitration_id, msg.is_extended_id, data, None, {}, None)
            continue
        status = None
        try:
            protected_data_id(dbc_msg.name)
        except ValueError:
            pass
        else:
            status = str(e2e.check(dbc_msg.name, data))
        try:
            decoded = dbc_msg.decode(data, decode_choices=True, allow_truncated=True, allow_excess=True)
            assert isinstance(decoded, dict)  # decode_choices on a plain (non-multiplexed container) message
            signals: dict[str, object] = {
                str(k): (str(v) if not isinstance(v, int | float) else v) for k, v in decoded.items()
            }
        except (cantools.database.DecodeError, ValueError):  # shown raw, not fatal
            signals = {"data": data.hex().upper()}
        yield TraceRecord(msg.timestamp, msg.arbitration_id, msg.is_extended_id, data, dbc_msg.name, signals, status)


def decode_trace(
    path: str | Path, filters: Sequence[CanFilter] = (), on_progress: ProgressCallback | None = None
) -> Iterator[TraceRecord]:
    """Decoded records of the frames of the trace at ``path`` that pass ``filters`` (:mod:`bus.id_filter`;
    none: every frame). E2E is checked on the frames kept, in order."""
    return decode_messages(filter_messages(read_trace(path, on_progress=on_progress), filters))


__all__ = [
    "DEFAULT_TRACE_SUFFIX",
    "FRAME_KINDS",
    "MAX_TRACE_LINE_CHARS",
    "NOTIFIER_STOP_S",
    "TRACE_SUFFIXES",
    "TraceError",
    "TraceRecord",
    "TraceRecorder",
    "decode_messages",
    "decode_trace",
    "frame_kind",
    "read_trace",
    "record",
]
