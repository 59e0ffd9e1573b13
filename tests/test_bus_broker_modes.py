"""The broker's socketcand modes against upstream's protocol: BCM jobs, control mode, error frames, NO_BUS, beacon."""

from __future__ import annotations

import re
import socket
import time

import can
import pytest
from support import Raw

from bus.broker import BEACON_PORT, Broker
from bus.spec import open_bus

BCM_LINE = re.compile(rb"< frame ([0-9A-F]+) (\d+)\.(\d{6}) ((?:[0-9A-F]{2} )*) >")


def bcm_frame(line: bytes) -> tuple[int, bytes]:
    m = BCM_LINE.fullmatch(line)
    assert m is not None, line
    return int(m.group(1), 16), bytes.fromhex(m.group(4).decode())


def test_bcm_client_receives_only_what_it_subscribed_to(broker: Broker) -> None:
    tx = Raw(broker).raw_mode()
    bcm = Raw(broker).opened()  # BCM is the mode after open
    bcm.sock.sendall(b"< subscribe 0 0 123 >< subscribe 0 0 1ABCDEF0 >")
    bcm.cmd(b"< echo >", b"< echo >")
    tx.sock.sendall(b"< send 124 1 1 >< send 123 2 11 22 >< send 1ABCDEF0 1 3 >< send 00000123 1 4 >")
    line = bcm.line()
    assert re.fullmatch(rb"< frame 123 \d+\.\d{6} 11 22  >", line), line  # upstream's BCM format, bytes spaced
    assert bcm_frame(bcm.line()) == (0x1ABCDEF0, b"\x03")
    assert bcm.silent()  # 0x124 and the extended 0x123 were not subscribed
    bcm.sock.sendall(b"< unsubscribe 123 >")
    bcm.cmd(b"< echo >", b"< echo >")
    tx.sock.sendall(b"< send 123 1 5 >< send 1ABCDEF0 1 6 >")
    assert bcm_frame(bcm.line()) == (0x1ABCDEF0, b"\x06")
    assert bcm.silent()


def test_bcm_subscribe_throttle_sends_the_latest_after_the_interval(broker: Broker) -> None:
    tx = Raw(broker).raw_mode()
    bcm = Raw(broker).opened()
    bcm.sock.sendall(b"< subscribe 0 300000 200 >")  # at most one notification per 0.3 s
    bcm.cmd(b"< echo >", b"< echo >")
    tx.sock.sendall(b"".join(b"< send 200 1 %x >" % i for i in range(10)))
    assert bcm_frame(bcm.line()) == (0x200, b"\x00")  # the first at once
    t0 = time.monotonic()
    assert bcm_frame(bcm.line(timeout=5)) == (0x200, b"\x09")  # then only the latest, when the throttle ends
    assert time.monotonic() - t0 > 0.1  # not before the interval (lower bound only: a loaded box may be late)
    assert bcm.silent(0.5)


def test_bcm_content_filter_passes_changes_under_the_mask(broker: Broker) -> None:
    tx = Raw(broker).raw_mode()
    bcm = Raw(broker).opened()
    bcm.sock.sendall(b"< filter 0 0 300 2 FF 0F >")
    bcm.cmd(b"< echo >", b"< echo >")
    for data, passes in [(b"1 10", True), (b"1 20", False), (b"1 21", True), (b"2 21", True), (b"2 21", False)]:
        tx.sock.sendall(b"< send 300 2 " + data + b" >")
        if passes:
            assert bcm_frame(bcm.line())[1] == bytes(int(x, 16) for x in data.split())
        else:
            assert bcm.silent()


def test_bcm_cyclic_jobs_add_update_delete(broker: Broker) -> None:
    rx = Raw(broker).raw_mode()
    bcm = Raw(broker).opened()
    bcm.sock.sendall(b"< add 0 20000 321 2 AA 01 >")  # every 20 ms
    for _ in range(3):
        assert rx.line().endswith(b" AA01 >")
    bcm.sock.sendall(b"< update 321 1 BB >")  # new data, same timer
    while not rx.line().endswith(b" BB >"):
        pass
    bcm.sock.sendall(b"< delete 321 >")
    bcm.cmd(b"< echo >", b"< echo >")
    while not rx.silent(0.3):  # what was in flight before the delete
        rx.buf = b""
    bcm.sock.sendall(b"< add 0 0 322 0 >")  # interval 0: never sent (no TX_ANNOUNCE, as the kernel's BCM)
    assert rx.silent(0.3)


def test_bcm_jobs_end_when_the_client_leaves_bcm_mode(broker: Broker) -> None:
    rx = Raw(broker).raw_mode()
    bcm = Raw(broker).opened()
    bcm.sock.sendall(b"< add 0 10000 111 1 1 >")
    assert rx.line().endswith(b" 01 >")
    bcm.cmd(b"< rawmode >", b"< ok >")
    while not rx.silent(0.3):
        rx.buf = b""
    bcm.cmd(b"< rawmode >", b"< error unknown command >")  # already in raw mode: upstream says unknown


