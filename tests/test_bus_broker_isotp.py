"""The broker's ISO-TP mode: a client without an ISO-TP stack reaches the ECU's UDS server through the broker.

The tester side is udsoncan over :class:`IsotpModeConnection`, which speaks
socketcand's ``isotpmode`` (``isotpconf`` / ``sendpdu`` / ``pdu``) on one TCP
socket; the ECU is the real :class:`EcuNode` on a python-can socketcand bus.
"""

from __future__ import annotations

import re
import socket
import time
from collections.abc import Iterator

import pytest
from support import GOOD, Raw
from udsoncan.client import Client
from udsoncan.connections import BaseConnection

from bus.broker import Broker
from bus.isotp_link import ISOTP_PADDING, diag_ids
from bus.spec import open_bus
from firmware_model.ecu import Ecu, Flash
from firmware_model.genome import image_crc as genome_crc
from firmware_model.spec import DID_ACTIVE_CRC, DID_ECU_STATE, DID_FAULTS, DID_SOFTWARE_VERSION, DID_VERIFY_RESULT
from hil.ecu_node import EcuNode
from hil.tester import client_config

PDU_LINE = re.compile(rb"< pdu (\d+)\.(\d{6}) ([0-9A-F]*) >")


class IsotpModeConnection(BaseConnection):
    """udsoncan connection over socketcand's ISO-TP mode: the broker does the ISO-TP."""

    def __init__(self, address: tuple[str, int], channel: str, txid: int, rxid: int) -> None:
        super().__init__("isotpmode")
        self.address, self.channel, self.txid, self.rxid = address, channel, txid, rxid
        self.sock: socket.socket | None = None
        self.buf = b""

    def _line(self, timeout: float | None) -> bytes | None:
        assert self.sock is not None
        deadline = None if timeout is None else time.monotonic() + timeout
        while b">" not in self.buf:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return None
            self.sock.settimeout(left)
            try:
                chunk = self.sock.recv(65536)
            except TimeoutError:
                return None
            if not chunk:
                raise ConnectionError("broker closed the connection")
            self.buf += chunk
        i = self.buf.index(b">") + 1
        line, self.buf = self.buf[:i].strip(), self.buf[i:]
        return line

    def _expect(self, reply: bytes) -> None:
        got = self._line(5.0)
        if got != reply:
            raise ConnectionError(f"expected {reply!r}, got {got!r}")

    def open(self) -> IsotpModeConnection:
        self.sock = socket.create_connection(self.address, timeout=5)
        self._expect(b"< hi >")
        self.sock.sendall(f"< open {self.channel} >".encode())
        self._expect(b"< ok >")
        self.sock.sendall(b"< isotpmode >")
        self._expect(b"< ok >")
        # flags 0x004 = CAN_ISOTP_TX_PADDING; blocksize 0, stmin 0, wftmax 0, txpad as the ECU's stack
        self.sock.sendall(f"< isotpconf {self.txid:03X} {self.rxid:03X} 4 0 0 0 {ISOTP_PADDING:02X} >".encode())
        self.sock.sendall(b"< echo >")
        self._expect(b"< echo >")
        return self

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def is_open(self) -> bool:
        return self.sock is not None

    def specific_send(self, payload: bytes, timeout: float | None = None) -> None:
        assert self.sock is not None
        self.sock.sendall(b"< sendpdu " + payload.hex().upper().encode() + b" >")

    def specific_wait_frame(self, timeout: float | None = None) -> bytes | None:
        line = self._line(timeout)
        if line is None:
            return None
        m = PDU_LINE.fullmatch(line)
        if m is None:
            raise ConnectionError(f"unexpected line {line!r}")
        return bytes.fromhex(m.group(3).decode())

    def empty_rxqueue(self) -> None:
        self.buf = b""


@pytest.fixture
def ecu_on_broker() -> Iterator[tuple[Broker, Ecu]]:
    ecu = Ecu(Flash(active_image=GOOD))
    with Broker(port=0) as br:
        bus = open_bus(br.url("uds"))
        node = EcuNode(bus, ecu).start()
        try:
            yield br, ecu
        finally:
            node.stop()
            bus.shutdown()


def test_udsoncan_over_isotpmode_reads_the_ecu(ecu_on_broker: tuple[Broker, Ecu]) -> None:
    broker, ecu = ecu_on_broker
    req, resp = diag_ids()
    conn = IsotpModeConnection(broker.address, "uds", req, resp)
    dids = [DID_ECU_STATE, DID_ACTIVE_CRC, DID_FAULTS, DID_VERIFY_RESULT, DID_SOFTWARE_VERSION]
    with Client(conn, config=client_config(2.0)) as client:  # type: ignore[arg-type]
        client.tester_present()  # single frames both ways
        for _ in range(3):  # an 11-byte request (FF + CF, the ECU's flow control) and a long answer
            values = client.read_data_by_identifier(dids).service_data.values
            crc = values[DID_ACTIVE_CRC]
            assert int(crc[0] if isinstance(crc, tuple) else crc) == ecu.active_crc == genome_crc(GOOD)
    assert broker.stats["bad_commands"] == 0


def test_isotpmode_segments_a_long_pdu_on_the_bus(ecu_on_broker: tuple[Broker, Ecu]) -> None:
    broker, _ = ecu_on_broker
    spy = Raw(broker).raw_mode(b"uds")
    c = Raw(broker).opened(b"uds")
    c.cmd(b"< isotpmode >", b"< ok >")
    c.sock.sendall(b"< sendpdu 00 >")  # before isotpconf: ignored, as upstream
    c.sock.sendall(b"< isotpconf 7A0 7A8 4 0 0 0 AA >< sendpdu " + bytes(range(20)).hex().encode() + b" >")
    first = spy.line()
    while b" 7A0 " not in first:  # the ECU's heartbeat shares the bus
        first = spy.line()
    assert re.fullmatch(rb"< frame 7A0 \d+\.\d{6} 1014000102030405 >", first), first  # First Frame, 20 bytes
    # nobody answers with a flow control; the channel times out (can-isotp's 1 s) and stays usable
    c.cmd(b"< echo >", b"< echo >")
    end = time.monotonic() + 0.3
    while time.monotonic() < end:  # no consecutive frames without a flow control
        assert spy.silent(0.05) or b" 7A0 " not in spy.line()
    c.sock.sendall(b"< sendpdu 0102 >")
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:  # once the failed transfer is abandoned, the single frame goes out
        line = spy.line(timeout=max(0.5, deadline - time.monotonic()))
        if line.endswith(b" 020102AAAAAAAAAA >"):
            break
    else:
        pytest.fail("the single frame never came")
    c.sock.sendall(b"< sendpdu 123 >")  # an odd number of hex digits: logged and ignored
    c.cmd(b"< echo >", b"< echo >")
    assert broker.stats["bad_commands"] >= 1
