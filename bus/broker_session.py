"""The broker's client sessions: reading and framing a client's commands, dispatching them, and how a client ends.

:class:`Sessions` holds every client (by socket), their queues under the budget
(:class:`~bus.broker_budget.Outbox`), the channels (:class:`~bus.broker_channels.Channels`)
and the clients whose mode has timers; the server (:mod:`bus.broker`) calls it for
each client's socket events, timers and deadlines.

One client's trouble is its own: every entry into one client's handling (its
bytes, its commands, its mode's timers and deadline, a frame delivered to it, a
write to its socket) is guarded, and an unexpected exception there ends that
client alone (:meth:`Sessions.fault`: ``< error internal error >``, one log line,
``client_faults`` counted), never the loop nor another client. A malformed
command is no fault: it is counted and logged (rate-limited) and the client
stays, as upstream; a refusal the client must hear (``CommandError.answer``)
gets ``< error REASON >``. After ``< rawmode >`` a client gets no frames until
``RAW_GRACE_S`` or its next command (python-can's handshake ``recv`` must see
``< ok >`` alone).
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import time

from bus.broker_budget import Outbox
from bus.broker_channels import Channels
from bus.broker_core import BrokerCounters, Client
from bus.broker_modes import dispatch
from bus.broker_nobus import NoBusMode
from bus.broker_protocol import MAX_COMMAND_BYTES, CommandError, format_error_reply
from bus.broker_raw import RawMode

log = logging.getLogger("bus.broker")

RAW_GRACE_S = 0.25  #: or until the client's next command (proof it has read the < ok >)
INTERNAL_ERROR = b"< error internal error >"  #: to a client whose handling raised, before it is closed
_RECV_BYTES = 1 << 16


class Sessions:
    """Every client's session; ``drop`` and ``fault`` are the only ways a client ends."""

    def __init__(
        self,
        counters: BrokerCounters,
        *,
        max_queue_bytes: int,
        memory_budget_bytes: int,
        bitrate: int | None,
        client_sndbuf_bytes: int,
    ) -> None:
        self.counters = counters
        self.client_sndbuf_bytes = client_sndbuf_bytes
        self.clients: dict[socket.socket, Client] = {}
        self.timed: set[Client] = set()  #: clients in a mode with timers (BCM, ISO-TP, control)
        self.out = Outbox(
            self.clients,
            counters,
            self.drop,
            self.fault,
            max_queue_bytes=max_queue_bytes,
            memory_budget_bytes=memory_budget_bytes,
        )
        self.channels = Channels(self.out, counters, bitrate, self.fault)

    # --- the loop's entries into one client (each guarded) ---------------------------
    def on_events(self, c: Client, events: int) -> None:
        """The selector says ``c``'s socket is readable and/or writable."""
        try:
            if events & selectors.EVENT_READ:
                self.read(c)
            if events & selectors.EVENT_WRITE and c.sock in self.clients:
                c.stalled = False
                self.out.dirty.add(c)
        except Exception as exc:  # that client's trouble alone
            self.fault(c, exc)

    def deadline(self, c: Client) -> float | None:
        """When ``c``'s timed mode must run next (None: not timed, gone, or its mode raised and it ended)."""
        try:
            return c.mode.deadline() if c.sock in self.clients else None
        except Exception as exc:  # that client's trouble alone
            self.fault(c, exc)
            return None

    def run_timers(self, c: Client, now: float) -> None:
        """Run ``c``'s mode timers if they are due."""
        if (d := self.deadline(c)) is not None and d <= now:
            try:
                self.run_mode(c, now)
            except Exception as exc:  # that client's trouble alone
                self.fault(c, exc)

    def resume(self, c: Client) -> None:
        """``c``'s read pause may have ended: what it sent meanwhile first, then its socket is watched again."""
        if c.sock not in self.clients:
            return
        try:
            if not self.out.paused(c) and c.inbuf:
                self.parse(c)
            if c.sock in self.clients:
                self.out.set_events(c)
        except Exception as exc:  # that client's trouble alone
            self.fault(c, exc)

    # --- one client ------------------------------------------------------------------
    def add(self, sock: socket.socket, peer: str) -> None:
        """A new connection: greeted ``< hi >``, in NO_BUS mode."""
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.client_sndbuf_bytes)
            sock.setblocking(False)
        except OSError as exc:  # reset before we got to it
            log.debug("client %s gone before it was set up: %s", peer, exc)
            sock.close()
            return
        client = Client(sock, peer, time.monotonic(), NoBusMode())
        client.progress_at = client.connected_at
        self.clients[sock] = client
        try:
            self.out.set_events(client)
            self.counters.connections += 1
            log.debug("client %s connected", peer)
            self.out.reply(client, b"< hi >")
        except Exception as exc:  # that client's trouble alone
            self.fault(client, exc)

    def reap_hung_up(self) -> int:
        """Drop the clients whose peer has already closed and sent nothing unread; returns how many.

        Called when the broker is full: a client that connected, read ``< hi >`` and closed (the
        bus opener's probe, a port scanner) holds its slot until the loop reads its EOF, and the
        connection that follows it a moment later must not be refused for it.
        """
        gone = []
        for c in list(self.clients.values()):
            try:
                head = c.sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:  # reset by the peer
                gone.append(c)
                continue
            if not head:
                gone.append(c)
        for c in gone:
            self.drop(c, "disconnected")
        return len(gone)

    def read(self, c: Client) -> None:
        try:
            chunk = c.sock.recv(_RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self.drop(c, f"receive failed: {exc}")
            return
        if not chunk:
            self.drop(c, "disconnected")
            return
        c.inbuf += chunk
        self.parse(c)

    def parse(self, c: Client) -> None:
        """Every whole ``< >`` command in ``c``'s input, in order, while it is not paused."""
        buf = c.inbuf
        pos, n = 0, len(buf)
        while pos < n and not self.out.paused(c):
            start = buf.find(b"<", pos)
            if start != pos:  # upstream discards what is not inside < >
                self.counters.garbage_bytes += (n if start < 0 else start) - pos
                if start < 0:
                    pos = n
                    break
            end = buf.find(b">", start)
            if end < 0 or end - start > MAX_COMMAND_BYTES:
                if end >= 0 or n - start > MAX_COMMAND_BYTES:
                    self.counters.protocol_errors += 1
                    log.warning("client %s: command longer than %d bytes; disconnecting", c.peer, MAX_COMMAND_BYTES)
                    self.close_with(c, b"< error command too long >", "protocol error")
                    return
                pos = start
                break
            self.command(c, bytes(buf[start + 1 : end]).split())
            if c.sock not in self.clients:
                return
            pos = end + 1
        del buf[:pos]

    def command(self, c: Client, tokens: list[bytes]) -> None:
        """One command of ``c`` to its mode, and what the mode's answer asks of the broker."""
        now = time.monotonic()
        if c.raw_at:  # it sent something after rawmode: it has read its < ok >, frames may flow
            c.raw_at = 0.0
        try:
            act = dispatch(c, tokens, now)
        except CommandError as exc:
            c.bad += 1
            self.counters.count_bad(exc.kind)
            if c.bad in (1, 10, 100) or c.bad % 10000 == 0:
                log.warning("client %s: %s (ignored; %d malformed commands from it so far)", c.peer, exc, c.bad)
            if exc.answer:
                self.out.reply(c, format_error_reply(str(exc)))
            return
        if act.refused:
            self.counters.cap_refusals += 1
        if act.open is not None:
            self.channels.join(c, act.open)
        if act.mode is not None:
            c.mode = act.mode
        if act.reply is not None:
            self.out.reply(c, act.reply)
        if act.close:
            self.out.flush_one(c)
            self.drop(c, "refused")
            return
        if isinstance(act.mode, RawMode):
            c.raw_at = now + RAW_GRACE_S
        for f in act.frames:
            if c.sock not in self.clients:  # a write on its behalf found it gone
                return
            self.channels.emit(c, f, now)
        if act.poll and c.sock in self.clients:
            self.run_mode(c, now)
        if c.sock not in self.clients:
            return
        if c.mode.timed:
            self.timed.add(c)
        else:
            self.timed.discard(c)

    def run_mode(self, c: Client, now: float) -> None:
        c.mode.run(c, now, self.channels)

    # --- how a client ends -----------------------------------------------------------
    def close_with(self, c: Client, line: bytes, why: str) -> None:
        """``line`` to ``c`` (as much as its socket takes now), then ``c`` ends."""
        try:
            self.out.reply(c, line)
            self.out.flush_one(c)
        except Exception as exc:  # that client's trouble alone
            self.fault(c, exc)
        self.drop(c, why)

    def fault(self, c: Client, exc: Exception) -> None:
        """An unexpected exception in ``c``'s handling: ``c`` is told and closed, logged once, counted; no one else
        notices (its state cannot be trusted, the broker's and the other clients' can)."""
        if c.sock not in self.clients:
            log.debug("client %s (already gone): %s: %s", c.peer, type(exc).__name__, exc)
            return
        self.counters.client_faults += 1
        log.error("client %s: internal error (%s: %s); closing that client", c.peer, type(exc).__name__, exc)
        log.debug("client %s: the internal error's traceback", c.peer, exc_info=exc)
        try:
            self.out.reply(c, INTERNAL_ERROR)
            self.out.flush_one(c)
        except Exception as again:  # its output is broken too: it is closed without a word
            log.debug("client %s: no error reply (%s)", c.peer, again)
        try:
            self.drop(c, "internal error")
        except Exception as again:  # the drop's bookkeeping failed half way: the socket goes regardless
            log.error("client %s: dropping it failed too (%s: %s)", c.peer, type(again).__name__, again)
            self.clients.pop(c.sock, None)
            self.timed.discard(c)
            with contextlib.suppress(Exception):
                c.sock.close()

    def drop(self, c: Client, why: str) -> None:
        """``c`` ends: out of every set, its queue off the budget, its socket closed (a second call does nothing)."""
        if self.clients.pop(c.sock, None) is None:
            return
        self.out.forget(c)
        self.timed.discard(c)
        self.channels.leave(c)
        if self.out.sel is not None and c.events:
            with contextlib.suppress(KeyError, ValueError, OSError):
                self.out.sel.unregister(c.sock)
        with contextlib.suppress(OSError):
            c.sock.close()
        quiet = why in ("disconnected", "broker stopping") and not c.dropped and not c.bad
        level = logging.DEBUG if quiet else logging.INFO
        log.log(
            level,
            "client %s dropped (%s); %d lines dropped for it, %d malformed commands from it",
            c.peer,
            why,
            c.dropped,
            c.bad,
        )


__all__ = ["INTERNAL_ERROR", "RAW_GRACE_S", "Sessions"]
