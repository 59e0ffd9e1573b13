"""``rover trace record`` over the broker and python-can's ``virtual`` bus, candump-style ``--filter ID:MASK`` on
record / decode / stats, and progress on ``trace stats`` / ``trace replay`` (issue 24).

The broker test runs the command as a real process and stops it with SIGINT once its progress line on stderr
says it has every frame (exit 130, the file whole and valid for python-can's reader); the ``virtual`` ones run
it in this process (``support.record_in_process``). Never a delay as synchronisation."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import queue
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import can
import pytest
from support import record_in_process

from bus.broker import Broker
from bus.e2e import E2ESender
from bus.id_filter import FilterError, matches, parse_filter
from bus.messages import encode_motor_command, encode_sensor_frames
from bus.spec import open_bus
from bus.trace_formats import mf4_available
from firmware_model.errors import (
    EXIT_BAD_INPUT,
    EXIT_CHECK_FAILED,
    EXIT_INTERRUPTED,
    Interrupted,
    signals_held,
    stop_on_signals,
)
from firmware_model.perceptron import SensorWords
from ga_host.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
WORDS = SensorWords(tuple(range(100, 1300, 100)), (1, 0, 0, 1, 1, 0), 2047, 4095)
WAIT_S = 600.0  #: a bound, never a delay (a loaded 2-core box)
EXTENDED = can.Message(arbitration_id=0x1F334455, is_extended_id=True, data=b"\x01\x02\x03")


def traffic(cycles: int = 1) -> list[can.Message]:
    """``cycles`` cycles of sensor sets (0x100-0x103) and MOTOR_CMD (0x110), then one extended-id frame."""
    plant, ecu = E2ESender(), E2ESender()
    out: list[can.Message] = []
    for k in range(cycles):
        out += [*encode_sensor_frames(k, WORDS, plant), encode_motor_command(k, 16384, 100, ecu)]
    return [*out, EXTENDED]


def key(msg: can.Message) -> tuple[int, bool, bytes]:
    return msg.arbitration_id, msg.is_extended_id, bytes(msg.data)


def write_trace(path: Path, frames: list[can.Message]) -> Path:
    writer = can.Logger(path)
    for i, m in enumerate(frames):
        m.timestamp = 1000.0 + i * 0.001
        writer.on_message_received(m)
    writer.stop()
    return path


# --- filters -------------------------------------------------------------------------------------
def test_filters_are_candumps_and_python_cans() -> None:
    assert parse_filter("123:7FF") == {"can_id": 0x123, "can_mask": 0x7FF, "extended": False}
    assert parse_filter("1F334455:1FFFFFFF") == {"can_id": 0x1F334455, "can_mask": 0x1FFFFFFF, "extended": True}
    sensors = [parse_filter("100:7FC")]  # 0x100-0x103
    assert [m.arbitration_id for m in traffic() if matches(sensors, m)] == [0x100, 0x101, 0x102, 0x103]
    assert not matches([parse_filter("00000100:1FFFFFFF")], can.Message(arbitration_id=0x100, is_extended_id=False))
    for bad, says in [
        ("123~7FF", "inverse filters (ID~MASK) are not supported"),
        ("123", "not ID:MASK"),
        ("12345:7FF", "1-3 hex digits or an extended one in 8"),
        ("800:7FF", "beyond the standard id range"),
        ("xyz:7FF", "not ID:MASK"),
    ]:
        with pytest.raises(FilterError, match=says.replace("(", r"\(").replace(")", r"\)")):
            parse_filter(bad)


def test_decode_and_stats_take_filters_beside_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_trace(tmp_path / "t.log", traffic(cycles=3))

    def decoded(*argv: str) -> list[int]:
        capsys.readouterr()
        assert main(["trace", "decode", str(path), "--json", *argv]) == 0
        return [f["id"] for f in json.loads(capsys.readouterr().out)["frames"]]

    assert decoded("--filter", "110:7FF") == [0x110] * 3
    assert decoded("--filter", "1F334455:1FFFFFFF") == [0x1F334455]
    assert decoded("--filter", "110:7FF", "--filter", "1F334455:1FFFFFFF") == [0x110] * 3 + [0x1F334455]
    assert decoded("--filter", "100:700", "--name", "MOTOR_CMD") == [0x110] * 3  # both: a frame passes each
    assert main(["trace", "stats", str(path), "--json", "-q", "--filter", "100:7FC"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["frames"] == 12 and st["frames_in_file"] == 16
    assert sorted(st["messages"]) == ["SENS_BODY", "SENS_GROUND_A", "SENS_GROUND_B", "SENS_GROUND_C"]
    assert st["cycles"]["sensor_sets"] == 3 and st["e2e"]["wrong_sequence"] == 0  # E2E sees each kept id whole
    assert main(["trace", "decode", str(path), "--filter", "123~7FF"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "python-can's filters have no inverse" in err and len(err.strip().splitlines()) == 1


# --- record --------------------------------------------------------------------------------------
def test_record_on_virtual_keeps_only_the_filtered_frames(tmp_path: Path) -> None:
    path = tmp_path / "f.log"
    rc, _ = record_in_process(path, traffic(cycles=2), "-q", "--filter", "110:7FF", "--filter", "1F334455:1FFFFFFF")
    assert rc == EXIT_INTERRUPTED
    kept = [key(m) for m in traffic(cycles=2) if m.arbitration_id in (0x110, 0x1F334455)]
    assert [key(m) for m in can.LogReader(path)] == kept


def test_record_stops_at_its_duration(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "quiet.blf"
    assert main(["trace", "record", "--bus", "virtual:nobody-sends", str(path), "--duration", "0.2", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["frames"] == 0 and out["file"] == str(path)
    assert "rover trace record: recording Virtual bus channel nobody-sends" in captured.err
    assert "rover trace record: 0 frames in" in captured.err
    assert list(can.LogReader(path)) == []  # a whole, valid (empty) BLF


@pytest.mark.parametrize(
    "bad",
    [
        ["--duration", "0"],
        ["--duration", "-1"],
        ["--filter", "1~2"],
        ["--bus", "socketcand://127.0.0.1:1/x"],
    ],
)
def test_record_refuses_bad_input_and_creates_nothing(
    tmp_path: Path, bad: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "never.log"
    argv = ["trace", "record", str(path), *bad]
    if "--bus" not in bad:
        argv += ["--bus", "virtual:bad-input"]
    assert main(argv) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("rover: error:") and "Traceback" not in err and not path.exists()


def test_a_signal_during_the_recorders_start_is_raised_once_it_exists() -> None:
    """``signals_held``: the Logger and its reader thread are made together, so a stop signal in between cannot
    leave a thread reading a bus the ``finally`` does not know of (it is raised where the block ends)."""
    reached: list[str] = []
    with stop_on_signals(), pytest.raises(Interrupted):
        with signals_held():
            os.kill(os.getpid(), signal.SIGINT)
            signal.raise_signal(signal.SIGINT)  # a second one: let pass, as the policy says
            reached.append("the end of the block")
        reached.append("after the block")
    assert reached == ["the end of the block"]


class _Recorder:
    """``rover trace record ...`` as a process; its stderr lines collected by a thread."""

    def __init__(self, argv: list[str]) -> None:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ga_host.cli.main", "trace", "record", *argv],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)
            self._q.put(line)
        self._q.put(None)

    def wait_for(self, needle: str) -> None:
        deadline = time.monotonic() + WAIT_S
        while True:
            try:
                line = self._q.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no {needle!r} on stderr: {self.lines}") from None
            assert line is not None, f"the recorder ended before {needle!r}: {self.lines}"
            if needle in line:
                return


@pytest.mark.timeout(3 * WAIT_S)
@pytest.mark.parametrize(
    "suffix",
    [".blf", pytest.param(".mf4", marks=pytest.mark.skipif(not mf4_available(), reason=".mf4 needs asammdf"))],
)
def test_record_the_broker_until_sigint_leaves_a_whole_file(tmp_path: Path, broker: Broker, suffix: str) -> None:
    path = tmp_path / f"bus{suffix}"
    spec = broker.url("rec")
    rec = _Recorder(["--bus", spec, str(path), "--filter", "110:7FF", "--filter", "1F334455:1FFFFFFF"])
    try:
        rec.wait_for("rover trace record: recording socketcand")
        sent = traffic(cycles=3)
        with open_bus(spec) as tx:
            for m in sent:
                tx.send(m)
            rec.wait_for("rover trace record: 4 frames")  # the progress line: 3 MOTOR_CMD and the extended one
        os.kill(rec.proc.pid, signal.SIGINT)
        rc = rec.proc.wait(WAIT_S)
    finally:
        if rec.proc.poll() is None:
            rec.proc.kill()
            rec.proc.wait()
    err = "".join(rec.lines)
    assert rc == EXIT_INTERRUPTED, err
    assert err.rstrip().splitlines()[-1] == "rover: interrupted (SIGINT)" and "Traceback" not in err
    assert "4 frames in" in err and "(interrupted)" in err
    reader = can.LogReader(path)
    try:
        back = [key(m) for m in reader]
    finally:
        reader.stop()
    assert back == [key(m) for m in sent if m.arbitration_id in (0x110, 0x1F334455)]


# --- progress ------------------------------------------------------------------------------------
def on_a_terminal(*argv: str) -> tuple[int, str]:
    """``rover ARGV`` as a process whose stderr is a terminal (a pty): (exit code, what the terminal got)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a bar needs columns
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "ga_host.cli.main", *argv],
        cwd=ROOT,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=slave,
    )
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the process has ended and closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    return proc.wait(WAIT_S), b"".join(chunks).decode(errors="replace")


