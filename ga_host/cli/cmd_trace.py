"""``rover trace decode|stats|replay|record``: a bus trace's decoded frames; its rates, gaps, E2E errors and
latencies; a fresh ECU re-run on its sensor frames; recording one (:mod:`ga_host.cli.trace_record`). Every
format python-can writes and reads (:mod:`bus.trace_formats`); ``--filter ID:MASK`` on decode, stats, record.

``rover trace replay FILE [--genome G] [--allow-faults]`` checks every recorded MOTOR_CMD (:mod:`hil.replay`); the
genome is the last UDS download the trace's ECU accepted (:mod:`hil.trace_genome`) unless ``--genome`` overrides
it; exit 1 on the first mismatch (the line says why), and exit 1 on a disturbed run (E2E and cycle-counter
findings, as ``rover hil`` judges) unless ``--allow-faults``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ga_host.cli.common import load_genome, trace_input
from ga_host.cli.flags import GENOME_HELP, flag, json_arg, quiet_arg
from ga_host.cli.registry import Registry, UserError, print_json
from ga_host.cli.trace_record import filter_arg, parse_filter_args, register_record, trace_file_help, trace_progress

GROUP_HELP = "bus traces in every python-can format: decode, statistics, replay, record"
EMPTY_TRACE = "empty trace (no frames)"  #: what `trace stats` and `trace replay` say of a trace without frames


def _unreadable(file: str, exc: Exception) -> UserError:
    """The one line of a trace that cannot be read: a TraceError names the file itself, other errors get it."""
    from bus.trace import TraceError

    return UserError(str(exc) if isinstance(exc, TraceError) else f"{file}: cannot read trace: {exc}")


def _motor_words(words: object) -> str:
    """A mismatch's motor words in words: ``speed_q15 S, steering_q15 T``; none; or the frame's bytes (hex)."""
    if words is None:
        return "no command"
    if isinstance(words, (list, tuple)) and len(words) == 2:
        return f"speed_q15 {words[0]}, steering_q15 {words[1]}"
    return f"bytes {words}"


def _decode(args: argparse.Namespace) -> int:
    from bus.dbc import load_db
    from bus.trace import decode_trace

    known = sorted(m.name for m in load_db().messages)
    wanted = set(args.name or ())
    unknown = sorted(wanted - set(known))
    if unknown:
        raise UserError(f"unknown message {unknown[0]!r} for --name; the DBC has {', '.join(known)}")
    filters = parse_filter_args(args)
    path = trace_input(args.file)
    frames = []
    try:
        for rec in decode_trace(path, filters):
            if wanted and rec.name not in wanted:
                continue
            if args.json:
                frames.append(
                    {
                        "time": rec.timestamp,
                        "id": rec.arbitration_id,
                        "extended": rec.is_extended_id,
                        "name": rec.name,
                        "e2e": rec.e2e,
                        "kind": rec.kind,
                        "signals": rec.signals,
                        "data": rec.data.hex(),
                    }
                )
            else:
                sys.stdout.write(rec.format() + "\n")
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    except (ValueError, OSError) as exc:
        raise _unreadable(args.file, exc) from exc
    if args.json:
        print_json({"file": args.file, "frames": frames})
    return 0


def _fmt(v: object, unit: str = "", scale: float = 1.0) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v * scale:.3f}{unit}"
    return f"{v}{unit}"


def _stats(args: argparse.Namespace) -> int:
    from bus.trace_stats import trace_stats

    filters = parse_filter_args(args)
    path = trace_input(args.file)
    try:
        st = trace_stats(path, filters, trace_progress("rover trace stats", args.quiet))
        st["file"] = args.file
    except (ValueError, OSError) as exc:
        raise _unreadable(args.file, exc) from exc
    if not st["frames_in_file"]:  # as `trace replay`: nothing to measure is bad input (a filter keeping none is not)
        raise UserError(f"{args.file}: {EMPTY_TRACE}")
    if args.json:
        print_json(st)
        return 0
    k = st["frame_kinds"]
    print(
        f"{st['file']}: {st['frames']} frames over {st['duration_s']:.3f} s: {k['data']} data "
        f"({st['unknown_frames']} of unknown ids), {k['error']} error, {k['remote']} remote, {k['fd']} CAN FD"
    )
    print(f"{'message':<14} {'id':>6} {'count':>8} {'rate Hz':>9} {'max gap ms':>11}  e2e errors")
    for name, m in st["messages"].items():
        e2e = m["e2e"]
        err = "-" if e2e is None else " ".join(f"{k}={v}" for k, v in e2e.items() if k != "ok" and v)
        print(
            f"{name:<14} {m['id']:>6} {m['count']:>8} {_fmt(m['rate_hz']):>9} "
            f"{_fmt(m['max_gap_s'], scale=1e3):>11}  {err or 'none'}"
        )
    c = st["cycles"]
    lat = c["latency_s"]
    print(
        f"cycles: {c['sensor_sets']} sensor sets, {c['commands']} commands, "
        f"{c['missing_sensor_cycles']} missing, {c['unanswered_cycles']} unanswered, "
        f"{c['incomplete_sets']} incomplete sets, {c['unsolicited_commands']} unsolicited commands"
    )
    print(
        f"sensor->command latency: p50 {_fmt(lat['p50'], ' ms', 1e3)}  p99 {_fmt(lat['p99'], ' ms', 1e3)}  "
        f"max {_fmt(lat['max'], ' ms', 1e3)}  (n={lat['count']})"
    )
    print("e2e totals: " + " ".join(f"{k}={v}" for k, v in st["e2e"].items()))
    return 0


def _replay(args: argparse.Namespace) -> int:
    from bus.trace import read_trace
    from firmware_model.errors import CheckFailedError
    from hil.replay import replay
    from hil.trace_genome import TraceGenomeError, trace_genome

    path = trace_input(args.file)
    try:
        frames = list(read_trace(path, on_progress=trace_progress("rover trace replay: reading", args.quiet)))
    except (ValueError, OSError) as exc:
        raise _unreadable(args.file, exc) from exc
    if not frames:
        raise UserError(f"{args.file}: {EMPTY_TRACE}")
    found = None
    try:
        found = trace_genome(frames, args.file)
    except TraceGenomeError:
        if args.genome is None:
            raise
    if args.genome is not None:
        genes = load_genome(args.genome, "rover trace replay")
        if found is not None and not np.array_equal(genes, found.genes_q14):
            print(
                f"rover trace replay: warning: --genome {args.genome} (CRC32 {_crc(genes):08X}) differs from the "
                f"genome the trace downloaded (CRC32 {found.image_crc:08X}); replaying --genome",
                file=sys.stderr,
            )
        source = args.genome
    else:
        assert found is not None
        genes = found.genes_q14
        source = f"the trace's download (CRC32 {found.image_crc:08X})"
        if found.refused:
            print(
                f"rover trace replay: note: a later download was refused ({found.refused[-1]}); replaying the "
                "accepted one",
                file=sys.stderr,
            )
        if not found.consistent:
            announced = "no ECU_STATUS" if found.announced_crc is None else f"ECU_STATUS {found.announced_crc:08X}"
            print(
                f"rover trace replay: warning: the ECU did not announce the downloaded genome ({announced})",
                file=sys.stderr,
            )
    rep = replay(frames, genes, progress=trace_progress("rover trace replay", args.quiet, "frames"))
    if args.json:
        print_json({**rep.as_dict(), "genome": source})
    else:
        print(f"genome: {source}")
        print(rep.summary())
    if rep.mismatches:
        m = rep.mismatches[0]
        raise CheckFailedError(
            f"trace replay: first mismatch at cycle {m['cycle']}: expected {_motor_words(m['expected'])}, "
            f"got {_motor_words(m['got'])}: {m['why']} ({len(rep.mismatches)} mismatches)"
        )
    if rep.commands_checked == 0:
        raise CheckFailedError("trace replay: no MOTOR_CMD frames to check")
    if rep.disturbances and not args.allow_faults:
        raise CheckFailedError(
            f"trace replay: the recorded run was disturbed: {'; '.join(rep.disturbances)} "
            "(--allow-faults accepts a disturbed run)"
        )
    return 0


def _crc(genes_q14: np.ndarray) -> int:
    from firmware_model import genome

    return genome.image_crc(genome.pack(genes_q14))


def register(reg: Registry) -> None:
    # replay first: the order `rover trace --help` lists them in
    p = reg.command(
        "trace", "replay", "re-run a fresh ECU on the recorded sensor frames; check every MOTOR_CMD", _replay
    )
    p.add_argument("file", metavar="FILE", help=trace_file_help())
    flag(
        p,
        "genome",
        help=f"replay this genome instead of the last download the ECU accepted in the trace: {GENOME_HELP}",
    )
    p.add_argument(
        "--allow-faults",
        action="store_true",
        help="exit 0 on a disturbed run whose commands all match (E2E failures, lost or repeated frames, "
        "cycle-counter gaps, SAFE_STOP; for fault-injection runs); without it a disturbed run exits 1",
    )
    quiet_arg(p)
    json_arg(p)
    p = reg.command(
        "trace",
        "decode",
        "one line per frame: time, id, message, E2E status, decoded signals",
        _decode,
        group_help=GROUP_HELP,
    )
    p.add_argument("file", metavar="FILE", help=trace_file_help())
    p.add_argument("--name", action="append", metavar="MESSAGE", help="only these DBC messages (repeatable)")
    filter_arg(p)
    json_arg(p, "print one JSON object {file, frames: [...]}")
    p = reg.command(
        "trace",
        "stats",
        "per message count/rate/max gap, E2E errors, per-cycle latency, missing cycles",
        _stats,
        group_help=GROUP_HELP,
    )
    p.add_argument("file", metavar="FILE", help=trace_file_help())
    filter_arg(p)
    quiet_arg(p)
    json_arg(p)
    register_record(reg, GROUP_HELP)
