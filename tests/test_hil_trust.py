"""Forged, E2E-valid frames from another node never pass for a clean HIL run (issue 23, points 4 and 5).

The attacker is what any node on the bus can be: a separate python-can client on the bench's channel (a
virtual channel in this process, or a broker channel), sending frames whose CRC and alive counters are
right (E2E is not authentication: the Data IDs are in the public DBC):

* forged ECU_STATUS heartbeats, each taking the alive counter the ECU's next one will carry, so the plant
  drops the genuine heartbeats as "repeated" -- the run is disturbed, ``rover hil`` exits 1;
* forged sensor sets on the channel of the GA's HIL evaluator -- the evaluation is retried on a fresh
  channel; when the forging follows it there, ``rover evolve`` exits 1 with one line and ``--resume``
  gives the undisturbed run.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import numpy as np
import pytest

from bus import dbc
from bus.broker import Broker
from bus.e2e import E2ESender
from bus.messages import SensorWords, encode_ecu_status, encode_sensor_frames
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.errors import EXIT_CHECK_FAILED, EXIT_OK
from ga_host.cli.main import main
from ga_host.evaluator_hil import MAX_HIL_ATTEMPTS, HilEvaluationDisturbedError, HilEvaluator
from ga_host.evaluators import InProcessEvaluator
from ga_host.evolution import evolve
from ga_host.ga import GAParams
from ga_host.rundir import RunDir
from hil.bench import run_bench
from hil.isolation import fresh_channel
from plant.evaluate import EvalResult, TrialSpec, evaluate

ROOT = Path(__file__).resolve().parents[1]
ROVER = [sys.executable, "-m", "ga_host.cli.main"]
DEADLINE_S = 120.0
FORGED_HEARTBEATS = 20  #: the issue's count
G = genome.quantize(genome.random_genes(np.random.default_rng(0)))
STATUS = dbc.STATUS_FRAMES[0]
SENSOR_IDS = {dbc.frame_id(n): n for n in dbc.SENSOR_FRAMES}


def _continued(counters: dict[str, int]) -> E2ESender:
    """A sender whose next alive counter of each message follows the last one seen on the bus."""
    tx = E2ESender()
    for name, counter in counters.items():
        while tx.next_counter(name) != counter:
            pass
    return tx


def forge_heartbeat(msg: can.Message, seen: dict[str, int]) -> list[can.Message]:
    """Once the loop runs, after each genuine ECU_STATUS: the same contents with the next alive counter,
    E2E-valid; the ECU's own next heartbeat then repeats that counter and a receiver drops it."""
    if msg.arbitration_id == dbc.frame_id("MOTOR_CMD"):
        seen["loop"] = 1
    if msg.arbitration_id != dbc.frame_id(STATUS) or "loop" not in seen:
        return []
    state, crc, last = dbc.codec(STATUS).unpack(msg.data)[2:]
    return [encode_ecu_status(state, crc, _continued({STATUS: msg.data[1] & 0x0F}), last_cycle=last)]


def forge_sensor_set(msg: can.Message, seen: dict[str, int]) -> list[can.Message]:
    """After a whole genuine sensor set of cycle k: a set for cycle k + 1 with other words, its alive counters
    continued -- it races the plant's own set k + 1 to the ECU."""
    name = SENSOR_IDS.get(msg.arbitration_id)
    if name is None:
        return []
    seen[name] = msg.data[1] & 0x0F
    if name != dbc.BODY_FRAME or len(seen) < len(SENSOR_IDS):
        return []
    cycle = int.from_bytes(msg.data[2:4], "little")  # SENS_BODY.Cycle: bits 16..31
    words = SensorWords((2000,) * 12, (1,) * 6, 2048, 2048)
    return encode_sensor_frames(cycle + 1, words, _continued(seen))


