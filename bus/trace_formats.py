"""Which trace formats the project records and reads: every one python-can both writes and reads back.

A trace's format is its file suffix, as for ``can.Logger`` / ``can.LogReader`` (python-can 4.x's own suffix
tables, ``can.io.logger.MESSAGE_WRITERS`` / ``can.io.player.MESSAGE_READERS``): candump ``.log`` (the default),
Vector ``.asc`` and ``.blf``, ``.csv``, SQLite ``.db``, ASAM MDF ``.mf4`` (python-can's ``[mf4]`` extra,
asammdf), PEAK ``.trc``, and the text ones gzip-compressed (``.log.gz``, ``.asc.gz``, ``.csv.gz``, ``.trc.gz``).
The same set is recorded (``rover trace record``, ``rover hil --trace``) and read (``rover trace
decode|stats|replay``), so every trace the project writes it can read again. Left out, each with its one line
(:func:`trace_format`): ``.txt`` (python-can's Printer writes it, no python-can reader reads it back), and
``.blf.gz`` / ``.db.gz`` / ``.mf4.gz`` (python-can cannot write them: ``.blf`` compresses itself, SQLite and
MDF need a seekable file).

What a format keeps is python-can's: ``.asc`` and ``.blf`` store times relative to the start of the
recording, ``.trc`` drops error, remote and CAN FD frames (python-can warns), ``.csv`` and ``.db`` lose the
CAN FD flag. The project's own traffic is classic CAN data frames, which every format keeps whole.
"""

from __future__ import annotations

from pathlib import Path

from bus import mf4_support
from firmware_model.errors import BadInputError

#: the plain formats, in the order the help lists them
PLAIN_TRACE_FORMATS = (".log", ".asc", ".blf", ".csv", ".db", ".mf4", ".trc")
#: the formats python-can writes (and reads) gzip-compressed: its text formats
GZIP_TRACE_FORMATS = (".log", ".asc", ".csv", ".trc")
GZIP_SUFFIX = ".gz"
#: every trace suffix the project records and reads
TRACE_SUFFIXES = PLAIN_TRACE_FORMATS + tuple(s + GZIP_SUFFIX for s in GZIP_TRACE_FORMATS)
DEFAULT_TRACE_SUFFIX = ".log"
#: the formats python-can reads as text (line by line; the rest are binary files)
TEXT_TRACE_FORMATS = (".log", ".asc", ".csv", ".trc")
MF4_FORMAT = ".mf4"
#: the help's short list of the formats
TRACE_FORMATS_HELP = ".log candump (default), .asc, .blf, .csv, .db, .mf4, .trc; .log/.asc/.csv/.trc also .gz"

_NOT_WRITABLE_GZIP = {
    ".blf": "python-can cannot write .blf gzip-compressed (BLF compresses itself: use .blf)",
    ".db": "python-can cannot write .db gzip-compressed (SQLite needs a seekable file: use .db)",
    ".mf4": "python-can cannot write .mf4 gzip-compressed (MDF needs a seekable file: use .mf4, it compresses)",
}


class TraceError(BadInputError, ValueError):
    """A trace file that cannot be read or written; the message is one line naming the file (and line)."""


def trace_suffix(path: str | Path) -> str:
    """The trace suffix of ``path``, lower case: ``.log``, or ``.log.gz`` for a compressed one."""
    p = Path(path)
    last = p.suffix.lower()
    if last == GZIP_SUFFIX:
        inner = Path(p.stem).suffix.lower()
        return inner + GZIP_SUFFIX if inner else last
    return last


def base_format(suffix: str) -> str:
    """The format of a trace suffix without its compression: ``.log.gz`` -> ``.log``."""
    return suffix.removesuffix(GZIP_SUFFIX) if suffix != GZIP_SUFFIX else suffix


def is_gzip(suffix: str) -> bool:
    return suffix.endswith(GZIP_SUFFIX) and suffix != GZIP_SUFFIX


def mf4_available() -> bool:
    """Whether python-can's ``.mf4`` reader and writer can run (they need asammdf: ``python-can[mf4]``)."""
    return mf4_support.available()


def trace_format(path: str | Path, what: str = "trace") -> str:
    """The trace suffix of ``path`` if the project records and reads it (:data:`TRACE_SUFFIXES`), else one
    :class:`TraceError` line (``{what} {path}: ...``, e.g. ``--trace run.txt: ...``) saying why and what to use."""
    suffix = trace_suffix(path)
    if suffix in TRACE_SUFFIXES:
        if base_format(suffix) == MF4_FORMAT:
            if not mf4_available():
                raise TraceError(
                    f"{what} {path}: .mf4 needs asammdf, python-can's [mf4] extra (pip install 'python-can[mf4]')"
                )
            mf4_support.load()
        return suffix
    if suffix in (".txt", ".txt.gz"):
        why = "python-can writes .txt (its Printer) but cannot read it back"
    elif is_gzip(suffix) and base_format(suffix) in _NOT_WRITABLE_GZIP:
        why = _NOT_WRITABLE_GZIP[base_format(suffix)]
    else:
        why = f"unsupported trace extension {suffix or 'none'!r}"
    raise TraceError(f"{what} {path}: {why}; use one of {', '.join(TRACE_SUFFIXES)}")


__all__ = [
    "DEFAULT_TRACE_SUFFIX",
    "GZIP_TRACE_FORMATS",
    "PLAIN_TRACE_FORMATS",
    "TEXT_TRACE_FORMATS",
    "TRACE_FORMATS_HELP",
    "TRACE_SUFFIXES",
    "TraceError",
    "base_format",
    "is_gzip",
    "mf4_available",
    "trace_format",
    "trace_suffix",
]
