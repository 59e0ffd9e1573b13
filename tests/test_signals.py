"""One signal policy for every command (issue 23, point 11; README "Exit codes"): SIGINT and SIGTERM stop a
command cleanly -- children stopped, scratch directories removed, outputs whole or absent, checkpoints
intact -- with one line on stderr and exit 130; what a SIGKILL leaves in the temporary directory the next
start removes (only dead owners' directories, never a live process's).

Each command runs as a subprocess with its own ``TMPDIR``; "running" is a line on stderr, a file or a
client on a broker, never a guessed delay."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from support import free_port

from bus.broker import Broker
from firmware_model import genome
from firmware_model.errors import EXIT_INTERRUPTED, Interrupted, stop_on_signals
from firmware_model.scratch import own_identity, scratch_dir, sweep_dead
from ga_host.cli.main import main
from ga_host.evaluators import InProcessEvaluator
from ga_host.evolution import evolve
from ga_host.ga import GAParams
from ga_host.rundir import RunDir

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
#: bounds only, never delays: a 2-core box shared with long runs at nice 0 gives a nice-19 test a few % of a core
START_S = 900.0
STOP_S = 300.0
GONE_S = 60.0
SIGNALS = pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
pytestmark = pytest.mark.timeout(3 * START_S)


# --- helpers -------------------------------------------------------------------------------------
def _stat(pid: int) -> list[str] | None:
    """/proc/PID/stat's fields after the name; None when gone or a zombie."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] in ("Z", "X") else fields


def descendants(root: int) -> set[int]:
    parents = {int(d): int(st[1]) for d in os.listdir("/proc") if d.isdigit() and (st := _stat(int(d))) is not None}
    out, frontier = set(), {root}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - out
        out |= frontier
    return out


def wait_until(cond, what: str, timeout: float = START_S, proc: subprocess.Popen | None = None) -> None:
    """Poll ``cond`` (bounded); fail saying ``what`` did not happen, or that ``proc`` ended first."""
    deadline = time.monotonic() + timeout
    while not cond():
        assert proc is None or proc.poll() is None, f"the command ended (code {proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"no {what} within {timeout:.0f} s"
        time.sleep(0.05)


def scratch_left(tmp: Path) -> list[str]:
    return sorted(p.name for p in tmp.iterdir() if p.name.startswith("rover-"))


class Command:
    """``rover ARGV`` as a subprocess with ``TMPDIR=tmp``; its stderr lines collected by a thread."""

    def __init__(self, argv: list[str], tmp: Path) -> None:
        tmp.mkdir(exist_ok=True)
        env = {**os.environ, "TMPDIR": str(tmp)}
        self.proc = subprocess.Popen(
            [*ROVER, *argv], cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)
            self._q.put(line)
        self._q.put(None)

    def wait_for_line(self, needle: str, timeout: float = START_S) -> str:
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._q.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no {needle!r} on stderr within {timeout:.0f} s: {self.lines}") from None
            assert line is not None, f"the command ended before {needle!r}: {self.lines}"
            if needle in line:
                return line

    def stop(self, sig: int) -> tuple[int, str]:
        """Send ``sig``; (exit code, stderr) once it has ended; its descendants are checked gone."""
        kids = descendants(self.proc.pid)
        os.kill(self.proc.pid, sig)
        rc = self.proc.wait(STOP_S)
        self._reader.join(STOP_S)
        wait_until(lambda: not any(_stat(k) for k in kids), "end of its children", GONE_S)
        return rc, "".join(self.lines)

    def kill(self) -> None:
        if self.proc.poll() is None:
            for k in descendants(self.proc.pid):
                os.kill(k, signal.SIGKILL)
            self.proc.kill()
            self.proc.wait()


def assert_interrupted(rc: int, err: str, sig: int) -> None:
    assert rc == EXIT_INTERRUPTED, (rc, err)
    assert err.rstrip().splitlines()[-1] == f"rover: interrupted ({signal.Signals(sig).name})", err
    assert "Traceback" not in err, err


