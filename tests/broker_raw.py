"""A hand-driven socketcand client speaking bytes, for the broker's tests (raw sockets, no python-can)."""

from __future__ import annotations

import socket
import time

from bus.broker import RAW_GRACE_S, Broker


class Raw:
    """One TCP connection to a broker; reads lines up to a token with a deadline."""

    def __init__(self, broker: Broker | tuple[str, int], rcvbuf: int | None = None) -> None:
        self.sock = socket.socket()
        if rcvbuf:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(5)
        self.sock.connect(broker.address if isinstance(broker, Broker) else broker)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = b""

    def read_until(self, token: bytes, timeout: float = 5.0) -> bytes:
        deadline = time.monotonic() + timeout
        while token not in self.buf:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError(f"closed; got {self.buf!r}")
            self.buf += chunk
        i = self.buf.index(token) + len(token)
        out, self.buf = self.buf[:i], self.buf[i:]
        return out

    def line(self, timeout: float = 5.0) -> bytes:
        return self.read_until(b">", timeout)

    def silent(self, timeout: float = 0.2) -> bool:
        """True if nothing arrives within ``timeout`` (a bounded wait, for 'no frame was sent' checks)."""
        if self.buf:
            return False
        self.sock.settimeout(timeout)
        try:
            chunk = self.sock.recv(65536)
        except TimeoutError:
            return True
        self.buf += chunk
        return False

    def cmd(self, line: bytes, reply: bytes) -> None:
        self.sock.sendall(line)
        got = self.read_until(b">")
        assert got == reply, got

    def opened(self, channel: bytes = b"can0") -> Raw:
        assert self.read_until(b">") == b"< hi >"
        self.cmd(b"< open " + channel + b" >", b"< ok >")
        return self

    def raw_mode(self, channel: bytes = b"can0") -> Raw:
        self.opened(channel)
        self.cmd(b"< rawmode >", b"< ok >")
        time.sleep(RAW_GRACE_S * 2)
        return self

    def closed(self, timeout: float = 5.0) -> bool:
        self.sock.settimeout(timeout)
        try:
            while True:
                chunk = self.sock.recv(65536)
                if not chunk:
                    return True
                self.buf += chunk
        except (ConnectionResetError, BrokenPipeError):
            return True
        except TimeoutError:
            return False

    def close(self) -> None:
        self.sock.close()
