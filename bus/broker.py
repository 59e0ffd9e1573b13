"""The socketcand-protocol broker: several processes share one CAN bus over TCP without kernel vcan.

Speaks the subset of linux-can/socketcand's ASCII protocol that python-can's
``socketcand`` interface uses, so clients cannot tell it from the daemon:

* on connect ``< hi >``; ``< open CH >`` -> ``< ok >`` (BCM mode); ``< rawmode >`` -> ``< ok >``;
  ``< bcmmode >`` -> ``< ok >``; ``< echo >`` -> ``< echo >``; anything else -> ``< error unknown command >``.
* ``< send ID LEN b0 .. >`` (hex id, 8 hex digits = extended, LEN <= 8, hex bytes) in BCM or raw mode;
  every other raw-mode client on the same channel receives ``< frame ID SEC.USEC DATA >`` (id ``%03X`` or
  ``%08X``, data ``%02X`` bytes concatenated). A frame never goes back to its sender.

Every reply of the handshake is its own write, sockets are TCP_NODELAY, and a
client gets no frames until ``RAW_GRACE_S`` after its rawmode ``< ok >`` (frames
meanwhile are queued), because python-can reads each handshake reply with one
``recv`` and compares exactly. A malformed ``send`` or bytes outside ``< .. >``
get ``< error ... >`` and a disconnect; a vanished client is dropped; each
client has a bounded output queue and what does not fit is dropped, counted
and logged, so a slow client never stalls the others. One thread, ``selectors``.
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

from firmware_model.errors import BadInputError

log = logging.getLogger("bus.broker")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 29536
DEFAULT_MAX_QUEUE_BYTES = 8 << 20  #: per client, ~170,000 frames
RAW_GRACE_S = 0.010
#: kernel send buffer per client (fixed, so the bounded queue above is the real bound, not TCP autotuning)
CLIENT_SNDBUF_BYTES = 256 << 10
MAX_COMMAND_BYTES = 128  #: the longest valid command is ~45 bytes
_RECV_BYTES = 1 << 16
_HEX = frozenset(b"0123456789abcdefABCDEF")


class ProtocolError(BadInputError):
    """A client broke the protocol; it gets ``< error MESSAGE >`` and is disconnected."""


@dataclass(eq=False)
class _Client:
    sock: socket.socket
    peer: str
    inbuf: bytearray = field(default_factory=bytearray)
    out: bytearray = field(default_factory=bytearray)
    channel: str | None = None
    raw: bool = False
    raw_at: float = 0.0  #: frames flow to this client from this monotonic time on
    dropped: int = 0
    want_write: bool = False


def parse_send(tokens: list[bytes]) -> tuple[int, bool, bytes]:
    """``[b'send', ID, LEN, b0, ...]`` -> (can id, extended, data); ProtocolError if malformed."""
    if len(tokens) < 3:
        raise ProtocolError("malformed send")
    tid, tlen, tdata = tokens[1], tokens[2], tokens[3:]
    if not tid or len(tid) > 8 or not set(tid) <= _HEX or not tlen.isdigit():
        raise ProtocolError("malformed send")
    can_id, length = int(tid, 16), int(tlen)
    extended = len(tid) == 8
    if length > 8 or length != len(tdata) or can_id > (0x1FFFFFFF if extended else 0x7FF):
        raise ProtocolError("malformed send")
    try:
        data = bytes(int(t, 16) for t in tdata)
    except ValueError:
        raise ProtocolError("malformed send") from None
    if any(len(t) > 2 for t in tdata):
        raise ProtocolError("malformed send")
    return can_id, extended, data


def format_frame(can_id: int, extended: bool, data: bytes, timestamp: float) -> bytes:
    """The server's ``< frame ... >`` line for one CAN frame."""
    sec = int(timestamp)
    usec = int((timestamp - sec) * 1e6)
    ident = f"{can_id:08X}" if extended else f"{can_id:03X}"
    return f"< frame {ident} {sec}.{usec:06d} {data.hex().upper()} >".encode("ascii")


