"""The ECU's flash as a file: what a firmware process keeps across its restarts.

An MCU's non-volatile memory holds the active genome image and, with it, the SecurityAccess
attempt counter and delay (so neither an ECUReset nor a power cycle buys a tester fresh key
attempts). ``rover firmware run --flash FILE`` keeps them in ``FILE`` (default
:func:`default_flash_path`: per user and per bus spec, so ECUs on two buses never share one); the bench gives
its firmware a file of its own. Whoever runs an ECU on a file holds its lock (:mod:`hil.flash_lock`).

Format (JSON, written atomically after every request that changed it, at most
``MAX_FLASH_FILE_BYTES``)::

    {"format": "rover-flash", "version": 1, "image": HEX or null,
     "security": {"failed_attempts": N, "delay_left_s": S, "saved_at_unix": T},
     "drbg": {"key": HEX, "counter": N}}

The delay left is counted down by wall-clock time while the process is not running. ``drbg`` (optional) is the
seed DRBG of the C ECU on the emulated board (``rover firmware run --impl qemu``), which has no TRNG: its key is
provisioned at random by the bench the first time (:class:`BoardFlashFile`, the mapping of this file to the C
flash image, :mod:`firmware.flash_image`); the Python ECU keeps it as it found it.

The path is checked at start (:func:`check_flash_path`: a directory where the file goes, a path under a file,
an unwritable directory are one line, exit 2). A write that fails later is a fault, never silence: the request
that needed it gets NRC 0x72 (generalProgrammingFailure) and a log line, and the server answers on
(:meth:`PersistentUdsServer.handle`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from firmware import flash_image
from firmware_model import genome
from firmware_model.atomic_file import atomic_write_text, create_temp
from firmware_model.control import ControlStep
from firmware_model.ecu import Ecu, EcuRam, Flash
from firmware_model.errors import BadInputError
from firmware_model.uds_security import DRBG_KEY_BYTES
from firmware_model.uds_server import NEGATIVE_RESPONSE, UdsServer

FLASH_FORMAT = "rover-flash"
FLASH_VERSION = 1
MAX_FLASH_FILE_BYTES = 4096
FLASH_WRITE_NRC = 0x72  #: generalProgrammingFailure: the answer to a request whose flash write failed

FLASH_NAME_SPEC_CHARS = 64  #: how much of a bus spec a default flash file's name shows

log = logging.getLogger(__name__)


class FlashFileError(BadInputError):
    """A flash file that cannot be read or written (one line)."""


def default_flash_path(bus_spec: str | None = None) -> Path:
    """``$XDG_STATE_HOME/rover-hil/flash.json`` (``~/.local/state/...`` without it) for the default bus (no
    spec), ``flash-SPEC-HASH.json`` for a bus spec: its characters outside ``[A-Za-z0-9.-]`` as ``_`` (at most
    :data:`FLASH_NAME_SPEC_CHARS`) and 8 hex digits of its SHA-256, so two specs never share a file."""
    base = Path(os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")) / "rover-hil"
    spec = (bus_spec or "").strip()
    if not spec:
        return base / "flash.json"
    readable = re.sub(r"[^A-Za-z0-9.-]+", "_", spec)[:FLASH_NAME_SPEC_CHARS]
    return base / f"flash-{readable}-{hashlib.sha256(spec.encode()).hexdigest()[:8]}.json"


def read_flash(path: Path) -> tuple[bytes | None, int, float]:
    """(active image, failed attempts, delay left in s) from ``path``; a missing file is an empty flash."""
    if not path.exists():
        return None, 0, 0.0
    try:
        if not path.is_file() or path.stat().st_size > MAX_FLASH_FILE_BYTES:
            raise FlashFileError(f"flash file {path}: not a regular file of at most {MAX_FLASH_FILE_BYTES} bytes")
        obj = json.loads(path.read_bytes().decode("utf-8"))
        if not isinstance(obj, dict) or obj.get("format") != FLASH_FORMAT or obj.get("version") != FLASH_VERSION:
            raise FlashFileError(f"flash file {path}: not a {FLASH_FORMAT} v{FLASH_VERSION} file")
        image = bytes.fromhex(obj["image"]) if obj.get("image") is not None else None
        sec = obj["security"]
        attempts, left, saved = int(sec["failed_attempts"]), float(sec["delay_left_s"]), float(sec["saved_at_unix"])
    except OSError as exc:
        raise FlashFileError(f"flash file {path}: cannot read: {exc.strerror or exc}") from exc
    except (ValueError, KeyError, TypeError, RecursionError) as exc:
        if isinstance(exc, FlashFileError):
            raise
        raise FlashFileError(f"flash file {path} is corrupt: {exc}") from exc
    if image is not None:
        try:
            genome.unpack(image)
        except genome.GenomeError:
            image = None  # as the ECU's boot does with a bad image: empty flash
    return image, max(0, attempts), max(0.0, left - max(0.0, time.time() - saved))


def read_drbg(path: Path) -> tuple[bytes, int] | None:
    """The board's DRBG (key, counter) kept in the flash file at ``path``; None when it holds none (or no file,
    or one :func:`read_flash` refuses)."""
    try:
        drbg = json.loads(path.read_bytes().decode("utf-8"))["drbg"]
        key, counter = bytes.fromhex(drbg["key"]), int(drbg["counter"])
    except (OSError, ValueError, KeyError, TypeError, RecursionError):
        return None
    return (key, counter) if len(key) == DRBG_KEY_BYTES and counter >= 0 else None


def write_flash(
    path: Path,
    image: bytes | None,
    attempts: int,
    delay_left_s: float,
    *,
    saved_at_unix: float | None = None,
    drbg: tuple[bytes, int] | None = None,
) -> None:
    obj: dict[str, Any] = {
        "format": FLASH_FORMAT,
        "version": FLASH_VERSION,
        "image": None if image is None else image.hex(),
        "security": {
            "failed_attempts": attempts,
            "delay_left_s": delay_left_s,
            "saved_at_unix": time.time() if saved_at_unix is None else saved_at_unix,
        },
    }
    if drbg is not None:
        obj["drbg"] = {"key": drbg[0].hex(), "counter": drbg[1]}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(obj) + "\n")
    except OSError as exc:
        raise FlashFileError(f"flash file {path}: cannot write: {exc.strerror or exc}") from exc


def check_flash_path(path: Path) -> None:
    """FlashFileError (one line) unless a flash file can be written at ``path``: its directory exists or can be
    made, nothing but a file is at the path, and a temporary file can be created beside it (the start check of
    ``rover firmware run --flash`` and of the bench)."""
    try:
        if path.is_dir():
            raise FlashFileError(f"flash file {path}: is a directory")
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = create_temp(path)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise FlashFileError(f"flash file {path}: cannot write: {exc.strerror or exc}") from exc


class PersistentUdsServer(UdsServer):
    """The UDS server of an ECU whose flash is a file: after each request that changed the active image or the
    SecurityAccess counter / delay, the file is rewritten (before the response goes out)."""

    def __init__(self, ecu: Ecu, path: Path, now: float, **options: Any) -> None:
        super().__init__(ecu, now=now, **options)
        self.path = path
        self.flash_write_failures = 0  #: requests answered NRC 0x72 because the file could not be written
        self.drbg = read_drbg(path)  #: the board's DRBG, kept as found
        self._saved = self._state(now)

    def restore_security(self, attempts: int, delay_left_s: float, now: float) -> None:
        """The attempt counter and delay back from the file (power-on)."""
        self.security.restore(attempts, delay_left_s, now)
        self._saved = self._state(now)

    def _state(self, now: float) -> tuple[bytes | None, int, bool]:
        attempts, left = self.security.persistent(now)
        return self.ecu.flash.active_image, attempts, left > 0

    def handle(self, request: bytes, now: float) -> bytes | None:
        """One request; when it changed what the flash keeps and the file cannot be written, the answer is NRC
        0x72 generalProgrammingFailure and a log line: an activation is undone (the active genome stays the one
        in the file), a security counter change stays in RAM (the stricter side). The server answers on."""
        before, ram_before = self._state(now), dataclasses.replace(self.ecu.ram)
        response = super().handle(request, now)
        state = self._state(now)
        if state == self._saved:
            return response
        try:
            write_flash(self.path, state[0], state[1], self.security.persistent(now)[1], drbg=self.drbg)
        except FlashFileError as exc:
            if state == before or not request:  # only time passed (a delay ran out): nothing to refuse
                log.error("%s; the expired security delay is kept in RAM only", exc)
                self.flash_write_failures += 1
                self._saved = state
                return response
            undone = state[0] != before[0]
            if undone:
                self._undo_activation(before[0], ram_before)
            self.flash_write_failures += 1
            self.counters.negative += 1
            self.counters.nrcs[FLASH_WRITE_NRC] = self.counters.nrcs.get(FLASH_WRITE_NRC, 0) + 1
            log.error(
                "%s; UDS request 0x%02X answered with NRC 0x%02X (generalProgrammingFailure), %s",
                exc,
                request[0],
                FLASH_WRITE_NRC,
                "the genome activation undone" if undone else "the change kept in RAM only",
            )
            self._saved = self._state(now)  # unrelated requests are not refused for it; the next change retries
            return bytes((NEGATIVE_RESPONSE, request[0], FLASH_WRITE_NRC))
        self._saved = state
        return response

    def _undo_activation(self, image: bytes | None, ram: EcuRam) -> None:
        """Back to the active genome (and ECU RAM) from before an activation whose flash write failed."""
        ram.staged = bytearray()  # the download was used up
        self.ecu.flash.active_image = image
        self.ecu.ram = ram
        if ram.genome_q14:
            self.ecu.control.activate(ram.genome_q14)
        self.counters.activations -= 1


def ecu_with_flash(
    path: Path, now: float, seed_source: Callable[[], int] | None = None, control: ControlStep | None = None
) -> tuple[Ecu, PersistentUdsServer]:
    """An ECU (with ``control``, the model's control step by default) booted from the flash file at ``path``
    and its persisting UDS server."""
    image, attempts, left = read_flash(path)
    check_flash_path(path)
    ecu = Ecu(Flash(active_image=image), control=control)
    server = PersistentUdsServer(ecu, path, now, seed_source=seed_source)
    server.restore_security(attempts, left, now)
    return ecu, server


class BoardFlashFile:
    """The flash file as the emulated board's flash (:class:`firmware.board.BoardFlash`): :meth:`load` maps it to
    the C flash image (a random DRBG key when the file has none: the provisioning step), :meth:`save` back.

    The C ECU keeps the lock-out left as the full delay while it runs; a save that leaves it unchanged keeps the
    file's ``delay_left_s`` and ``saved_at_unix``, so the wall-clock countdown runs on across restarts."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._delay: tuple[int, float, float] | None = None  #: (delay µs in the image, delay_left_s, saved_at)

    def load(self) -> bytes:
        image, attempts, left = read_flash(self.path)
        check_flash_path(self.path)
        delay_us = round(left * 1e6)
        drbg = read_drbg(self.path)
        content = flash_image.provisioned(image, attempts, delay_us)
        if drbg is not None:
            content = dataclasses.replace(content, drbg_key=drbg[0], drbg_counter=drbg[1])
        self._delay = (delay_us, left, time.time())
        return flash_image.pack(content)

    def save(self, raw: bytes) -> None:
        c = flash_image.unpack(raw)
        if self._delay is not None and self._delay[0] == c.delay_left_us:
            left, saved_at = self._delay[1], self._delay[2]
        else:
            left, saved_at = c.delay_left_us / 1e6, time.time()
            self._delay = (c.delay_left_us, left, saved_at)
        write_flash(
            self.path, c.image, c.failed_attempts, left, saved_at_unix=saved_at, drbg=(c.drbg_key, c.drbg_counter)
        )


__all__ = [
    "FLASH_WRITE_NRC",
    "BoardFlashFile",
    "FlashFileError",
    "PersistentUdsServer",
    "check_flash_path",
    "default_flash_path",
    "ecu_with_flash",
    "read_drbg",
    "read_flash",
    "write_flash",
]
