"""Functional addressing: requests on 0x7DF served for TesterPresent and
DiagnosticSessionControl, answered on 0x7E8; other services and the NRCs ISO 14229-1 suppresses get no
answer; functional ``3E 80`` keeps a non-default session alive (what flash tools send) (issue 16, point 8)."""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator

import can
import pytest

from bus.dbc import diag_functional_id, diag_ids
from firmware_model.ecu import Ecu
from firmware_model.uds_server import UdsServer
from hil.ecu_node import EcuNode

_channels = itertools.count()
RESPONSE_ID = diag_ids()[1]
FUNCTIONAL_ID = diag_functional_id()
DEADLINE_S = 10.0


def test_server_functional_services_and_silence() -> None:
    s = UdsServer(Ecu(), s3_timeout=5.0)
    assert s.handle_functional(b"\x3e\x00", 0.0) == b"\x7e\x00"
    assert s.handle_functional(b"\x3e\x80", 0.0) is None  # suppressed positive response
    assert s.handle_functional(b"\x10\x03", 0.0)[:2] == b"\x50\x03"
    assert s.session == 0x03
    for t in (4.0, 8.0, 12.0):  # functional 3E 80 every 4 s: S3 (5 s) never expires
        assert s.handle_functional(b"\x3e\x80", t) is None
    s.poll(16.0)
    assert s.session == 0x03
    s.poll(17.5)
    assert s.session == 0x01  # no more TesterPresent: back to default after S3
    assert s.handle_functional(b"\x22\xf1\xa0", 20.0) is None  # ReadDataByIdentifier: not served functionally
    assert s.handle_functional(b"\x11\x01", 20.0) is None  # nor ECUReset
    assert s.handle_functional(b"\x10\x09", 20.0) is None  # 0x12 subFunctionNotSupported: suppressed
    assert s.handle_functional(b"\x3e\x00\x00", 20.0) == b"\x7f\x3e\x13"  # a length error is still sent
    assert s.counters.resets == 0


@pytest.fixture
def node_bus() -> Iterator[tuple[EcuNode, can.BusABC]]:
    ch = f"functional{next(_channels)}"
    ebus, tbus = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    node = EcuNode(ebus, Ecu()).start()
    try:
        yield node, tbus
    finally:
        node.stop()
        ebus.shutdown()
        tbus.shutdown()


def send_single_frame(bus: can.BusABC, arbitration_id: int, payload: bytes) -> None:
    data = bytes((len(payload),)) + payload
    bus.send(can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data.ljust(8, b"\xcc")))


def next_response(bus: can.BusABC) -> bytes:
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        msg = bus.recv(0.1)
        if msg is not None and msg.arbitration_id == RESPONSE_ID:
            return bytes(msg.data[1 : 1 + (msg.data[0] & 0x0F)])
    raise AssertionError("no response on 0x7E8")


def test_functional_requests_over_the_bus(node_bus: tuple[EcuNode, can.BusABC]) -> None:
    node, bus = node_bus
    send_single_frame(bus, FUNCTIONAL_ID, b"\x10\x03")
    assert next_response(bus)[:2] == b"\x50\x03"
    # unanswered requests, each followed by an answered one: the next response is the answered one's
    for silent in (b"\x3e\x80", b"\x22\xf1\xa0", b"\x10\x09", b"\x31\x01\xff\x01"):
        send_single_frame(bus, FUNCTIONAL_ID, silent)
        send_single_frame(bus, FUNCTIONAL_ID, b"\x3e\x00")
        assert next_response(bus) == b"\x7e\x00", silent.hex()
    assert node.server is not None and node.server.session == 0x03
    send_single_frame(bus, diag_ids()[0], b"\x22\xf1\x86")  # physical still works: session is extended
    assert next_response(bus) == b"\x62\xf1\x86\x03"
