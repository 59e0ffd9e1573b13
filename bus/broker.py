"""The socketcand-protocol broker: several processes share one CAN bus over TCP without kernel vcan.

Speaks linux-can/socketcand's ASCII protocol (``doc/protocol.md``), one module
per mode as upstream's ``state_*.c``: :mod:`bus.broker_nobus`, :mod:`bus.broker_raw`,
:mod:`bus.broker_bcm`, :mod:`bus.broker_control`, :mod:`bus.broker_isotp`, over
the typed core :mod:`bus.broker_core`, in the formats of :mod:`bus.broker_protocol`.
This module is the server: the loop, timers, handshake timeouts and the
lifecycle; each client's session (reading and framing its commands, dispatch to
its mode, how it ends) is :mod:`bus.broker_session`. A frame never goes back to
its sender (:mod:`bus.broker_channels`). Handshake replies are each one write
(python-can reads each with one ``recv`` and compares exactly), sockets are
TCP_NODELAY, and a raw client gets no frames until ``RAW_GRACE_S`` after its
rawmode ``< ok >`` or its next command, whichever is first (frames meanwhile are
queued): python-can's handshake ``recv`` must see ``< ok >`` alone, and a loaded
box may take a while to schedule it.

Bounds against hostile clients: a malformed command is logged and counted and
the client stays (as upstream); only a command longer than upstream's MAXLEN
disconnects. One client's trouble is its own: an unexpected exception while
handling its input, its frames, its timers or its socket ends that client alone
(``< error internal error >``, logged once, counted as ``client_faults``) and
never the loop or another client. Every queued line is charged against one global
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
)
from bus.broker_protocol import CommandError, Frame, format_frame, parse_send
from bus.broker_session import Sessions

log = logging.getLogger("bus.broker")

HOUSEKEEPING_S = 0.25
TRIM_PERIOD_S = 5.0  #: at most this often, and only after queues were shed: malloc_trim(0)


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
        self._sessions = Sessions(
            self.counters,
            max_queue_bytes=max_queue_bytes,
            memory_budget_bytes=memory_budget_bytes,
            bitrate=bitrate,
            client_sndbuf_bytes=client_sndbuf_bytes,
        )
        self._clients = self._sessions.clients
        self._out = self._sessions.out
        self._channels = self._sessions.channels
        self._timed = self._sessions.timed
        self._listener = Listener(self.counters, max_connections)
        self._bound: tuple[str, int] | None = None
        self._sel: selectors.BaseSelector | None = None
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
    def running(self) -> bool:
        """The serving thread (:meth:`start`) is alive."""
        return self._thread is not None and self._thread.is_alive()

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
                        sessions = self._sessions
                        self._listener.accept(lambda: len(self._clients), sessions.add, sessions.reap_hung_up)
                        if not self._listener.listening:
                            self._next_housekeeping = min(self._next_housekeeping, self._listener.backoff.resume_at)
                    elif obj is self._wake_r:
                        with contextlib.suppress(OSError):
                            self._wake_r.recv(4096)
                    else:
                        client = self._clients.get(obj)  # type: ignore[call-overload]
                        if client is None:
                            continue
                        self._sessions.on_events(client, events)
                while self._calls:
                    call = self._calls.popleft()
                    try:
                        call()
                    except Exception:  # a call from another thread (inject_error): its caller's trouble
                        log.exception("socketcand broker: a call from another thread failed")
                self._timers(time.monotonic())
                self._out.flush()
        finally:
            for c in list(self._clients.values()):
                self._sessions.drop(c, "broker stopping")
            sel.close()
            self._listener.close()
            if self._beacon is not None:
                self._beacon.close()
            self._wake_r.close()
            self._wake_w.close()
            log.info("socketcand broker stopped")  # its counters: .stats (`rover bus serve` prints them once)

    def _timeout(self, now: float) -> float | None:
        deadlines = [self._next_housekeeping] if self._clients or not self._listener.listening else []
        if self._beacon is not None:
            deadlines.append(self._beacon.next_at)
        deadlines.extend(c.raw_at for c in self._out.dirty if c.raw_at > 0)
        deadlines.extend(self._channels.next_events())
        deadlines.extend(d for c in list(self._timed) if (d := self._sessions.deadline(c)) is not None)
        if self._out.recheck:
            return 0.0
        return max(0.0, min(deadlines) - now) if deadlines else None

    def _timers(self, now: float) -> None:
        self._channels.complete(now)
        for c in list(self._timed):
            self._sessions.run_timers(c, now)
        recheck = self._out.recheck
        for c in list(recheck):
            recheck.discard(c)
            self._sessions.resume(c)  # what it sent before it was paused, first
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
            self._sessions.close_with(c, b"< error handshake timeout >", "handshake timeout")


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
