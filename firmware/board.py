"""The emulated board on the host: QEMU's ``mps2-an386`` booted with the PIL image, its UART as python-can ``slcan``.

:class:`QemuBoard` builds the board image (:func:`firmware.build.build_board_image`: the whole ECU by
default, or the control-step server), starts
``qemu-system-arm -M mps2-an386 -nographic`` with UART0 as a TCP server on a free port of 127.0.0.1
(``-serial tcp:127.0.0.1:PORT,server=on,wait=off,nodelay=on``: without ``nodelay`` QEMU's socket
batches to ~22 frames/s) and connects python-can's own ``slcan`` interface to it
(``socket://127.0.0.1:PORT``, ``sleep_after_open=0``; as :class:`firmware.slcan_bus.BulkSlcanBus`: bulk reads
and writes, TCP_NODELAY). QEMU is started first (bytes the board sends before the host
connects are lost; the board sends nothing unasked). QEMU dies with its parent (``PR_SET_PDEATHSIG``,
own process group) and :meth:`QemuBoard.close` stops it on every exit path.

The whole-ECU image's flash (:mod:`firmware.flash_image`) is a file in QEMU's own working directory
(``RFW_PIL_FLASH_FILE``), read and written by the firmware over semihosting: :class:`QemuBoard` writes it
from its :class:`BoardFlash` before the boot (without one: an erased flash with a fresh random DRBG key) and
hands it back to ``BoardFlash.save`` whenever the board says it wrote it (``FLASH_SAVED``, see
:meth:`QemuBoard.sync_flash`) and once more after QEMU stopped.

QEMU, the Cortex-M4 compiler or pyserial (python-can's slcan transport) missing: :class:`CBuildError`
(one line naming the Debian packages, exit 2). QEMU gone mid-run: :class:`BoardLostError` (exit 3).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Any, Protocol

import can

from firmware import flash_image, pil_protocol
from firmware.build import CBuildError, build_board_image
from firmware.qemu import MACHINE, QEMU, qemu_command, qemu_missing
from firmware.slcan_bus import BulkSlcanBus
from firmware_model.errors import LoopLostError

LOOPBACK = "127.0.0.1"
CONNECT_TIMEOUT_S = 20.0  #: QEMU start on a loaded box, until its UART socket accepts
STOP_TIMEOUT_S = 3.0
#: the Debian packages the board needs (named in the one-line refusal)
DEBIAN_PACKAGES = "qemu-system-arm, gcc-arm-none-eabi libnewlib-arm-none-eabi"
_PR_SET_PDEATHSIG = 1


class BoardLostError(LoopLostError):
    """The emulated board stopped answering or QEMU exited: the loop cannot go on (exit 3)."""


def board_missing() -> str | None:
    """None when the board can run here (QEMU, the Cortex-M4 toolchain, pyserial), else why not, one line."""
    missing = qemu_missing()
    if missing is None and importlib.util.find_spec("serial") is None:
        missing = "pyserial not installed (python-can's slcan transport; pip install pyserial)"
    if missing is None:
        return None
    return f"the emulated board cannot run: {missing}; Debian packages: {DEBIAN_PACKAGES}"


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port free on ``host`` just now (QEMU binds it a moment later)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


def qemu_board_command(elf: Path, port: int) -> list[str]:
    """QEMU booting ``elf`` with UART0 as a TCP server on 127.0.0.1:``port`` (semihosting on)."""
    return qemu_command(elf, f"tcp:{LOOPBACK}:{port},server=on,wait=off,nodelay=on")


class BoardFlash(Protocol):
    """Where a board's flash image lives between QEMU runs (``hil.flash_file.BoardFlashFile``: the flash file)."""

    def load(self) -> bytes:
        """The ``rfw_flash_t`` bytes to boot from (:mod:`firmware.flash_image`)."""
        ...

    def save(self, raw: bytes) -> None:
        """Keep the ``rfw_flash_t`` bytes the board wrote."""
        ...