class Forger:
    """One attacker client per channel; each answers the genuine frames it hears with ``forge``'s frames, up to
    ``limit`` forgeries in all, from the moment ``armed`` says so."""

    def __init__(
        self,
        channels: list[str],
        forge: Callable[[can.Message, dict[str, int]], list[can.Message]],
        limit: int | None = None,
        armed: Callable[[], bool] = lambda: True,
    ) -> None:
        self.forge, self.limit, self.armed = forge, limit, armed
        self.sent: dict[str, int] = dict.fromkeys(channels, 0)
        self.stop = threading.Event()
        self._lock = threading.Lock()
        self.buses = [open_bus(ch) for ch in channels]  # open before the bench: no frame of it is missed
        self.threads = [
            threading.Thread(target=self._run, args=(ch, b), daemon=True)
            for ch, b in zip(channels, self.buses, strict=True)
        ]

    def total(self) -> int:
        return sum(self.sent.values())

    def _run(self, channel: str, bus: can.BusABC) -> None:
        seen: dict[str, int] = {}
        while not self.stop.is_set():
            msg = bus.recv(0.05)
            if msg is None or not self.armed():
                continue
            frames = self.forge(msg, seen)
            with self._lock:
                if not frames or (self.limit is not None and self.total() >= self.limit):
                    continue
                self.sent[channel] += 1
            for frame in frames:
                bus.send(frame)

    @contextmanager
    def running(self) -> Iterator[Forger]:
        for t in self.threads:
            t.start()
        try:
            yield self
        finally:
            self.stop.set()
            for t in self.threads:
                t.join(10)
            for b in self.buses:
                b.shutdown()


def assert_same_rows(a: EvalResult, b: EvalResult) -> None:
    for name in a.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# --- point 5: forged heartbeats --------------------------------------------------------------------------
def test_forged_heartbeats_make_the_run_disturbed_on_both_sides() -> None:
    """20 E2E-valid ECU_STATUS frames, each with the counter of the ECU's next one: the plant refuses the
    genuine heartbeats (repeated) and the ECU hears frames of its own ids -- the run is not clean."""
    channel = "virtual:forged-heartbeats"
    spec = TrialSpec("original", 1, 60, 0)  # paced: 6 s of loop, 60 heartbeats to forge 20 of
    with Forger([channel], forge_heartbeat, limit=FORGED_HEARTBEATS).running() as forger:
        outcome = run_bench(G, channel, spec, plant_options={"paced": True})
    assert forger.total() == FORGED_HEARTBEATS
    faults = outcome.loop["faults"]
    assert faults["heartbeat_e2e_errors"] > 0 and outcome.loop["clean"] is False, faults
    assert outcome.ecu_foreign_frames is not None and outcome.ecu_foreign_frames > 0
    reasons = outcome.disturbances()
    assert any(r.startswith("ECU heartbeat E2E errors") for r in reasons), reasons
    assert any("frames with its own ids from another node" in r for r in reasons), reasons
    assert outcome.to_json(spec)["clean"] is False


def test_rover_hil_with_forged_heartbeats_exits_check_failed(broker: Broker, tmp_path: Path) -> None:
    """The same from outside, through the broker: ``rover hil`` prints ``clean: false`` and exits 1, one line."""
    url = broker.url("forgedhb")
    g = tmp_path / "g.json"
    genome.save_file(g, genome.dequantize(G))
    cmd = [*ROVER, "hil", str(g), "--bus", url, "--trials", "1", "--cycles", "60", "--paced", "--quiet", "--json"]
    with Forger([url], forge_heartbeat, limit=FORGED_HEARTBEATS).running() as forger:
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=DEADLINE_S)
    assert forger.total() == FORGED_HEARTBEATS
    assert "Traceback" not in proc.stderr
    assert proc.returncode == EXIT_CHECK_FAILED, proc.stderr
    out = json.loads(proc.stdout)
    assert out["clean"] is False and out["faults"]["plant"]["heartbeat_e2e_errors"] > 0, out["faults"]
    assert out["faults"]["ecu_foreign_frames"] > 0, out["faults"]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rover: error: the HIL run was not clean"), proc.stderr
    assert "ECU heartbeat E2E errors" in lines[0], lines[0]


# --- point 4: the GA's HIL evaluator -------------------------------------------------------------------------
def test_an_undisturbed_hil_evaluation_equals_the_fast_path_without_retry() -> None:
    spec = TrialSpec("original", 2, 40, 5)
    with HilEvaluator("virtual:trust-clean") as ev:
        got = ev.evaluate(G[None], spec)
    assert ev.disturbed == []
    assert_same_rows(evaluate(G[None], "original", 2, 40, 5), got)


def test_forged_sensor_sets_make_the_evaluation_run_again_on_a_fresh_channel() -> None:
    """Forged sets on the evaluator's channel only: that run is thrown away, the retry on a fresh channel is
    clean and its result is the fast path's bit for bit."""
    base = "virtual:trust-once"
    spec = TrialSpec("original", 1, 40, 6)
    with Forger([base], forge_sensor_set).running() as forger, HilEvaluator(base, plant_options={"paced": True}) as ev:
        got = ev.evaluate(G[None], spec)
    assert forger.total() > 0
    assert len(ev.disturbed) == 1, ev.disturbed
    assert any(r.startswith("sensor frames sent by another node") for r in ev.disturbed[0]), ev.disturbed
    assert ev.spec == fresh_channel(base, 1)
    assert_same_rows(evaluate(G[None], "original", 1, 40, 6), got)


