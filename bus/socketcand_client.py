"""python-can's socketcand client with one fix, and the one adapter to its private parts.

python-can 4.6's ``SocketCanDaemonBus._recv_internal`` treats ``recv() == b''``
(the server closed the socket) as "no data yet", so every later ``recv`` (and a
Notifier thread) spins at 100 % CPU once the broker or daemon goes away.
:class:`SocketcandBus` peeks before handing over to python-can's own reader and raises
``can.CanOperationError`` on end-of-stream. Everything else -- the handshake,
the protocol, ``tcp_tune`` -- is python-can's code, unchanged.

python-can has no public API for either need here (peeking at its socket, writing several
``< send >`` commands at once), so :func:`socketcand_internals` is the one place that
reaches into the client's private attributes; ``tests/test_bus_spec.py`` fails with a
clear message when a python-can release renames them.
"""

from __future__ import annotations

import select
import socket
from collections.abc import Callable
from dataclasses import dataclass

import can
from can.interfaces.socketcand import socketcand as _scd
from can.interfaces.socketcand.socketcand import SocketCanDaemonBus


@dataclass(frozen=True)
class SocketcandInternals:
    """The private parts of python-can's socketcand client this project uses."""

    message_buffer: object  #: frames already parsed and not yet handed out (a deque)
    sock: socket.socket
    raw_send: Callable[[str], None]  #: writes protocol text as it is (``_tcp_send``)


def socketcand_internals(bus: can.BusABC) -> SocketcandInternals | None:
    """The adapter to python-can's socketcand client: None for another interface, or when this python-can
    lacks the private attributes (the callers then fall back to the public API)."""
    if not isinstance(bus, SocketCanDaemonBus):
        return None
    buffer = getattr(bus, "_SocketCanDaemonBus__message_buffer", None)
    sock = getattr(bus, "_SocketCanDaemonBus__socket", None)
    raw_send = getattr(bus, "_tcp_send", None)
    if buffer is None or not isinstance(sock, socket.socket) or not callable(raw_send):
        return None
    return SocketcandInternals(buffer, sock, raw_send)


class SocketcandBus(SocketCanDaemonBus):
    """:class:`SocketCanDaemonBus` that raises when the server closes the connection."""

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        internals = socketcand_internals(self)
        if internals is None or internals.message_buffer:  # frames already parsed, or unknown internals
            return super()._recv_internal(timeout)
        try:
            ready, _, _ = select.select([internals.sock], [], [], timeout)
            if not ready:
                return None, False
            head = internals.sock.recv(1, socket.MSG_PEEK)
        except OSError as exc:
            raise can.CanOperationError(f"socketcand connection lost: {exc}") from exc
        if not head:
            raise can.CanOperationError(f"socketcand server closed the connection ({self.channel_info})")
        return super()._recv_internal(0)


def frame_sender(bus: can.BusABC) -> Callable[[list[can.Message]], None]:
    """A function sending a cycle's frames in order, in one write where the interface allows it.

    python-can's socketcand client writes every frame as its own TCP segment (with
    TCP_NODELAY each ``sendall`` costs ~150 us on loopback, 4 per cycle); the protocol is
    a byte stream, so the same ``< send ... >`` commands go out in one write: the bytes on
    the wire are those of four ``bus.send`` calls. Other interfaces: ``bus.send`` per frame.
    """
    internals = socketcand_internals(bus)
    if internals is not None:
        raw_send, to_ascii = internals.raw_send, _scd.convert_can_message_to_ascii_message

        def send_joined(frames: list[can.Message]) -> None:
            raw_send("".join([to_ascii(f) for f in frames]))

        return send_joined
    send = bus.send

    def send_each(frames: list[can.Message]) -> None:
        for f in frames:
            send(f)

    return send_each


__all__ = ["SocketcandBus", "SocketcandInternals", "frame_sender", "socketcand_internals"]
