"""One ECU per flash file: the exclusive lock a firmware process holds on its flash for as long as it runs.

Two ECUs on one flash file would overwrite each other's genome and SecurityAccess counter. ``rover firmware
run`` takes :func:`lock_flash` before it reads its flash (:mod:`hil.flash_file`) and keeps it until it exits; a
second process on the same file is refused at once (:class:`FlashInUseError`, one line, exit 2). The lock is an
``fcntl.flock`` on a lock file beside the flash, ``.NAME.lock`` -- not on the flash file itself, which every
write replaces (a new inode that a second process could lock afresh) -- opened without following a symlink and
never removed (removing a lock file lets two processes hold two locks). The kernel drops the lock with the
process, however it ends (a SIGKILLed ECU leaves no stale lock); the file holds the holder's pid, for the message.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from firmware_model.errors import BadInputError

_LOCK_FLAGS = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
MAX_PID_BYTES = 32  #: how much of a lock file is read for the holder's pid


class FlashInUseError(BadInputError):
    """Another process holds the flash file's lock, or the lock cannot be taken (one line)."""


def lock_path(flash: Path) -> Path:
    """The lock file of the flash file ``flash``: ``.NAME.lock`` in the same directory."""
    return flash.with_name(f".{flash.name}.lock")


class FlashLock:
    """The held lock of one flash file (:func:`lock_flash`); :meth:`release` gives it up (idempotent)."""

    def __init__(self, flash: Path, fd: int) -> None:
        self.flash = flash
        self._fd: int | None = fd

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)  # closing the descriptor drops the flock

    def __enter__(self) -> FlashLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def lock_flash(flash: Path) -> FlashLock:
    """Take the exclusive lock of ``flash`` (creating its directory and lock file); FlashInUseError when
    another process holds it or it cannot be taken."""
    path = lock_path(flash)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, _LOCK_FLAGS, 0o600)
    except OSError as exc:
        raise FlashInUseError(f"flash file {flash}: cannot open its lock {path}: {exc.strerror or exc}") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as exc:
        holder = os.pread(fd, MAX_PID_BYTES, 0).decode("ascii", "replace").strip()
        os.close(fd)
        who = f"pid {holder}" if holder.isdigit() else "another process"
        raise FlashInUseError(
            f"flash file {flash} is in use by another ECU ({who}): two ECUs never share a flash (give --flash FILE)"
        ) from exc
    except OSError as exc:
        os.close(fd)
        raise FlashInUseError(f"flash file {flash}: cannot lock {path}: {exc.strerror or exc}") from exc
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
    return FlashLock(flash, fd)


__all__ = ["FlashInUseError", "FlashLock", "lock_flash", "lock_path"]
