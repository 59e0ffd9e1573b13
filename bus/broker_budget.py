"""The broker's memory budget: every client's output queue, shedding, writes, and which sockets the selector watches.

Every queued line is charged against ``memory_budget_bytes``; over it, the
slowest clients (lines queued and no byte written, for the longest time) are
shed until the total is 7/8 of the budget; a client over ``max_queue_bytes`` is
shed too. Shedding drops the client's backlog, oldest first (never a line half
written), and stalls it: frames for it are dropped and counted, at no cost,
until its socket is writable again, then it gets fresh frames. A client whose
unread replies exceed ``REPLY_BACKLOG_BYTES`` is not read until its queue is
empty (what a blocking ``send`` does to upstream's per-client process), nor is
a sender whose emulated bus queue is full. A write to one client that raises
(beyond the socket errors that drop it) goes to ``fault``: that client ends,
the others are written.
"""

from __future__ import annotations

import logging
import selectors
import socket
import time
from collections.abc import Callable

from bus.broker_core import BrokerCounters, Client
from bus.broker_limits import LINE_OVERHEAD_BYTES
from bus.broker_protocol import MAX_COMMAND_BYTES

log = logging.getLogger("bus.broker")

REPLY_BACKLOG_BYTES = 64 << 10  #: a client's unread replies beyond this: it is not read until its queue drains


class Outbox:
    """All clients' queued output under one budget; ``drop`` is the broker's way to end a client."""

    def __init__(
        self,
        clients: dict[socket.socket, Client],
        counters: BrokerCounters,
        drop: Callable[[Client, str], None],
        fault: Callable[[Client, Exception], None],
        *,
        max_queue_bytes: int,
        memory_budget_bytes: int,
    ) -> None:
        self.clients = clients
        self.counters = counters
        self.drop = drop
        self.fault = fault
        self.max_queue_bytes = max_queue_bytes
        self.memory_budget_bytes = memory_budget_bytes
        self.sel: selectors.BaseSelector | None = None  #: set when the broker binds
        self.queued = 0  #: bytes charged against the budget
        self.dirty: set[Client] = set()  #: clients with output to write
        self.recheck: set[Client] = set()  #: clients whose read pause may have ended

    def forget(self, c: Client) -> None:
        """A client is gone: its queue leaves the budget."""
        self.queued -= c.out.cost()
        self.dirty.discard(c)
        self.recheck.discard(c)

    def push(self, c: Client, line: bytes, reply: bool = False) -> None:
        """Queue one line for ``c`` (a frame line unless ``reply``)."""
        if not reply:
            self.counters.frames_out += 1
            if c.stalled:  # shed and its socket has not taken a byte since: new frames go too
                c.dropped += 1
                self.counters.dropped += 1
                return
        self.enqueue(c, line, reply)

    def enqueue(self, c: Client, line: bytes, reply: bool) -> None:
        """The hot path (a frame times every client): no counters but the peak, the bounds checked."""
        out = c.out
        if not out.lens:
            c.progress_at = time.monotonic()  # waiting from now on
        out.buf += line
        out.lens.append(len(line))
        cost = len(line) + LINE_OVERHEAD_BYTES
        self.queued += cost
        if reply:
            c.reply_cost += cost
        if not c.events & selectors.EVENT_WRITE:  # else the selector says when it can take more
            self.dirty.add(c)
        if len(out.buf) > self.max_queue_bytes:
            self.shed(c)
        if self.queued > self.memory_budget_bytes:
            self._over_budget(c)
        if self.queued > self.counters.peak_queued_bytes:
            self.counters.peak_queued_bytes = self.queued

    def _over_budget(self, c: Client) -> None:
        now = time.monotonic()
        for x in list(self.dirty):  # first hand what the kernel will take to the clients that read
            if x.raw_at <= now and x is not c:
                self._flush_guarded(x)  # a reset x is dropped here, maybe in the middle of a delivery
        target = self.memory_budget_bytes * 7 // 8
        while self.queued > target:  # the slowest: queued lines and no write for the longest time
            waiting = [x for x in self.clients.values() if len(x.out.lens) > 1]
            if not waiting:
                break
            self.shed(min(waiting, key=lambda x: x.progress_at))

    def shed(self, c: Client) -> None:
        """Drop the client's backlog, oldest first (all but a line being written), and stall it."""
        n, freed = c.out.drop_oldest(0)
        self.queued -= freed
        c.dropped += n
        self.counters.dropped += n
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
        self.set_events(c)

    def reply(self, c: Client, line: bytes) -> None:
        """A reply, written on its own if nothing is queued (python-can reads each handshake reply alone)."""
        if not c.out and c.raw_at == 0.0:
            try:
                n = c.sock.send(line)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                self.drop(c, f"send failed: {exc}")
                return
            if n == len(line):
                return
            line = line[n:]  # the rest is queued as a line of its own
        self.push(c, line, reply=True)
        if self.paused(c):
            self.set_events(c)

    @staticmethod
    def paused(c: Client) -> bool:
        """Not to be read now: too many unread replies, or its emulated bus queue is full."""
        if c.reply_cost > REPLY_BACKLOG_BYTES:
            return True
        bus = c.channel.bus if c.channel else None
        return bus is not None and bus.full(c)

    def set_events(self, c: Client) -> None:
        assert self.sel is not None
        # not read while paused, nor while it holds unparsed input beyond one partial command: input stays bounded
        readable = not self.paused(c) and len(c.inbuf) <= MAX_COMMAND_BYTES
        want = (selectors.EVENT_READ if readable else 0) | (selectors.EVENT_WRITE if c.out or c.stalled else 0)
        if want == c.events:
            return
        if c.events == 0:
            self.sel.register(c.sock, want, None)
        elif want == 0:
            self.sel.unregister(c.sock)
        else:
            self.sel.modify(c.sock, want, None)
        c.events = want

    def flush(self) -> None:
        """Write what every dirty client's socket takes (a raw client in its grace keeps its frames queued)."""
        if not self.dirty:
            return
        now = time.monotonic()
        for c in list(self.dirty):
            if c.raw_at > now:
                continue  # rawmode grace: keep queued
            c.raw_at = 0.0
            self.dirty.discard(c)
            self._flush_guarded(c)

    def _flush_guarded(self, c: Client) -> None:
        try:
            self.flush_one(c)
        except Exception as exc:  # that client's trouble alone
            self.fault(c, exc)

    def flush_one(self, c: Client) -> None:
        if c.sock not in self.clients:
            return
        if c.out:
            try:
                n = c.sock.send(c.out.buf)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                self.drop(c, f"send failed: {exc}")
                return
            if n:
                self.queued -= c.out.consumed(n)
                c.progress_at = time.monotonic()
            if not c.out and c.reply_cost:
                c.reply_cost = 0
                self.recheck.add(c)
        self.set_events(c)


__all__ = ["REPLY_BACKLOG_BYTES", "Outbox"]
