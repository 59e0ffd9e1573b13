"""python-can's socketcand client with one fix: a closed connection is an error, not a busy loop.

python-can 4.6's ``SocketCanDaemonBus._recv_internal`` treats ``recv() == b''``
(the server closed the socket) as "no data yet", so every later ``recv`` (and a
Notifier thread) spins at 100 % CPU once the broker or daemon goes away. This
subclass peeks before handing over to python-can's own reader and raises
``can.CanOperationError`` on end-of-stream. Everything else -- the handshake,
the protocol, ``tcp_tune`` -- is python-can's code, unchanged.
"""

from __future__ import annotations

import select
import socket

import can
from can.interfaces.socketcand.socketcand import SocketCanDaemonBus


class SocketcandBus(SocketCanDaemonBus):
    """:class:`SocketCanDaemonBus` that raises when the server closes the connection."""

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        buffered = getattr(self, "_SocketCanDaemonBus__message_buffer", None)
        sock: socket.socket | None = getattr(self, "_SocketCanDaemonBus__socket", None)
        if buffered or sock is None:  # frames already parsed, or a python-can without these internals
            return super()._recv_internal(timeout)
        try:
            ready, _, _ = select.select([sock], [], [], timeout)
            if not ready:
                return None, False
            head = sock.recv(1, socket.MSG_PEEK)
        except OSError as exc:
            raise can.CanOperationError(f"socketcand connection lost: {exc}") from exc
        if not head:
            raise can.CanOperationError(f"socketcand server closed the connection ({self.channel_info})")
        return super()._recv_internal(0)


__all__ = ["SocketcandBus"]
