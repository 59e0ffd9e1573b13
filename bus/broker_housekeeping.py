"""The broker's housekeeping: accepting (connection limit, accept() back-off), handshake timeouts, the beacon, timers.

Mixed into :class:`bus.broker.Broker`. Timers: bus emulation completions, BCM
jobs, ISO-TP channels, control-mode statistics, clients whose read pause may
have ended; every ``HOUSEKEEPING_S`` the handshake timeouts and the listener's
back-off. The beacon (opt-in) goes to ``127.0.0.1:beacon_port`` only, every
``BEACON_INTERVAL_S`` as upstream, listing the configured and the open channels.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import logging
import selectors
import socket
import time
from typing import TYPE_CHECKING

from bus.broker_client import Client
from bus.broker_limits import AcceptBackoff, BusEmulator
from bus.broker_protocol import Frame, beacon_xml, format_bcm_frame, format_stat

log = logging.getLogger("bus.broker")

BEACON_INTERVAL_S = 3.0  #: upstream's period
HOUSEKEEPING_S = 0.25
CLIENT_SNDBUF_BYTES = 128 << 10  #: kernel send buffer per client (fixed, so the queues above are the real bound)
TRIM_PERIOD_S = 5.0  #: at most this often, and only after queues were shed: malloc_trim(0)
_ACCEPT_ERRNOS = frozenset({24, 23, 105, 12})  # EMFILE, ENFILE, ENOBUFS, ENOMEM


def _malloc_trim() -> None:
    """glibc's malloc_trim(0), where there is one (elsewhere nothing)."""
    global _libc
    if _libc is None:
        try:
            _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            _libc.malloc_trim.argtypes = [ctypes.c_size_t]
        except (OSError, AttributeError):
            _libc = False
    if isinstance(_libc, ctypes.CDLL):
        _libc.malloc_trim(0)


_libc: ctypes.CDLL | bool | None = None


