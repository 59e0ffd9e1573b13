"""Self-contained traces: ``rover trace replay FILE`` takes the genome from the UDS download recorded in the
trace (ISO-TP reassembled, image CRC checked, compared with ECU_STATUS); ``--genome`` overrides with the
difference said first; empty traces and traces without a download are clear errors; ``trace decode/stats``
show and count error, remote and FD frames and read ``-`` from stdin."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bus.trace import read_trace
from firmware_model import genome
from ga_host.cli.main import main
from hil.bench import run_bench
from hil.trace_genome import TraceGenomeError, isotp_payloads, trace_genome
from plant.evaluate import TrialSpec

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, np.ndarray]:
    d = tmp_path_factory.mktemp("selfcontained")
    genes_q14 = genome.quantize(genome.random_genes(np.random.default_rng(3)))
    gfile = d / "g.json"
    genome.save_file(gfile, genome.dequantize(genes_q14))
    trace = d / "run.log"
    run_bench(genes_q14, "virtual:selfcontained", TrialSpec("original", 1, 60, 4), trace=trace)
    return gfile, trace, genes_q14


def test_the_trace_holds_the_genome_it_downloaded(recorded: tuple[Path, Path, np.ndarray]) -> None:
    _, trace, genes_q14 = recorded
    found = trace_genome(list(read_trace(trace)))
    assert np.array_equal(found.genes_q14, genes_q14)
    assert found.image_crc == genome.image_crc(genome.pack(genes_q14))
    assert found.consistent and found.announced_crc == found.image_crc


def test_isotp_reassembly_of_single_first_and_consecutive_frames() -> None:
    import can

    payload = bytes(range(20))
    frames = [
        can.Message(arbitration_id=0x7E0, is_extended_id=False, data=bytes([0x02, 0x10, 0x02]) + b"\xcc" * 5),
        can.Message(arbitration_id=0x7E0, is_extended_id=False, data=bytes([0x10, 20]) + payload[:6]),
        can.Message(arbitration_id=0x7E8, is_extended_id=False, data=bytes([0x30, 0, 0]) + b"\xcc" * 5),
        can.Message(arbitration_id=0x7E0, is_extended_id=False, data=bytes([0x21]) + payload[6:13]),
        can.Message(arbitration_id=0x7E0, is_extended_id=False, data=bytes([0x22]) + payload[13:20] + b"\xcc"),
    ]
    assert [p for _, p in isotp_payloads(frames, 0x7E0)] == [bytes([0x10, 0x02]), payload]


def test_replay_without_genome_uses_the_download(recorded, capsys: pytest.CaptureFixture[str]) -> None:
    _, trace, genes_q14 = recorded
    assert main(["trace", "replay", str(trace)]) == 0
    out = capsys.readouterr().out
    assert f"genome: the trace's download (CRC32 {genome.image_crc(genome.pack(genes_q14)):08X})" in out
    assert "replay OK" in out


def test_a_wrong_genome_is_said_before_the_mismatches(recorded, tmp_path: Path, capsys) -> None:
    _, trace, _ = recorded
    other = tmp_path / "other.json"
    genome.save_file(other, genome.random_genes(np.random.default_rng(99)))
    assert main(["trace", "replay", str(trace), "--genome", str(other)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert "differs from the genome the trace downloaded" in err[0]
    assert "first mismatch" in err[1]


def test_empty_trace_and_trace_without_download_are_errors(recorded, tmp_path: Path, capsys) -> None:
    _, trace, _ = recorded
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert main(["trace", "replay", str(empty)]) == 2
    assert "empty trace" in capsys.readouterr().err
    no_dl = tmp_path / "nodl.log"
    no_dl.write_text("".join(ln for ln in trace.read_text().splitlines(True) if " 7E0#" not in ln))
    assert main(["trace", "replay", str(no_dl)]) == 2
    err = capsys.readouterr().err
    assert "no genome download in the trace" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(TraceGenomeError):
        trace_genome(list(read_trace(no_dl)))


KINDS_LOG = (
    "(1.000000) can0 110#0000000000000000\n"
    "(1.100000) can0 20000080#0000000000000000\n"
    "(1.200000) can0 123#R\n"
    "(1.300000) can0 123##1112233\n"
)


def test_decode_and_stats_show_error_remote_and_fd_frames(tmp_path: Path, capsys) -> None:
    log = tmp_path / "kinds.log"
    log.write_text(KINDS_LOG)
    assert main(["trace", "decode", str(log)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4
    assert "ERROR frame" in lines[1] and "REMOTE frame" in lines[2] and "FD frame" in lines[3]
    assert main(["trace", "stats", str(log), "--json"]) == 0
    import json

    st = json.loads(capsys.readouterr().out)
    assert st["frames"] == 4
    assert st["frame_kinds"] == {"data": 1, "error": 1, "remote": 1, "fd": 1}


def test_dash_reads_the_trace_from_stdin(recorded) -> None:
    _, trace, _ = recorded
    for argv in (["trace", "stats", "-"], ["trace", "replay", "-"]):
        r = subprocess.run(
            [sys.executable, "-m", "ga_host.cli.main", *argv],
            input=trace.read_text(),
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=120,
        )
        assert r.returncode == 0, r.stderr
        assert ("replay OK" in r.stdout) if "replay" in argv else r.stdout.startswith("-: ")
