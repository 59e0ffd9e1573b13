"""Child processes of the bench: start them so they die with their parent, stop them for sure.

Every process the bench starts runs in its own process group and gets SIGTERM when its
parent dies (Linux ``PR_SET_PDEATHSIG``); :func:`stop_process` escalates SIGTERM -> SIGKILL
of the group. :func:`listening` probes a TCP port; :func:`is_loopback` says where the bench
may start a server (loopback only).
"""

from __future__ import annotations

import contextlib
import ctypes
import ipaddress
import os
import signal
import socket
import subprocess
from typing import Any

CHILD_STOP_TIMEOUT_S = 3.0
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def spawn(args: list[str], *, die_with_parent: bool = True, **kwargs: Any) -> subprocess.Popen[Any]:
    """Start a child in its own process group that gets SIGTERM when its parent dies (Linux
    ``PR_SET_PDEATHSIG``: strictly, when the spawning *thread* ends -- spawn from a long-lived thread).
    ``die_with_parent=False`` is for a child that ends itself (the bench's broker: it exits when idle)."""
    preexec = _die_with_parent if die_with_parent else None
    return subprocess.Popen(args, start_new_session=True, preexec_fn=preexec, **kwargs)


def stop_process(proc: subprocess.Popen[Any] | None, timeout: float = CHILD_STOP_TIMEOUT_S) -> int | None:
    """SIGTERM, wait, then SIGKILL (the whole process group); returns the exit code."""
    if proc is None:
        return None
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout)
    return proc.returncode


def listening(host: str, port: int, timeout: float = 0.5) -> bool:
    """True when something accepts TCP connections at host:port."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def is_loopback(host: str) -> bool:
    """True for localhost / 127.0.0.0/8 / ::1: the only places ``rover hil`` starts a broker."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
