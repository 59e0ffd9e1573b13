"""Reading a trace file in any format of :mod:`bus.trace_formats`: streamed, bounded, one line per problem.

Every frame is parsed by python-can's reader for the suffix (``can.LogReader``'s own table,
``can.io.player.MESSAGE_READERS``); nothing here parses a trace format itself. The binary formats (``.blf``,
``.db``, ``.mf4``) go through ``can.LogReader`` as they are. The text formats (``.log``, ``.asc``, ``.csv``,
``.trc``, and gzip-compressed) are handed to the same reader classes through :class:`_BoundedLines` rather
than by file name, because ``can.LogReader`` alone loses what the project needs of a damaged trace: each line
is at most ``MAX_TRACE_LINE_CHARS`` characters (python-can would read a 1 GB line whole); a last line cut
short (a trace copied while it was being written, a full disk, a gzip stream that ends early) is reported as a
warning and skipped with every earlier frame kept (python-can raises, or for candump yields a wrong frame); and
anything else unreadable (a bad line inside the trace, a garbage ``.blf`` / ``.db`` / ``.mf4``, non-UTF-8
text) is one :class:`~bus.trace_formats.TraceError` line naming the file and line.

Progress: ``on_progress(done, total)`` gets the bytes of the file read so far (of the compressed file for a
``.gz``) every ``PROGRESS_EVERY_FRAMES`` frames and once at the end.
"""

from __future__ import annotations

import contextlib
import gc
import gzip
import io
import logging
import re
import sqlite3
import struct
import sys
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import can
from can.io.player import MESSAGE_READERS

from bus.trace_formats import TEXT_TRACE_FORMATS, TraceError, base_format, is_gzip, trace_format

log = logging.getLogger(__name__)

MAX_TRACE_LINE_CHARS = 4096  #: a candump / ASC / CSV / TRC line is < 200 characters; longer ones are refused
PROGRESS_EVERY_FRAMES = 4096  #: how often ``on_progress`` hears of the position
#: one complete candump line: (time) channel id#data [R|T], data an even number of hex digits or R[dlc]
_CANDUMP_LINE = re.compile(
    r"^\s*\(\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]{3,8}#(#[0-9A-Fa-f])?(R\d*|([0-9A-Fa-f]{2})*)(\s+[RTrt])?\s*$"
)
#: what python-can's binary readers raise on a damaged file (asammdf's own exception besides)
_BINARY_ERRORS: tuple[type[BaseException], ...] = (
    can.io.blf.BLFParseError,
    struct.error,
    zlib.error,
    ValueError,
    EOFError,
    KeyError,
    IndexError,
    OSError,
    sqlite3.DatabaseError,
)
try:
    from asammdf.blocks.utils import MdfException

    _BINARY_ERRORS += (MdfException,)
except ImportError:  # no [mf4] extra: .mf4 is refused before reading (bus.trace_formats)
    pass

ProgressCallback = Callable[[int, int], None]


class _BoundedLines:
    """A text trace's lines for python-can's readers (an iterator, as their ``file``), each at most
    ``MAX_TRACE_LINE_CHARS``; an incomplete last line (no newline at the end of the file) that is not a whole
    frame, or the end of a gzip stream cut short, is held back and reported."""

    def __init__(self, path: Path, raw: IO[bytes], gz: bool, candump: bool) -> None:
        self.path = path
        self.raw = raw  #: the file on disk (its position is the progress)
        stream: IO[bytes] = gzip.GzipFile(fileobj=raw, mode="rb") if gz else raw  # type: ignore[assignment]
        self._fh = io.TextIOWrapper(stream, encoding="utf-8", newline="")
        self._candump = candump
        self.number = 0  #: lines read so far
        self.cut: str | None = None  #: the held-back last line's description
        self.last = ""  #: the line read last (what a reader failed on)
        self.incomplete_last = False  #: the line being parsed is the file's last and has no newline

    def __iter__(self) -> _BoundedLines:
        return self

    def __next__(self) -> str:
        if self.cut is not None:
            raise StopIteration
        try:
            line = self._fh.readline(MAX_TRACE_LINE_CHARS + 1)
        except UnicodeDecodeError as exc:
            raise TraceError(f"trace {self.path}: line {self.number + 1} is not UTF-8 text") from exc
        except EOFError:  # gzip: the compressed stream ends before its end marker (a file copied while written)
            self.cut = f"line {self.number + 1} (the gzip stream ends early)"
            raise StopIteration from None
        except (gzip.BadGzipFile, zlib.error) as exc:
            raise TraceError(f"trace {self.path}: not a gzip file ({exc})") from exc
        if not line:
            raise StopIteration
        self.number += 1
        self.last = line
        if len(line) > MAX_TRACE_LINE_CHARS:
            raise TraceError(f"trace {self.path}: line {self.number} is longer than {MAX_TRACE_LINE_CHARS} characters")
        self.incomplete_last = not line.endswith("\n")
        if self.incomplete_last and line.strip() and self._candump and not _CANDUMP_LINE.match(line):
            self.cut = f"line {self.number} ({line.strip()[:40]!r})"
            raise StopIteration
        return line

    def readline(self) -> str:  # some readers ask for one line at a time
        return next(self, "")

    def close(self) -> None:
        self._fh.close()


def _warn_cut(message: str) -> None:
    log.warning("%s", message)


