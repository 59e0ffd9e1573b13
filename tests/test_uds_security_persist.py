"""SecurityAccess across resets and restarts: seeds from ``secrets`` by default, the attempt
counter and the delay kept with the flash image (ECUReset and a restart of ``rover firmware run``), a key
sniffed once useless after a restart; the flash file itself (bad one: one line, exit 2)
(issue 16, point 2)."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import pytest
from support import GOOD
from udsoncan.exceptions import NegativeResponseException
from udsoncan.ResponseCode import ResponseCode

from bus import dbc
from bus.broker import Broker
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.ecu import Ecu
from firmware_model.spec import DID_ACTIVE_CRC, UDS_SECURITY_MAX_ATTEMPTS
from firmware_model.uds_security import SecurityAccess, XorShift32, compute_key, parse_seed_source
from firmware_model.uds_server import UdsServer
from hil.flash_file import FlashFileError, read_flash, write_flash
from hil.tester import open_client, upload_image

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
DEADLINE_S = 60.0


def nrc_of(fn: Callable[[], object]) -> int:
    with pytest.raises(NegativeResponseException) as exc:
        fn()
    return int(exc.value.response.code)


@contextmanager
def firmware(url: str, flash: Path, *extra: str) -> Iterator[can.BusABC]:
    """``rover firmware run --flash FLASH`` on ``url``; yields a tester bus once its heartbeat is there."""
    proc = subprocess.Popen(
        [*ROVER, "firmware", "run", "--bus", url, "--flash", str(flash), *extra],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    bus = open_bus(url)
    try:
        deadline = time.monotonic() + DEADLINE_S
        while (m := bus.recv(0.1)) is None or m.arbitration_id != dbc.frame_id("ECU_STATUS"):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no heartbeat from rover firmware run"
        yield bus
    finally:
        bus.shutdown()
        proc.terminate()
        _, err = proc.communicate(timeout=DEADLINE_S)
        assert "Traceback" not in err, err


def seed(client) -> bytes:
    return bytes(client.request_seed(1).service_data.seed)


def test_default_seeds_are_secret_and_never_the_same_sequence() -> None:
    """5 power-ons x (ECUReset + 10 seeds): 50 seeds, all different; xorshift stays reproducible."""
    seeds = []
    for _ in range(5):
        server = UdsServer(Ecu())
        for i in range(10):
            server.handle(b"\x11\x01", float(i))
            server.handle(b"\x10\x02", float(i))
            resp = server.handle(b"\x27\x01", float(i))
            assert resp is not None and resp[:2] == b"\x67\x01"
            seeds.append(resp[2:])
    assert len(set(seeds)) == 50
    a, b = parse_seed_source("xorshift:7"), XorShift32(7)
    assert [a() for _ in range(5)] == [b() for _ in range(5)]
    with pytest.raises(ValueError, match="seed source"):
        parse_seed_source("dice")


def test_attempts_and_delay_survive_restore() -> None:
    sa = SecurityAccess(XorShift32(3), max_attempts=3, delay_s=10.0)
    for _ in range(3):
        sa.request_seed(0.0)
        with pytest.raises(Exception):  # noqa: B017 - NrcError 0x35 then 0x36
            sa.send_key(b"\0\0\0\0", 0.0)
    attempts, left = sa.persistent(4.0)
    assert (attempts, left) == (3, 6.0)
    fresh = SecurityAccess(XorShift32(3), max_attempts=3, delay_s=10.0)
    fresh.restore(attempts, left, 100.0)
    with pytest.raises(Exception, match="security delay"):
        fresh.request_seed(105.0)
    fresh.request_seed(106.5)  # the delay has passed: one more attempt


def test_flash_file_round_trip_and_corrupt(tmp_path: Path) -> None:
    p = tmp_path / "flash.json"
    assert read_flash(p) == (None, 0, 0.0)
    write_flash(p, GOOD, 2, 0.0)
    image, attempts, left = read_flash(p)
    assert (image, attempts, left) == (GOOD, 2, 0.0)
    p.write_text('{"format": "rover-flash", "version": 1, "image": "zz"}')
    with pytest.raises(FlashFileError, match="corrupt"):
        read_flash(p)
    proc = subprocess.run(
        [*ROVER, "firmware", "run", "--bus", "virtual", "--flash", str(p)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=DEADLINE_S,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().startswith("rover: error: flash file") and proc.stderr.strip().count("\n") == 0


def test_lockout_survives_ecu_reset_and_a_restart(broker: Broker, tmp_path: Path) -> None:
    url, flash = broker.url("secure"), tmp_path / "flash.json"
    with firmware(url, flash) as bus, open_client(bus) as client:
        client.change_session(2)
        sniffed_seed = seed(client)
        sniffed_key = compute_key(int.from_bytes(sniffed_seed, "big")).to_bytes(4, "big")
        client.send_key(1, sniffed_key)  # unlocked once: what an eavesdropper records
        client.ecu_reset(1)
        client.change_session(2)
        assert seed(client) != sniffed_seed  # ECUReset: a new seed
        for i in range(UDS_SECURITY_MAX_ATTEMPTS):
            code = nrc_of(lambda: client.send_key(1, b"\0\0\0\0"))
            assert code == (ResponseCode.ExceedNumberOfAttempts if i == UDS_SECURITY_MAX_ATTEMPTS - 1 else 0x35)
            if i < UDS_SECURITY_MAX_ATTEMPTS - 1:
                seed(client)
        client.ecu_reset(1)
        client.change_session(2)
        assert nrc_of(lambda: seed(client)) == ResponseCode.RequiredTimeDelayNotExpired
    assert read_flash(flash)[1] == UDS_SECURITY_MAX_ATTEMPTS
    with firmware(url, flash) as bus, open_client(bus) as client:  # a restart buys no fresh attempts
        client.change_session(2)
        assert nrc_of(lambda: seed(client)) == ResponseCode.RequiredTimeDelayNotExpired


def test_genome_survives_a_restart_and_a_sniffed_key_does_not_open_it(broker: Broker, tmp_path: Path) -> None:
    url, flash = broker.url("sniff"), tmp_path / "flash.json"
    with firmware(url, flash) as bus:
        assert upload_image(bus, GOOD).ok
    with firmware(url, flash) as bus, open_client(bus) as client:
        client.change_session(2)
        s = seed(client)
        sniffed_key = compute_key(int.from_bytes(s, "big")).to_bytes(4, "big")
        client.send_key(1, sniffed_key)
    with firmware(url, flash) as bus, open_client(bus) as client:
        client.change_session(2)
        assert seed(client) != s
        assert nrc_of(lambda: client.send_key(1, sniffed_key)) == ResponseCode.InvalidKey
        crc = client.read_data_by_identifier([DID_ACTIVE_CRC]).service_data.values[DID_ACTIVE_CRC]
        assert int(crc[0] if isinstance(crc, tuple) else crc) == genome.image_crc(GOOD)  # the flash kept it