def test_forging_that_follows_every_fresh_channel_stops_the_evaluation() -> None:
    base = "virtual:trust-always"
    channels = [fresh_channel(base, n) or base for n in range(MAX_HIL_ATTEMPTS)]
    assert len(set(channels)) == MAX_HIL_ATTEMPTS
    with (
        Forger(channels, forge_sensor_set).running() as forger,
        HilEvaluator(base, plant_options={"paced": True}) as ev,
        pytest.raises(HilEvaluationDisturbedError, match=f"disturbed in all {MAX_HIL_ATTEMPTS} attempts") as err,
    ):
        ev.evaluate(G[None], TrialSpec("original", 1, 30, 7))
    assert all(forger.sent[ch] > 0 for ch in channels), forger.sent
    assert len(ev.disturbed) == MAX_HIL_ATTEMPTS
    assert "\n" not in str(err.value) and "sensor frames sent by another node" in str(err.value)


def _csv_without_seconds(run: Path) -> list[list[str]]:
    return [line.split(",")[:-1] for line in (run / "generations.csv").read_text().splitlines()]


def _same_run(a: Path, b: Path) -> None:
    assert _csv_without_seconds(a) == _csv_without_seconds(b)
    names = sorted(p.name for p in (a / "genomes").iterdir())
    assert names == sorted(p.name for p in (b / "genomes").iterdir())
    for n in names:
        assert (a / "genomes" / n).read_bytes() == (b / "genomes" / n).read_bytes(), n
    ca, cb = (json.loads((x / "checkpoint.json").read_text()) for x in (a, b))
    for ck in (ca, cb):
        for r in ck["rows"]:
            r.pop("seconds")
    assert ca == cb


def test_evolve_stops_on_persistent_forging_and_resumes_to_the_undisturbed_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``rover evolve --evaluator hil`` (the CLI's entry, in this process: the virtual bus lives here):
    generation 0 clean, then forged sensor sets on the channel and on every fresh one -> exit 1, one line
    naming the disturbance, generation 0's checkpoint intact; ``--resume`` (no attacker) gives the run an
    undisturbed evolution gives."""
    params = GAParams(population=2, offspring=2, generations=2, trials=1, cycles=40, seed=3)
    ref = tmp_path / "ref"
    evolve(RunDir(ref), params, InProcessEvaluator())
    run = tmp_path / "run"
    bus = "virtual:trust-evolve"
    argv = ["evolve", "--out", str(run), "--population", "2", "--offspring", "2", "--generations", "2"]
    argv += ["--trials", "1", "--cycles", "40", "--seed", "3", "--progress", "none", "--evaluator", "hil"]
    channels = [fresh_channel(bus, n) or bus for n in range(MAX_HIL_ATTEMPTS)]
    armed = (run / "checkpoint.json").is_file  # from generation 1 on
    with Forger(channels, forge_sensor_set, armed=armed).running() as forger:
        rc = main([*argv, "--bus", bus])
    err = capsys.readouterr().err
    assert all(forger.sent[ch] > 0 for ch in channels), (forger.sent, err)
    assert rc == EXIT_CHECK_FAILED, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"rover: error: a HIL evaluation was disturbed in all {MAX_HIL_ATTEMPTS} attempts")
    assert "sensor frames sent by another node" in lines[0], lines[0]
    checkpoint = json.loads((run / "checkpoint.json").read_text())
    assert checkpoint["next_generation"] == 1 and len(_csv_without_seconds(run)) == 2  # header + generation 0

    rc = main(["evolve", "--out", str(run), "--resume", "--progress", "none", "--evaluator", "hil", "--bus", bus])
    assert rc == EXIT_OK, capsys.readouterr().err
    _same_run(ref, run)


@pytest.mark.timeout(900)  # two benches, each starting a firmware process (interpreter and imports)
def test_hil_evaluations_over_a_broker_equal_the_fast_path(broker: Broker) -> None:
    """With a firmware process the bench is restarted for every genome (the process reports its counts when it
    stops): two genomes, both clean, both the fast path's rows."""
    genomes = genome.quantize(genome.random_genes(np.random.default_rng(1), 2))
    spec = TrialSpec("original", 1, 30, 8)
    with HilEvaluator(broker.url("trustproc")) as ev:
        got = ev.evaluate(genomes, spec)
    assert ev.disturbed == []
    assert_same_rows(evaluate(genomes, "original", 1, 30, 8), got)