def read_trace(
    path: str | Path, on_cut: Callable[[str], None] = _warn_cut, on_progress: ProgressCallback | None = None
) -> Iterator[can.Message]:
    """The frames of a trace file, in file order, streamed. A last line cut short is skipped and reported to
    ``on_cut`` (default: a logged warning) with the earlier frames kept; any other unreadable content raises
    :class:`~bus.trace_formats.TraceError` (one line); ``on_progress`` as the module docstring says."""
    p = Path(path)
    suffix = trace_format(p)
    if not p.exists():
        raise FileNotFoundError(f"no such trace: {p}")
    if not p.is_file():
        raise TraceError(f"trace {p}: not a regular file")
    total = p.stat().st_size
    fmt = base_format(suffix)
    if fmt in TEXT_TRACE_FORMATS:
        source = _read_text(p, fmt, is_gzip(suffix), on_cut)
    else:
        source = _read_binary(p, fmt)
    position = next(source)  # the generators first yield their position function
    assert callable(position)
    for frames, msg in enumerate(source, 1):
        assert isinstance(msg, can.Message)
        if on_progress is not None and frames % PROGRESS_EVERY_FRAMES == 0:
            at = position()
            if at is not None:
                on_progress(min(at, total), total)
        yield msg
    if on_progress is not None:
        on_progress(total, total)


def _read_text(p: Path, fmt: str, gz: bool, on_cut: Callable[[str], None]) -> Iterator[Any]:
    raw = open(p, "rb")  # noqa: SIM115 - closed through the reader's stop()
    lines = _BoundedLines(p, raw, gz, candump=fmt == ".log")
    yield raw.tell
    reader = MESSAGE_READERS[fmt](lines)  # type: ignore[arg-type]  # a line iterator, as python-can iterates it
    frames = 0
    try:
        it = iter(reader)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                break
            except (ValueError, IndexError, KeyError, TypeError) as exc:
                if isinstance(exc, TraceError):
                    raise
                if lines.incomplete_last:
                    lines.cut = f"line {lines.number}"
                    break
                raise TraceError(f"trace {p}: line {lines.number} {_not_a_frame(fmt, lines.last)}") from exc
            frames += 1
            yield msg
    finally:
        reader.stop()
        raw.close()
    if lines.cut is not None:
        on_cut(f"trace {p}: the last {lines.cut} is cut short: skipped, the {frames} frames before it kept")


#: what a frame line of each text format looks like, for the one line that says a line is not one
FRAME_LINE_FORMS = {
    ".log": "a candump -L line '(TIME) CHANNEL ID#DATA'",
    ".asc": "a Vector ASC frame line",
}
#: ``can0  123   [2]  11 22``: candump's default output, and what can-utils' log2long turns a log into
_CANDUMP_SCREEN_LINE = re.compile(r"^(\(\S+\)\s+)?\S+\s+[0-9A-Fa-f]+\s+\[\d+\]")


def _not_a_frame(fmt: str, line: str) -> str:
    """``is not ...: 'the line'``: the format's frame form and the offending line (shortened), never the reader's
    own exception (python-can's ``too many values to unpack``); a candump screen line (``candump`` without
    ``-L``, ``log2long``'s output) is named as such."""
    text = line.strip()
    shown = repr(text if len(text) <= 60 else text[:57] + "...")
    why = f"is not {FRAME_LINE_FORMS.get(fmt, 'a ' + fmt + ' frame')}: {shown}"
    if fmt == ".log" and _CANDUMP_SCREEN_LINE.match(text):
        why += " (candump's screen format, as log2long writes it; record with candump -L)"
    return why


@contextlib.contextmanager
def _quiet_unraisable() -> Iterator[None]:
    """asammdf's half-built reader of a damaged ``.mf4`` complains from ``__del__`` (a traceback on stderr):
    collected here, said nowhere (the damage is our one line)."""
    saved = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        yield
    finally:
        gc.collect()
        sys.unraisablehook = saved


def _read_binary(p: Path, fmt: str) -> Iterator[Any]:
    what = {".blf": "BLF", ".db": "SQLite (python-can's .db)", ".mf4": "ASAM MDF 4 CAN bus logging"}[fmt]
    reader: can.io.generic.MessageReader
    with _quiet_unraisable():
        try:
            reader = can.LogReader(p)
        except _BINARY_ERRORS as exc:
            raise TraceError(f"trace {p}: not a {what} file ({_one_line(exc)})") from exc
    yield _position(reader, p)
    try:
        yield from reader
    except _BINARY_ERRORS as exc:
        raise TraceError(f"trace {p}: damaged {what} data ({_one_line(exc)})") from exc
    finally:
        reader.stop()


def _position(reader: can.io.generic.MessageReader, p: Path) -> Callable[[], int | None]:
    """Where a binary reader is in its file: the file's own position (BLF), or unknown (SQLite, read by
    query; MDF, read as a whole by asammdf): then only the end is reported."""
    fh = getattr(reader, "file", None)
    if fh is not None and hasattr(fh, "tell") and not isinstance(reader, can.SqliteReader):
        return fh.tell
    return lambda: None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:160] or type(exc).__name__


__all__ = ["MAX_TRACE_LINE_CHARS", "PROGRESS_EVERY_FRAMES", "ProgressCallback", "read_trace"]
