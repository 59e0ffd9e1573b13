"""Atomic file writes: the project's one way to replace a file so that no reader ever sees it torn.

:func:`atomic_write_bytes` (and :func:`atomic_write_text`) write a new temporary file beside the target,
fsync it, ``os.replace`` it over the target and fsync the directory. The temporary file is created with
``O_CREAT | O_EXCL | O_NOFOLLOW`` under an unpredictable name (``.NAME.<random>.tmp``), so a symlink or
file planted in the directory is never followed nor overwritten: a name that exists already is skipped
for another. A symlink at the target itself is replaced (the link, never the file it points to). On any
failure the temporary file is removed and the target is as it was; what a process killed mid-write leaves is
removed by its directory's next writer (:func:`remove_stale_temps`).

Here because every package may import ``firmware_model``: run directories (``ga_host.rundir``) and the
ECU's flash file (``hil.flash_file``) share it. The file's mode is ``0o666`` less the umask, as ``open``
gives.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
from pathlib import Path

TEMP_NAME_ATTEMPTS = 16  #: fresh random names tried before giving up (each taken one is skipped)
TEMP_FILE_MODE = 0o666  #: before the umask, as open(..., "w") creates files
TEMP_HEX_DIGITS = 16  #: the random part of a temporary name
#: a temporary name of :func:`temp_name` (what a process killed mid-write leaves behind)
TEMP_NAME_PATTERN = re.compile(rf"^\..+\.[0-9a-f]{{{TEMP_HEX_DIGITS}}}\.tmp$")
_TEMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


def temp_name(target: Path) -> Path:
    """A fresh unpredictable temporary name beside ``target`` (``.NAME.<64 random bits>.tmp``)."""
    return target.with_name(f".{target.name}.{secrets.token_hex(TEMP_HEX_DIGITS // 2)}.tmp")


def create_temp(target: Path) -> tuple[int, Path]:
    """(fd, path) of a new, empty temporary file beside ``target``; never follows nor reuses an existing name."""
    for _ in range(TEMP_NAME_ATTEMPTS):
        tmp = temp_name(target)
        try:
            return os.open(tmp, _TEMP_FLAGS, TEMP_FILE_MODE), tmp
        except FileExistsError:  # planted or a collision: another name
            continue
    raise FileExistsError(f"no free temporary name beside {target} after {TEMP_NAME_ATTEMPTS} attempts")


def remove_stale_temps(directory: Path) -> int:
    """Remove what writers killed mid-write left in ``directory`` (names of :func:`temp_name`; a symlink of such
    a name is removed itself, never followed). Only for a directory with one writer, before it writes
    (``rover evolve --resume``). Returns how many were removed."""
    removed = 0
    with contextlib.suppress(FileNotFoundError, NotADirectoryError):
        for entry in os.scandir(directory):
            if TEMP_NAME_PATTERN.match(entry.name) and not entry.is_dir(follow_symlinks=False):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(entry.path)
                    removed += 1
    return removed


def _fsync_dir(directory: Path) -> None:
    """Make a rename in ``directory`` durable (where the platform lets a directory be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):  # some file systems refuse fsync on a directory
            os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Replace ``path`` by a file holding ``data``: temporary file (O_EXCL | O_NOFOLLOW), fsync, ``os.replace``,
    fsync of the directory. Raises OSError (the temporary file removed, ``path`` untouched) on failure."""
    target = Path(path)
    fd, tmp = create_temp(target)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(target.parent)


def atomic_write_text(path: str | Path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))


__all__ = [
    "TEMP_NAME_ATTEMPTS",
    "TEMP_NAME_PATTERN",
    "atomic_write_bytes",
    "atomic_write_text",
    "create_temp",
    "remove_stale_temps",
    "temp_name",
]
