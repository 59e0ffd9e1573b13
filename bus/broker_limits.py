"""The broker's bounds: per-client caps, output queues, CAN bus emulation (bit rate, arbitration), accept back-off.

* The per-client caps on what a client's mode holds (``BCM_MAX_JOBS``,
  ``ISOTP_MAX_WAITING_PDUS``): a command beyond one is refused with
  :class:`CapError`'s ``< error ... >`` line and the session goes on. With them
  and the memory budget, :func:`rss_bound_bytes` is the broker's stated RSS bound.

* :class:`OutQueue` -- one client's pending output as a bytearray plus the
  length of every line in it, so the oldest whole lines can be dropped (never
  the line being written, which would corrupt the stream). The broker charges
  ``len(line) + LINE_OVERHEAD_BYTES`` per line against its global budget.
* :class:`BusEmulator` -- optional, one per channel: frames leave no faster than
  a classic CAN bus of the given bit rate carries them (nominal frame length
  without stuffing bits: 47 + 8*DLC bits standard, 67 + 8*DLC extended, 3 bits
  of interframe space included). Every sender has a short transmit queue; when
  the bus is free the lowest id among the senders' queue heads wins (CAN
  arbitration); equal ids go in the order the frames reached the head of their
  sender's queue. A sender whose queue is full is not read (TCP back-pressure).
  A mode's timers fill it only to one frame short (so they never stop the
  broker reading, and seeing, a client that hung up): a BCM frame beyond is
  dropped (the kernel's BCM on a full device queue), ISO-TP's frames wait.
* :class:`AcceptBackoff` -- after ``accept()`` fails (EMFILE, ENFILE, ENOBUFS,
  ENOMEM) the listener is ignored for a doubling delay, logged once per episode.
"""

from __future__ import annotations

import heapq
import itertools
from collections import deque
from collections.abc import Hashable

from bus.broker_protocol import Frame

LINE_OVERHEAD_BYTES = 8  #: what one queued line costs beyond its bytes (its length in a deque)
TX_QUEUE_FRAMES = 16  #: per sender, bus emulation only: frames waiting for the bus before reading stops
BITRATES = (125_000, 250_000, 500_000, 1_000_000)
BACKOFF_MIN_S = 0.05
BACKOFF_MAX_S = 1.0
BCM_MAX_JOBS = 256  #: per client, transmit and receive jobs together; one more: ``< error too many bcm jobs >``
#: per client, PDUs waiting behind the one being sent; one more: ``< error isotp transmit queue full >``
ISOTP_MAX_WAITING_PDUS = 4
#: one client's own state at the caps, measured (tests/test_bus_broker_memory.py) with margin: its input buffer,
#: its BCM jobs and timers or its ISO-TP channel with a full queue and a PDU's frames waiting for the bus
CLIENT_STATE_MAX_BYTES = 512 << 10
QUEUE_RSS_PER_BUDGET_BYTE = 3  #: RSS per byte of the memory budget, allocator overhead included (measured)


class CapError(Exception):
    """A command refused at a per-client cap; the client gets ``reply`` (an ``< error ... >`` line) and stays."""

    def __init__(self, reply: bytes) -> None:
        super().__init__(reply.decode("ascii"))
        self.reply = reply


def rss_bound_bytes(baseline_bytes: int, memory_budget_bytes: int, max_connections: int) -> int:
    """The broker's RSS bound: its idle RSS, the queues under the budget, every client's own state at the caps."""
    return baseline_bytes + QUEUE_RSS_PER_BUDGET_BYTE * memory_budget_bytes + max_connections * CLIENT_STATE_MAX_BYTES


class OutQueue:
    """Lines waiting for one client's socket."""

    __slots__ = ("buf", "head_sent", "lens")

    def __init__(self) -> None:
        self.buf = bytearray()
        self.lens: deque[int] = deque()
        self.head_sent = 0  #: bytes of the first line already written

    def __len__(self) -> int:
        return len(self.buf)

    def cost(self) -> int:
        """Bytes charged against the budget."""
        return len(self.buf) + LINE_OVERHEAD_BYTES * len(self.lens)

    def push(self, line: bytes) -> int:
        self.buf += line
        self.lens.append(len(line))
        return len(line) + LINE_OVERHEAD_BYTES

    def consumed(self, n: int) -> int:
        """``n`` bytes were written; returns the cost released."""
        del self.buf[:n]
        done = self.head_sent + n
        released = n
        lens = self.lens
        while lens and done >= lens[0]:
            done -= lens.popleft()
            released += LINE_OVERHEAD_BYTES
        self.head_sent = done
        return released

    def drop_oldest(self, target_cost: int) -> tuple[int, int]:
        """Drop whole lines from the front (after a partly written one) until cost <= target; (lines, cost freed)."""
        lens = self.lens
        keep = 1 if self.head_sent else 0
        start = lens[0] - self.head_sent if keep else 0
        cost, n, size = self.cost(), 0, 0
        while len(lens) > keep + n and cost > target_cost:
            k = lens[keep + n]
            size += k
            cost -= k + LINE_OVERHEAD_BYTES
            n += 1
        if n:
            del self.buf[start : start + size]
            first = lens.popleft() if keep else None
            for _ in range(n):
                lens.popleft()
            if first is not None:
                lens.appendleft(first)
        return n, size + n * LINE_OVERHEAD_BYTES


