"""One ECU per channel and per flash file (issue 23, point 12): ``rover firmware run`` refuses a channel where an
ECU already sends, as ``rover hil`` does (one line, exit 2); ECUs on two bus specs get two default flash files;
a second ECU on a flash file another one holds is refused (one line, exit 2), and a SIGKILLed holder leaves no
stale lock."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import numpy as np
import pytest
from support import wait_until

from bus import dbc
from bus.broker import Broker
from bus.spec import open_bus
from firmware_model import genome
from hil.flash_file import default_flash_path, read_flash
from hil.flash_lock import FlashInUseError, lock_flash, lock_path
from hil.processes import spawn, stop_process
from hil.tester import upload_image

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
DEADLINE_S = 120.0  #: interpreter start and imports on a loaded box (pytest-timeout ends a test at 300 s)
REFUSAL_TIMEOUT_S = 120.0


def _firmware(*argv: str) -> subprocess.Popen[str]:
    return spawn(
        [*ROVER, "firmware", "run", *argv], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )


def _wait_heartbeat(bus: can.BusABC, proc: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while (m := bus.recv(0.1)) is None or m.arbitration_id != dbc.frame_id("ECU_STATUS"):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no heartbeat from rover firmware run"


@contextmanager
def _running(url: str, *argv: str) -> Iterator[tuple[subprocess.Popen[str], can.BusABC]]:
    """``rover firmware run --bus URL ARGV``; yields (process, a tester bus) once its heartbeat is there."""
    proc = _firmware("--bus", url, *argv)
    bus = open_bus(url)
    try:
        _wait_heartbeat(bus, proc)
        yield proc, bus
    finally:
        bus.shutdown()
        stop_process(proc)


def _refused(*argv: str) -> str:
    """Run ``rover firmware run ARGV``, which must refuse to start: its one stderr line (exit 2)."""
    r = subprocess.run(
        [*ROVER, "firmware", "run", *argv], cwd=ROOT, capture_output=True, text=True, timeout=REFUSAL_TIMEOUT_S
    )
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith("rover: error: ") and "Traceback" not in r.stderr
    return lines[0]


def test_a_second_ecu_on_a_busy_channel_is_refused(tmp_path: Path) -> None:
    with Broker("127.0.0.1", 0) as broker:
        url = broker.url("busy")
        with _running(url, "--flash", str(tmp_path / "a.json")) as (first, _):
            line = _refused("--bus", url, "--flash", str(tmp_path / "b.json"))
            assert f"another ECU is sending on {url}" in line
            assert first.poll() is None  # the first ECU goes on
        # ... and on a channel of its own the same command starts
        with _running(broker.url("free"), "--flash", str(tmp_path / "b.json")) as (second, _):
            assert second.poll() is None


def test_ecus_on_two_channels_keep_two_default_flash_files() -> None:
    a_genes, b_genes = (genome.quantize(genome.random_genes(np.random.default_rng(s))) for s in (21, 22))
    with Broker("127.0.0.1", 0) as broker:
        url_a, url_b = broker.url("flash-a"), broker.url("flash-b")
        assert default_flash_path(url_a) != default_flash_path(url_b) != default_flash_path(None)
        with _running(url_a) as (_, bus_a), _running(url_b) as (_, bus_b):
            assert upload_image(bus_a, genome.pack(a_genes)).ok
            assert upload_image(bus_b, genome.pack(b_genes)).ok
    assert read_flash(default_flash_path(url_a))[0] == genome.pack(a_genes)
    assert read_flash(default_flash_path(url_b))[0] == genome.pack(b_genes)


def test_a_second_ecu_on_a_held_default_flash_is_refused() -> None:
    flash = default_flash_path(None)  # no --bus: python-can's configuration, here virtual, in each process
    first = _firmware()
    try:
        wait_until(
            lambda: lock_path(flash).is_file() and lock_path(flash).read_text().strip() == str(first.pid),
            DEADLINE_S,
            "the first ECU to hold its flash",
        )
        line = _refused()
        assert f"flash file {flash} is in use by another ECU (pid {first.pid})" in line
        assert first.poll() is None
        first.send_signal(signal.SIGKILL)
        first.wait(DEADLINE_S)
        with lock_flash(flash):  # the kernel dropped the killed holder's lock
            pass
    finally:
        stop_process(first)


def test_the_lock_refuses_a_second_holder_in_process(tmp_path: Path) -> None:
    flash = tmp_path / "f.json"
    with lock_flash(flash), pytest.raises(FlashInUseError, match="in use by another ECU"):
        lock_flash(flash)
    with lock_flash(flash):  # released
        pass
    planted = tmp_path / "g.json"
    lock_path(planted).symlink_to(tmp_path / "target")
    with pytest.raises(FlashInUseError, match="cannot open its lock"):
        lock_flash(planted)  # never through a planted symlink
    assert not (tmp_path / "target").exists()
