"""Traces: python-can Logger formats, our decoder, the statistics, cantools' own decoder, and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from bus.dbc import dbc_path
from bus.e2e import E2ESender
from bus.messages import EcuFaults, encode_motor_command, encode_sensor_frames, encode_status
from bus.spec import open_bus
from bus.trace import decode_trace, read_trace, record
from bus.trace_stats import percentile, trace_stats
from firmware_model.ecu import EcuState
from firmware_model.perceptron import SensorWords
from ga_host.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
WORDS = SensorWords(tuple(range(100, 1300, 100)), (1, 0, 0, 1, 1, 0), 2047, 4095)
T0 = 1000.0


def _stamp(msg: can.Message, t: float) -> can.Message:
    msg.timestamp = t
    return msg


def _synthetic(
    path: Path,
    cycles: int = 20,
    skip: frozenset[int] = frozenset(),
    corrupt: int | None = None,
    unanswered: frozenset[int] = frozenset(),
) -> None:
    """Cycle k at T0 + k*0.1 s: 4 sensor frames 1 ms apart, command (k+1) ms after the last one."""
    plant, ecu = E2ESender(), E2ESender()
    with record(None, path) as rec:
        for k in range(cycles):
            if k in skip:
                continue
            t = T0 + k * 0.1
            frames = encode_sensor_frames(k, WORDS, plant)
            if k == corrupt:
                frames[1].data[3] ^= 0x40
            for i, f in enumerate(frames):
                rec.write(_stamp(f, t + i * 0.001))
            if k not in unanswered and k != corrupt:
                rec.write(_stamp(encode_motor_command(k, 16384 + k, 100, ecu), t + 0.003 + (k + 1) * 0.001))
        for f in encode_status(EcuState.RUNNING, 0xCAFEBABE, EcuFaults(1, 2, 3), ecu, last_cycle=cycles - 1):
            rec.write(_stamp(f, T0 + cycles * 0.1))


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_record_a_bus_in_each_format(tmp_path: Path, suffix: str) -> None:
    tx, rx = open_bus("virtual:trace1"), open_bus("virtual:trace1")
    path = tmp_path / f"run{suffix}"
    sender = E2ESender()
    sent = [*encode_sensor_frames(7, WORDS, sender), encode_motor_command(7, 1, 2, sender)]
    try:
        rec = record(rx, path)
        for m in sent:
            tx.send(m)
        deadline = 50
        while rec.frames < len(sent) and deadline:
            time.sleep(0.02)
            deadline -= 1
        rec.stop()
    finally:
        tx.shutdown()
        rx.shutdown()
    back = list(read_trace(path))
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [(m.arbitration_id, bytes(m.data)) for m in sent]
    assert all(not m.is_extended_id for m in back)


def test_record_counts_frames_fed_by_the_notifier(tmp_path: Path) -> None:
    bus = open_bus("virtual:trace2")
    peer = open_bus("virtual:trace2")
    notifier = can.Notifier(bus, [], timeout=0.05)
    try:
        rec = record(notifier, tmp_path / "n.log")
        peer.send(encode_motor_command(1, 2, 3, E2ESender()))
        for _ in range(50):
            if rec.frames:
                break
            time.sleep(0.02)
        rec.stop()
    finally:
        notifier.stop()
        bus.shutdown()
        peer.shutdown()
    assert [m.arbitration_id for m in read_trace(tmp_path / "n.log")] == [0x110]


def test_decode_names_signals_and_e2e(tmp_path: Path) -> None:
    path = tmp_path / "s.log"
    _synthetic(path, cycles=3, corrupt=1)
    recs = list(decode_trace(path))
    assert [r.name for r in recs[:5]] == ["SENS_GROUND_A", "SENS_GROUND_B", "SENS_GROUND_C", "SENS_BODY", "MOTOR_CMD"]
    # decoded in physical units (the DBC's factor and offset): speed word 2047 is -0.5 LSB of 0.244 mm/s
    assert recs[3].signals["Cycle"] == 0 and recs[3].signals["Lateral3"] == 1
    assert recs[3].signals["Speed"] == pytest.approx(2047 / 4095 - 0.5, abs=1e-12)
    assert recs[4].signals["Speed"] == 0.25  # motor word 16384: a force level of 0.5 -> half of vmax (0 = stop)
    assert [r.e2e for r in recs if r.name == "SENS_GROUND_B"] == ["ok", "wrong_crc", "ok_some_lost"]
    status = next(r for r in recs if r.name == "ECU_STATUS")
    assert status.signals["State"] == "RUNNING" and status.signals["GenomeCRC"] == 0xCAFEBABE
    line = recs[4].format()
    assert "MOTOR_CMD" in line and "ok" in line and "Steer=-89.4507 deg" in line and line.startswith("1000.")


def test_stats_rates_gaps_latency_and_missing(tmp_path: Path) -> None:
    path = tmp_path / "s.log"
    _synthetic(path, cycles=20, skip=frozenset({5, 6}), corrupt=9, unanswered=frozenset({12}))
    st = trace_stats(path)
    body = st["messages"]["SENS_BODY"]
    assert body["count"] == 18 and body["id"] == "0x103"
    assert body["max_gap_s"] == pytest.approx(0.3, abs=1e-6)  # cycles 5 and 6 absent
    assert body["rate_hz"] == pytest.approx(17 / 1.9, rel=1e-6)
    c = st["cycles"]
    assert c["sensor_sets"] == 17  # 20 - 2 skipped - 1 corrupted
    assert c["missing_sensor_cycles"] == 3  # 5, 6 and the corrupted 9
    assert c["unanswered_cycles"] == 1  # 12
    answered = [k for k in range(20) if k not in {5, 6, 9, 12}]
    lat = sorted(0.001 * (k + 1) for k in answered)  # command (k+1) ms after the frame completing the set
    assert c["latency_s"]["count"] == len(answered)
    assert c["latency_s"]["p50"] == pytest.approx(percentile(lat, 0.5), abs=2e-6)
    assert c["latency_s"]["max"] == pytest.approx(0.020, abs=2e-6)
    assert st["e2e"]["wrong_crc"] == 1
    assert st["messages"]["SENS_GROUND_B"]["e2e"]["wrong_crc"] == 1
    assert st["messages"]["ECU_FAULTS"]["count"] == 1


def test_percentile_nearest_rank() -> None:
    v = [float(i) for i in range(1, 101)]
    assert (percentile(v, 0.5), percentile(v, 0.99), percentile(v, 1.0)) == (50.0, 99.0, 100.0)
    assert percentile([], 0.5) is None and percentile([3.0], 0.99) == 3.0


def test_cantools_decode_reads_our_log(tmp_path: Path) -> None:
    path = tmp_path / "s.log"
    _synthetic(path, cycles=2)
    with path.open() as f:
        out = subprocess.run(
            [sys.executable, "-m", "cantools", "decode", dbc_path()],
            stdin=f,
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        ).stdout
    assert out.count("SENS_GROUND_A(") == 2 and out.count("MOTOR_CMD(") == 2
    # cycle 1's motor word 16385 in physical units: 16385 / 32768 * 0.5 m/s (the speed word is a force level)
    assert "Speed: 0.2500152587890625 m/s" in out and "State: RUNNING" in out and "Ground11: 1200" in out


def test_cli_decode_and_stats(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.log"
    _synthetic(path, cycles=4)
    assert main(["trace", "decode", str(path), "--name", "MOTOR_CMD"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and all("MOTOR_CMD" in ln for ln in lines)
    assert main(["trace", "decode", str(path), "--json"]) == 0
    frames = json.loads(capsys.readouterr().out)["frames"]
    assert len(frames) == 4 * 5 + 2 and frames[4]["name"] == "MOTOR_CMD" and frames[4]["e2e"] == "ok"
    assert frames[-2]["signals"]["State"] == "RUNNING"
    assert main(["trace", "stats", str(path), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["cycles"]["sensor_sets"] == 4 and st["cycles"]["unanswered_cycles"] == 0
    assert main(["trace", "stats", str(path)]) == 0
    assert "sensor->command latency" in capsys.readouterr().out


def test_cli_bus_dbc_path(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bus", "dbc"]) == 0
    assert capsys.readouterr().out.strip() == dbc_path()
    assert main(["bus", "dbc", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["messages"]["MOTOR_CMD"]["id"] == 0x110


def test_cli_bad_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["trace", "decode", str(tmp_path / "missing.log")]) == 2
    (tmp_path / "x.xyz").write_text("hello")
    assert main(["trace", "stats", str(tmp_path / "x.xyz")]) == 2
    err = capsys.readouterr().err
    assert "no such trace file" in err and "unsupported trace extension" in err
    (tmp_path / "x.txt").write_text("hello")  # python-can writes .txt but reads no .txt: its own line
    assert main(["trace", "stats", str(tmp_path / "x.txt")]) == 2
    assert "cannot read it back" in capsys.readouterr().err
