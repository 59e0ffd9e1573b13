"""The UDS server on its own: request bytes in, response bytes out, time injected (no bus, no sleeping)."""

from __future__ import annotations

import pytest
from support import GOOD, NEW, WORDS, UdsBench, bad_images

from firmware_model import genome
from firmware_model.ecu import Ecu, EcuState, Flash
from firmware_model.spec import UDS_DOWNLOAD_ADDRESS
from firmware_model.uds_security import (
    SecurityAccess,
    XorShift32,
    compute_key,
    key_for_seed,
    rotl32,
)
from firmware_model.uds_server import MAX_BLOCK_LENGTH, VERIFY_RESULTS, UdsServer


@pytest.fixture
def rig() -> tuple[Ecu, UdsBench]:
    ecu = Ecu(Flash(active_image=GOOD))
    tester = UdsBench(
        UdsServer(ecu, seed_source=XorShift32(7), security_delay=10.0, s3_timeout=5.0, transfer_timeout=5.0)
    )
    yield ecu, tester
    assert ecu.flash.active_image in (GOOD, NEW)


def test_key_algorithm_documented_example():
    assert key_for_seed(bytes.fromhex("12345678")) == bytes.fromhex("997279F2")
    assert rotl32(0x80000001, 1) == 0x00000003
    assert compute_key(0) == (rotl32(0x5EC0DE01, 7) + 0x1F2E3D4C) & 0xFFFFFFFF


def test_seed_source_deterministic_and_nonzero():
    a, b = XorShift32(7), XorShift32(7)
    seq = [a() for _ in range(1000)]
    assert seq == [b() for _ in range(1000)] and 0 not in seq and len(set(seq)) == 1000
    assert SecurityAccess(lambda: 0).request_seed(0.0) != bytes(4)  # a locked ECU never sends the zero seed


def test_happy_path_activates_and_reports(rig):
    ecu, t = rig
    t.unlock()
    assert t.flash(NEW) == bytes.fromhex("7101FF01")
    assert ecu.active_crc == genome.image_crc(NEW) and ecu.state is EcuState.READY
    resp = t.ok("22F1A0F1A1F1A3")
    assert resp == b"\x62\xf1\xa0" + genome.image_crc(NEW).to_bytes(4, "big") + b"\xf1\xa1\x02\xf1\xa3\x00"
    assert t.ok("22F195")[3:] == b"rover-hil-fw 0.1.0"
    assert t.ok("22F186") == bytes.fromhex("62F18602")
    assert t.ok("22F1A2") == b"\x62\xf1\xa2" + ecu.faults.as_bytes()


def test_session_control_timing_and_suppress(rig):
    _, t = rig
    assert t.ok("1003") == bytes.fromhex("500300FA01F4")
    assert t.req("3E80") is None and t.ok("3E00") == bytes.fromhex("7E00")
    assert t.req("1081") is None and t.server.session == 1
    assert t.nrc("3E80FF") == 0x13  # negative responses are never suppressed


@pytest.mark.parametrize(
    "payload,code",
    [
        ("19", 0x11),
        ("85", 0x11),
        ("23", 0x11),
        ("7F", 0x11),
        ("00", 0x11),
        ("FF", 0x11),
        ("10", 0x13),
        ("1002FF", 0x13),
        ("1004", 0x12),
        ("1000", 0x12),
        ("1082FF", 0x13),
        ("3E", 0x13),
        ("3E01", 0x12),
        ("3E0000", 0x13),
        ("11", 0x13),
        ("1102", 0x12),
        ("1104", 0x12),
        ("110100", 0x13),
        ("22", 0x13),
        ("22F1", 0x13),
        ("22F1A0F1", 0x13),
        ("221234", 0x31),
        ("22" + "F1A0" * 9, 0x13),
        ("2701", 0x7F),
        ("34004400010000", 0x7F),
        ("360100", 0x7F),
        ("37", 0x7F),
        ("3101FF01", 0x7F),
    ],
)
def test_default_session_refusals(rig, payload, code):
    ecu, t = rig
    crc = ecu.active_crc
    assert t.nrc(payload) == code
    assert ecu.active_crc == crc


