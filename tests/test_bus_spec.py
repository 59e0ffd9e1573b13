"""Bus specs: every form opens the right python-can bus, and bad specs get one clear error."""

from __future__ import annotations

import collections
import socket
import threading
import time

import can
import pytest

from bus.spec import BusSpecError, open_bus, parse_socketcand_url, socketcan_supported

SENT = (0x123, False, b"\x01\x02")  #: the frame _exchange sends: id, extended, data


def _exchange(a: can.BusABC, b: can.BusABC) -> tuple[int, bool, bytes] | None:
    """Send SENT on ``a``; what ``b`` receives within 2 s as (id, extended, data), None if nothing."""
    a.send(can.Message(arbitration_id=SENT[0], is_extended_id=SENT[1], data=SENT[2]))
    got = b.recv(2.0)
    return None if got is None else (got.arbitration_id, got.is_extended_id, bytes(got.data))


def test_virtual_with_and_without_channel() -> None:
    a, b, other = open_bus("virtual:spec1"), open_bus("virtual:spec1"), open_bus("virtual")
    try:
        assert _exchange(a, b) == SENT
        assert other.recv(0.05) is None  # default channel is another bus
        assert other.channel_info and "rover" in str(other.channel_info)
    finally:
        for bus in (a, b, other):
            bus.shutdown()


def test_generic_interface_channel_form() -> None:
    bus = open_bus("virtual:generic", receive_own_messages=True)
    try:
        assert _exchange(bus, bus) == SENT  # kwargs reach can.Bus: receive_own_messages
    finally:
        bus.shutdown()


@pytest.mark.parametrize(
    "spec, fragment",
    [
        ("", "empty"),
        ("nosuchiface:0", "unknown bus interface"),
        ("virtual:", "empty channel"),
        ("socketcand://", "malformed socketcand"),
        ("socketcand://127.0.0.1:notaport/can0", "malformed port"),
        ("socketcand://127.0.0.1:1/a/b", "bad socketcand channel"),
        ("socketcan", "needs an interface"),
    ],
)
def test_malformed_specs(spec: str, fragment: str) -> None:
    with pytest.raises(BusSpecError, match=fragment):
        open_bus(spec)


def test_socketcand_url_defaults() -> None:
    assert parse_socketcand_url("socketcand://localhost") == ("localhost", 29536, "can0")
    assert parse_socketcand_url("socketcand://127.0.0.1:1234/vcan3") == ("127.0.0.1", 1234, "vcan3")


def test_unreachable_broker_is_a_quick_clear_error(refused_port: int) -> None:
    with pytest.raises(BusSpecError, match=r"unreachable.*rover bus serve"):
        open_bus(f"socketcand://127.0.0.1:{refused_port}/can0")


def test_a_server_that_is_not_socketcand() -> None:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)

    def serve() -> None:
        conn, _ = srv.accept()
        conn.sendall(b"HTTP/1.0 400 nope\r\n\r\n")
        conn.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        with pytest.raises(BusSpecError, match="not a socketcand server"):
            open_bus(f"socketcand://127.0.0.1:{srv.getsockname()[1]}/can0")
    finally:
        t.join(2)
        srv.close()


def test_no_spec_uses_python_can_environment(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "fromenv")
    bus, peer = open_bus(None), open_bus("virtual:fromenv")
    try:
        assert _exchange(peer, bus) == SENT
    finally:
        bus.shutdown()
        peer.shutdown()


def test_no_spec_uses_canrc_file(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    monkeypatch.delenv("CAN_CHANNEL", raising=False)
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = fromrc\n")
    bus, peer = open_bus(None), open_bus("virtual:fromrc")
    try:
        assert _exchange(peer, bus) == SENT
    finally:
        bus.shutdown()
        peer.shutdown()


def test_no_spec_canrc_socketcand_uses_host_and_port(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    from bus.broker import Broker

    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    monkeypatch.delenv("CAN_CHANNEL", raising=False)
    with Broker(port=0) as broker:
        host, port = broker.address
        (tmp_path / ".canrc").write_text(
            f"[default]\ninterface = socketcand\nchannel = rc\nhost = {host}\nport = {port}\n"
        )
        bus, peer = open_bus(None), open_bus(broker.url("rc"))
        try:
            time.sleep(0.03)
            assert _exchange(peer, bus) == SENT
        finally:
            bus.shutdown()
            peer.shutdown()


def test_no_spec_and_no_config_falls_back_to_virtual(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    monkeypatch.delenv("CAN_CHANNEL", raising=False)
    bus, peer = open_bus(None), open_bus("virtual")
    try:
        assert _exchange(peer, bus) == SENT
    finally:
        bus.shutdown()
        peer.shutdown()


@pytest.mark.skipif(socketcan_supported(), reason="this kernel has AF_CAN; the unsupported path cannot be seen")
def test_socketcan_without_kernel_support_is_a_clear_error() -> None:
    with pytest.raises(BusSpecError, match="no AF_CAN"):
        open_bus("socketcan:vcan0")


@pytest.mark.skipif(not socketcan_supported(), reason="kernel lacks AF_CAN (no can/vcan module): SocketCAN untestable")
def test_socketcan_vcan0_exchange() -> None:
    try:
        a, b = open_bus("socketcan:vcan0"), open_bus("socketcan:vcan0")
    except BusSpecError as exc:
        pytest.skip(f"AF_CAN present but vcan0 not configured: {exc}")
    try:
        assert _exchange(a, b) == SENT
    finally:
        a.shutdown()
        b.shutdown()


def test_python_can_socketcand_internals_are_where_the_adapter_looks(broker):
    """The one adapter to python-can's private socketcand parts: fails loudly when a release moves them."""
    from bus.socketcand_client import SocketcandInternals, socketcand_internals

    bus = open_bus(broker.url("internals"))
    try:
        internals = socketcand_internals(bus)
        assert isinstance(internals, SocketcandInternals), (
            "python-can renamed SocketCanDaemonBus.__message_buffer / __socket / _tcp_send: update "
            "bus.socketcand_client.socketcand_internals (the rest of the project only uses the adapter)"
        )
        assert internals.sock.fileno() >= 0 and internals.sock.getpeername()[:2] == tuple(broker.address)
        assert internals.message_buffer == collections.deque()  # python-can's parsed frames: none yet
        assert internals.raw_send == bus._tcp_send  # type: ignore[attr-defined]
    finally:
        bus.shutdown()
