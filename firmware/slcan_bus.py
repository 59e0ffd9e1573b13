"""python-can's ``slcan`` interface on a TCP socket (the emulated board's UART), reading and writing in bulk.

python-can 4.6's ``slcanBus._read`` takes the serial port one byte at a time (a pyserial ``read(1)``, each a
``select`` and a ``recv`` for ``socket://``) and ``send`` writes and flushes every frame on its own. On the
board's link that is most of a cycle's host time. :class:`BulkSlcanBus` keeps python-can's protocol code
(the open sequence, the frame text, the line parser ``_recv_internal``) and replaces the two transport
methods: :meth:`BulkSlcanBus._read` takes whatever the socket holds in one ``recv`` and hands out one line
at a time; :meth:`BulkSlcanBus.send_many` writes several frames in one write (the bytes on the wire are
those of as many ``send`` calls). TCP_NODELAY is set on pyserial's socket (it leaves Nagle on).

The adapter to python-can's and pyserial's private parts (``serialPortOrig``, ``_buffer``, ``_socket``) is
:func:`_raw_socket` and this class; a release that renames them fails ``tests/test_pil_qemu.py``.
"""

from __future__ import annotations

import select
import socket
import time

import can
from can.interfaces.slcan import slcanBus

from bus.socketcand_client import frame_sender

READ_CHUNK = 4096  #: bytes taken from the socket per ``recv``
LINE_ENDS = (0x0D, 0x07)  #: SLCAN's OK (CR) and ERROR (BEL) end every answer and frame


def _raw_socket(bus: slcanBus) -> socket.socket:
    sock = getattr(getattr(bus, "serialPortOrig", None), "_socket", None)
    if not isinstance(sock, socket.socket):
        raise can.CanInitializationError("slcan: not a socket:// channel (pyserial's socket handler changed?)")
    return sock


class BulkSlcanBus(slcanBus):
    """``slcanBus`` on a ``socket://`` channel, reading what is there and writing frames together."""

    def __init__(self, channel: str, **kwargs: object) -> None:
        self._batch: list[bytes] | None = None
        super().__init__(channel, **kwargs)  # type: ignore[arg-type]
        _raw_socket(self).setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def _write(self, string: str) -> None:
        line = string.encode() + self.LINE_TERMINATOR
        if self._batch is not None:
            self._batch.append(line)
            return
        self._write_bytes(line)

    def _write_bytes(self, data: bytes) -> None:
        try:
            self.serialPortOrig.write(data)  # pyserial's socket write: select + send until all is out
        except OSError as exc:  # pyserial's SerialException (and its timeout) are OSErrors
            raise can.CanOperationError(f"Could not write to serial device: {exc}") from exc

    def send_many(self, msgs: list[can.Message]) -> None:
        """``send`` each of ``msgs`` (python-can's frame text), all in one write."""
        self._batch = []
        try:
            for msg in msgs:
                super().send(msg)
            data = b"".join(self._batch)
        finally:
            self._batch = None
        self._write_bytes(data)

    def _line(self) -> str | None:
        buf = self._buffer
        for i, b in enumerate(buf):
            if b in LINE_ENDS:
                line = bytes(buf[: i + 1]).decode()
                del buf[: i + 1]
                return line
        return None

    def _read(self, timeout: float | None) -> str | None:
        line = self._line()
        if line is not None:
            return line
        sock = _raw_socket(self)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                ready, _, _ = select.select([sock], [], [], wait)
                chunk = sock.recv(READ_CHUNK) if ready else b""
            except BlockingIOError:  # pyserial's socket is non-blocking: a wake-up without data
                ready, chunk = [], b""
            except OSError as exc:
                raise can.CanOperationError(f"Could not read from serial device: {exc}") from exc
            if ready and not chunk:
                raise can.CanOperationError("Could not read from serial device: the board closed the link")
            self._buffer.extend(chunk)
            line = self._line()
            if line is not None or (deadline is not None and time.monotonic() >= deadline):
                return line


def send_frames(bus: can.BusABC, msgs: list[can.Message]) -> None:
    """``msgs`` in one write on a :class:`BulkSlcanBus` or a socketcand bus (:func:`bus.socketcand_client.
    frame_sender`), else ``bus.send`` each."""
    if isinstance(bus, BulkSlcanBus):
        bus.send_many(msgs)
    else:
        frame_sender(bus)(msgs)


__all__ = ["BulkSlcanBus", "send_frames"]