@pytest.mark.parametrize(
    "payload,code",
    [
        ("27", 0x13),
        ("2703", 0x12),
        ("2705", 0x12),
        ("2700", 0x12),
        ("270100", 0x13),
        ("2702", 0x13),
        ("270200000000", 0x24),
        ("340044000100000000", 0x33),
        ("360100", 0x33),
        ("37", 0x33),
        ("31", 0x13),
        ("3101", 0x13),
        ("3101FF", 0x13),
        ("3104FF01", 0x12),
        ("3101FF02", 0x31),
        ("3101FF01", 0x33),
    ],
)
def test_programming_session_locked_refusals(rig, payload, code):
    ecu, t = rig
    t.ok("1002")
    assert t.nrc(payload) == code
    assert ecu.active_crc == genome.image_crc(GOOD)


def test_extended_session_has_security_but_no_download(rig):
    _ecu, t = rig
    t.ok("1003")
    assert t.ok("2701")[0] == 0x67
    assert t.nrc("34004400010000" + "00000062") == 0x7F
    assert t.nrc("3101FF01") == 0x31  # routine 0xFF01 exists in the programming session only


def test_wrong_keys_lock_out_then_delay(rig):
    ecu, t = rig
    t.ok("1002")
    for expected in (0x35, 0x35, 0x36):
        t.ok("2701")
        assert t.nrc("270200000000") == expected
    assert t.nrc("2701") == 0x37 and t.nrc("270200000000") == 0x37
    t.ok("3E00", dt=4.0)
    assert t.nrc("2701", dt=4.0) == 0x37  # 8 s into the 10 s delay
    t.ok("3E00", dt=2.5)  # the delay has passed: one more attempt
    t.ok("2701")
    assert t.nrc("270200000000") == 0x36  # a wrong key now restarts the delay at once
    assert t.nrc("2701") == 0x37
    t.ok("3E00", dt=4.0), t.ok("3E00", dt=4.0), t.ok("3E00", dt=4.0)
    seed = t.ok("2701")[2:]
    t.ok(b"\x27\x02" + key_for_seed(seed))
    assert t.ok("2701") == bytes.fromhex("670100000000")  # unlocked: zero seed
    assert t.nrc("270200000000") == 0x24
    assert ecu.active_crc == genome.image_crc(GOOD)


def test_lockout_survives_reset_and_session_change(rig):
    _ecu, t = rig
    t.ok("1002")
    for _ in range(3):
        t.ok("2701")
        t.nrc("270200000000")
    t.ok("1101")
    t.ok("1002")
    assert t.nrc("2701") == 0x37


def test_seed_is_single_use_and_relocked_by_session_change(rig):
    _, t = rig
    t.ok("1002")
    seed = t.ok("2701")[2:]
    key = b"\x27\x02" + key_for_seed(seed)
    t.ok(key)
    assert t.nrc(key) == 0x24
    t.ok("1002")  # re-entering a non-default session relocks
    assert t.nrc("340044000100000000000062") == 0x33


@pytest.mark.parametrize(
    "request_download,code",
    [
        ("34004400020000" + "00000062", 0x31),  # wrong address
        ("34004400010001" + "00000062", 0x31),
        ("34004400010000" + "00000061", 0x31),  # wrong size (a truncated image)
        ("34004400010000" + "00000063", 0x31),
        ("34004400010000" + "00000000", 0x31),
        ("34104400010000" + "00000062", 0x31),  # compression
        ("34014400010000" + "00000062", 0x31),  # encryption
        ("34000000010000", 0x31),  # alfid without lengths
        ("340054" + "0000010000" + "00000062", 0x31),  # 5-byte address
        ("34004400010000" + "000000", 0x13),
        ("34004400010000" + "0000006200", 0x13),
        ("3400", 0x13),
        ("34", 0x13),
        ("34002400010000" + "62", 0x13),
        ("34001400010000" + "6200", 0x13),
    ],
)
def test_request_download_refusals(rig, request_download, code):
    ecu, t = rig
    t.unlock()
    assert t.nrc(request_download) == code
    assert t.nrc("360100") == 0x24 and t.server.download is None
    assert ecu.active_crc == genome.image_crc(GOOD)


