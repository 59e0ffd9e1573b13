"""The socketcand-protocol broker: several processes share one CAN bus over TCP without kernel vcan.

Speaks linux-can/socketcand's ASCII protocol (``doc/protocol.md``): NO_BUS,
BCM, RAW, CONTROL and ISO-TP modes (see :mod:`bus.broker_client`), the
formats of :mod:`bus.broker_protocol`, BCM jobs (:mod:`bus.broker_bcm`), ISO-TP
on can-isotp (:mod:`bus.broker_isotp`), an opt-in discovery beacon sent only to
``127.0.0.1``. A frame never goes back to its sender. Handshake replies are
each one write (python-can reads each with one ``recv`` and compares exactly),
sockets are TCP_NODELAY, and a raw client gets no frames until ``RAW_GRACE_S``
after its rawmode ``< ok >`` or its next command, whichever is first (frames
meanwhile are queued): python-can's handshake ``recv`` must see ``< ok >`` alone,
and a loaded box may take a while to schedule it.

Bounds against hostile clients (:mod:`bus.broker_limits`): a malformed command
is logged and counted and the client stays (as upstream); only a command longer
than upstream's MAXLEN disconnects. Every queued line (frames and replies) is
charged against one global ``memory_budget_bytes``; over it, the slowest client
is shed (its backlog dropped oldest first, then frames for it dropped and counted
until its socket takes data again: :mod:`bus.broker_output`), as is a client over
the per-client ``max_queue_bytes``. A client whose own replies pile up unread is not
read until its queue drains. ``max_connections`` (more are told
``< error too many connections >`` and closed), ``handshake_timeout_s`` (no
``open`` in time: closed), accept() errors back off and are logged once, and
``bitrate`` emulates the bus. One thread, ``selectors``.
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

from bus.broker_client import BCM, CONTROL, ISOTP, RAW, Client, dispatch
from bus.broker_housekeeping import CLIENT_SNDBUF_BYTES, HousekeepingMixin
from bus.broker_limits import AcceptBackoff, BusEmulator
from bus.broker_output import OutputMixin
from bus.broker_protocol import (
    MAX_COMMAND_BYTES,
    CommandError,
    Frame,
    format_frame,
    parse_send,
)

log = logging.getLogger("bus.broker")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 29536
DEFAULT_MAX_QUEUE_BYTES = 1 << 20  #: per client beyond its kernel buffers, ~22,000 frames (~5 s of a full 500k bus)
DEFAULT_MEMORY_BUDGET_BYTES = 32 << 20  #: all queues of all clients together
DEFAULT_MAX_CONNECTIONS = 256
DEFAULT_HANDSHAKE_TIMEOUT_S = 10.0
RAW_GRACE_S = 0.25  #: or until the client's next command (proof it has read the < ok >)
BEACON_PORT = 42000  #: upstream's discovery port
_RECV_BYTES = 1 << 16


class Broker(HousekeepingMixin, OutputMixin):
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
        beacon_channels: tuple[str, ...] = ("can0",),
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
        self._listener: socket.socket | None = None
        self._bound: tuple[str, int] | None = None
        self._listening = False
        self._sel: selectors.BaseSelector | None = None
        self._clients: dict[socket.socket, Client] = {}
        self._channels: dict[str, set[Client]] = {}
        self._timed: set[Client] = set()  #: clients with BCM, ISO-TP or statistics timers
        self._recheck: set[Client] = set()  #: clients whose read pause may have ended
        self._dirty: set[Client] = set()
        self._buses: dict[str, BusEmulator] = {}
        self._chan_stats: dict[str, list[int]] = {}
        self._backoff = AcceptBackoff()
        self._queued = 0
        self._next_housekeeping = 0.0
        self._next_beacon = 0.0
        self._trimmed_at_drops = 0
        self._next_trim = 0.0
        self._beacon: socket.socket | None = None
        self._calls: deque[Callable[[], None]] = deque()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self.stats = {
            "connections": 0,
            "refused": 0,
            "handshake_timeouts": 0,
            "frames_in": 0,
            "frames_out": 0,
            "dropped": 0,
            "protocol_errors": 0,
            "bad_commands": 0,
            "fd_frame": 0,
            "remote_frame": 0,
            "garbage_bytes": 0,
            "accept_errors": 0,
            "error_frames": 0,
            "peak_queued_bytes": 0,
        }

    # --- lifecycle -----------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually bound (port 0 in the constructor picks a free one)."""
        return self._bound or (self.host, self.port)

    def url(self, channel: str = "can0") -> str:
        """The bus spec clients use: ``socketcand://HOST:PORT/CHANNEL``."""
        h, p = self.address
        return f"socketcand://{h}:{p}/{channel}"

    def bind(self) -> None:
        """Create the listening socket (raises OSError if the port is taken)."""
        ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            ls.bind((self.host, self.port))
            ls.listen(128)
        except OSError:
            ls.close()
            raise
        ls.setblocking(False)
        self._listener = ls
        self._bound = ls.getsockname()[:2]
        self._sel = selectors.DefaultSelector()
        self._sel.register(ls, selectors.EVENT_READ, None)
        self._listening = True
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
        if self.beacon_port is not None:
            self._beacon = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        log.info("socketcand broker listening on %s:%d", *self.address)

    def start(self) -> Broker:
        """Bind, then serve in a daemon thread; returns self."""
        self.bind()
        self._thread = threading.Thread(target=self._loop, name="socketcand-broker", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Bind (if needed) and serve in the calling thread until :meth:`stop`."""
        if self._listener is None:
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
        return self._queued

    def inject_error(self, channel: str, error_class: int) -> None:
        """Put an error frame (``CAN_ERR_*`` class bits) on ``channel``; safe from any thread."""
        self._calls.append(lambda: self._deliver(None, channel, Frame(error_class, True, bytes(8), True), time.time()))
        self._wake()

    def _wake(self) -> None:
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    # --- the loop ------------------------------------------------------------------
    def _loop(self) -> None:
        sel = self._sel
        assert sel is not None and self._listener is not None
        try:
            while not self._stop.is_set():
                for key, events in sel.select(self._timeout(time.monotonic())):
                    obj = key.fileobj
                    if obj is self._listener:
                        self._accept()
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
                            self._dirty.add(client)
                while self._calls:
                    self._calls.popleft()()
                self._timers(time.monotonic())
                self._flush()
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
        deadlines = [self._next_housekeeping] if self._clients or not self._listening else []
        if self._beacon is not None:
            deadlines.append(self._next_beacon)
        deadlines.extend(c.raw_at for c in self._dirty if c.raw_at > 0)
        deadlines.extend(t for bus in self._buses.values() if (t := bus.next_event()) is not None)
        for c in self._timed:
            deadlines.extend(t for t in self._client_deadlines(c, now) if t is not None)
        if self._recheck:
            return 0.0
        return max(0.0, min(deadlines) - now) if deadlines else None

    # --- input ---------------------------------------------------------------------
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
        while pos < n and not self._paused(c):
            start = buf.find(b"<", pos)
            if start != pos:  # upstream discards what is not inside < >
                self.stats["garbage_bytes"] += (n if start < 0 else start) - pos
                if start < 0:
                    pos = n
                    break
            end = buf.find(b">", start)
            if end < 0 or end - start > MAX_COMMAND_BYTES:
                if end >= 0 or n - start > MAX_COMMAND_BYTES:
                    self.stats["protocol_errors"] += 1
                    log.warning("client %s: command longer than %d bytes; disconnecting", c.peer, MAX_COMMAND_BYTES)
                    self._reply(c, b"< error command too long >")
                    self._flush_one(c)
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
            self.stats["bad_commands"] += 1
            if exc.kind != "bad_command":
                self.stats[exc.kind] += 1
            if c.bad in (1, 10, 100) or c.bad % 10000 == 0:
                log.warning("client %s: %s (ignored; %d malformed commands from it so far)", c.peer, exc, c.bad)
            return
        if act.reply is not None:
            self._reply(c, act.reply)
        if act.close:
            self._flush_one(c)
            self._drop(c, "refused")
            return
        if act.mode_changed:
            self._join_channel(c)
            if c.mode == RAW:
                c.raw_at = now + RAW_GRACE_S
        for f in act.frames:
            self._emit(c, f, now)
        if act.isotp_poll:
            self._isotp_poll(c, now)
        if c.bcm is not None or c.isotp is not None or c.stat_ival > 0 or c.mode in (BCM, ISOTP, CONTROL):
            self._timed.add(c)
        else:
            self._timed.discard(c)

    def _join_channel(self, c: Client) -> None:
        assert c.channel is not None
        self._channels.setdefault(c.channel, set()).add(c)
        if self.bitrate and c.channel not in self._buses:
            self._buses[c.channel] = BusEmulator(self.bitrate)

    def _drop(self, c: Client, why: str) -> None:
        if self._clients.pop(c.sock, None) is None:
            return
        self._queued -= c.out.cost()
        for s in (self._dirty, self._timed, self._recheck):
            s.discard(c)
        if c.channel is not None:
            self._channels.get(c.channel, set()).discard(c)
            if c.channel in self._buses:
                self._buses[c.channel].forget(c)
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
    "DEFAULT_HOST",
    "DEFAULT_MAX_QUEUE_BYTES",
    "DEFAULT_PORT",
    "Broker",
    "CommandError",
    "format_frame",
    "parse_send",
]
