"""The socketcand-protocol broker: several processes share one CAN bus over TCP without kernel vcan.

Speaks linux-can/socketcand's ASCII protocol (``doc/protocol.md``), one module
per mode as upstream's ``state_*.c``: :mod:`bus.broker_nobus`, :mod:`bus.broker_raw`,
:mod:`bus.broker_bcm`, :mod:`bus.broker_control`, :mod:`bus.broker_isotp`, over
the typed core :mod:`bus.broker_core`, in the formats of :mod:`bus.broker_protocol`.
This module is the server: the loop, reading and framing commands, dispatch to
the client's mode (:mod:`bus.broker_modes`), timers, handshake timeouts and the
lifecycle. A frame never goes back to its sender (:mod:`bus.broker_channels`). Handshake
replies are each one write (python-can reads each with one ``recv`` and compares
exactly), sockets are TCP_NODELAY, and a raw client gets no frames until
``RAW_GRACE_S`` after its rawmode ``< ok >`` or its next command, whichever is
first (frames meanwhile are queued): python-can's handshake ``recv`` must see
``< ok >`` alone, and a loaded box may take a while to schedule it.

Bounds against hostile clients: a malformed command is logged and counted and
the client stays (as upstream); only a command longer than upstream's MAXLEN
disconnects. Every queued line is charged against one global
``memory_budget_bytes`` (:mod:`bus.broker_budget`), as is each client against
``max_queue_bytes``; ``max_connections``, accept() back-off and the opt-in
beacon are :mod:`bus.broker_accept`; ``handshake_timeout_s`` (no ``open`` in
time: closed); ``bitrate`` emulates the bus (:mod:`bus.broker_limits`). One
thread, ``selectors``.
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import threading
import time
from collections import deque
from collections.abc import Callable

from bus.broker_accept import BEACON_INTERVAL_S, Beacon, Listener, malloc_trim
from bus.broker_budget import Outbox
from bus.broker_channels import Channels
from bus.broker_core import (
    BEACON_PORT,
    CLIENT_SNDBUF_BYTES,
    DEFAULT_CHANNEL,
    DEFAULT_HANDSHAKE_TIMEOUT_S,
    DEFAULT_HOST,
    DEFAULT_MAX_CONNECTIONS,
    DEFAULT_MAX_QUEUE_BYTES,
    DEFAULT_MEMORY_BUDGET_BYTES,
    DEFAULT_PORT,
    BrokerCounters,
    Client,
)
from bus.broker_modes import dispatch
from bus.broker_nobus import NoBusMode
from bus.broker_protocol import MAX_COMMAND_BYTES, CommandError, Frame, format_frame, parse_send
from bus.broker_raw import RawMode

log = logging.getLogger("bus.broker")

RAW_GRACE_S = 0.25  #: or until the client's next command (proof it has read the < ok >)
HOUSEKEEPING_S = 0.25
TRIM_PERIOD_S = 5.0  #: at most this often, and only after queues were shed: malloc_trim(0)
_RECV_BYTES = 1 << 16


class Broker:
    """A socketcand-protocol server; :meth:`start` runs it in a thread, :meth:`serve_forever` in this one."""

    def __init__(
        self,
        host: str = DEFAULT_HOST,
        port: int = DEFAULT_PORT,
        max_queue_bytes: int = DEFAULT_MAX_QUEUE_BYTES,
        *,
        memory_budget_bytes: int = DEFAULT_MEMORY_BUDGET_BYTES,
        max_connections: int = DEFAULT_MAX_CONNECTIONS,
        handshake_timeout_s: float = DEFAULT_HANDSHAKE_TIMEOUT_S,
        bitrate: int | None = None,
        beacon_port: int | None = None,
        beacon_channels: tuple[str, ...] = (DEFAULT_CHANNEL,),
        client_sndbuf_bytes: int = CLIENT_SNDBUF_BYTES,
    ) -> None:
        self.host, self.port = host, port
        self.max_queue_bytes = max_queue_bytes
        self.memory_budget_bytes = memory_budget_bytes
        self.max_connections = max_connections
        self.handshake_timeout_s = handshake_timeout_s
        self.bitrate = bitrate
        self.beacon_port = beacon_port
        self.beacon_channels = beacon_channels
        self.client_sndbuf_bytes = client_sndbuf_bytes
        self.counters = BrokerCounters()
        self._clients: dict[socket.socket, Client] = {}
        self._out = Outbox(
            self._clients,
            self.counters,
            self._drop,
            max_queue_bytes=max_queue_bytes,
            memory_budget_bytes=memory_budget_bytes,
        )
        self._channels = Channels(self._out, self.counters, bitrate)
        self._listener = Listener(self.counters, max_connections)
        self._bound: tuple[str, int] | None = None
        self._sel: selectors.BaseSelector | None = None
        self._timed: set[Client] = set()  #: clients in a mode with timers (BCM, ISO-TP, control)
        self._next_housekeeping = 0.0
        self._trimmed_at_drops = 0
        self._next_trim = 0.0
        self._beacon: Beacon | None = None
        self._calls: deque[Callable[[], None]] = deque()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()

    # --- lifecycle -----------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually bound (port 0 in the constructor picks a free one)."""
        return self._bound or (self.host, self.port)

    @property
    def stats(self) -> dict[str, int]:
        """The counters by name (a snapshot: :attr:`counters` as a dict)."""
        return self.counters.as_dict()

    def url(self, channel: str = DEFAULT_CHANNEL) -> str:
        """The bus spec clients use: ``socketcand://HOST:PORT/CHANNEL``."""
        h, p = self.address
        return f"socketcand://{h}:{p}/{channel}"

    def bind(self) -> None:
        """Create the listening socket (raises OSError if the port is taken)."""
        sel = selectors.DefaultSelector()
        try:
            self._bound = self._listener.bind(self.host, self.port, sel)
        except OSError:
            sel.close()
            raise
        self._sel = self._out.sel = sel
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        if self.beacon_port is not None:
            self._beacon = Beacon(self.beacon_port)
        log.info("socketcand broker listening on %s:%d", *self.address)

    def start(self) -> Broker:
        """Bind, then serve in a daemon thread; returns self."""
        self.bind()
        self._thread = threading.Thread(target=self._loop, name="socketcand-broker", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Bind (if needed) and serve in the calling thread until :meth:`stop`."""
        if self._listener.sock is None:
            self.bind()
        self._loop()

    def stop(self) -> None:
        """Stop serving, close every socket, join the thread."""
        self._stop.set()
        self._wake()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)

    def __enter__(self) -> Broker:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def client_count(self) -> int:
        return len(self._clients)

    @property
    def queued_bytes(self) -> int:
        """Bytes charged against the memory budget right now."""
        return self._out.queued

    def inject_error(self, channel: str, error_class: int) -> None:
        """Put an error frame (``CAN_ERR_*`` class bits) on ``channel``; safe from any thread."""
        frame = Frame(error_class, True, bytes(8), True)
        self._calls.append(lambda: self._channels.deliver(None, self._channels.get(channel), frame, time.time()))
        self._wake()

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    # --- the loop ------------------------------------------------------------------
    def _loop(self) -> None:
        sel = self._sel
        listener = self._listener.sock
        assert sel is not None and listener is not None
        try:
            while not self._stop.is_set():
                for key, events in sel.select(self._timeout(time.monotonic())):
                    obj = key.fileobj
                    if obj is listener:
                        self._listener.accept(lambda: len(self._clients), self._add_client)
                        if not self._listener.listening:
                            self._next_housekeeping = min(self._next_housekeeping, self._listener.backoff.resume_at)
                    elif obj is self._wake_r:
                        with contextlib.suppress(OSError):
                            self._wake_r.recv(4096)
                    else:
                        client = self._clients.get(obj)  # type: ignore[call-overload]
                        if client is None:
                            continue
                        if events & selectors.EVENT_READ:
                            self._read(client)
                        if events & selectors.EVENT_WRITE and client.sock in self._clients:
                            client.stalled = False
                            self._out.dirty.add(client)
                while self._calls:
                    self._calls.popleft()()
                self._timers(time.monotonic())
                self._out.flush()
        finally:
            for c in list(self._clients.values()):
                self._drop(c, "broker stopping")
            sel.close()
            self._listener.close()
            if self._beacon is not None:
                self._beacon.close()
            self._wake_r.close()
            self._wake_w.close()
            log.info("socketcand broker stopped: %s", self.stats)

    def _timeout(self, now: float) -> float | None:
        deadlines = [self._next_housekeeping] if self._clients or not self._listener.listening else []
        if self._beacon is not None:
            deadlines.append(self._beacon.next_at)
        deadlines.extend(c.raw_at for c in self._out.dirty if c.raw_at > 0)
        deadlines.extend(self._channels.next_events())
        deadlines.extend(d for c in self._timed if (d := c.mode.deadline()) is not None)
        if self._out.recheck:
            return 0.0
        return max(0.0, min(deadlines) - now) if deadlines else None

    def _timers(self, now: float) -> None:
        self._channels.complete(now)
        for c in list(self._timed):
            if c.sock in self._clients and (d := c.mode.deadline()) is not None and d <= now:
                c.mode.run(c, now, self._channels)
        recheck = self._out.recheck
        for c in list(recheck):
            recheck.discard(c)
            if c.sock in self._clients:
                if not self._out.paused(c) and c.inbuf:
                    self._parse(c)  # what it sent before it was paused, first
                if c.sock in self._clients:
                    self._out.set_events(c)
        if now >= self._next_housekeeping:
            self._next_housekeeping = now + HOUSEKEEPING_S
            self._housekeeping(now)
        if self._beacon is not None and now >= self._beacon.next_at:
            self._beacon.next_at = now + BEACON_INTERVAL_S
            host, port = self.address
            self._beacon.send(host, port, sorted(set(self.beacon_channels) | self._channels.opened()))

    def _housekeeping(self, now: float) -> None:
        if self.counters.dropped != self._trimmed_at_drops and now >= self._next_trim:
            # queues were shed: hand the freed memory back to the system (glibc keeps it otherwise)
            self._trimmed_at_drops, self._next_trim = self.counters.dropped, now + TRIM_PERIOD_S
            malloc_trim()
        self._listener.resume(now)
        limit = now - self.handshake_timeout_s
        for c in [c for c in self._clients.values() if c.channel is None and c.connected_at < limit]:
            self.counters.handshake_timeouts += 1
            self._out.reply(c, b"< error handshake timeout >")
            self._out.flush_one(c)
            self._drop(c, "handshake timeout")

    # --- clients -------------------------------------------------------------------
    def _add_client(self, sock: socket.socket, peer: str) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.client_sndbuf_bytes)
        sock.setblocking(False)
        client = Client(sock, peer, time.monotonic(), NoBusMode())
        client.progress_at = client.connected_at
        self._clients[sock] = client
        self._out.set_events(client)
        self.counters.connections += 1
        log.debug("client %s connected", peer)
        self._out.reply(client, b"< hi >")

    def _read(self, client: Client) -> None:
        try:
            chunk = client.sock.recv(_RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._drop(client, f"receive failed: {exc}")
            return
        if not chunk:
            self._drop(client, "disconnected")
            return
        client.inbuf += chunk
        self._parse(client)

    def _parse(self, c: Client) -> None:
        buf = c.inbuf
        pos, n = 0, len(buf)
        while pos < n and not self._out.paused(c):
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
                    self._out.reply(c, b"< error command too long >")
                    self._out.flush_one(c)
                    self._drop(c, "protocol error")
                    return
                pos = start
                break
            self._command(c, bytes(buf[start + 1 : end]).split())
            if c.sock not in self._clients:
                return
            pos = end + 1
        del buf[:pos]

    def _command(self, c: Client, tokens: list[bytes]) -> None:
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
            return
        if act.refused:
            self.counters.cap_refusals += 1
        if act.open is not None:
            self._channels.join(c, act.open)
        if act.mode is not None:
            c.mode = act.mode
        if act.reply is not None:
            self._out.reply(c, act.reply)
        if act.close:
            self._out.flush_one(c)
            self._drop(c, "refused")
            return
        if isinstance(act.mode, RawMode):
            c.raw_at = now + RAW_GRACE_S
        for f in act.frames:
            self._channels.emit(c, f, now)
        if act.poll:
            c.mode.run(c, now, self._channels)
        if c.mode.timed:
            self._timed.add(c)
        else:
            self._timed.discard(c)

    def _drop(self, c: Client, why: str) -> None:
        if self._clients.pop(c.sock, None) is None:
            return
        self._out.forget(c)
        self._timed.discard(c)
        self._channels.leave(c)
        if self._sel is not None and c.events:
            with contextlib.suppress(KeyError, ValueError, OSError):
                self._sel.unregister(c.sock)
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


__all__ = [
    "BEACON_PORT",
    "DEFAULT_CHANNEL",
    "DEFAULT_HOST",
    "DEFAULT_MAX_QUEUE_BYTES",
    "DEFAULT_PORT",
    "Broker",
    "CommandError",
    "format_frame",
    "parse_send",
]
