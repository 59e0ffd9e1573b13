"""Statistics of a bus trace: per-message rates and gaps, E2E errors, per-cycle latency, missing cycles.

The cycle view replays the receiver side: a :class:`bus.messages.SensorAssembler`
rebuilds the sensor sets in trace order (E2E-failed frames never count), each
valid MOTOR_CMD is matched to the set of the cycle it names, and the
sensor->command latency is the time from the frame that completed the set to
that command. ``missing_sensor_cycles`` counts gaps in the sequence of
assembled sets' cycle counters (16-bit, wrap-aware); ``unanswered_cycles`` sets
without a command; ``unsolicited_commands`` commands for no known set.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import can
from can.typechecking import CanFilter

from bus.dbc import MOTOR_FRAME, SENSOR_FRAMES, load_db
from bus.e2e import COUNTER_KEYS, E2EReceiver
from bus.id_filter import filter_messages
from bus.messages import MotorCommandReceiver, SensorAssembler
from bus.trace import FRAME_KINDS, frame_kind
from bus.trace_read import ProgressCallback, read_trace
from firmware_model.spec import CYCLE_COUNTER_MOD


def percentile(sorted_values: list[float], q: float) -> float | None:
    """The project's one percentile: nearest rank of an ascending list (None when empty).

    The value at 1-based rank ``ceil(q * n)`` (at least 1), so always a latency that was measured; not numpy's
    default linear interpolation between ranks. ``rover hil``'s ``latency_s``, ``rover trace stats`` and the
    benchmarks all report through this function, so one run's p50 / p99 mean the same in each.
    """
    if not sorted_values:
        return None
    rank = min(len(sorted_values), max(1, math.ceil(q * len(sorted_values) - 1e-9)))
    return sorted_values[rank - 1]


class _PerMessage:
    __slots__ = ("count", "first", "last", "max_gap")

    def __init__(self, t: float) -> None:
        self.count, self.first, self.last, self.max_gap = 0, t, t, 0.0

    def add(self, t: float) -> None:
        if self.count:
            self.max_gap = max(self.max_gap, t - self.last)
        self.count += 1
        self.last = t


def message_stats(messages: Iterable[can.Message]) -> dict[str, Any]:
    """Trace statistics of an iterable of frames (see the module docstring)."""
    db = load_db()
    names = {m.frame_id: m.name for m in db.messages}
    sensor_e2e, command_e2e = E2EReceiver(), E2EReceiver()
    other_e2e = E2EReceiver()
    assembler = SensorAssembler(sensor_e2e)
    commands = MotorCommandReceiver(command_e2e)
    per: dict[str, _PerMessage] = {}
    set_time: dict[int, float] = {}
    latencies: list[float] = []
    frames = unknown = unsolicited = unanswered = missing = sets = 0
    last_cycle: int | None = None
    t0 = t1 = None
    kinds = dict.fromkeys(FRAME_KINDS, 0)
    for msg in messages:
        t = float(msg.timestamp)
        t0 = t if t0 is None else t0
        t1 = t
        frames += 1
        kind = frame_kind(msg)
        kinds[kind] += 1
        if kind != "data":  # counted, kept out of the per-message and cycle views (the DBC has data frames only)
            continue
        name = None if msg.is_extended_id else names.get(msg.arbitration_id)
        if name is None:
            unknown += 1
            continue
        per.setdefault(name, _PerMessage(t)).add(t)
        if name in SENSOR_FRAMES:
            done = assembler.feed(msg)
            if done is not None:
                cycle = done[0]
                sets += 1
                if last_cycle is not None:
                    d = (cycle - last_cycle) % CYCLE_COUNTER_MOD
                    if 1 < d < CYCLE_COUNTER_MOD // 2:
                        missing += d - 1
                last_cycle = cycle
                if cycle in set_time:
                    unanswered += 1
                set_time[cycle] = t
        elif name == MOTOR_FRAME:
            cmd = commands.feed(msg)
            if cmd is not None:
                ts = set_time.pop(cmd.cycle, None)
                if ts is None:
                    unsolicited += 1
                else:
                    latencies.append(t - ts)
        elif name in ("ECU_STATUS", "ECU_FAULTS"):
            other_e2e.check(name, bytes(msg.data))
    unanswered += len(set_time)
    latencies.sort()
    e2e_by_name: dict[str, dict[str, int]] = {}
    for rx in (sensor_e2e, command_e2e, other_e2e):
        e2e_by_name.update(rx.counters)
    out_messages = {}
    for name, pm in sorted(per.items()):
        span = pm.last - pm.first
        out_messages[name] = {
            "id": f"0x{db.get_message_by_name(name).frame_id:03X}",
            "count": pm.count,
            "rate_hz": (pm.count - 1) / span if pm.count > 1 and span > 0 else None,
            "max_gap_s": pm.max_gap if pm.count > 1 else None,
            "e2e": e2e_by_name.get(name),
        }
    totals = dict.fromkeys(COUNTER_KEYS, 0)
    for cnt in e2e_by_name.values():
        for k, v in cnt.items():
            totals[k] += v
    return {
        "frames": frames,
        "duration_s": (t1 - t0) if t0 is not None and t1 is not None else 0.0,
        "unknown_frames": unknown,
        "frame_kinds": kinds,
        "messages": out_messages,
        "e2e": totals,
        "cycles": {
            "sensor_sets": sets,
            "incomplete_sets": assembler.assembly["incomplete_sets"],
            "commands": len(latencies) + unsolicited,
            "missing_sensor_cycles": missing,
            "unanswered_cycles": unanswered,
            "unsolicited_commands": unsolicited,
            "latency_s": {
                "count": len(latencies),
                "p50": percentile(latencies, 0.50),
                "p99": percentile(latencies, 0.99),
                "max": latencies[-1] if latencies else None,
            },
        },
    }


def trace_stats(
    path: str | Path, filters: Sequence[CanFilter] = (), on_progress: ProgressCallback | None = None
) -> dict[str, Any]:
    """:func:`message_stats` of the frames of the trace file at ``path`` that pass ``filters``
    (:mod:`bus.id_filter`; none: every frame), plus its name and ``frames_in_file`` (every frame, kept or not);
    ``on_progress`` as :func:`bus.trace_read.read_trace`."""
    read = 0

    def counted() -> Iterator[can.Message]:
        nonlocal read
        for msg in read_trace(path, on_progress=on_progress):
            read += 1
            yield msg

    out = message_stats(filter_messages(counted(), filters))
    out["frames_in_file"] = read  #: every frame of the file; ``frames`` are those the filters kept
    out["file"] = str(path)
    return out


__all__ = ["message_stats", "percentile", "trace_stats"]