def test_request_download_other_formats_accepted(rig):
    _, t = rig
    t.unlock()
    assert t.ok("340013010000" + "62") == bytes.fromhex("74200022")  # 3-byte address, 1-byte size
    assert t.nrc("34004400010000" + "00000062") == 0x22  # a download is already active


def test_transfer_sequence_errors(rig):
    ecu, t = rig
    t.unlock()
    assert t.nrc("37") == 0x24 and t.nrc("360101") == 0x24 and t.nrc("3101FF01") == 0x24
    assert t.request_download()[0] == 0x74
    blocks = list(t.blocks(NEW))
    assert t.nrc(b"\x36\x02" + blocks[0][2:]) == 0x73  # starts at 0x01
    assert t.nrc(b"\x36\x00" + blocks[0][2:]) == 0x73
    assert t.nrc("36") == 0x13 and t.nrc("3601") == 0x13  # no counter / no data
    assert t.nrc(b"\x36\x01" + bytes(MAX_BLOCK_LENGTH - 1)) == 0x13  # longer than maxNumberOfBlockLength
    t.ok(blocks[0])
    assert t.ok(blocks[0]) == b"\x76\x01"  # a repeated block is acknowledged, not written twice
    assert t.nrc(blocks[2]) == 0x73
    t.ok(blocks[1])
    assert t.nrc("37") == 0x24  # exit before all data: 64 of 98 bytes
    assert t.nrc("3101FF01") == 0x24
    t.ok(blocks[2])
    t.ok(blocks[3])
    assert t.nrc("3700") == 0x13
    t.ok("37")
    assert t.nrc("37") == 0x24 and t.nrc(blocks[3]) == 0x24
    assert t.nrc("3101FF0100") == 0x13
    assert t.nrc("3102FF01") == 0x12 and t.nrc("3103FF01") == 0x12
    assert ecu.active_crc == genome.image_crc(GOOD)
    assert t.ok("3101FF01") == bytes.fromhex("7101FF01")
    assert ecu.active_crc == genome.image_crc(NEW)
    assert t.nrc("3101FF01") == 0x24  # the staged image is gone once active


def test_too_much_data_suspends_transfer(rig):
    ecu, t = rig
    t.unlock()
    t.request_download()
    blocks = list(t.blocks(NEW + bytes(40)))
    for b in blocks[:3]:
        t.ok(b)
    assert t.nrc(blocks[3]) == 0x71
    assert t.server.download is None and ecu.ram.staged == bytearray()
    assert t.nrc(blocks[4]) == 0x24 and t.nrc("37") == 0x24
    assert ecu.active_crc == genome.image_crc(GOOD)


@pytest.mark.parametrize("name", list(bad_images()))
def test_bad_image_refused_at_activation(rig, name):
    ecu, t = rig
    image, verdict = bad_images()[name]
    assert len(image) == genome.IMAGE_SIZE
    t.unlock()
    faults = ecu.faults.verify_failures
    assert t.flash(image) == bytes.fromhex("7F3172")
    assert ecu.active_crc == genome.image_crc(GOOD) and ecu.flash.active_image == GOOD
    assert ecu.faults.verify_failures == faults + 1 and ecu.ram.staged == bytearray()
    assert VERIFY_RESULTS[t.ok("22F1A3")[3]] == verdict
    assert t.nrc("3101FF01") == 0x24
    assert t.flash(NEW) == bytes.fromhex("7101FF01")  # and a good image still goes in afterwards
    assert t.ok("22F1A3")[3] == 0


def test_download_refused_while_running(rig):
    ecu, t = rig
    assert ecu.step(1, WORDS) is not None and ecu.state is EcuState.RUNNING
    t.unlock()
    assert t.nrc(b"\x34\x00\x44" + UDS_DOWNLOAD_ADDRESS.to_bytes(4, "big") + (98).to_bytes(4, "big")) == 0x22
    assert t.server.download is None and ecu.active_crc == genome.image_crc(GOOD)
    ecu.tick(5)  # watchdog: SAFE_STOP, not running any more
    assert ecu.state is EcuState.SAFE_STOP
    t.request_download()
    t.transfer(NEW)
    t.ok("37")
    assert ecu.step(10, WORDS) is not None  # SAFE_STOP answers neutral words, stays SAFE_STOP
    assert t.ok("3101FF01") and ecu.active_crc == genome.image_crc(NEW)