class HousekeepingMixin:
    """Accepting, timeouts, beacon and timers of :class:`bus.broker.Broker`."""

    max_connections: int
    handshake_timeout_s: float
    beacon_port: int | None
    beacon_channels: tuple[str, ...]
    client_sndbuf_bytes: int
    stats: dict[str, int]
    _listener: socket.socket | None
    _listening: bool
    _sel: selectors.BaseSelector | None
    _clients: dict[socket.socket, Client]
    _channels: dict[str, set[Client]]
    _timed: set[Client]
    _recheck: set[Client]
    _buses: dict[str, BusEmulator]
    _chan_stats: dict[str, list[int]]
    _backoff: AcceptBackoff
    _next_housekeeping: float
    _next_beacon: float
    _beacon: socket.socket | None
    _trimmed_at_drops: int
    _next_trim: float

    if TYPE_CHECKING:

        @property
        def address(self) -> tuple[str, int]: ...

        def _drop(self, c: Client, why: str) -> None: ...

        def _reply(self, c: Client, line: bytes) -> None: ...

        def _flush_one(self, c: Client) -> None: ...

        def _push(self, c: Client, line: bytes, reply: bool = False) -> None: ...

        def _set_events(self, c: Client) -> None: ...

        def _paused(self, c: Client) -> bool: ...

        def _parse(self, c: Client) -> None: ...

        def _deliver(self, sender: Client | None, channel: str, frame: Frame, timestamp: float) -> None: ...

        def _emit(self, sender: Client, frame: Frame, now: float) -> None: ...

        def _isotp_poll(self, c: Client, now: float) -> None: ...

    @staticmethod
    def _client_deadlines(c: Client, now: float) -> tuple[float | None, ...]:
        return (
            c.bcm.next_deadline() if c.bcm else None,
            c.isotp.due if c.isotp else None,
            c.stat_next if c.stat_ival > 0 else None,
        )

    def _timers(self, now: float) -> None:
        wall = time.time()
        for channel, bus in self._buses.items():
            for sender, frame, end in bus.complete(now):
                self._deliver(sender, channel, frame, wall - (now - end))  # type: ignore[arg-type]
                if isinstance(sender, Client):
                    self._recheck.add(sender)
        for c in list(self._timed):
            if c.sock not in self._clients:
                continue
            if c.bcm is not None and (d := c.bcm.next_deadline()) is not None and d <= now:
                sends, notes = c.bcm.due(now)
                for f in sends:
                    self._emit(c, f, now)
                for f, ts in notes:
                    self._push(c, format_bcm_frame(f.can_id, f.extended, f.data, ts))
            if c.isotp is not None and c.isotp.due is not None and c.isotp.due <= now:
                self._isotp_poll(c, now)
            if c.stat_ival > 0 and c.stat_next <= now:
                c.stat_next = max(c.stat_next + c.stat_ival, now)
                s = self._chan_stats.get(c.channel or "", [0, 0])
                self._push(c, format_stat(s[0], s[1], s[0], s[1]))
        for c in list(self._recheck):
            self._recheck.discard(c)
            if c.sock in self._clients:
                if not self._paused(c) and c.inbuf:
                    self._parse(c)  # what it sent before it was paused, first
                if c.sock in self._clients:
                    self._set_events(c)
        if now >= self._next_housekeeping:
            self._next_housekeeping = now + HOUSEKEEPING_S
            self._housekeeping(now)
        if self._beacon is not None and now >= self._next_beacon:
            self._next_beacon = now + BEACON_INTERVAL_S
            self._send_beacon()

    def _housekeeping(self, now: float) -> None:
        if self.stats["dropped"] != self._trimmed_at_drops and now >= self._next_trim:
            # queues were shed: hand the freed memory back to the system (glibc keeps it otherwise)
            self._trimmed_at_drops, self._next_trim = self.stats["dropped"], now + TRIM_PERIOD_S
            _malloc_trim()
        if not self._listening and now >= self._backoff.resume_at:
            assert self._sel is not None and self._listener is not None
            self._sel.register(self._listener, selectors.EVENT_READ, None)
            self._listening = True
        limit = now - self.handshake_timeout_s
        for c in [c for c in self._clients.values() if c.channel is None and c.connected_at < limit]:
            self.stats["handshake_timeouts"] += 1
            self._reply(c, b"< error handshake timeout >")
            self._flush_one(c)
            self._drop(c, "handshake timeout")

    def _send_beacon(self) -> None:
        assert self._beacon is not None and self.beacon_port is not None
        host, port = self.address
        channels = sorted(set(self.beacon_channels) | set(self._channels))
        with contextlib.suppress(OSError):
            self._beacon.sendto(
                beacon_xml(socket.gethostname()[:31], host, port, channels), ("127.0.0.1", self.beacon_port)
            )

    def _accept(self) -> None:
        assert self._listener is not None and self._sel is not None
        for _ in range(64):
            try:
                sock, addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno not in _ACCEPT_ERRNOS:
                    log.debug("accept: %s", exc)
                    continue
                self.stats["accept_errors"] += 1
                now = time.monotonic()
                if self._backoff.failed(now):
                    log.warning("accept() failed (%s); not accepting for a while, retrying with back-off", exc)
                self._sel.unregister(self._listener)
                self._listening = False
                self._next_housekeeping = min(self._next_housekeeping, self._backoff.resume_at)
                return
            if self._backoff.delay:
                log.info("accepting connections again after %d accept() errors", self._backoff.errors)
                self._backoff.succeeded()
            if len(self._clients) >= self.max_connections:
                self.stats["refused"] += 1
                with contextlib.suppress(OSError):
                    sock.setblocking(False)
                    sock.send(b"< error too many connections >")
                sock.close()
                if self.stats["refused"] in (1, 10, 100) or self.stats["refused"] % 1000 == 0:
                    log.warning("refused %d connections so far (max %d)", self.stats["refused"], self.max_connections)
                continue
            self._add_client(sock, f"{addr[0]}:{addr[1]}")

    def _add_client(self, sock: socket.socket, peer: str) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.client_sndbuf_bytes)
        sock.setblocking(False)
        client = Client(sock, peer, time.monotonic())
        client.progress_at = client.connected_at
        self._clients[sock] = client
        self._set_events(client)
        self.stats["connections"] += 1
        log.debug("client %s connected", peer)
        self._reply(client, b"< hi >")


__all__ = ["BEACON_INTERVAL_S", "CLIENT_SNDBUF_BYTES", "HOUSEKEEPING_S", "HousekeepingMixin"]
