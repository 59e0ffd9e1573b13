"""One percentile (nearest rank, :func:`bus.trace_stats.percentile`) behind ``rover hil``'s latency summary and
``rover trace stats``: a real run over the ``virtual`` bus with a trace, both commands' p50 / p99 compared.

The two commands measure latency at different points (the plant: sensor set sent -> command received, on its
clock; the trace: the frame completing the set -> the command, on the frames' timestamps), so the run's two
latency lists differ by a few microseconds per cycle. What must agree is how each list becomes p50 / p99: each
command reports the nearest-rank percentile of its own list, and on the same list both give the same figures.
"""

from __future__ import annotations

import json
import signal
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from bus.trace import decode_trace
from bus.trace_stats import percentile
from firmware_model import genome
from ga_host.cli.main import main
from hil.plant_node import PlantNode
from hil.plant_outcome import PlantFaults, PlantOutcome
from plant.evaluate import EvalResult

CYCLES = 80


@pytest.fixture
def signals_restored() -> Iterator[None]:
    """``rover hil`` turns SIGTERM into KeyboardInterrupt in its process: put the handlers back after it."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def _trace_latencies(path: Path) -> list[float]:
    """Per cycle of a clean run: the SENS_BODY frame (the last of a set) -> the MOTOR_CMD naming its cycle."""
    body: dict[int, float] = {}
    out = []
    for rec in decode_trace(path):
        if rec.name == "SENS_BODY" and rec.e2e == "ok":
            body[int(rec.signals["Cycle"])] = rec.timestamp
        elif rec.name == "MOTOR_CMD" and rec.e2e == "ok":
            out.append(rec.timestamp - body.pop(int(rec.signals["Cycle"])))
    return out


def test_rover_hil_and_trace_stats_report_one_percentile(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    signals_restored: None,
) -> None:
    gfile, trace = tmp_path / "g.json", tmp_path / "run.log"
    genome.save_file(gfile, genome.random_genes(np.random.default_rng(7)))
    outcomes: list[PlantOutcome] = []
    drive = PlantNode.drive

    def keep(node: PlantNode) -> PlantOutcome:
        outcomes.append(drive(node))
        return outcomes[-1]

    monkeypatch.setattr(PlantNode, "drive", keep)  # the virtual bus runs the plant in this process
    argv = ["hil", str(gfile), "--bus", "virtual:percentile", "--trials", "1", "--cycles", str(CYCLES)]
    assert main([*argv, "--seed", "3", "--trace", str(trace), "--json", "-q"]) == 0
    hil = json.loads(capsys.readouterr().out)
    assert main(["trace", "stats", str(trace), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)["cycles"]["latency_s"]

    # the same run: every cycle answered, in both views
    (plant,) = outcomes
    trace_lat = _trace_latencies(trace)
    assert hil["clean"] and hil["hil"]["cycles"] == CYCLES == len(plant.latencies_s)
    assert stats["count"] == CYCLES == len(trace_lat)

    # each command: the nearest-rank percentile of its own latencies
    own = sorted(plant.latencies_s)
    assert hil["hil"]["latency_s"] == {"p50": percentile(own, 0.5), "p99": percentile(own, 0.99), "max": own[-1]}
    assert stats["p50"] == percentile(sorted(trace_lat), 0.5)
    assert stats["p99"] == percentile(sorted(trace_lat), 0.99)

    # rover hil's summary of the trace's latencies is rover trace stats' figure for figure
    summary = PlantOutcome(
        result=EvalResult.zeros(1, 1),
        faults=PlantFaults(),
        cycles=CYCLES,
        next_cycle=CYCLES,
        elapsed_s=1.0,
        latencies_s=trace_lat,
    ).summary()["latency_s"]
    assert summary == {"p50": stats["p50"], "p99": stats["p99"], "max": stats["max"]}