class QemuBoard:
    """One emulated board and the python-can ``slcan`` bus on its UART (:meth:`open`, :meth:`close`)."""

    def __init__(
        self,
        elf: Path | None = None,
        *,
        app: str = "ecu",
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
        flash: BoardFlash | None = None,
    ) -> None:
        missing = board_missing()
        if missing:
            raise CBuildError(missing)
        self.elf = elf or build_board_image(app)
        self.connect_timeout_s = connect_timeout_s
        self.flash = flash
        self.port = 0
        self.proc: subprocess.Popen[bytes] | None = None
        self.bus: can.BusABC | None = None
        self.flash_saves = 0  #: flash images handed to ``flash.save``
        self._log: IO[bytes] | None = None
        self._workdir: Path | None = None
        self._flash_lock = threading.Lock()
        self._last_saved: bytes | None = None

    @property
    def flash_path(self) -> Path | None:
        """The board's flash file (in QEMU's working directory) while it runs."""
        return None if self._workdir is None else self._workdir / pil_protocol.flash_file_name()

    def open(self) -> QemuBoard:
        """Start QEMU (first), then connect python-can's slcan to its UART; CBuildError/BoardLostError."""
        self.port = free_port()
        self._log = tempfile.TemporaryFile(prefix="rfw-qemu-")  # noqa: SIM115 - closed by close()
        self._workdir = Path(tempfile.mkdtemp(prefix="rfw-board-"))
        raw = self.flash.load() if self.flash is not None else flash_image.pack(flash_image.provisioned())
        self._last_saved = raw
        (self._workdir / pil_protocol.flash_file_name()).write_bytes(raw)
        self.proc = subprocess.Popen(
            qemu_board_command(self.elf, self.port),
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            cwd=self._workdir,
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
        try:
            self.bus = self._connect()
        except BaseException:
            self.close()
            raise
        return self

    def _connect(self) -> can.BusABC:
        deadline = time.monotonic() + self.connect_timeout_s
        while True:
            if self.proc is not None and self.proc.poll() is not None:
                raise BoardLostError(self.why_lost())
            try:
                with socket.create_connection((LOOPBACK, self.port), timeout=0.5):
                    pass  # QEMU accepts one client at a time: this probe is closed before the real one
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise BoardLostError(
                        f"{QEMU} did not open its UART on {LOOPBACK}:{self.port} in {self.connect_timeout_s:.0f} s"
                    ) from None
                time.sleep(0.05)  # polling a port QEMU is about to open: a bounded wait, not synchronisation
        return BulkSlcanBus(channel=f"socket://{LOOPBACK}:{self.port}", sleep_after_open=0)

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def why_lost(self, wait_s: float = 2.0) -> str:
        """One line: how QEMU ended (its exit code and first message), or that it stopped answering. A broken
        link usually means QEMU is going: it is given ``wait_s`` to be reaped first."""
        if self.proc is not None and self.proc.poll() is None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(wait_s)
        if self.proc is None or self.proc.poll() is None:
            return f"the emulated {MACHINE} board stopped answering"
        said = ""
        if self._log is not None:
            with contextlib.suppress(OSError, ValueError):
                self._log.seek(0)
                said = self._log.read(400).decode(errors="replace").strip().replace("\n", " ")
        code = self.proc.returncode
        how = f"killed by signal {-code}" if code < 0 else f"exited with code {code}"
        return f"QEMU ({MACHINE}) {how}" + (f": {said}" if said else "")

    def sync_flash(self) -> bool:
        """Hand the flash image the board last wrote to ``flash.save`` (when it is whole and changed); True when
        it was. A half-written or missing file (QEMU killed mid-write) is left alone: the last saved stays."""
        path = self.flash_path
        if path is None or self.flash is None:
            return False
        with self._flash_lock:
            try:
                raw = path.read_bytes()
                flash_image.unpack(raw)
            except (OSError, flash_image.FlashImageError):
                return False
            if raw == self._last_saved:
                return False
            self.flash.save(raw)
            self._last_saved = raw
            self.flash_saves += 1
            return True

    def close(self) -> None:
        """Close the slcan bus and stop QEMU (SIGTERM, then SIGKILL of its group), then keep its flash;
        idempotent."""
        bus, self.bus = self.bus, None
        if bus is not None:
            with contextlib.suppress(Exception):
                bus.shutdown()
        proc = self.proc
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.terminate()
            try:
                proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(STOP_TIMEOUT_S)
        if self._log is not None and proc is not None and proc.poll() is not None:
            self._log.close()
            self._log = None
        if self._workdir is not None and (proc is None or proc.poll() is not None):
            try:
                self.sync_flash()
            finally:
                shutil.rmtree(self._workdir, ignore_errors=True)
                self._workdir = None

    def __enter__(self) -> QemuBoard:
        return self.open()

    def __exit__(self, *exc: Any) -> None:
        self.close()


__all__ = [
    "DEBIAN_PACKAGES",
    "BoardFlash",
    "BoardLostError",
    "QemuBoard",
    "board_missing",
    "free_port",
    "qemu_board_command",
]
