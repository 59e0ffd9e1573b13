"""The broker's output side: delivery of frames (bus emulation, per mode), queues under the memory budget, writes.

Mixed into :class:`bus.broker.Broker` (it uses the broker's client table,
selector and stats). Every queued line is charged against
``memory_budget_bytes``; over it, the slowest clients (lines queued and no byte
written, for the longest time) are shed until the total is 7/8 of the budget;
a client over ``max_queue_bytes`` is shed too. Shedding drops the client's
backlog, oldest first (never a line half written), and stalls it: frames for
it are dropped and counted, at no cost, until its socket is writable again,
then it gets fresh frames. A client whose unread replies exceed
``REPLY_BACKLOG_BYTES`` is not read until its queue is empty (what a blocking
``send`` does to upstream's per-client process).
Delivery: raw clients get every frame (``< frame >`` / ``< error >``), BCM clients
what their jobs pass, ISO-TP clients feed their channel; never the sender.
"""

from __future__ import annotations

import logging
import selectors
import socket
import time
from typing import TYPE_CHECKING

from bus.broker_client import BCM, ISOTP, RAW, Client
from bus.broker_limits import LINE_OVERHEAD_BYTES, BusEmulator
from bus.broker_protocol import MAX_COMMAND_BYTES, Frame, format_bcm_frame, format_error, format_frame, format_pdu

log = logging.getLogger("bus.broker")

REPLY_BACKLOG_BYTES = 64 << 10  #: a client's unread replies beyond this: it is not read until its queue drains


