"""``rover trace replay``: a fresh ECU on a recorded HIL trace agrees with every recorded MOTOR_CMD,
and one altered motor frame (re-protected so its E2E check passes, or not) is caught with its cycle."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from bus.dbc import MOTOR_FRAME, codec
from bus.e2e import E2ESender
from bus.trace import read_trace
from bus.trace_stats import trace_stats
from firmware_model import genome
from hil.bench import run_bench
from hil.replay import replay_trace
from plant.evaluate import TrialSpec

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 2-trial HIL run over virtual recorded to a candump .log; (genome file, trace, cycles run)."""
    d = tmp_path_factory.mktemp("replay")
    genes = genome.random_genes(np.random.default_rng(0))
    gfile = d / "g.json"
    genome.save_file(gfile, genes)
    trace = d / "run.log"
    run = run_bench(genome.quantize(genes), "virtual:replay", TrialSpec("original", 2, 150, 9), trace=trace)
    return gfile, trace, int(run.result.cycles_run.sum())


def _rewrite(src: Path, dst: Path, nth: int, *, reprotect: bool) -> int:
    """Copy the trace, changing the speed word of the ``nth`` MOTOR_CMD; returns that command's cycle."""
    c = codec(MOTOR_FRAME)
    frames = list(read_trace(src))
    seen, cycle = 0, -1
    for i, m in enumerate(frames):
        if m.arbitration_id != c.frame_id:
            continue
        if seen == nth:
            crc, counter, cycle, speed, steer = c.unpack(bytes(m.data))
            data = bytearray(c.pack(crc, counter, cycle, (speed + 1000) % 32768, steer))
            if reprotect:  # as a wrong ECU would send it: valid CRC over the wrong words
                tx = E2ESender()
                tx.next_counter(MOTOR_FRAME)
                data = tx.protect(MOTOR_FRAME, data)
            frames[i] = can.Message(
                timestamp=m.timestamp,
                arbitration_id=m.arbitration_id,
                is_extended_id=False,
                data=bytes(data),
                channel=m.channel,
                is_rx=m.is_rx,
            )
            break
        seen += 1
    with can.Logger(str(dst)) as log:
        for m in frames:
            log.on_message_received(m)
    return cycle


def test_replay_of_a_clean_trace_matches_every_command(recorded):
    gfile, trace, cycles = recorded
    rep = replay_trace(trace, genome.load_any_q14(gfile))
    assert rep.commands_checked == cycles == rep.matched == rep.sensor_sets
    assert rep.mismatches == [] and rep.unanswered_sets == 0
    st = trace_stats(trace)
    assert st["cycles"]["sensor_sets"] == cycles and st["cycles"]["unanswered_cycles"] == 0
    cli = subprocess.run(
        [*ROVER, "trace", "replay", str(trace), "--genome", str(gfile)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert cli.returncode == 0, cli.stderr
    assert f"{cycles} motor commands checked" in cli.stdout


@pytest.mark.parametrize("reprotect", [True, False], ids=["valid-e2e", "bad-crc"])
def test_one_altered_motor_frame_is_caught(recorded, tmp_path, reprotect):
    gfile, trace, _ = recorded
    bad = tmp_path / "altered.log"
    cycle = _rewrite(trace, bad, 57, reprotect=reprotect)
    rep = replay_trace(bad, genome.load_any_q14(gfile))
    assert len(rep.mismatches) == 1
    m = rep.mismatches[0]
    assert m["cycle"] == cycle and m["expected"] != m["got"]
    assert m["e2e"] == ("ok" if reprotect else "wrong_crc")
    cli = subprocess.run(
        [*ROVER, "trace", "replay", str(bad), "--genome", str(gfile)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert cli.returncode == 1
    line = cli.stderr.strip().splitlines()[-1]
    assert f"first mismatch at cycle {cycle}" in line and "expected speed_q15 " in line and "got speed_q15 " in line
    assert "expected [" not in line and "got [" not in line, line  # motor words in words, not a Python list
    why = "other motor words than the fresh ECU's" if reprotect else "MOTOR_CMD E2E wrong_crc (CRC 0x"
    assert why in line and m["why"] in line


def test_replay_with_another_genome_fails(recorded, tmp_path):
    _, trace, _ = recorded
    other = genome.quantize(genome.random_genes(np.random.default_rng(99)))
    rep = replay_trace(trace, other)
    assert rep.mismatches and rep.matched < rep.commands_checked


def test_replay_reads_blf_traces(tmp_path):
    g = genome.quantize(genome.random_genes(np.random.default_rng(3)))
    trace = tmp_path / "run.blf"
    run = run_bench(g, "virtual:replay-blf", TrialSpec("rough", 1, 100, 2), trace=trace)
    rep = replay_trace(trace, g)
    assert rep.commands_checked == int(run.result.cycles_run.sum()) == rep.matched