@pytest.fixture(scope="module")
def still(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A slow rover (every ground input 1 at threshold 1.0, each pulling the speed neuron to its floor; straight
    wheels): its trials last long, so a run is surely under way when it is stopped."""
    genes = np.zeros(43)
    genes[0:12], genes[20], genes[42] = -1.0, 1.0, 1.0
    p = tmp_path_factory.mktemp("still") / "still.json"
    genome.save_file(p, genes)
    return p


# --- the policy in process -----------------------------------------------------------------------
def test_stop_on_signals_raises_once_then_lets_the_stop_finish_and_restores_the_handlers() -> None:
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    seen = []
    with stop_on_signals():
        try:
            signal.raise_signal(signal.SIGTERM)
            pytest.fail("SIGTERM did not interrupt")  # pragma: no cover
        except Interrupted as exc:
            seen.append(exc.signame)
            signal.raise_signal(signal.SIGINT)  # a second signal while stopping: the stop goes on
            seen.append("stop finished")
    assert seen == ["SIGTERM", "stop finished"]
    assert {s: signal.getsignal(s) for s in before} == before


# --- scratch directories -------------------------------------------------------------------------
def test_sweep_removes_dead_owners_dirs_only(tmp_path: Path) -> None:
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    pid, start = own_identity()
    parent_pid = os.getppid()
    parent_start = int(_stat(parent_pid)[19])
    made = {
        "dead": tmp_path / f"rover-bench-flash-{dead_pid}-0-abc",
        "reused": tmp_path / f"rover-bench-flash-{pid}-{start + 1}-abc",  # this pid, another start: not the owner
        "live": tmp_path / f"rover-bench-flash-{pid}-{start}-abc",
        "parent": tmp_path / f"rover-bench-flash-{parent_pid}-{parent_start}-abc",
        "other purpose": tmp_path / f"rover-report-{dead_pid}-0-abc",
        "foreign name": tmp_path / "rover-bench-flash-abc",
    }
    for d in made.values():
        d.mkdir()
        (d / "flash.json").write_text("{}")
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep").write_text("x")
    link = tmp_path / f"rover-bench-flash-{dead_pid}-0-link"
    link.symlink_to(victim)
    removed = sweep_dead("bench-flash", tmp_path)
    assert sorted(removed) == sorted([made["dead"], made["reused"]])
    assert {k for k, d in made.items() if d.exists()} == {"live", "parent", "other purpose", "foreign name"}
    assert (victim / "keep").is_file() and link.is_symlink()  # a planted symlink is neither followed nor removed


def test_scratch_dir_is_removed_on_an_interrupt_and_names_its_owner(tmp_path: Path) -> None:
    pid, start = own_identity()
    with pytest.raises(KeyboardInterrupt), scratch_dir("report", tmp_path) as d:
        assert d.name.startswith(f"rover-report-{pid}-{start}-") and d.parent == tmp_path
        (d / "fig.png").write_bytes(b"x")
        raise KeyboardInterrupt
    assert not d.exists()


# --- one command class after another -------------------------------------------------------------
@SIGNALS
def test_eval_stops_with_130(sig: int, still: Path, tmp_path: Path) -> None:
    cmd = Command(["eval", str(still), "--trials", "500", "--cycles", "3000", "--seed", "0"], tmp_path / "tmp")
    try:
        cmd.wait_for_line("rover eval: 500 trials")  # started: 1.5 M rover-cycles ahead
        assert_interrupted(*cmd.stop(sig), sig)
    finally:
        cmd.kill()
    assert scratch_left(tmp_path / "tmp") == []


def _csv_without_seconds(run: Path) -> list[list[str]]:
    return [line.split(",")[:-1] for line in (run / "generations.csv").read_text().splitlines()]


def test_evolve_sigterm_leaves_its_checkpoint_intact_and_resumable(tmp_path: Path) -> None:
    gens = 6
    flags = ["--population", "5", "--trials", "1", "--cycles", "40", "--seed", "5"]
    run = tmp_path / "run"
    cmd = Command(
        ["evolve", "--out", str(run), "--generations", str(gens), "--workers", "2", "--progress", "log", *flags],
        tmp_path / "tmp",
    )
    try:
        cmd.wait_for_line("evolve gen 1 ")  # two generations done: the checkpoint names generation 2
        wait_until(lambda: len(descendants(cmd.proc.pid)) >= 3, "pool workers", proc=cmd.proc)
        assert_interrupted(*cmd.stop(signal.SIGTERM), signal.SIGTERM)
    finally:
        cmd.kill()
    cp = RunDir(run).read_checkpoint()  # validated in full
    assert cp is not None and 2 <= cp.next_generation < gens
    assert not [p.name for p in run.iterdir() if p.name.endswith(".tmp")]
    assert main(["evolve", "--out", str(run), "--resume", "--workers", "1", "--progress", "none"]) == 0
    ref = tmp_path / "ref"
    evolve(RunDir(ref), GAParams(population=5, trials=1, cycles=40, seed=5, generations=gens), InProcessEvaluator())
    assert _csv_without_seconds(run) == _csv_without_seconds(ref)
    assert (run / "checkpoint.json").is_file()
    a, b = (json.loads((d / "checkpoint.json").read_text()) for d in (run, ref))
    assert a["population_q14"] == b["population_q14"] and a["next_generation"] == b["next_generation"] == gens


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("evolved") / "run"
    evolve(RunDir(run), GAParams(population=5, trials=1, cycles=30, seed=2, generations=2), InProcessEvaluator())
    return run


@SIGNALS
def test_report_stopped_removes_its_scratch_dir_and_writes_nothing(sig: int, run_dir: Path, tmp_path: Path) -> None:
    tmp, out = tmp_path / "tmp", tmp_path / "report.html"
    cmd = Command(["report", str(run_dir), "--cycles", "3000", "--out", str(out)], tmp)
    try:
        wait_until(lambda: scratch_left(tmp), "scratch directory", proc=cmd.proc)
        cmd.wait_for_line("rover report")  # a step done: under way
        assert_interrupted(*cmd.stop(sig), sig)
    finally:
        cmd.kill()
    assert scratch_left(tmp) == [] and not out.exists() and list(tmp_path.glob("*.tmp")) == []


def test_a_sigkilled_reports_scratch_dir_goes_at_the_next_report(
    run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tmp = tmp_path / "tmp"
    cmd = Command(["report", str(run_dir), "--cycles", "3000", "--out", str(tmp_path / "a.html")], tmp)
    try:
        wait_until(lambda: scratch_left(tmp), "scratch directory", proc=cmd.proc)
        cmd.proc.kill()
        cmd.proc.wait(STOP_S)
    finally:
        cmd.kill()
    (left,) = scratch_left(tmp)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    assert main(["report", str(run_dir), "--cycles", "5", "--out", str(tmp_path / "b.html"), "--quiet"]) == 0
    assert scratch_left(tmp) == [], left
    assert (tmp_path / "b.html").read_text().rstrip().endswith("</html>")


@SIGNALS
def test_bus_serve_stops_with_130(sig: int, tmp_path: Path) -> None:
    cmd = Command(["bus", "serve", "--port", "0"], tmp_path / "tmp")
    try:
        cmd.wait_for_line("rover bus: serving")
        rc, err = cmd.stop(sig)
    finally:
        cmd.kill()
    assert_interrupted(rc, err, sig)
    assert "rover bus: stopped" in err


@SIGNALS
def test_firmware_run_stops_with_130(sig: int, broker: Broker, tmp_path: Path) -> None:
    argv = ["firmware", "run", "--bus", broker.url("fw"), "--flash", str(tmp_path / "flash.json")]
    cmd = Command(argv, tmp_path / "tmp")
    try:
        cmd.wait_for_line("rover firmware: ECU on")
        rc, err = cmd.stop(sig)
    finally:
        cmd.kill()
    assert_interrupted(rc, err, sig)
    assert "rover firmware: stopped" in err
    wait_until(lambda: broker.client_count == 0, "the ECU's bus closed", GONE_S)


@SIGNALS
def test_plant_run_stops_with_130(sig: int, broker: Broker, tmp_path: Path) -> None:
    cmd = Command(["plant", "run", "--bus", broker.url("pl"), "--cycles", "10", "--wait-ecu", "600"], tmp_path / "tmp")
    try:
        wait_until(lambda: broker.client_count >= 1, "plant on the bus", proc=cmd.proc)  # waiting for an ECU
        rc, err = cmd.stop(sig)
    finally:
        cmd.kill()
    assert_interrupted(rc, err, sig)
    wait_until(lambda: broker.client_count == 0, "the plant's bus closed", GONE_S)


def _hil_argv(still: Path, port: int, channel: str, trials: int, cycles: int) -> list[str]:
    bus = f"socketcand://127.0.0.1:{port}/{channel}"
    return ["hil", str(still), "--bus", bus, "--trials", str(trials), "--cycles", str(cycles), "--seed", "1"]


def _bench_under_way(cmd: Command, tmp: Path) -> None:
    """Broker, firmware and plant up, the firmware's flash in the bench's scratch directory."""
    wait_until(
        lambda: (
            len(descendants(cmd.proc.pid)) >= 3 and any((tmp / d / "flash.json").exists() for d in scratch_left(tmp))
        ),
        "bench under way",
        proc=cmd.proc,
    )


def test_hil_sigterm_stops_everything_and_removes_its_flash_dir(still: Path, tmp_path: Path) -> None:
    tmp = tmp_path / "tmp"
    cmd = Command([*_hil_argv(still, free_port(), "term", 3, 3000), "--realtime"], tmp)
    try:
        _bench_under_way(cmd, tmp)
        assert_interrupted(*cmd.stop(signal.SIGTERM), signal.SIGTERM)
    finally:
        cmd.kill()
    assert scratch_left(tmp) == []


def test_a_sigkilled_benchs_flash_dir_goes_at_the_next_bench_start(still: Path, tmp_path: Path) -> None:
    tmp = tmp_path / "tmp"
    cmd = Command([*_hil_argv(still, free_port(), "kill", 3, 3000), "--realtime"], tmp)
    try:
        _bench_under_way(cmd, tmp)
        kids = descendants(cmd.proc.pid)
        cmd.proc.kill()
        cmd.proc.wait(STOP_S)
        wait_until(lambda: not any(_stat(k) for k in kids), "end of the bench's children (the broker when idle)")
    finally:
        cmd.kill()
    (left,) = scratch_left(tmp)
    pid, start = own_identity()  # a live bench's directory (this process's): the next start keeps it
    live = tmp / f"rover-bench-flash-{pid}-{start}-live"
    live.mkdir()
    nxt = Command(_hil_argv(still, free_port(), "next", 1, 20), tmp)
    try:
        nxt.proc.wait(START_S)
    finally:
        nxt.kill()
    assert nxt.proc.returncode == 0, nxt.lines
    assert scratch_left(tmp) == [live.name], left


def test_reproduce_sigterm_stops_its_parallel_evolutions_with_their_checkpoints_intact(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    argv = ["--runs", "2", "--generations", "10000", "--population", "5", "--trials", "1", "--cycles", "40"]
    argv += ["--workers", "2", "--parallel-runs", "2", "--runs-dir", str(runs), "--docs", str(tmp_path / "docs")]
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "ga_host.cli.reproduce", *argv],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    cps = [runs / f"seed_{i:02d}" / "checkpoint.json" for i in (1, 2)]
    try:
        wait_until(lambda: all(cp.is_file() for cp in cps), "both runs' checkpoints", proc=proc)
        kids = descendants(proc.pid)
        assert len(kids) >= 2, kids
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=STOP_S)
        wait_until(lambda: not any(_stat(k) for k in kids), "end of the evolutions", GONE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == EXIT_INTERRUPTED, err
    assert err.rstrip().splitlines()[-1] == "reproduce: interrupted (SIGTERM)", err
    for cp in cps:
        checkpoint = RunDir(cp.parent).read_checkpoint()
        assert checkpoint is not None and checkpoint.next_generation < 10000  # stopped, not finished
        assert (runs / f"{cp.parent.name}.log").read_text().rstrip().endswith("rover: interrupted (SIGTERM)")