@pytest.mark.timeout(3 * WAIT_S)
def test_stats_and_replay_show_progress_on_a_terminal_only(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_trace(tmp_path / "long.log", traffic(cycles=2000))  # 10,001 frames
    rc, term = on_a_terminal("trace", "stats", str(path))
    assert rc == 0 and "rover trace stats: 100%" in term and "bytes" in term, term
    rc, term = on_a_terminal("trace", "stats", str(path), "-q")
    assert rc == 0 and "%" not in term, term
    genome_file = tmp_path / "g.json"
    assert main(["genome", "random", "--seed", "1", "--out", str(genome_file)]) == 0
    # the recorded commands are not this genome's: a mismatch (exit 1), after the progress
    rc, term = on_a_terminal("trace", "replay", str(path), "--genome", str(genome_file))
    assert rc == EXIT_CHECK_FAILED and "rover trace replay: reading: 100%" in term, term
    assert "rover trace replay: 100%" in term and "10000/10000" in term, term  # extended ids are not replayed
    capsys.readouterr()
    # not a terminal (a log, a pipe): stderr keeps its one line
    assert main(["trace", "replay", str(path), "--genome", str(genome_file)]) == EXIT_CHECK_FAILED
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main(["trace", "stats", str(path)]) == 0
    assert capsys.readouterr().err == ""
