"""The broker's door: the listening socket (connection limit, accept() back-off), the discovery beacon, malloc_trim.

* :class:`Listener` -- accepts up to 64 connections per wake-up; over
  ``max_connections`` a connection is told ``< error too many connections >``
  and closed at once (after the slots of peers that already hung up are freed).
  accept() errors (EMFILE, ENFILE, ENOBUFS, ENOMEM) take the
  listener off the selector for a doubling pause
  (:class:`~bus.broker_limits.AcceptBackoff`), logged once per episode.
* :class:`Beacon` -- opt-in: upstream's ``<CANBeacon ...>`` to ``127.0.0.1:port``
  only (never broadcast), every ``BEACON_INTERVAL_S`` as upstream.
* :func:`malloc_trim` -- hands memory freed by shed queues back to the system (glibc keeps it otherwise).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import logging
import selectors
import socket
import time
from collections.abc import Callable

from bus.broker_core import BrokerCounters
from bus.broker_limits import AcceptBackoff
from bus.broker_protocol import beacon_xml

log = logging.getLogger("bus.broker")

BEACON_INTERVAL_S = 3.0  #: upstream's period
_ACCEPT_ERRNOS = frozenset({24, 23, 105, 12})  # EMFILE, ENFILE, ENOBUFS, ENOMEM
_ACCEPT_BATCH = 64


def malloc_trim() -> None:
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


class Listener:
    """The listening socket on the broker's selector; off it while accept() backs off."""

    def __init__(self, counters: BrokerCounters, max_connections: int) -> None:
        self.counters = counters
        self.max_connections = max_connections
        self.sock: socket.socket | None = None
        self.sel: selectors.BaseSelector | None = None
        self.listening = False
        self.backoff = AcceptBackoff()

    def bind(self, host: str, port: int, sel: selectors.BaseSelector) -> tuple[str, int]:
        """Listen on (host, port) (OSError if taken); returns the address bound."""
        ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            ls.bind((host, port))
            ls.listen(128)
        except OSError:
            ls.close()
            raise
        ls.setblocking(False)
        self.sock, self.sel = ls, sel
        sel.register(ls, selectors.EVENT_READ, None)
        self.listening = True
        bound: tuple[str, int] = ls.getsockname()[:2]
        return bound

    def accept(
        self,
        clients: Callable[[], int],
        add: Callable[[socket.socket, str], None],
        reap: Callable[[], int] = lambda: 0,
    ) -> None:
        """Accept what is waiting: ``add(sock, peer)`` each, unless ``clients()`` is at the limit.

        At the limit ``reap()`` (once per wake-up) first frees the slots of peers that already hung up.
        """
        assert self.sock is not None and self.sel is not None
        reaped = False
        for _ in range(_ACCEPT_BATCH):
            try:
                sock, addr = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno not in _ACCEPT_ERRNOS:
                    log.debug("accept: %s", exc)
                    continue
                self.counters.accept_errors += 1
                if self.backoff.failed(time.monotonic()):
                    log.warning("accept() failed (%s); not accepting for a while, retrying with back-off", exc)
                self.sel.unregister(self.sock)
                self.listening = False
                return
            if self.backoff.delay:
                log.info("accepting connections again after %d accept() errors", self.backoff.errors)
                self.backoff.succeeded()
            if clients() >= self.max_connections and not reaped:
                reaped = True
                reap()
            if clients() >= self.max_connections:
                self._refuse(sock)
                continue
            add(sock, f"{addr[0]}:{addr[1]}")

    def _refuse(self, sock: socket.socket) -> None:
        self.counters.refused += 1
        with contextlib.suppress(OSError):
            sock.setblocking(False)
            sock.send(b"< error too many connections >")
        sock.close()
        refused = self.counters.refused
        if refused in (1, 10, 100) or refused % 1000 == 0:
            log.warning("refused %d connections so far (max %d)", refused, self.max_connections)

    def resume(self, now: float) -> None:
        """Back on the selector once the back-off has passed."""
        if not self.listening and now >= self.backoff.resume_at:
            assert self.sel is not None and self.sock is not None
            self.sel.register(self.sock, selectors.EVENT_READ, None)
            self.listening = True

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()


class Beacon:
    """The discovery beacon, sent to ``127.0.0.1:port`` only."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.next_at = 0.0

    def send(self, host: str, port: int, channels: list[str]) -> None:
        with contextlib.suppress(OSError):
            self.sock.sendto(beacon_xml(socket.gethostname()[:31], host, port, channels), ("127.0.0.1", self.port))

    def close(self) -> None:
        self.sock.close()


__all__ = ["BEACON_INTERVAL_S", "Beacon", "Listener", "malloc_trim"]
