"""No orphans: SIGKILL ``rover evolve`` (pool workers, forkserver, resource tracker) and
``rover hil`` (broker, firmware, plant) -- 5 s later no process of theirs is left, and the caller's pipes
close (a caller waiting on them does not hang) (issue 16, point 4)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from support import free_port

from firmware_model import genome

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
GONE_WITHIN_S = 5.0
START_DEADLINE_S = 60.0


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, ppid) of a live process, None when it is gone (or a zombie: it runs nothing any more)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] in ("Z", "X") else (fields[0], int(fields[1]))


def descendants(root: int) -> set[int]:
    parents: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit() and (st := _stat(int(d))) is not None:
            parents[int(d)] = st[1]
    out, frontier = set(), {root}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - out
        out |= frontier
    return out


def wait_for_descendants(proc: subprocess.Popen, n: int) -> set[int]:
    deadline = time.monotonic() + START_DEADLINE_S
    while len(found := descendants(proc.pid)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"only {len(found)} of {n} processes started"
        time.sleep(0.05)
    return found


def kill_and_check(proc: subprocess.Popen, tree: set[int]) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=GONE_WITHIN_S + 5)  # the pipes close: nothing of theirs holds them
    deadline = time.monotonic() + GONE_WITHIN_S
    while alive := {p for p in tree if _stat(p) is not None}:
        if time.monotonic() > deadline:
            for p in alive:  # clean up before failing
                os.kill(p, signal.SIGKILL)
            raise AssertionError(f"{len(alive)} processes left {GONE_WITHIN_S} s after SIGKILL: {sorted(alive)}")
        time.sleep(0.05)


def test_sigkill_rover_evolve_leaves_no_process(tmp_path: Path) -> None:
    argv = [*ROVER, "evolve", "--out", str(tmp_path / "run"), "--generations", "200", "--population", "20"]
    argv += ["--trials", "2", "--cycles", "300", "--workers", "2", "--progress", "none"]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        tree = wait_for_descendants(proc, 4)  # forkserver, resource tracker, 2 workers
        kill_and_check(proc, tree)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_sigkill_rover_hil_leaves_no_process(tmp_path: Path) -> None:
    g = tmp_path / "g.json"
    genome.save_file(g, genome.random_genes(np.random.default_rng(0)))
    url = f"socketcand://127.0.0.1:{free_port()}"  # its own broker, its own channel
    argv = [*ROVER, "hil", str(g), "--bus", url, "--trials", "1", "--cycles", "600", "--realtime"]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        tree = wait_for_descendants(proc, 3)  # broker, firmware, plant
        kill_and_check(proc, tree)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
