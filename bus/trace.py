"""Bus traces: recording every frame with python-can's Logger and decoding a trace with the DBC.

Formats by file extension, as python-can writes and reads them: candump
``.log`` (the default; ``cantools decode`` and ``can.player`` read it), Vector
``.asc`` and ``.blf``. :func:`record` attaches a Logger to a bus (through a
``can.Notifier``) or, with no bus, gives a recorder the caller feeds with
:meth:`TraceRecorder.write` -- for a loop that reads the bus itself, since a
Notifier would take its frames. A recorder on its own bus connection (a third
broker client, or another ``virtual`` bus on the channel) sees every frame the
others send. :func:`decode_trace` yields one :class:`TraceRecord` per frame:
time, id, DBC message name, decoded signals, E2E status (checked in trace order
with one receiver state per message).

Reading is streamed and bounded (:func:`read_trace`): text traces line by line, each line at most
``MAX_TRACE_LINE_CHARS`` characters; a last line cut short (a trace copied while it was being
written, a full disk) is reported as a warning and skipped, every earlier frame kept; anything
else unreadable (a bad line inside the trace, a garbage ``.blf``, non-UTF-8 text) is one
:class:`TraceError` line naming the file and line.
"""

from __future__ import annotations

import functools
import logging
import re
import struct
import time
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import cantools.database

from bus.dbc import load_db
from bus.e2e import E2EReceiver, protected_data_id
from firmware_model.errors import BadInputError

log = logging.getLogger(__name__)

DEFAULT_TRACE_SUFFIX = ".log"
TRACE_SUFFIXES = (".log", ".asc", ".blf")
MAX_TRACE_LINE_CHARS = 4096  #: a candump / ASC line is < 200 characters; longer ones are refused
#: one complete candump line: (time) channel id#data [R|T], data an even number of hex digits or R[dlc]
_CANDUMP_LINE = re.compile(
    r"^\s*\(\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]{3,8}#(#[0-9A-Fa-f])?(R\d*|([0-9A-Fa-f]{2})*)(\s+[RTrt])?\s*$"
)


class TraceError(BadInputError, ValueError):
    """A trace file that cannot be read; the message is one line naming the file (and line)."""


def _check_suffix(path: str | Path) -> Path:
    p = Path(path)
    if p.suffix.lower() not in TRACE_SUFFIXES:
        raise ValueError(f"trace {p}: unsupported extension {p.suffix!r} (use .log, .asc or .blf)")
    return p


class TraceRecorder(can.Listener):
    """A python-can Logger writing one trace file; fed by a Notifier or by :meth:`write`."""

    def __init__(self, path: str | Path, source: can.BusABC | can.Notifier | None = None) -> None:
        self.path = _check_suffix(path)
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
            own.stop()  # joins its thread, then calls this stop() again as its listener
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


class _BoundedLines:
    """A text file's lines for python-can's readers, each at most ``MAX_TRACE_LINE_CHARS``; an incomplete last
    line (no newline at the end of the file) that is not a whole frame is held back and reported."""

    def __init__(self, path: Path, candump: bool) -> None:
        self.path = path
        self._fh = open(path, encoding="utf-8", newline="")  # noqa: SIM115 - closed by close()
        self._candump = candump
        self.number = 0  #: lines read so far
        self.last = ""  #: the line read last (what a reader failed on)
        self.cut: str | None = None  #: the held-back last line's description
        self.incomplete_last = False  #: the line being parsed is the file's last and has no newline

    def __iter__(self) -> Iterator[str]:
        while True:
            try:
                line = self._fh.readline(MAX_TRACE_LINE_CHARS + 1)
            except UnicodeDecodeError as exc:
                raise TraceError(f"trace {self.path}: line {self.number + 1} is not UTF-8 text") from exc
            if not line:
                return
            self.number += 1
            self.last = line
            if len(line) > MAX_TRACE_LINE_CHARS:
                raise TraceError(
                    f"trace {self.path}: line {self.number} is longer than {MAX_TRACE_LINE_CHARS} characters"
                )
            self.incomplete_last = not line.endswith("\n")
            if self.incomplete_last and line.strip() and self._candump and not _CANDUMP_LINE.match(line):
                self.cut = f"line {self.number} ({line.strip()[:40]!r})"
                return
            yield line

    def close(self) -> None:
        self._fh.close()


