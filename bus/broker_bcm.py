"""BCM mode (upstream's ``state_bcm.c``): one client's broadcast-manager jobs, as the kernel's CAN_BCM runs them.

The default mode after ``open``. Besides its jobs a BCM client may ``send`` and
``senderror`` (:func:`bus.broker_raw.send_command`); it receives only what it
subscribed to, in BCM format ``< frame ID SEC.USEC D0 D1  >``, and its jobs end
when it leaves BCM mode or goes.

Transmission (``add`` = TX_SETUP with SETTIMER|STARTTIMER, ``update`` = TX_SETUP
without timer flags, ``delete`` = TX_DELETE): a job with a non-zero interval
sends its frame every interval, the first one interval after ``add`` (no
TX_ANNOUNCE); interval 0 never sends. ``update`` replaces the data, timers
untouched; ``update`` of an unknown id makes a job that never sends (the
kernel's behaviour).

Reception (``subscribe`` = RX_SETUP|RX_FILTER_ID, ``filter`` = RX_SETUP with a
content mask, ``unsubscribe`` = RX_DELETE): a subscription passes every frame
of its id; a filter passes the first frame and then each frame whose masked
data differs from the last one received. A non-zero interval throttles: after
a notification, further ones wait until the interval has passed and then the
latest pending frame is sent (the kernel's ``bcm_rx_thr_handler``). One job
per (id, standard/extended); a new ``add``/``filter`` replaces the old, timer
included (the old one's timer is void: no pile-up however often an id is re-added).
``muxfilter`` is not implemented (answered ``< error unknown command >``).
All times are the broker's monotonic clock; the caller passes ``now``.

Bounds: at most ``BCM_MAX_JOBS`` jobs per client, transmit and receive
together; a job beyond them is refused with ``< error too many bcm jobs >`` and
the session goes on (replacing, updating or deleting a job always works). The
timer heap holds at most about two entries per job (void ones are swept). A
cyclic frame goes through the channel's transmit limit (``--bitrate``): made
while the client's transmit queue is full (for timers: one frame short of it),
it is dropped and counted, as the kernel's BCM loses a frame on a full device
queue.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import ClassVar

from bus.broker_core import Action, Client, Delivery, Mode, Wire
from bus.broker_limits import BCM_MAX_JOBS, CapError
from bus.broker_protocol import CommandError, Frame, format_bcm_frame, parse_frame_args, parse_id, parse_interval
from bus.broker_raw import send_command

_Key = tuple[int, bool]
TOO_MANY_JOBS = b"< error too many bcm jobs >"
_TIMER_SLACK = 64  #: void timer entries tolerated beyond one per job before the heap is swept


@dataclass(slots=True)
class _TxJob:
    frame: Frame
    interval: float
    timer: int = 0  #: the sequence number of its live timer entry (0: none)


@dataclass(slots=True)
class _RxOp:
    interval: float
    mask: bytes | None  #: None = subscribe (RX_FILTER_ID)
    last: bytes | None = None  #: data of the last frame received (content filter)
    throttle_until: float = 0.0
    pending: tuple[Frame, float] | None = None  #: (frame, timestamp) waiting for the throttle
    timer: int = 0  #: the sequence number of its live timer entry (0: none)


@dataclass
class BcmJobs:
    """All BCM jobs of one client; a timer entry ``(at, seq, is_tx, key)`` is live while its job's ``timer`` is seq."""

    tx: dict[_Key, _TxJob] = field(default_factory=dict)
    rx: dict[_Key, _RxOp] = field(default_factory=dict)
    _timers: list[tuple[float, int, bool, _Key]] = field(default_factory=list)
    _seq: int = 0

    # --- commands (tokens after the command word) ----------------------------------
    def command(self, cmd: bytes, args: list[bytes], now: float) -> bool:
        """Run one BCM command; False if ``cmd`` is not one. CommandError if malformed, CapError over the cap."""
        if cmd == b"add":
            if len(args) < 4:
                raise CommandError("malformed add")
            interval, frame = parse_interval(args[:2]), parse_frame_args(args[2:], "add")
            key = (frame.can_id, frame.extended)
            self._room(self.tx, key)
            job = self.tx[key] = _TxJob(frame, interval)  # the old job's timer, if any, is void now
            if interval > 0:
                job.timer = self._timer(now + interval, True, key)
        elif cmd == b"update":
            frame = parse_frame_args(args, "update")
            key = (frame.can_id, frame.extended)
            if key in self.tx:
                self.tx[key].frame = frame
            else:
                self._room(self.tx, key)
                self.tx[key] = _TxJob(frame, 0.0)
        elif cmd == b"delete":
            self.tx.pop(self._one_id(args, "delete"), None)
        elif cmd == b"subscribe":
            if len(args) != 3:
                raise CommandError("malformed subscribe")
            interval, key = parse_interval(args[:2]), parse_id(args[2])
            self._room(self.rx, key)
            self.rx[key] = _RxOp(interval, None)
        elif cmd == b"filter":
            if len(args) < 4:
                raise CommandError("malformed filter")
            interval, mask = parse_interval(args[:2]), parse_frame_args(args[2:], "filter")
            key = (mask.can_id, mask.extended)
            self._room(self.rx, key)
            self.rx[key] = _RxOp(interval, mask.data.ljust(8, b"\0"))
        elif cmd == b"unsubscribe":
            self.rx.pop(self._one_id(args, "unsubscribe"), None)
        else:
            return False
        return True

    def __len__(self) -> int:
        """Jobs held, transmit and receive."""
        return len(self.tx) + len(self.rx)

    def _room(self, table: dict[_Key, _TxJob] | dict[_Key, _RxOp], key: _Key) -> None:
        if key not in table and len(self) >= BCM_MAX_JOBS:
            raise CapError(TOO_MANY_JOBS)

    @staticmethod
    def _one_id(args: list[bytes], what: str) -> _Key:
        if len(args) != 1:
            raise CommandError(f"malformed {what}")
        return parse_id(args[0])

    # --- reception -------------------------------------------------------------------
    def on_frame(self, frame: Frame, timestamp: float, now: float) -> tuple[Frame, float] | None:
        """A frame from the bus; returns what to send to the client now, if anything."""
        if frame.error:
            return None
        key = (frame.can_id, frame.extended)
        op = self.rx.get(key)
        if op is None:
            return None
        if op.mask is not None:
            data8 = frame.data.ljust(8, b"\0")
            if op.last is not None and all((a & m) == (b & m) for a, b, m in zip(data8, op.last, op.mask, strict=True)):
                return None
            op.last = data8
        if op.interval <= 0:
            return frame, timestamp
        if now < op.throttle_until:
            if op.pending is None:
                op.timer = self._timer(op.throttle_until, False, key)
            op.pending = (frame, timestamp)
            return None
        op.throttle_until = now + op.interval
        return frame, timestamp

    # --- timers ----------------------------------------------------------------------
    def _timer(self, at: float, is_tx: bool, key: _Key) -> int:
        """A timer entry; returns its sequence number (the job's ``timer``). Sweeps void entries when they pile up."""
        self._seq += 1
        heapq.heappush(self._timers, (at, self._seq, is_tx, key))
        if len(self._timers) > 2 * len(self) + _TIMER_SLACK:
            self._timers = [e for e in self._timers if self._live(e)]
            self._timers.append((at, self._seq, is_tx, key))  # the new one: its job learns its number on return
            heapq.heapify(self._timers)
        return self._seq

    def _live(self, entry: tuple[float, int, bool, _Key]) -> bool:
        _, seq, is_tx, key = entry
        job = (self.tx if is_tx else self.rx).get(key)
        return job is not None and job.timer == seq

    def timer_entries(self) -> int:
        """Timer entries held, live and void (at most about two per job)."""
        return len(self._timers)

    def next_deadline(self) -> float | None:
        return self._timers[0][0] if self._timers else None

    def due(self, now: float) -> tuple[list[Frame], list[tuple[Frame, float]]]:
        """(frames the tx jobs send now, throttled notifications released now)."""
        sends: list[Frame] = []
        notes: list[tuple[Frame, float]] = []
        while self._timers and self._timers[0][0] <= now:
            entry = heapq.heappop(self._timers)
            if not self._live(entry):
                continue
            at, _, is_tx, key = entry
            if is_tx:
                job = self.tx[key]
                sends.append(job.frame)
                due = at + job.interval
                if due <= now:  # the loop fell behind: skip missed periods, no burst
                    due = now + job.interval
                job.timer = self._timer(due, True, key)
            else:
                op = self.rx[key]
                op.timer = 0
                if op.pending is None:
                    continue
                notes.append(op.pending)
                op.pending = None
                op.throttle_until = at + op.interval
        return sends, notes


