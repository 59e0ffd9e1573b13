"""Scratch directories owned by a live process: removed on every exit path, swept by the next start.

A command's temporary directory (a bench's flash file, a report's pictures) is made by
:func:`scratch_dir` in the system's temporary directory (``TMPDIR``) and named
``rover-PURPOSE-PID-START-XXXXXXXX``: PID is the owner's process id and START its start time
(``/proc/PID/stat``, 0 where there is no ``/proc``), so a reused pid is not taken for the owner.
The directory is removed when the block ends -- normally, by an error, or by SIGINT / SIGTERM
(:func:`firmware_model.errors.stop_on_signals` turns them into an exception). What a SIGKILL leaves
behind, the next :func:`scratch_dir` of the same purpose removes (:func:`sweep_dead`): only this
user's directories whose owner is dead, never a live process's.

It lives in ``firmware_model`` (as :mod:`firmware_model.errors` does) so that every package can use it.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

#: every scratch directory's name starts so; then PURPOSE-PID-START-
SCRATCH_PREFIX = "rover-"
_PURPOSE = re.compile(r"[a-z][a-z0-9]*(?:-[a-z][a-z0-9]*)*")
_PROC = Path("/proc")


def _proc_start(pid: int) -> int | None:
    """The start time (clock ticks since boot) of live process ``pid``; None when it is gone or a zombie."""
    try:
        fields = (_PROC / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return None if fields[0] in ("Z", "X") else int(fields[19])


def _has_proc() -> bool:
    return (_PROC / "self" / "stat").is_file()


def own_identity() -> tuple[int, int]:
    """(pid, start time) of this process, as a scratch directory's name records them."""
    pid = os.getpid()
    start = _proc_start(pid) if _has_proc() else None
    return pid, start or 0


def owner_alive(pid: int, start: int) -> bool:
    """True while process ``pid`` started at ``start`` runs (a zombie or a reused pid is not the owner)."""
    if _has_proc():
        now = _proc_start(pid)
        return now is not None and (start == 0 or now == start)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def _pattern(purpose: str) -> re.Pattern[str]:
    if not _PURPOSE.fullmatch(purpose):
        raise ValueError(f"scratch purpose {purpose!r}: lower-case words joined by '-'")
    return re.compile(rf"{re.escape(SCRATCH_PREFIX + purpose)}-(\d+)-(\d+)-")


def sweep_dead(purpose: str, parent: str | Path | None = None) -> list[Path]:
    """Remove the ``purpose`` scratch directories in ``parent`` (default: the temporary directory) whose
    owner has died; returns them. Symlinks, files and other users' directories are left alone."""
    pattern = _pattern(purpose)
    where = Path(parent if parent is not None else tempfile.gettempdir())
    removed: list[Path] = []
    try:
        names = os.listdir(where)
    except OSError:
        return removed
    uid = os.getuid()
    for name in names:
        m = pattern.match(name)
        if m is None or owner_alive(int(m[1]), int(m[2])):
            continue
        path = where / name
        try:
            st = os.lstat(path)
        except OSError:
            continue
        if stat.S_ISDIR(st.st_mode) and st.st_uid == uid:
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


@contextlib.contextmanager
def scratch_dir(purpose: str, parent: str | Path | None = None) -> Iterator[Path]:
    """A fresh directory of this process for ``purpose`` (lower-case words joined by '-'), removed when the
    block ends; dead owners' directories of the same purpose are swept first (:func:`sweep_dead`)."""
    pattern = _pattern(purpose)
    sweep_dead(purpose, parent)
    pid, start = own_identity()
    path = Path(tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{purpose}-{pid}-{start}-", dir=parent))
    assert pattern.match(path.name), path
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


__all__ = ["SCRATCH_PREFIX", "own_identity", "owner_alive", "scratch_dir", "sweep_dead"]
