"""firmware.slcan_bus.BulkSlcanBus: python-can's slcan protocol on a loopback socket with bulk reads and writes --
the same bytes on the wire as python-can's own slcanBus, frames parsed across any chunking."""

from __future__ import annotations

import contextlib
import socket
import threading
import time

import can
import pytest

from firmware.slcan_bus import BulkSlcanBus

WAIT_S = 30.0
MSGS = [
    can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01\x02"),
    can.Message(arbitration_id=0x1ABCDE, is_extended_id=True, data=bytes(range(8))),
    can.Message(arbitration_id=0x7E0, is_extended_id=False, is_remote_frame=True, dlc=3),
]


class Peer:
    """A loopback TCP server standing in for the board's UART: records what it gets, sends what it is told."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.conn: socket.socket | None = None
        self.got = bytearray()
        self._accepted = threading.Event()
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        self.conn, _ = self.server.accept()
        self._accepted.set()
        with contextlib.suppress(OSError):  # closed by close()
            while chunk := self.conn.recv(4096):
                self.got.extend(chunk)

    def bytes_after(self, n: int) -> bytes:
        deadline = time.monotonic() + WAIT_S
        while len(self.got) < n and time.monotonic() < deadline:
            time.sleep(0.01)  # polling a recording thread, bounded
        return bytes(self.got)

    def send(self, data: bytes) -> None:
        assert self._accepted.wait(WAIT_S) and self.conn is not None
        self.conn.sendall(data)

    def close(self) -> None:
        if self.conn is not None:
            with contextlib.suppress(OSError):
                self.conn.shutdown(socket.SHUT_RDWR)
            self.conn.close()
        self.server.close()


def _open(cls: type, peer: Peer) -> can.BusABC:
    return cls(channel=f"socket://127.0.0.1:{peer.port}", sleep_after_open=0)


def test_send_many_writes_what_python_cans_slcan_writes():
    wire = {}
    for name, cls in (("python-can", can.interfaces.slcan.slcanBus), ("bulk", BulkSlcanBus)):
        peer = Peer()
        bus = _open(cls, peer)
        try:
            opened = len(peer.bytes_after(1))
            if name == "bulk":
                bus.send_many(MSGS)
            else:
                for m in MSGS:
                    bus.send(m)
            expect = opened + sum(len(x) for x in (b"t12320102\r", b"T1ABCDE8" + b"0001020304050607\r", b"r7E03\r"))
            wire[name] = peer.bytes_after(expect)
        finally:
            bus.shutdown()
            peer.close()
    assert wire["bulk"] == wire["python-can"] and b"t12320102\rT001ABCDE8" in wire["bulk"]


@pytest.mark.parametrize("split", [1, 3, 7, 1000])
def test_frames_split_anywhere_or_together_are_parsed(split):
    text = b"z\rt12320102\rT001ABCDE80001020304050607\r\x07r7E03\r"
    peer = Peer()
    bus = _open(BulkSlcanBus, peer)
    try:
        for i in range(0, len(text), split):
            peer.send(text[i : i + split])
        got = []
        deadline = time.monotonic() + WAIT_S
        while len(got) < 3 and time.monotonic() < deadline:
            msg = bus.recv(0.5)
            if msg is not None:
                got.append(msg)
        assert [(m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data)) for m in got] == [
            (0x123, False, False, b"\x01\x02"),
            (0x1ABCDE, True, False, bytes(range(8))),
            (0x7E0, False, True, b""),
        ]
    finally:
        bus.shutdown()
        peer.close()


def test_the_board_closing_the_link_is_an_error_not_silence():
    peer = Peer()
    bus = _open(BulkSlcanBus, peer)
    try:
        peer.bytes_after(1)
        peer.close()
        with pytest.raises(can.CanOperationError):
            deadline = time.monotonic() + WAIT_S
            while time.monotonic() < deadline:
                bus.recv(0.2)
    finally:
        bus.shutdown()
