"""The board's SLCAN (LAWICEL) engine, c/rfw_slcan.c, on the host build: commands, frames, errors, and
python-can's own slcan interface on both sides of it (over pyserial's ``loop://``)."""

from __future__ import annotations

import importlib.util

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware.build import host_compiler
from firmware.slcan_codec import Frame, SlcanEngine, format_frame

pytestmark = pytest.mark.skipif(host_compiler() is None, reason="no host C compiler (cc/gcc or $CC) on PATH")
needs_pyserial = pytest.mark.skipif(
    importlib.util.find_spec("serial") is None, reason="pyserial (python-can's slcan transport) not installed"
)

BEL = b"\a"


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ROVER_HIL_CACHE", str(tmp_path_factory.getbasetemp() / "rover-hil-cache"))


def opened() -> SlcanEngine:
    e = SlcanEngine()
    assert e.feed(b"O\r") == (b"\r", [])
    return e


def test_python_can_open_sequence_and_version():
    e = SlcanEngine()
    # python-can's slcanBus(bitrate=500000): close, S6, empty line (no FD data rate), open, and O again
    assert e.feed(b"C\rS6\r\rO\rO\r") == (b"\r" * 5, [])
    assert e.is_open == 1
    assert e.feed(b"V\r") == (b"V1013\r", [])  # python-can parses "Vhhss": hw 10, sw 13
    assert e.feed(b"v\rN\r") == (b"v13\rN0001\r", [])


def test_frames_are_passed_on_and_acknowledged():
    e = opened()
    replies, frames = e.feed(b"t1238DEADBEEF01020304\rT1ABCDEF02CAFE\rr7FF3\rR000000010\rt0000\r")
    assert replies == b"z\rZ\rz\rZ\rz\r"
    assert frames == [
        Frame(0x123, False, False, bytes.fromhex("DEADBEEF01020304"), 8),
        Frame(0x1ABCDEF0, True, False, b"\xca\xfe", 2),
        Frame(0x7FF, False, True, b"", 3),
        Frame(0x1, True, True, b"", 0),
        Frame(0x0, False, False, b"", 0),
    ]


def test_lower_case_hex_and_lf_are_taken():
    e = opened()
    assert e.feed(b"t1a22abcd\r\n") == (b"z\r", [Frame(0x1A2, False, False, b"\xab\xcd", 2)])


@pytest.mark.parametrize(
    "line",
    [
        b"t12",  # too short
        b"t1239",  # dlc 9
        b"t8001AA",  # 11-bit id above 0x7FF
        b"T200000001AA",  # 29-bit id above 0x1FFFFFFF
        b"t1232AA",  # fewer data bytes than the dlc
        b"t1231AABB",  # more
        b"t1231GG",  # not hex
        b"r1231AA",  # a remote frame with data
        b"X",  # unknown command
        b"S6",  # bit rate while open
        b"O1",  # trailing characters
        b"t" + b"0" * 40,  # longer than the line buffer
    ],
)
def test_malformed_lines_get_the_bell_and_pass_nothing(line):
    e = opened()
    assert e.feed(line + b"\r") == (BEL, [])
    assert e.feed(b"t1231AA\r") == (b"z\r", [Frame(0x123, False, False, b"\xaa", 1)])  # the engine goes on


def test_frames_while_closed_or_listening_are_refused():
    e = SlcanEngine()
    assert e.feed(b"t1231AA\r") == (BEL, [])
    assert e.feed(b"L\rt1231AA\r") == (b"\r" + BEL, [])
    assert e.feed(b"C\rS4\rO\rt1231AA\r") == (b"\r\r\rz\r", [Frame(0x123, False, False, b"\xaa", 1)])


def test_status_flags_report_an_overrun_once():
    e = opened()
    assert e.feed(b"F\r") == (b"F00\r", [])
    e.overrun()
    assert e.feed(b"F\rF\r") == (b"F08\rF00\r", [])


def test_format_is_the_lawicel_line():
    assert format_frame(Frame(0x110, data=bytes(range(8)))) == b"t11080001020304050607\r"
    assert format_frame(Frame(0x1F0C0001, ext=True, data=b"\x0a")) == b"T1F0C0001" + b"10A\r"
    assert format_frame(Frame(0x7E8, rtr=True, dlc=2)) == b"r7E82\r"
    assert format_frame(Frame(0x800, data=b"")) == b""  # not an 11-bit id
    assert format_frame(Frame(0x1, dlc=9)) == b""


frames = st.builds(
    lambda ext, rtr, ident, data, rdlc: Frame(
        ident & (0x1FFFFFFF if ext else 0x7FF), ext, rtr, b"" if rtr else data, rdlc if rtr else len(data)
    ),
    st.booleans(),
    st.booleans(),
    st.integers(0, 0x1FFFFFFF),
    st.binary(max_size=8),
    st.integers(0, 8),
)


@settings(max_examples=300, deadline=None)
@given(frames)
def test_format_then_feed_is_the_same_frame(frame):
    e = opened()
    line = format_frame(frame)
    assert e.feed(line) == (b"Z\r" if frame.ext else b"z\r", [frame])


def _loop_bus() -> can.BusABC:
    return can.Bus(interface="slcan", channel="loop://", sleep_after_open=0)


@needs_pyserial
@settings(max_examples=100, deadline=None)
@given(frames)
def test_python_can_sends_what_the_engine_parses_and_parses_what_it_formats(frame):
    bus = _loop_bus()
    try:
        port = bus.serialPortOrig
        port.reset_input_buffer()  # python-can's own open sequence, looped back
        msg = can.Message(
            arbitration_id=frame.id,
            is_extended_id=frame.ext,
            is_remote_frame=frame.rtr,
            dlc=frame.dlc or 0,
            data=None if frame.rtr else frame.data,
        )
        bus.send(msg)
        port.timeout = 2.0  # a bounded wait (python-can's 1 ms read timeout can cut a line on a loaded box)
        line = port.read_until(b"\r")
        port.timeout = 0.001
        assert opened().feed(line)[1] == [frame], line  # what python-can sends, the board takes
        port.write(format_frame(frame))
        got = bus.recv(2.0)  # what the board sends, python-can reads
        assert got is not None
        assert (got.arbitration_id, got.is_extended_id, got.is_remote_frame, got.dlc) == (
            frame.id,
            frame.ext,
            frame.rtr,
            frame.dlc,
        )
        assert frame.rtr or bytes(got.data) == frame.data
    finally:
        bus.shutdown()


@needs_pyserial
def test_python_can_open_sequence_over_the_engine():
    """Everything python-can's slcanBus(bitrate=...) writes at open is answered CR by the engine."""
    bus = can.Bus(interface="slcan", channel="loop://", sleep_after_open=0, bitrate=500000)
    try:
        bus.serialPortOrig.timeout = 2.0
        written = b"".join(bus.serialPortOrig.read_until(b"\r") for _ in range(5))
    finally:
        bus.shutdown()
    assert written == b"C\rS6\r\rO\rO\r"
    e = SlcanEngine()
    assert e.feed(written) == (b"\r" * 5, []) and e.is_open == 1