class BcmMode(Mode):
    """A BCM client: its jobs, run on the broker's clock."""

    name: ClassVar[str] = "bcm"
    timed: ClassVar[bool] = True

    def __init__(self) -> None:
        self.jobs = BcmJobs()

    def command(self, c: Client, cmd: bytes, args: list[bytes], now: float) -> Action | None:
        act = send_command(cmd, args)
        if act is not None:
            return act
        try:
            return Action() if self.jobs.command(cmd, args, now) else None
        except CapError as exc:
            return Action(reply=exc.reply, refused=True)

    def on_frame(self, c: Client, d: Delivery, now: float, wire: Wire) -> None:
        if self.jobs.on_frame(d.frame, d.timestamp, now) is not None:
            f = d.frame
            wire.push(c, format_bcm_frame(f.can_id, f.extended, f.data, d.timestamp))

    def deadline(self) -> float | None:
        return self.jobs.next_deadline()

    def run(self, c: Client, now: float, wire: Wire) -> None:
        if (d := self.jobs.next_deadline()) is not None and d <= now:
            sends, notes = self.jobs.due(now)
            for f in sends:
                wire.emit(c, f, now, timed=True)  # dropped and counted if its transmit queue is full (--bitrate)
            for f, ts in notes:
                wire.push(c, format_bcm_frame(f.can_id, f.extended, f.data, ts))


__all__ = ["TOO_MANY_JOBS", "BcmJobs", "BcmMode"]
