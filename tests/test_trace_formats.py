"""Every trace format python-can writes and reads (issue 24): ``rover trace record`` writes what ``can.LogReader``
reads back frame for frame, and ``rover trace decode`` reads what ``can.Logger`` writes, in each of
``.log .asc .blf .csv .db .mf4 .trc`` and the text ones ``.gz``; the formats python-can cannot round-trip are one
line each; damaged binary and compressed traces are one line (or a warning keeping the earlier frames).

The recorder runs in this process on python-can's ``virtual`` bus (``support.record_in_process``)."""

from __future__ import annotations

import gzip
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import can
import pytest
from support import record_in_process

from bus.e2e import E2ESender
from bus.messages import encode_motor_command, encode_sensor_frames
from bus.trace_formats import TRACE_SUFFIXES, base_format, mf4_available
from firmware_model.errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED
from firmware_model.perceptron import SensorWords
from ga_host.cli.main import main

ROOT = Path(__file__).resolve().parents[1]

WORDS = SensorWords(tuple(range(100, 1300, 100)), (1, 0, 0, 1, 1, 0), 2047, 4095)


def _param(suffix: str) -> object:
    marks = []
    if base_format(suffix) == ".mf4" and not mf4_available():
        marks.append(pytest.mark.skip(reason=".mf4 needs asammdf (python-can[mf4]), not installed here"))
    return pytest.param(suffix, marks=marks, id=suffix)


FORMATS = [_param(s) for s in TRACE_SUFFIXES]


def sample_frames() -> list[can.Message]:
    """One cycle of the project's traffic, a diagnostic request and an extended-id frame (classic data frames:
    what every format keeps)."""
    sender = E2ESender()
    frames = [*encode_sensor_frames(7, WORDS, sender), encode_motor_command(7, 16384, 100, sender)]
    frames.append(can.Message(arbitration_id=0x7E0, is_extended_id=False, data=bytes.fromhex("0210020000000000")))
    frames.append(can.Message(arbitration_id=0x1F334455, is_extended_id=True, data=b"\x01\x02\x03"))
    return frames


def key(msg: can.Message) -> tuple[int, bool, bytes]:
    return msg.arbitration_id, msg.is_extended_id, bytes(msg.data)


@pytest.mark.parametrize("suffix", FORMATS)
def test_record_writes_what_python_cans_reader_reads(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"run{suffix}"
    rc, sent = record_in_process(path, sample_frames(), "-q")
    assert rc == EXIT_INTERRUPTED  # SIGINT: the project's exit, the file still whole
    reader = can.LogReader(path)
    try:
        back = list(reader)
    finally:
        reader.stop()
    assert [key(m) for m in back] == [key(m) for m in sent]


@pytest.mark.parametrize("suffix", FORMATS)
def test_decode_reads_what_python_cans_logger_writes(
    tmp_path: Path, suffix: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / f"theirs{suffix}"
    sent = sample_frames()
    writer = can.Logger(path)
    for i, m in enumerate(sent):
        m.timestamp = 1_700_000_000.0 + i * 0.001
        writer.on_message_received(m)
    writer.stop()
    capsys.readouterr()
    assert main(["trace", "decode", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    got = [(f["id"], f["extended"], bytes.fromhex(f["data"])) for f in out["frames"]]
    assert got == [key(m) for m in sent]
    assert out["frames"][4]["name"] == "MOTOR_CMD" and out["frames"][4]["e2e"] == "ok"


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("t.txt", "python-can writes .txt (its Printer) but cannot read it back"),
        ("t.blf.gz", "BLF compresses itself"),
        ("t.db.gz", "SQLite needs a seekable file"),
        ("t.xyz", "unsupported trace extension '.xyz'"),
    ],
)
def test_formats_python_can_cannot_round_trip_are_one_line(
    tmp_path: Path, name: str, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / name
    assert main(["trace", "record", "--bus", "virtual:refused", str(path), "--duration", "1"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert says in err and "use one of .log, .asc, .blf, .csv, .db, .mf4, .trc, .log.gz" in err
    assert len(err.strip().splitlines()) == 1 and not path.exists()  # nothing created
    path.write_bytes(b"x")
    assert main(["trace", "decode", str(path)]) == EXIT_BAD_INPUT
    assert says in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".db", _param(".mf4"), ".blf"])
def test_a_garbage_binary_trace_is_one_line(tmp_path: Path, suffix: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / f"garbage{suffix}"
    path.write_bytes(bytes(range(256)) * 12)
    assert main(["trace", "stats", str(path), "-q"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("rover: error:") and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_gzip_trace_cut_short_keeps_the_frames_before(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    whole = tmp_path / "whole.log.gz"
    writer = can.Logger(whole)
    for i in range(2000):
        writer.on_message_received(can.Message(timestamp=1000 + i * 0.001, arbitration_id=0x110, data=bytes(8)))
    writer.stop()
    data = whole.read_bytes()
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(data[: len(data) * 2 // 3])  # copied while it was being written: no gzip end marker
    assert main(["trace", "decode", str(cut), "--json"]) == 0
    captured = capsys.readouterr()
    frames = json.loads(captured.out)["frames"]
    assert 0 < len(frames) < 2000
    assert "gzip stream ends early" in caplog.text and f"the {len(frames)} frames before it kept" in caplog.text
    assert "Traceback" not in captured.err
    garbage = tmp_path / "garbage.log.gz"
    garbage.write_bytes(b"not gzip at all\n")
    assert main(["trace", "decode", str(garbage)]) == EXIT_BAD_INPUT
    assert "not a gzip file" in capsys.readouterr().err
    assert gzip.decompress(data)  # the whole one was valid all along


def test_mf4_support_is_loaded_only_when_a_mf4_trace_is_named(tmp_path: Path) -> None:
    """bus.mf4_support: the rover command imports python-can without asammdf (0.7 s of every start); naming a
    .mf4 trace loads it, and python-can's Logger and LogReader then write and read .mf4 in that process. A
    program importing the packages as a library keeps python-can as installed."""
    if importlib.util.find_spec("asammdf") is None:
        pytest.skip("asammdf not installed (python-can[mf4])")
    cli = f"""
import sys
import ga_host.cli.main
import bus.trace_formats as tf
import can
assert sys.modules["asammdf"] is None and "pandas" not in sys.modules
assert tf.mf4_available()
path = {str(tmp_path / "t.mf4")!r}
tf.trace_format(path)
assert sys.modules["asammdf"] is not None
with can.Logger(path) as log:
    log(can.Message(timestamp=1.0, arbitration_id=0x110, data=bytes(range(8)), is_extended_id=False))
print([(m.arbitration_id, bytes(m.data).hex()) for m in can.LogReader(path)])
"""
    library = "import sys, bus.trace, hil.replay; print(sys.modules['asammdf'] is not None)"
    for code, out in ((cli, "[(272, '0001020304050607')]"), (library, "True")):
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
        assert run.returncode == 0, run.stderr
        assert run.stdout.strip() == out, run.stdout
