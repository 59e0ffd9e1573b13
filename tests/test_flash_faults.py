"""An unwritable flash file is a clear fault, never silence (issue 23, point 9): refused at start (one line,
exit 2) by ``rover firmware run --flash`` and the bench; a write that fails later answers the request that
needed it with NRC 0x72 generalProgrammingFailure and a log line, undoes an activation, and the server
answers every later request. Run as root, so "unwritable" is a directory where the file goes or a path under
a file, which no permission bit lets root past."""

from __future__ import annotations

import logging
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import pytest
from support import GOOD, UdsBench, make_image

from bus import dbc
from bus.broker import Broker
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.ecu import EcuState
from firmware_model.spec import DID_ACTIVE_CRC
from hil.bench import HilBench
from hil.flash_file import FLASH_WRITE_NRC, FlashFileError, check_flash_path, ecu_with_flash, read_flash, write_flash
from hil.tester import open_client, upload_image

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
DEADLINE_S = 300.0  #: generous: the box is loaded (the reproduction owns its cores)
NEW = make_image(2)
CRC_DID = f"22{DID_ACTIVE_CRC:04X}"


def _break(flash: Path) -> None:
    """A directory where the flash file goes: os.replace onto it fails, for root too."""
    flash.unlink(missing_ok=True)
    flash.mkdir()


def _mend(flash: Path) -> None:
    flash.rmdir()


def _unwritable_paths(tmp_path: Path) -> dict[str, Path]:
    a_file = tmp_path / "a_file"
    a_file.write_text("not a directory\n")
    a_dir = tmp_path / "a_dir"
    a_dir.mkdir()
    return {"a directory": a_dir, "under a file": a_file / "flash.json", "deep under a file": a_file / "x" / "f.json"}


def test_check_flash_path(tmp_path: Path) -> None:
    for name, path in _unwritable_paths(tmp_path).items():
        with pytest.raises(FlashFileError, match=r"^flash file ") as exc:
            check_flash_path(path)
        assert "\n" not in str(exc.value), name
    fresh = tmp_path / "new" / "state" / "flash.json"
    check_flash_path(fresh)  # a missing directory is made; nothing is left in it
    assert fresh.parent.is_dir() and list(fresh.parent.iterdir()) == []


@pytest.mark.parametrize("name", ["a directory", "under a file"])
def test_firmware_run_refuses_an_unwritable_flash_at_start(tmp_path: Path, name: str) -> None:
    path = _unwritable_paths(tmp_path)[name]
    proc = subprocess.run(
        [*ROVER, "firmware", "run", "--bus", "virtual", "--flash", str(path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=DEADLINE_S,
    )
    err = proc.stderr.strip()
    assert proc.returncode == 2 and "Traceback" not in err, err
    assert err.startswith(f"rover: error: flash file {path}") and err.count("\n") == 0, err


def test_the_bench_refuses_a_flash_directory_it_cannot_make(
    broker: Broker, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The bench's own flash goes in the temporary directory; one that cannot hold it is exit 2, one line,
    before any firmware process starts."""
    (tmp_path / "a_file").write_text("x")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "a_file" / "tmp"))
    bench = HilBench(broker.url("flashcheck"), firmware_process=True)
    try:
        with pytest.raises(FlashFileError, match="flash") as exc:
            bench.start()
        assert exc.value.exit_code == 2 and "\n" not in str(exc.value)
        assert bench.firmware is None
    finally:
        bench.close()


def test_a_failed_write_is_nrc_0x72_the_activation_undone_and_the_server_answers_on(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    flash = tmp_path / "flash.json"
    write_flash(flash, GOOD, 0, 0.0)
    ecu, server = ecu_with_flash(flash, 0.0)
    rig = UdsBench(server)
    good_crc = genome.image_crc(GOOD).to_bytes(4, "big")
    _break(flash)
    rig.unlock()
    with caplog.at_level(logging.ERROR, logger="hil.flash_file"):
        resp = rig.flash(NEW)
    assert resp == bytes((0x7F, 0x31, FLASH_WRITE_NRC))
    assert any("cannot write" in r.getMessage() and "0x72" in r.getMessage() for r in caplog.records)
    assert ecu.flash.active_image == GOOD and ecu.state is EcuState.READY  # the active genome as in the file
    assert ecu.ram.genome_q14 == tuple(int(g) for g in genome.unpack(GOOD))
    assert rig.ok(CRC_DID)[3:] == good_crc  # answered, and honest
    assert rig.ok("3E00") == b"\x7e\x00"
    # a wrong key changes the attempt counter: that request needed the flash too
    rig.ok("1002")
    rig.ok("2701")
    assert rig.nrc(b"\x27\x02\x00\x00\x00\x00") == FLASH_WRITE_NRC
    assert server.security.persistent(rig.t)[0] == 1  # kept in RAM: the stricter side
    assert rig.ok(CRC_DID)[3:] == good_crc
    assert server.flash_write_failures == 2 and server.counters.nrcs[FLASH_WRITE_NRC] == 2
    # mended: the next change writes the whole flash
    _mend(flash)
    rig.unlock()
    assert rig.flash(NEW) == b"\x71\x01\xff\x01"
    assert read_flash(flash)[:2] == (NEW, 0)


def test_a_failed_first_activation_leaves_the_ecu_waiting(tmp_path: Path) -> None:
    flash = tmp_path / "flash.json"
    ecu, server = ecu_with_flash(flash, 0.0)
    rig = UdsBench(server)
    _break(flash)
    rig.unlock()
    assert rig.flash(NEW) == bytes((0x7F, 0x31, FLASH_WRITE_NRC))
    assert ecu.flash.active_image is None and ecu.state is EcuState.WAIT_GENOME and ecu.ram.genome_q14 == ()
    assert ecu.step(0, [0] * 20) is None  # no genome: nothing drives


@contextmanager
def _firmware(url: str, flash: Path) -> Iterator[tuple[can.BusABC, subprocess.Popen[str]]]:
    proc = subprocess.Popen(
        [*ROVER, "firmware", "run", "--bus", url, "--flash", str(flash), "--seed-source", "xorshift:5"],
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
        yield bus, proc
    finally:
        bus.shutdown()
        proc.terminate()
        proc.wait(timeout=DEADLINE_S)


def test_firmware_run_answers_on_after_its_flash_became_unwritable(broker: Broker, tmp_path: Path) -> None:
    url, flash = broker.url("flashfault"), tmp_path / "flash.json"
    write_flash(flash, GOOD, 0, 0.0)
    with _firmware(url, flash) as (bus, proc):
        _break(flash)
        report = upload_image(bus, NEW)
        assert not report.ok and report.nrc == FLASH_WRITE_NRC, report
        with open_client(bus) as client:  # still answering, still on the genome in the file
            crc = client.read_data_by_identifier([DID_ACTIVE_CRC]).service_data.values[DID_ACTIVE_CRC]
            assert crc in (genome.image_crc(GOOD), (genome.image_crc(GOOD),))
        _mend(flash)
        assert upload_image(bus, NEW).ok
        assert proc.poll() is None
    assert read_flash(flash)[0] == NEW
    assert proc.stderr is not None
    err = proc.stderr.read()
    assert "Traceback" not in err
    assert f"flash file {flash}: cannot write" in err and "NRC 0x72" in err, err