def frame_bits(frame: Frame) -> int:
    """Nominal bits on the wire (no stuffing), interframe space included."""
    return (67 if frame.extended else 47) + 8 * len(frame.data)


class BusEmulator:
    """One channel's bus: arbitration between senders' queue heads, frames timed by the bit rate."""

    def __init__(self, bitrate: int) -> None:
        if bitrate <= 0:
            raise ValueError("bitrate must be positive")
        self.bitrate = bitrate
        self.queues: dict[Hashable, deque[Frame]] = {}
        self._heads: list[tuple[int, int, int, Hashable]] = []  # (prio id, head order, 0, sender)
        self._order = itertools.count()
        self.busy_until = 0.0
        self.on_wire: tuple[Hashable, Frame] | None = None
        self.peak_queue_len = 0  #: the longest any sender's transmit queue has been

    def queue_len(self, sender: Hashable) -> int:
        q = self.queues.get(sender)
        return len(q) if q else 0

    def full(self, sender: Hashable) -> bool:
        return self.queue_len(sender) >= TX_QUEUE_FRAMES

    def room(self, sender: Hashable) -> int:
        """Frames the sender may still queue."""
        return max(0, TX_QUEUE_FRAMES - self.queue_len(sender))

    def submit(self, sender: Hashable, frame: Frame, now: float) -> None:
        q = self.queues.setdefault(sender, deque())
        q.append(frame)
        if len(q) > self.peak_queue_len:
            self.peak_queue_len = len(q)
        if len(q) == 1:
            self._push_head(sender, frame)
        if self.on_wire is None:
            self._start(max(now, self.busy_until))

    def forget(self, sender: Hashable) -> None:
        """A sender went away: its waiting frames go with it (a frame on the wire completes)."""
        self.queues.pop(sender, None)
        self._heads = [h for h in self._heads if h[3] != sender]
        heapq.heapify(self._heads)

    def next_event(self) -> float | None:
        return self.busy_until if self.on_wire is not None else None

    def complete(self, now: float) -> list[tuple[Hashable, Frame, float]]:
        """Frames whose transmission ended by ``now``: (sender, frame, end time), in bus order."""
        out = []
        while self.on_wire is not None and self.busy_until <= now:
            sender, frame = self.on_wire
            out.append((sender, frame, self.busy_until))
            self.on_wire = None
            self._start(self.busy_until)
        return out

    def _push_head(self, sender: Hashable, frame: Frame) -> None:
        # the 11-bit base id first; standard beats extended on the same base id (SRR/IDE recessive)
        if frame.extended:
            prio = ((frame.can_id >> 18) << 1 | 1) << 18 | (frame.can_id & 0x3FFFF)
        else:
            prio = (frame.can_id << 1) << 18
        heapq.heappush(self._heads, (prio, next(self._order), 0, sender))

    def _start(self, at: float) -> None:
        while self._heads:
            _, _, _, sender = heapq.heappop(self._heads)
            q = self.queues.get(sender)
            if not q:
                continue
            frame = q.popleft()
            if q:
                self._push_head(sender, q[0])
            else:
                del self.queues[sender]
            self.on_wire = (sender, frame)
            self.busy_until = at + frame_bits(frame) / self.bitrate
            return


class AcceptBackoff:
    """Doubling pause of the listener after accept() errors."""

    def __init__(self) -> None:
        self.delay = 0.0
        self.resume_at = 0.0
        self.episodes = 0
        self.errors = 0

    def failed(self, now: float) -> bool:
        """Record one failure; True if this starts an episode (log it)."""
        self.errors += 1
        first = self.delay == 0.0
        self.delay = BACKOFF_MIN_S if first else min(BACKOFF_MAX_S, self.delay * 2)
        self.resume_at = now + self.delay
        if first:
            self.episodes += 1
        return first

    def succeeded(self) -> None:
        self.delay = 0.0
        self.resume_at = 0.0


__all__ = [
    "BACKOFF_MAX_S",
    "BACKOFF_MIN_S",
    "BCM_MAX_JOBS",
    "BITRATES",
    "CLIENT_STATE_MAX_BYTES",
    "ISOTP_MAX_WAITING_PDUS",
    "LINE_OVERHEAD_BYTES",
    "QUEUE_RSS_PER_BUDGET_BYTE",
    "TX_QUEUE_FRAMES",
    "AcceptBackoff",
    "BusEmulator",
    "CapError",
    "OutQueue",
    "frame_bits",
    "rss_bound_bytes",
]
