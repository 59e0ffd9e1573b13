"""``rover trace record --bus SPEC FILE [--duration S] [--filter ID:MASK ...]``, and the options every
``rover trace`` command shares (``--filter``, progress on stderr).

``record`` opens any bus spec ``--bus`` takes (:func:`bus.spec.open_bus`, python-can's -i/-c/--bus-kwargs
too), hands the filters to python-can (``set_filters``: the kernel's or python-can's own filtering), and
writes every frame with python-can's Logger in the format FILE's suffix names (:mod:`bus.trace_formats`).
It stops after ``--duration`` seconds or at SIGINT / SIGTERM (the project's signal policy: exit 130); either
way the Logger is stopped first, so the file is complete and valid (a ``.blf``'s or ``.mf4``'s trailer
written, a ``.gz`` closed). Progress (frames recorded) on stderr unless ``-q``.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from typing import TYPE_CHECKING

from ga_host.cli.common import bus_arg, check_out_file
from ga_host.cli.flags import quiet_arg
from ga_host.cli.registry import Registry, UserError, print_json

if TYPE_CHECKING:
    import can
    from can.typechecking import CanFilter

    from bus.trace import TraceRecorder
    from ga_host.progress import CountProgress

MAX_DURATION_S = 7 * 24 * 3600.0  #: --duration's upper bound (a week)
RECORD_POLL_S = 0.2  #: how often the recorder's count is looked at while recording
NOTIFIER_TIMEOUT_S = 0.05  #: the reader thread's receive timeout (how soon it sees a stop)
RECORD_DESC = "rover trace record"


def filter_arg(p: argparse.ArgumentParser) -> None:
    """``--filter ID:MASK`` (repeatable), candump-style (:mod:`bus.id_filter`)."""
    from bus.id_filter import FILTER_HELP

    p.add_argument("--filter", action="append", metavar="ID:MASK", help=FILTER_HELP)


def parse_filter_args(args: argparse.Namespace) -> list[CanFilter]:
    """The ``--filter`` values as python-can filters (FilterError: one line, exit 2)."""
    from bus.id_filter import parse_filters

    return parse_filters(args.filter)


class _ProgressUntilDone:
    """A ``progress(done, total)`` callback on a :class:`ga_host.progress.PartsBar` that ends the bar when the
    work is complete (a trace reader's last call says ``total, total``)."""

    def __init__(self, desc: str, quiet: bool, unit: str) -> None:
        from ga_host.progress import PartsBar

        self._bar = PartsBar(desc, quiet, unit)

    def __call__(self, done: int, total: int) -> None:
        self._bar(done, total)
        if done >= total:
            self._bar.close()


def trace_progress(desc: str, quiet: bool, unit: str = "bytes") -> _ProgressUntilDone:
    """Progress of reading (bytes of the file) or replaying (frames) a trace on stderr: a bar
    (:class:`ga_host.progress.WorkProgress`) when stderr is a terminal; nothing with ``-q`` or in a log or pipe,
    where a trace command's stderr stays its one line of error or warning."""
    return _ProgressUntilDone(desc, quiet or not sys.stderr.isatty(), unit)


def _record(args: argparse.Namespace) -> int:
    import can

    from bus.trace import NOTIFIER_STOP_S, record
    from bus.trace_formats import trace_format
    from firmware_model.errors import Interrupted, signals_held
    from ga_host.cli.loop_common import open_node_bus
    from ga_host.progress import CountProgress

    filters = parse_filter_args(args)
    trace_format(args.file)  # TraceError: one line, exit 2, before anything is opened or created
    path = check_out_file(args.file, "FILE")
    if args.duration is not None and not 0 < args.duration <= MAX_DURATION_S:
        raise UserError(f"--duration {args.duration:g}: give seconds in (0, {MAX_DURATION_S:.0f}]")
    bus = open_node_bus(args.bus)  # BusSpecError: one line, exit 2
    rec: TraceRecorder | None = None
    notifier: can.Notifier | None = None
    bar = CountProgress(RECORD_DESC, "frames", quiet=args.quiet)
    interrupted = False
    t0 = time.monotonic()
    try:  # a signal at any point from here on still stops the reader thread and closes the file whole
        if filters:
            bus.set_filters(filters)
        with signals_held():  # both exist, or neither: a signal now is raised once they are held here
            rec = record(None, path)  # the Logger (the file), fed by the Notifier's thread
            notifier = can.Notifier(bus, [rec], timeout=NOTIFIER_TIMEOUT_S)
        if not args.quiet:
            until = f"for {args.duration:g} s" if args.duration is not None else "until Ctrl-C"
            print(f"{RECORD_DESC}: recording {bus.channel_info} to {path} {until}", file=sys.stderr, flush=True)
        _wait(rec, bar, args.duration)
    except Interrupted:
        interrupted = True
        raise
    finally:
        if notifier is not None:
            notifier.stop(NOTIFIER_STOP_S)  # joins its thread (a frame it took is written), stops the recorder
        bar.close()
        if rec is not None:
            rec.stop()  # the Logger closes the file whole, interrupted or not
            if not args.quiet:
                how = " (interrupted)" if interrupted else ""
                print(
                    f"{RECORD_DESC}: {rec.frames} frames in {time.monotonic() - t0:.1f} s to {path}{how}",
                    file=sys.stderr,
                )
        bus.shutdown()
    if args.json:
        print_json(
            {
                "file": str(path),
                "frames": rec.frames,
                "duration_s": time.monotonic() - t0,
                "filters": list(args.filter or ()),
            }
        )
    return 0


def _wait(rec: TraceRecorder, bar: CountProgress, duration: float | None) -> None:
    """Until ``duration`` seconds have passed (None: until a signal), the count shown as it grows."""
    deadline = None if duration is None else time.monotonic() + duration
    idle = threading.Event()  # never set: a bounded wait the signal handler interrupts
    while deadline is None or (left := deadline - time.monotonic()) > 0:
        idle.wait(RECORD_POLL_S if deadline is None else min(RECORD_POLL_S, left))
        bar.set(rec.frames)


def register_record(reg: Registry, group_help: str) -> None:
    """Add ``rover trace record``."""
    from bus.trace_formats import TRACE_FORMATS_HELP

    p = reg.command(
        "trace",
        "record",
        "record a bus to a trace file in any format python-can writes (by FILE's suffix)",
        _record,
        group_help=group_help,
    )
    bus_arg(p)
    p.add_argument("file", metavar="FILE", type=str, help=f"trace file to write ({TRACE_FORMATS_HELP})")
    p.add_argument(
        "--duration", type=float, metavar="S", help="stop after S seconds (default: at Ctrl-C / SIGINT / SIGTERM)"
    )
    filter_arg(p)
    quiet_arg(p)
    p.add_argument("--json", action="store_true", help="print one JSON object {file, frames, duration_s, filters}")


def trace_file_help(what: str = "trace file") -> str:
    """The FILE help of the reading commands: every format, and ``-`` for stdin."""
    from bus.trace_formats import TRACE_FORMATS_HELP

    return f"{what} ({TRACE_FORMATS_HELP}; - reads a candump log on stdin)"


__all__ = ["filter_arg", "parse_filter_args", "register_record", "trace_file_help", "trace_progress"]
