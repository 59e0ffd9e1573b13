"""The ECU's flash as a file: what a firmware process keeps across its restarts.

An MCU's non-volatile memory holds the active genome image and, with it, the SecurityAccess
attempt counter and delay (so neither an ECUReset nor a power cycle buys a tester fresh key
attempts). ``rover firmware run --flash FILE`` keeps them in ``FILE`` (default
:func:`default_flash_path`: per user and per bus spec, so ECUs on two buses never share one); the bench gives
its firmware a file of its own. Whoever runs an ECU on a file holds its lock (:mod:`hil.flash_lock`).

Format (JSON, written atomically after every request that changed it, at most
``MAX_FLASH_FILE_BYTES``)::

    {"format": "rover-flash", "version": 1, "image": HEX or null,
     "security": {"failed_attempts": N, "delay_left_s": S, "saved_at_unix": T}}

The delay left is counted down by wall-clock time while the process is not running.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from firmware_model import genome
from firmware_model.control import ControlStep
from firmware_model.ecu import Ecu, Flash
from firmware_model.errors import BadInputError
from firmware_model.uds_server import UdsServer

FLASH_FORMAT = "rover-flash"
FLASH_VERSION = 1
MAX_FLASH_FILE_BYTES = 4096
FLASH_NAME_SPEC_CHARS = 64  #: how much of a bus spec a default flash file's name shows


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


def write_flash(path: Path, image: bytes | None, attempts: int, delay_left_s: float) -> None:
    obj: dict[str, Any] = {
        "format": FLASH_FORMAT,
        "version": FLASH_VERSION,
        "image": None if image is None else image.hex(),
        "security": {"failed_attempts": attempts, "delay_left_s": delay_left_s, "saved_at_unix": time.time()},
    }
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "w") as fh:
            fh.write(json.dumps(obj) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise FlashFileError(f"flash file {path}: cannot write: {exc.strerror or exc}") from exc


class PersistentUdsServer(UdsServer):
    """The UDS server of an ECU whose flash is a file: after each request that changed the active image or the
    SecurityAccess counter / delay, the file is rewritten (before the response goes out)."""

    def __init__(self, ecu: Ecu, path: Path, now: float, **options: Any) -> None:
        super().__init__(ecu, now=now, **options)
        self.path = path
        self._saved = self._state(now)

    def restore_security(self, attempts: int, delay_left_s: float, now: float) -> None:
        """The attempt counter and delay back from the file (power-on)."""
        self.security.restore(attempts, delay_left_s, now)
        self._saved = self._state(now)

    def _state(self, now: float) -> tuple[bytes | None, int, bool]:
        attempts, left = self.security.persistent(now)
        return self.ecu.flash.active_image, attempts, left > 0

    def handle(self, request: bytes, now: float) -> bytes | None:
        response = super().handle(request, now)
        state = self._state(now)
        if state != self._saved:
            write_flash(self.path, state[0], state[1], self.security.persistent(now)[1])
            self._saved = state
        return response


def ecu_with_flash(
    path: Path, now: float, seed_source: Callable[[], int] | None = None, control: ControlStep | None = None
) -> tuple[Ecu, PersistentUdsServer]:
    """An ECU (with ``control``, the model's control step by default) booted from the flash file at ``path``
    and its persisting UDS server."""
    image, attempts, left = read_flash(path)
    ecu = Ecu(Flash(active_image=image), control=control)
    server = PersistentUdsServer(ecu, path, now, seed_source=seed_source)
    server.restore_security(attempts, left, now)
    return ecu, server


__all__ = [
    "FlashFileError",
    "PersistentUdsServer",
    "default_flash_path",
    "ecu_with_flash",
    "read_flash",
    "write_flash",
]