def test_activation_refused_if_rover_started_running_meanwhile(rig):
    ecu, t = rig
    t.unlock()
    t.request_download()
    t.transfer(NEW)
    t.ok("37")
    ecu.step(1, WORDS)
    assert ecu.state is EcuState.RUNNING
    assert t.nrc("3101FF01") == 0x22
    assert ecu.active_crc == genome.image_crc(GOOD)


def test_transfer_abandoned_after_timeout(rig):
    ecu, t = rig
    t.unlock()
    t.request_download()
    blocks = list(t.blocks(NEW))
    t.ok(blocks[0])
    t.ok(blocks[1])
    t.ok("3E00", dt=3.0)  # TesterPresent keeps the session, not the download
    t.ok("3E00", dt=2.5)
    assert t.server.download is None and ecu.ram.staged == bytearray()
    assert t.nrc(blocks[2]) == 0x24
    assert t.server.session == 2 and t.server.security.unlocked
    assert ecu.active_crc == genome.image_crc(GOOD)


def test_poll_discards_abandoned_transfer_without_requests(rig):
    ecu, t = rig
    t.unlock()
    t.request_download()
    t.ok(next(t.blocks(NEW)))
    t.server.poll(t.t + 4.9)
    assert t.server.download is not None
    t.server.poll(t.t + 5.1)
    assert t.server.download is None and ecu.ram.staged == bytearray()
    t.server.poll(t.t + 5.2)
    assert t.server.session == 1 and not t.server.security.unlocked  # S3 expired too
    assert t.server.counters.s3_timeouts == 1


def test_s3_timeout_returns_to_default_session(rig):
    _ecu, t = rig
    t.unlock()
    t.ok("3E00", dt=4.9)
    t.ok("3E00", dt=4.9)
    assert t.ok("22F186")[3] == 2
    assert t.nrc("340044000100000000000062", dt=5.1) == 0x7F
    assert t.ok("22F186")[3] == 1


def test_reset_mid_transfer_discards_and_keeps_flash(rig):
    ecu, t = rig
    t.unlock()
    t.request_download()
    blocks = list(t.blocks(NEW))
    t.ok(blocks[0])
    t.ok(blocks[1])
    assert t.ok("1101") == bytes.fromhex("5101")
    assert ecu.ram.staged == bytearray() and t.server.download is None
    assert t.server.session == 1 and ecu.state is EcuState.READY
    assert ecu.active_crc == genome.image_crc(GOOD)
    assert t.nrc(blocks[2]) == 0x7F
    t.unlock()
    assert t.nrc(blocks[2]) == 0x24
    assert t.req("1181") is None and t.server.session == 1


def test_session_change_mid_transfer_discards(rig):
    ecu, t = rig
    t.unlock()
    t.request_download()
    t.ok(next(t.blocks(NEW)))
    t.ok("1003")
    assert t.server.download is None and ecu.ram.staged == bytearray()
    assert ecu.active_crc == genome.image_crc(GOOD)


def test_no_genome_reports_zero_crc_and_accepts_first_image():
    ecu = Ecu()
    t = UdsBench(UdsServer(ecu))
    assert ecu.state is EcuState.WAIT_GENOME
    assert t.ok("22F1A0F1A1") == bytes.fromhex("62F1A000000000F1A101")
    t.unlock()
    assert t.flash(GOOD) == bytes.fromhex("7101FF01")
    assert ecu.active_crc == genome.image_crc(GOOD) and ecu.state is EcuState.READY


def test_block_counter_wraps():
    """A (hypothetical) long download: the counter runs 0x01..0xFF, 0x00, 0x01; checked on the Download state."""
    from firmware_model.uds_server import Download

    d = Download(address=0, size=0, last_activity=0.0, last_counter=0xFF)
    assert d.next_counter == 0x00
