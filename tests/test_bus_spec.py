"""Bus specs: every form opens the right python-can bus, and bad specs get one clear error."""

from __future__ import annotations

import collections
import socket
import threading
import time

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bus.spec import (
    BusSpecError,
    open_bus,
    parse_socketcand_url,
    parse_spec,
    socketcan_supported,
    spec_from_parts,
    spec_interface,
)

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


# --- python-can's own form: INTERFACE[:CHANNEL]?KEY=VALUE and -i/-c/--bus-kwargs (issue 24) ---------------------


def _exchange_within(a: can.BusABC, b: can.BusABC, timeout_s: float = 10.0) -> tuple[int, bool, bytes] | None:
    """:func:`_exchange`, repeated until ``b`` gets the frame or ``timeout_s`` passes (a socketcand client's
    subscription reaches the broker a moment after the bus opens)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if (got := _exchange(a, b)) is not None:
            return got
    return None


def test_query_kwargs_reach_can_bus_cast_as_python_can_casts_them() -> None:
    bus = open_bus("virtual:kwq?receive_own_messages=True")  # "True" -> True: the bus hears itself
    try:
        assert _exchange(bus, bus) == SENT
    finally:
        bus.shutdown()


def test_python_can_socketcand_form_opens_our_broker(broker) -> None:
    host, port = broker.address
    spec = f"socketcand:pcform?host={host}&port={port}"
    assert parse_spec(spec) == parse_spec(broker.url("pcform"))  # the same bus as the URL form
    a, b = open_bus(spec), open_bus(broker.url("pcform"))
    try:
        assert _exchange_within(b, a) == SENT
        assert _exchange_within(a, b) == SENT
    finally:
        a.shutdown()
        b.shutdown()


def test_spec_from_parts_is_python_can_command_line_form(broker, monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    host, port = broker.address
    spec = spec_from_parts("socketcand", "parts", [f"host={host}", f"port={port}"])
    assert spec == broker.url("parts")
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    assert spec_from_parts(None, "x", ["receive_own_messages=True"]) == "virtual:x?receive_own_messages=True"
    monkeypatch.setenv("CAN_INTERFACE", "socketcand")  # no -i: python-can's configured interface
    assert spec_from_parts(None, "y", [f"host={host}", f"port={port}"]) == broker.url("y")


@pytest.mark.parametrize(
    "spec, fragment",
    [
        ("virtual?receive_own_messages", "malformed bus keyword argument"),
        ("virtual?1x=2", "malformed bus keyword argument"),
        ("virtual?a=1&a=2", "given twice"),
        ("socketcand:", "empty channel"),
        ("socketcand:c?port=http", "malformed port"),
        ("socketcand:c?port=70000", "not in 1..65535"),
        ("socketcand://127.0.0.1:1/c?host=x", "belong in the URL"),
    ],
)
def test_malformed_python_can_form(spec: str, fragment: str) -> None:
    with pytest.raises(BusSpecError, match=fragment):
        open_bus(spec)


@pytest.mark.parametrize(
    "interface, channel, kwargs, fragment",
    [
        ("nosuch", None, [], "unknown bus interface 'nosuch'"),
        ("virtual", "", [], "empty bus channel"),
        ("virtual", None, ["bitrate"], "expected KEY=VALUE"),
    ],
)
def test_malformed_parts(interface: str, channel: str | None, kwargs: list[str], fragment: str) -> None:
    with pytest.raises(BusSpecError, match=fragment):
        spec_from_parts(interface, channel, kwargs)


_names = st.from_regex(r"[a-z_][a-z0-9_]{0,8}", fullmatch=True)
_values = st.text(st.characters(codec="ascii", categories=("L", "N", "P", "S")), max_size=8)


@settings(max_examples=200, deadline=None)
@given(
    interface=st.sampled_from(["virtual", "pcan", "slcan", "socketcand"]),
    channel=st.none() | st.from_regex(r"[A-Za-z0-9_]{1,12}", fullmatch=True),
    kwargs=st.dictionaries(_names.filter(lambda k: k not in ("host", "port")), _values, max_size=3),
)
def test_every_config_survives_its_spec_string(interface: str, channel: str | None, kwargs: dict[str, str]) -> None:
    """What ``-i/-c/--bus-kwargs`` fold into one string is what a bench's child processes parse back."""
    spec = spec_from_parts(interface, channel, [f"{k}={v}" for k, v in kwargs.items()])
    config = parse_spec(spec)
    assert config.interface == interface and config.channel == channel
    assert {k: v for k, v in config.kwargs if k not in ("host", "port")} == kwargs
    assert parse_spec(config.to_spec()) == config


def test_spec_interface_reads_every_form() -> None:
    assert spec_interface("virtual:x?receive_own_messages=True") == spec_interface("virtual") == "virtual"
    assert spec_interface("socketcand:c?host=127.0.0.1") == spec_interface("socketcand://h:1/c") == "socketcand"
    assert spec_interface(None) is None and spec_interface("nosuch:0") is None
