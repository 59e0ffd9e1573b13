"""The emulated board on the host: QEMU's ``mps2-an386`` booted with the PIL image, its UART as python-can ``slcan``.

:class:`QemuBoard` builds the board image (:func:`firmware.build.build_board_image`: the whole ECU by
default, or the control-step server), starts
``qemu-system-arm -M mps2-an386 -nographic`` with UART0 as a TCP server on a free port of 127.0.0.1
(``-serial tcp:127.0.0.1:PORT,server=on,wait=off,nodelay=on``: without ``nodelay`` QEMU's socket
batches to ~22 frames/s) and connects python-can's own ``slcan`` interface to it
(``socket://127.0.0.1:PORT``, ``sleep_after_open=0``; pyserial's ``socket://`` leaves Nagle on, so
TCP_NODELAY is set on its socket here). QEMU is started first (bytes the board sends before the host
connects are lost; the board sends nothing unasked). QEMU dies with its parent (``PR_SET_PDEATHSIG``,
own process group) and :meth:`QemuBoard.close` stops it on every exit path.

QEMU, the Cortex-M4 compiler or pyserial (python-can's slcan transport) missing: :class:`CBuildError`
(one line naming the Debian packages, exit 2). QEMU gone mid-run: :class:`BoardLostError` (exit 3).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import os
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from typing import IO, Any

import can

from firmware.build import CBuildError, build_board_image
from firmware.qemu import MACHINE, QEMU, qemu_missing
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
    return [
        QEMU,
        "-M",
        MACHINE,
        "-nographic",
        "-semihosting",
        "-monitor",
        "none",
        "-serial",
        f"tcp:{LOOPBACK}:{port},server=on,wait=off,nodelay=on",
        "-kernel",
        str(elf),
    ]


class QemuBoard:
    """One emulated board and the python-can ``slcan`` bus on its UART (:meth:`open`, :meth:`close`)."""

    def __init__(
        self, elf: Path | None = None, *, app: str = "ecu", connect_timeout_s: float = CONNECT_TIMEOUT_S
    ) -> None:
        missing = board_missing()
        if missing:
            raise CBuildError(missing)
        self.elf = elf or build_board_image(app)
        self.connect_timeout_s = connect_timeout_s
        self.port = 0
        self.proc: subprocess.Popen[bytes] | None = None
        self.bus: can.BusABC | None = None
        self._log: IO[bytes] | None = None

    def open(self) -> QemuBoard:
        """Start QEMU (first), then connect python-can's slcan to its UART; CBuildError/BoardLostError."""
        self.port = free_port()
        self._log = tempfile.TemporaryFile(prefix="rfw-qemu-")  # noqa: SIM115 - closed by close()
        self.proc = subprocess.Popen(
            qemu_board_command(self.elf, self.port),
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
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
        bus = can.Bus(interface="slcan", channel=f"socket://{LOOPBACK}:{self.port}", sleep_after_open=0)
        sock = getattr(bus, "serialPortOrig", None)
        raw = getattr(sock, "_socket", None)
        if isinstance(raw, socket.socket):
            raw.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return bus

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

    def close(self) -> None:
        """Close the slcan bus and stop QEMU (SIGTERM, then SIGKILL of its group); idempotent."""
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

    def __enter__(self) -> QemuBoard:
        return self.open()

    def __exit__(self, *exc: Any) -> None:
        self.close()


__all__ = [
    "DEBIAN_PACKAGES",
    "BoardLostError",
    "QemuBoard",
    "board_missing",
    "free_port",
    "qemu_board_command",
]