def test_bcm_malformed_commands_are_ignored(broker: Broker) -> None:
    bcm = Raw(broker).opened()
    for bad in (
        b"< add 1 >",
        b"< subscribe 0 x 123 >",
        b"< filter 0 0 123 2 FF >",
        b"< delete >",
        b"< add 0 -1 123 0 >",
        b"< unsubscribe 1 2 >",
    ):
        bcm.sock.sendall(bad)
    bcm.cmd(b"< echo >", b"< echo >")
    assert broker.stats["bad_commands"] == 6
    bcm.cmd(b"< muxfilter 0 0 123 2 FF 00 00 00 00 00 00 00 33 FF FF FF FF FF FF FF >", b"< error unknown command >")


def test_control_mode_statistics(broker: Broker) -> None:
    tx, rx = Raw(broker).raw_mode(b"st"), Raw(broker).raw_mode(b"st")
    ctl = Raw(broker).opened(b"st")
    ctl.cmd(b"< controlmode >", b"< ok >")
    tx.sock.sendall(b"< send 100 2 1 2 >< send 101 3 1 2 3 >")
    rx.line()
    rx.line()
    ctl.sock.sendall(b"< statistics 50 >")
    stat = re.compile(rb"< stat (\d+) (\d+) (\d+) (\d+) >")
    for _ in range(3):  # periodic
        m = stat.fullmatch(ctl.line())
        assert m is not None and tuple(map(int, m.groups())) == (5, 2, 5, 2)
    ctl.sock.sendall(b"< statistics 0 >")
    ctl.cmd(b"< echo >", b"< echo >")
    while not ctl.silent(0.2):  # a stat line may have been on its way
        ctl.buf = b""
    ctl.cmd(b"< send 100 0 >", b"< error unknown command >")  # no CAN in control mode


def test_bus_setting_commands_answered_as_upstream_on_a_virtual_bus(broker: Broker) -> None:
    c = Raw(broker)
    assert c.line() == b"< hi >"
    c.sock.sendall(b"< can0 B 500000 875 0 0 0 0 0 0 >")
    assert c.closed()
    assert c.buf == b"< error configuring interface can0 > \n"
    c = Raw(broker)
    assert c.line() == b"< hi >"
    c.sock.sendall(b"< can0 C 0 1 0 >")
    assert c.closed() and c.buf == b"< error configuring interface can0 > \n"
    c = Raw(broker)
    assert c.line() == b"< hi >"
    c.sock.sendall(b"< open " + b"x" * 17 + b" >")
    assert c.closed() and c.buf == b"< error could not open bus >"


def test_error_frames_reach_raw_clients_as_upstream_prints_them(broker: Broker) -> None:
    rx = Raw(broker).raw_mode()
    plant = Raw(broker).raw_mode()
    plant.sock.sendall(b"< senderror 20000004 >")  # CAN_ERR_FLAG | CAN_ERR_CRTL: the flag bit is masked off
    assert re.fullmatch(rb"< error 004 \d+\.\d{6} >", rx.line())
    broker.inject_error("can0", 0x040)  # CAN_ERR_BUSOFF, from the Python side
    assert re.fullmatch(rb"< error 040 \d+\.\d{6} >", rx.line())
    bus = open_bus(broker.url())
    try:
        plant.sock.sendall(b"< senderror 80 >")
        msg = bus.recv(5)
        assert msg is not None and msg.is_error_frame and msg.arbitration_id == 0x80
    finally:
        bus.shutdown()
    assert broker.stats["error_frames"] == 3


def test_python_can_client_sees_frames_and_survives_fd_and_remote_sends(broker: Broker) -> None:
    a, b = open_bus(broker.url()), open_bus(broker.url())
    try:
        a.send(can.Message(arbitration_id=0x125, is_fd=True, data=bytes(range(12)), is_extended_id=False))
        a.send(can.Message(arbitration_id=0x125, is_remote_frame=True, dlc=4, is_extended_id=False))
        a.send(can.Message(arbitration_id=0x1ABCDEF0, data=b"\x01\x02", is_extended_id=True))
        got = b.recv(5)
        assert got is not None and (got.arbitration_id, got.is_extended_id, bytes(got.data)) == (
            0x1ABCDEF0,
            True,
            b"\x01\x02",
        )
        assert broker.stats["fd_frame"] == 1 and broker.stats["remote_frame"] == 1
    finally:
        a.shutdown()
        b.shutdown()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_beacon_found_by_python_can_detect_beacon(monkeypatch: pytest.MonkeyPatch) -> None:
    from can.interfaces.socketcand import socketcand as pc

    port = _free_udp_port()
    monkeypatch.setattr(pc, "DEFAULT_SOCKETCAND_DISCOVERY_PORT", port)  # python-can binds ("", port) and listens
    with Broker(port=0, beacon_port=port, beacon_channels=("can0", "can1")) as b:
        found = pc.detect_beacon(timeout_ms=8000)
    assert sorted(found, key=lambda d: d["channel"]) == [
        {"interface": "socketcand", "host": "127.0.0.1", "port": b.address[1], "channel": ch} for ch in ("can0", "can1")
    ]


def test_no_beacon_by_default() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", BEACON_PORT))
        except OSError:
            pytest.skip(f"UDP port {BEACON_PORT} is in use here")
        s.settimeout(0.5)
        with Broker(port=0), pytest.raises(TimeoutError):  # a beacon would be sent at once, when the loop starts
            s.recv(1024)