def _warn_cut(message: str) -> None:
    log.warning("%s", message)


def read_trace(path: str | Path, on_cut: Callable[[str], None] = _warn_cut) -> Iterator[can.Message]:
    """The frames of a trace file, in file order, streamed. A last line cut short is skipped and reported to
    ``on_cut`` (default: a logged warning) with the earlier frames kept; any other unreadable content raises
    :class:`TraceError` (one line)."""
    p = _check_suffix(path)
    if not p.exists():
        raise FileNotFoundError(f"no such trace: {p}")
    if not p.is_file():
        raise TraceError(f"trace {p}: not a regular file")
    suffix = p.suffix.lower()
    if suffix == ".blf":
        yield from _read_blf(p)
        return
    lines = _BoundedLines(p, candump=suffix == ".log")
    reader: can.io.generic.MessageReader
    reader = can.CanutilsLogReader(lines) if suffix == ".log" else can.ASCReader(lines)  # type: ignore[arg-type]
    frames = 0
    try:
        it = iter(reader)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                break
            except (ValueError, IndexError, KeyError) as exc:
                if isinstance(exc, TraceError):
                    raise
                if lines.incomplete_last:
                    lines.cut = f"line {lines.number}"
                    break
                raise TraceError(f"trace {p}: line {lines.number} {_not_a_frame(suffix, lines.last)}") from exc
            frames += 1
            yield msg
    finally:
        reader.stop()
    if lines.cut is not None:
        on_cut(f"trace {p}: the last {lines.cut} is cut short: skipped, the {frames} frames before it kept")


#: what a frame line of each text format looks like, for the one line that says a line is not one
FRAME_LINE_FORMS = {
    ".log": "a candump -L line '(TIME) CHANNEL ID#DATA'",
    ".asc": "a Vector ASC frame line",
}


def _not_a_frame(suffix: str, line: str) -> str:
    """``is not ...: 'the line'``: the format's frame form and the offending line (shortened), never the reader's
    own exception (python-can's ``too many values to unpack``); a candump screen line (``candump`` without
    ``-L``, ``log2long``'s output) is named as such."""
    text = line.strip()
    shown = repr(text if len(text) <= 60 else text[:57] + "...")
    why = f"is not {FRAME_LINE_FORMS.get(suffix, 'a ' + suffix + ' frame')}: {shown}"
    if suffix == ".log" and _CANDUMP_SCREEN_LINE.match(text):
        why += " (candump's screen format, as log2long writes it; record with candump -L)"
    return why


#: ``can0  123   [2]  11 22``: candump's default output, and what can-utils' log2long turns a log into
_CANDUMP_SCREEN_LINE = re.compile(r"^(\(\S+\)\s+)?\S+\s+[0-9A-Fa-f]+\s+\[\d+\]")


def _read_blf(p: Path) -> Iterator[can.Message]:
    try:
        reader = can.BLFReader(str(p))
    except (can.io.blf.BLFParseError, struct.error, zlib.error, ValueError, EOFError) as exc:
        raise TraceError(f"trace {p}: not a BLF file ({exc})") from exc
    try:
        yield from reader
    except (can.io.blf.BLFParseError, struct.error, zlib.error, ValueError, EOFError) as exc:
        raise TraceError(f"trace {p}: damaged BLF data ({exc})") from exc
    finally:
        reader.stop()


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


def decode_messages(messages: Iterator[can.Message] | list[can.Message]) -> Iterator[TraceRecord]:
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


def decode_trace(path: str | Path) -> Iterator[TraceRecord]:
    """Decoded records of every frame of the trace at ``path``."""
    return decode_messages(read_trace(path))


__all__ = [
    "DEFAULT_TRACE_SUFFIX",
    "FRAME_KINDS",
    "MAX_TRACE_LINE_CHARS",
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