class Broker:
    """A socketcand-protocol server; :meth:`start` runs it in a thread, :meth:`serve_forever` in this one."""

    def __init__(
        self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, max_queue_bytes: int = DEFAULT_MAX_QUEUE_BYTES
    ) -> None:
        self.host = host
        self.port = port
        self.max_queue_bytes = max_queue_bytes
        self._listener: socket.socket | None = None
        self._sel: selectors.BaseSelector | None = None
        self._clients: dict[socket.socket, _Client] = {}
        self._dirty: set[_Client] = set()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self.stats = {"connections": 0, "frames_in": 0, "frames_out": 0, "dropped": 0, "protocol_errors": 0}

    # --- lifecycle -----------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually bound (port 0 in the constructor picks a free one)."""
        if self._listener is None:
            return self.host, self.port
        h, p = self._listener.getsockname()[:2]
        return h, p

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
            ls.listen(64)
        except OSError:
            ls.close()
            raise
        ls.setblocking(False)
        self._listener = ls
        self._sel = selectors.DefaultSelector()
        self._sel.register(ls, selectors.EVENT_READ, None)
        self._sel.register(self._wake_r, selectors.EVENT_READ, None)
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
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)

    def __enter__(self) -> Broker:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def client_count(self) -> int:
        return len(self._clients)

    # --- the loop ------------------------------------------------------------------
    def _loop(self) -> None:
        sel = self._sel
        assert sel is not None and self._listener is not None
        try:
            while not self._stop.is_set():
                timeout = self._grace_timeout()
                for key, events in sel.select(timeout):
                    obj = key.fileobj
                    if obj is self._listener:
                        self._accept()
                    elif obj is self._wake_r:
                        with contextlib.suppress(OSError):
                            self._wake_r.recv(64)
                    else:
                        client = self._clients.get(obj) if isinstance(obj, socket.socket) else None
                        if client is None:
                            continue
                        if events & selectors.EVENT_READ:
                            self._read(client)
                        if events & selectors.EVENT_WRITE and client.sock in self._clients:
                            self._dirty.add(client)
                self._flush()
        finally:
            for c in list(self._clients.values()):
                self._drop(c, "broker stopping")
            sel.close()
            self._listener.close()
            self._wake_r.close()
            self._wake_w.close()
            log.info("socketcand broker stopped: %s", self.stats)

    def _grace_timeout(self) -> float | None:
        pending = [c.raw_at for c in self._dirty if c.raw_at > 0]
        if not pending:
            return None
        return max(0.0, min(pending) - time.monotonic())

    def _accept(self) -> None:
        assert self._listener is not None and self._sel is not None
        try:
            sock, addr = self._listener.accept()
        except OSError:
            return
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, CLIENT_SNDBUF_BYTES)
        sock.setblocking(False)
        client = _Client(sock, f"{addr[0]}:{addr[1]}")
        self._clients[sock] = client
        self._sel.register(sock, selectors.EVENT_READ, None)
        self.stats["connections"] += 1
        log.debug("client %s connected", client.peer)
        self._reply(client, b"< hi >")

    def _reply(self, client: _Client, line: bytes) -> None:
        """A handshake/control reply, written on its own (after anything already queued)."""
        if client.out:
            client.out += line
            self._dirty.add(client)
            return
        try:
            n = client.sock.send(line)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            self._drop(client, f"send failed: {exc}")
            return
        if n < len(line):
            client.out += line[n:]
            self._dirty.add(client)

    def _read(self, client: _Client) -> None:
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
        try:
            self._parse(client)
        except ProtocolError as exc:
            self.stats["protocol_errors"] += 1
            log.warning("client %s: %s; disconnecting", client.peer, exc)
            self._reply(client, f"< error {exc} >".encode("ascii"))
            self._flush_one(client)
            self._drop(client, "protocol error")

    def _parse(self, client: _Client) -> None:
        buf = client.inbuf
        pos = 0
        n = len(buf)
        while pos < n:
            start = buf.find(b"<", pos)
            if start < 0:
                if buf[pos:].strip():
                    raise ProtocolError("garbage outside < >")
                pos = n
                break
            if buf[pos:start].strip():
                raise ProtocolError("garbage outside < >")
            end = buf.find(b">", start)
            if end < 0:
                if n - start > MAX_COMMAND_BYTES:
                    raise ProtocolError("command too long")
                pos = start
                break
            if end - start > MAX_COMMAND_BYTES or b"<" in buf[start + 1 : end]:
                raise ProtocolError("malformed command")
            self._command(client, bytes(buf[start + 1 : end]).split())
            if client.sock not in self._clients:
                return
            pos = end + 1
        del buf[:pos]

    def _command(self, client: _Client, tokens: list[bytes]) -> None:
        cmd = tokens[0] if tokens else b""
        if cmd == b"send" and client.channel is not None:
            can_id, extended, data = parse_send(tokens)
            self._forward(client, format_frame(can_id, extended, data, time.time()))
        elif cmd == b"echo" and len(tokens) == 1:
            self._reply(client, b"< echo >")
        elif cmd == b"open" and len(tokens) == 2 and client.channel is None:
            name = tokens[1].decode("ascii", "replace")
            if len(name) > 16:
                self._reply(client, b"< error channel name too long >")
                return
            client.channel = name
            self._reply(client, b"< ok >")
        elif cmd == b"rawmode" and len(tokens) == 1 and client.channel is not None:
            self._reply(client, b"< ok >")
            client.raw = True
            client.raw_at = time.monotonic() + RAW_GRACE_S
        elif cmd == b"bcmmode" and len(tokens) == 1 and client.channel is not None:
            client.raw = False
            self._reply(client, b"< ok >")
        else:
            self._reply(client, b"< error unknown command >")

    def _forward(self, sender: _Client, line: bytes) -> None:
        self.stats["frames_in"] += 1
        for c in self._clients.values():
            if c is sender or not c.raw or c.channel != sender.channel:
                continue
            if len(c.out) + len(line) > self.max_queue_bytes:
                c.dropped += 1
                self.stats["dropped"] += 1
                if c.dropped == 1 or c.dropped % 10000 == 0:
                    log.warning("client %s is not reading: %d frames dropped so far", c.peer, c.dropped)
                continue
            c.out += line
            self.stats["frames_out"] += 1
            self._dirty.add(c)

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

    def _flush_one(self, c: _Client) -> None:
        if c.sock not in self._clients:
            return
        if c.out:
            try:
                n = c.sock.send(c.out)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                self._drop(c, f"send failed: {exc}")
                return
            if n:
                del c.out[:n]
        want = bool(c.out)
        if want != c.want_write:
            c.want_write = want
            assert self._sel is not None
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if want else 0)
            self._sel.modify(c.sock, events, None)

    def _drop(self, client: _Client, why: str) -> None:
        if self._clients.pop(client.sock, None) is None:
            return
        self._dirty.discard(client)
        if self._sel is not None:
            with contextlib.suppress(KeyError, ValueError, OSError):
                self._sel.unregister(client.sock)
        with contextlib.suppress(OSError):
            client.sock.close()
        level = logging.DEBUG if why in ("disconnected", "broker stopping") else logging.INFO
        log.log(
            level,
            "client %s dropped (%s)%s",
            client.peer,
            why,
            f"; {client.dropped} frames dropped for it" if client.dropped else "",
        )


__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_MAX_QUEUE_BYTES",
    "DEFAULT_PORT",
    "Broker",
    "ProtocolError",
    "format_frame",
    "parse_send",
]