class OutputMixin:
    """Queues, budget and writes of :class:`bus.broker.Broker`."""

    max_queue_bytes: int
    memory_budget_bytes: int
    stats: dict[str, int]
    _clients: dict[socket.socket, Client]
    _dirty: set[Client]
    _recheck: set[Client]
    _buses: dict[str, BusEmulator]
    _sel: selectors.BaseSelector | None
    _queued: int
    _channels: dict[str, set[Client]]
    _chan_stats: dict[str, list[int]]

    if TYPE_CHECKING:

        def _drop(self, c: Client, why: str) -> None: ...

    def _emit(self, sender: Client, frame: Frame, now: float) -> None:
        """A frame from a client onto its channel: through the bus emulation if any, else at once."""
        assert sender.channel is not None
        self.stats["frames_in"] += 1
        bus = self._buses.get(sender.channel)
        if bus is None or frame.error:
            self._deliver(sender, sender.channel, frame, time.time())
            return
        bus.submit(sender, frame, now)
        if bus.full(sender):
            self._set_events(sender)

    def _deliver(self, sender: Client | None, channel: str, frame: Frame, timestamp: float) -> None:
        stats = self._chan_stats.setdefault(channel, [0, 0])
        stats[0] += len(frame.data)
        stats[1] += 1
        if frame.error:
            self.stats["error_frames"] += 1
        raw_line: bytes | None = None
        now = time.monotonic()
        stalled = pushed = 0
        for c in self._channels.get(channel, ()):
            if c is sender:
                continue
            if c.stalled:  # the cheap path: hundreds of clients that do not read cost a counter each
                c.dropped += 1
                stalled += 1
            elif c.mode == RAW:
                if raw_line is None:
                    raw_line = (
                        format_error(frame.can_id, timestamp)
                        if frame.error
                        else format_frame(frame.can_id, frame.extended, frame.data, timestamp)
                    )
                pushed += 1
                self._enqueue(c, raw_line, False)
            elif c.mode == BCM and c.bcm is not None:
                note = c.bcm.on_frame(frame, timestamp, now)
                if note is not None:
                    self._push(c, format_bcm_frame(frame.can_id, frame.extended, frame.data, timestamp))
            elif c.mode == ISOTP and c.isotp is not None and c.isotp.wants(frame):
                c.isotp.on_frame(frame)
                self._isotp_poll(c, now)
        if stalled:
            self.stats["dropped"] += stalled
        self.stats["frames_out"] += stalled + pushed

    def _isotp_poll(self, c: Client, now: float) -> None:
        assert c.isotp is not None
        frames, pdus = c.isotp.process()
        for f in frames:
            self._emit(c, f, now)
        for data, ts in pdus:
            self._push(c, format_pdu(data, ts))

    def _push(self, c: Client, line: bytes, reply: bool = False) -> None:
        """Queue one line for ``c`` (a frame line unless ``reply``)."""
        if not reply:
            self.stats["frames_out"] += 1
            if c.stalled:  # shed and its socket has not taken a byte since: new frames go too
                c.dropped += 1
                self.stats["dropped"] += 1
                return
        self._enqueue(c, line, reply)

    def _enqueue(self, c: Client, line: bytes, reply: bool) -> None:
        """The hot path (a frame times every client): no stats, the bounds checked."""
        out = c.out
        if not out.lens:
            c.progress_at = time.monotonic()  # waiting from now on
        out.buf += line
        out.lens.append(len(line))
        cost = len(line) + LINE_OVERHEAD_BYTES
        self._queued += cost
        if reply:
            c.reply_cost += cost
        if not c.events & selectors.EVENT_WRITE:  # else the selector says when it can take more
            self._dirty.add(c)
        if len(out.buf) > self.max_queue_bytes:
            self._shed(c)
        if self._queued > self.memory_budget_bytes:
            self._over_budget(c)
        if self._queued > self.stats["peak_queued_bytes"]:
            self.stats["peak_queued_bytes"] = self._queued

    def _over_budget(self, c: Client) -> None:
        now = time.monotonic()
        for x in list(self._dirty):  # first hand what the kernel will take to the clients that read
            if x.raw_at <= now and x is not c:
                self._flush_one(x)
        target = self.memory_budget_bytes * 7 // 8
        while self._queued > target:  # the slowest: queued lines and no write for the longest time
            waiting = [x for x in self._clients.values() if len(x.out.lens) > 1]
            if not waiting:
                break
            self._shed(min(waiting, key=lambda x: x.progress_at))

    def _shed(self, c: Client) -> None:
        """Drop the client's backlog, oldest first (all but a line being written), and stall it."""
        n, freed = c.out.drop_oldest(0)
        self._queued -= freed
        c.dropped += n
        self.stats["dropped"] += n
        if not c.stalled:
            c.stalled = True
            c.stalls += 1
            if c.stalls in (1, 10, 100) or c.stalls % 1000 == 0:
                log.warning(
                    "client %s is not reading: backlog dropped (%d lines dropped so far, stall %d)",
                    c.peer,
                    c.dropped,
                    c.stalls,
                )
        self._set_events(c)

    def _reply(self, c: Client, line: bytes) -> None:
        """A reply, written on its own if nothing is queued (python-can reads each handshake reply alone)."""
        if not c.out and c.raw_at == 0.0:
            try:
                n = c.sock.send(line)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                self._drop(c, f"send failed: {exc}")
                return
            if n == len(line):
                return
            line = line[n:]  # the rest is queued as a line of its own
        self._push(c, line, reply=True)
        if self._paused(c):
            self._set_events(c)

    def _paused(self, c: Client) -> bool:
        if c.reply_cost > REPLY_BACKLOG_BYTES:
            return True
        bus = self._buses.get(c.channel) if c.channel else None
        return bus is not None and bus.full(c)

    def _set_events(self, c: Client) -> None:
        assert self._sel is not None
        # not read while paused, nor while it holds unparsed input beyond one partial command: input stays bounded
        readable = not self._paused(c) and len(c.inbuf) <= MAX_COMMAND_BYTES
        want = (selectors.EVENT_READ if readable else 0) | (selectors.EVENT_WRITE if c.out or c.stalled else 0)
        if want == c.events:
            return
        if c.events == 0:
            self._sel.register(c.sock, want, None)
        elif want == 0:
            self._sel.unregister(c.sock)
        else:
            self._sel.modify(c.sock, want, None)
        c.events = want

    def _flush(self) -> None:
        if not self._dirty:
            return
        now = time.monotonic()
        for c in list(self._dirty):
            if c.raw_at > now:
                continue  # rawmode grace: keep queued
            c.raw_at = 0.0
            self._dirty.discard(c)
            self._flush_one(c)

    def _flush_one(self, c: Client) -> None:
        if c.sock not in self._clients:
            return
        if c.out:
            try:
                n = c.sock.send(c.out.buf)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                self._drop(c, f"send failed: {exc}")
                return
            if n:
                self._queued -= c.out.consumed(n)
                c.progress_at = time.monotonic()
            if not c.out and c.reply_cost:
                c.reply_cost = 0
                self._recheck.add(c)
        self._set_events(c)


__all__ = ["REPLY_BACKLOG_BYTES", "OutputMixin"]
