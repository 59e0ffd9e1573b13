"""The emulated board's flash across QEMU restarts (issue 22): the C ECU reads and writes its flash image over
semihosting, the host keeps it in the same flash file ``rover firmware run --flash`` uses (the genome, the
SecurityAccess attempts and lock-out, the DRBG key the bench provisions and its counter)."""

from __future__ import annotations

import contextlib
import itertools
import json
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest
from support import GOOD, NEW
from udsoncan.exceptions import NegativeResponseException
from udsoncan.ResponseCode import ResponseCode

from bus.spec import open_bus
from firmware import flash_image
from firmware.board import QemuBoard, board_missing
from firmware.build import build_board_image
from firmware.pil import SlcanBridge
from firmware_model import genome
from firmware_model.spec import DID_ACTIVE_CRC, UDS_SECURITY_DELAY_S, UDS_SECURITY_MAX_ATTEMPTS
from hil.flash_file import BoardFlashFile, read_drbg, read_flash, write_flash
from hil.tester import open_client, upload_image

pytestmark = pytest.mark.skipif(board_missing() is not None, reason=str(board_missing()))
ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 20.0  #: udsoncan's wait for an answer on a loaded 2-core box
_channels = itertools.count()


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ROVER_HIL_CACHE", str(tmp_path_factory.getbasetemp() / "rover-hil-cache"))


@contextlib.contextmanager
def board_on_a_bus(flash: Path) -> Iterator[tuple[QemuBoard, can.BusABC]]:
    """The whole-ECU board on ``flash``, bridged to a python-can virtual bus; yields (board, tester's bus)."""
    channel = f"pil-flash-{next(_channels)}"
    side = can.Bus(interface="virtual", channel=channel)
    tester = can.Bus(interface="virtual", channel=channel)
    try:
        with QemuBoard(build_board_image("ecu"), flash=BoardFlashFile(flash)) as board, SlcanBridge(board, side):
            yield board, tester
    finally:
        tester.shutdown()
        side.shutdown()


def nrc_of(fn: Callable[[], object]) -> int:
    with pytest.raises(NegativeResponseException) as exc:
        fn()
    return int(exc.value.response.code)


def seed(client) -> bytes:
    return bytes(client.request_seed(1).service_data.seed)


def active_crc(client) -> int:
    crc = client.read_data_by_identifier([DID_ACTIVE_CRC]).service_data.values[DID_ACTIVE_CRC]
    return int(crc[0] if isinstance(crc, tuple) else crc)


def test_flash_image_mapping_round_trips():
    content = flash_image.provisioned(GOOD, 2, 1_500_000)
    raw = flash_image.pack(content)
    assert len(raw) == flash_image.FLASH_IMAGE_BYTES == 138 and flash_image.unpack(raw) == content
    with pytest.raises(flash_image.FlashImageError):
        flash_image.unpack(raw[:-1])
    assert flash_image.provisioned().drbg_key != flash_image.provisioned().drbg_key  # random each time


def test_genome_attempts_lockout_and_drbg_survive_qemu_restarts(tmp_path: Path):
    flash = tmp_path / "flash.json"
    write_flash(flash, GOOD, 0, 0.0)  # as the Python ECU (rover firmware run --flash) leaves it
    with board_on_a_bus(flash) as (_board, bus):
        with open_client(bus, timeout=TIMEOUT_S) as client:
            assert active_crc(client) == genome.image_crc(GOOD)  # the Python ECU's file boots the board
        assert upload_image(bus, NEW, timeout=TIMEOUT_S).ok
        with open_client(bus, timeout=TIMEOUT_S) as client:
            client.change_session(2)
            for _ in range(UDS_SECURITY_MAX_ATTEMPTS - 1):
                seed(client)
                assert nrc_of(lambda: client.send_key(1, b"\0\0\0\0")) == ResponseCode.InvalidKey
    assert read_flash(flash)[:2] == (NEW, UDS_SECURITY_MAX_ATTEMPTS - 1)
    drbg = read_drbg(flash)
    assert drbg is not None and drbg[1] == 1 + UDS_SECURITY_MAX_ATTEMPTS - 1  # provisioned; the upload's seed + 2

    with board_on_a_bus(flash) as (_board, bus), open_client(bus, timeout=TIMEOUT_S) as client:
        assert active_crc(client) == genome.image_crc(NEW)  # the downloaded genome survived
        client.change_session(2)
        seed(client)
        code = nrc_of(lambda: client.send_key(1, b"\0\0\0\0"))
        assert code == ResponseCode.ExceedNumberOfAttempts  # the attempt counter survived
    image, attempts, left = read_flash(flash)
    assert (image, attempts) == (NEW, UDS_SECURITY_MAX_ATTEMPTS) and 0 < left <= UDS_SECURITY_DELAY_S
    assert json.loads(flash.read_text())["drbg"]["key"] == drbg[0].hex()

    with board_on_a_bus(flash) as (_board, bus), open_client(bus, timeout=TIMEOUT_S) as client:
        client.change_session(2)
        assert nrc_of(lambda: seed(client)) == ResponseCode.RequiredTimeDelayNotExpired  # the lock-out survived
    after = read_drbg(flash)
    assert after is not None and after[0] == drbg[0] and after[1] == drbg[1] + 1  # no seed replayed


def test_firmware_run_impl_qemu_keeps_an_upload_in_its_flash_file(broker, tmp_path: Path):
    """``rover firmware run --impl qemu --flash FILE``: a genome uploaded over the broker is in FILE after
    SIGTERM (exit 130), and the Python ECU boots from that file."""
    flash = tmp_path / "flash.json"
    url = broker.url("qflash")
    cmd = [sys.executable, "-m", "ga_host.cli.main", "firmware", "run", "--impl", "qemu", "--bus", url]
    proc = subprocess.Popen([*cmd, "--flash", str(flash)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        assert "the whole C ECU on the emulated board" in line, line
        bus = open_bus(url)
        try:
            assert upload_image(bus, GOOD, timeout=TIMEOUT_S).ok
        finally:
            bus.shutdown()
        proc.terminate()
        _out, err = proc.communicate(timeout=TIMEOUT_S * 3)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert read_flash(flash)[:2] == (GOOD, 0) and read_drbg(flash) is not None
