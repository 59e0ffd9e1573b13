"""The central promise: the HIL loop over a bus gives bit-identical trials to the fast path (``rover eval``).

Per-trial fitness, termination causes, final poses, exploration (footprint and centre) and cycles run are
compared with ``==`` (no tolerance) against ``plant.evaluate.evaluate``, for random
genomes (some crash, fall into holes or tip over within the cycles run), several seeds, all three
terrains and other arenas than the fixed one (``--arena-seed``): over ``virtual`` (ECU in threads), over the broker
(firmware and plant as separate processes) and -- where the kernel has AF_CAN --
over kernel SocketCAN.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from support import child_pids, free_port, wait_until

from bus.spec import socketcan_supported
from firmware_model import genome
from ga_host.cli.main import main
from ga_host.evaluator_hil import HilEvaluator
from hil.bench import run_bench
from plant.evaluate import TrialSpec, evaluate
from plant.terrain import ARENA_SEED

ROOT = Path(__file__).resolve().parents[1]
#: genome seeds: 0 and 3 and 10 drive into crashes / holes / tip-overs in 300 cycles, 5 barely moves
GENOME_SEEDS = (0, 3, 10, 5)


def _genome(seed: int) -> np.ndarray:
    return genome.quantize(genome.random_genes(np.random.default_rng(seed)))


def _assert_same(hil_result, fast_result, g: int = 0) -> None:
    for name in ("fitness", "termination", "final_pose", "exploration", "exploration_centre", "cycles_run"):
        a, b = np.asarray(getattr(hil_result, name))[0], np.asarray(getattr(fast_result, name))[g]
        assert a.dtype == b.dtype or name == "termination", name
        assert np.array_equal(a, b), f"{name}: hil {a} != fast {b}"


@pytest.mark.parametrize(
    ("gseed", "terrain", "seed"),
    [
        (0, "original", 11),
        (3, "rough", 12),
        (10, "obstacles", 13),
        (5, "original", 14),
    ],
)
def test_virtual_bus_equals_fast_path(gseed, terrain, seed):
    g = _genome(gseed)
    run = run_bench(g, f"virtual:eq{gseed}{seed}", TrialSpec(terrain, 2, 250, seed))
    _assert_same(run.result, evaluate(g[None], terrain, 2, 250, seed))
    assert run.loop["faults"]["missed_commands"] == 0 and run.loop["safe_stop_seen"] is False
    assert run.loop["clean"] is True
    # read after the plant's last cycle: the watchdog trips 3 periods later, so on a loaded box the readout may
    # already see that one (expected) trip; a trip during the run would have shown as missed commands
    assert run.ecu["state"] in ("RUNNING", "SAFE_STOP") and run.ecu["faults"]["watchdog_trips"] <= 1


def test_broker_processes_equal_fast_path(broker):
    """Firmware and plant as separate processes through the socketcand broker."""
    g = _genome(3)
    before = child_pids()
    run = run_bench(g, broker.url("eq"), TrialSpec("obstacles", 3, 200, 21, arena_seed=ARENA_SEED + 3))
    _assert_same(run.result, evaluate(g[None], "obstacles", 3, 200, 21, arena_seed=ARENA_SEED + 3))
    assert run.loop["faults"]["frames_sent"] == 4 * int(run.result.cycles_run.sum())
    assert broker.stats["dropped"] == 0
    assert child_pids() <= before


def test_rover_hil_cli_prints_rover_eval_json(broker, tmp_path):
    """``rover hil --json`` over the broker (own broker check: one already listens) vs ``rover eval --json``."""
    gfile = tmp_path / "g.json"
    genome.save_file(gfile, genome.random_genes(np.random.default_rng(10)))
    common = ["--terrain", "rough", "--trials", "2", "--cycles", "150", "--seed", "4", "--json"]
    cmd = [sys.executable, "-m", "ga_host.cli.main"]
    hil = subprocess.run(
        [*cmd, "hil", str(gfile), "--bus", broker.url("cli"), *common],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert hil.returncode == 0, hil.stderr
    fast = subprocess.run([*cmd, "eval", str(gfile), *common], capture_output=True, text=True, timeout=120, cwd=ROOT)
    a, b = json.loads(hil.stdout), json.loads(fast.stdout)
    assert {k: a[k] for k in b} == b
    # the ECU is read after the run: its watchdog may have tripped by then on a loaded box (see above)
    assert a["faults"]["plant"]["missed_commands"] == 0 and a["ecu_state"] in ("RUNNING", "SAFE_STOP")


def test_arena_seed_7_rover_eval_and_rover_hil_agree_exactly(tmp_path, capsys):
    """``rover eval --arena-seed 7`` and ``rover hil --arena-seed 7`` (virtual bus): the same JSON results, and
    not the fixed arena's (the HIL plant builds the arena the fast path does)."""
    gfile = tmp_path / "g.json"
    genome.save_file(gfile, genome.random_genes(np.random.default_rng(3)))
    common = ["--terrain", "obstacles", "--trials", "2", "--cycles", "200", "--seed", "6", "--json", "-q"]

    def run(*argv: str) -> dict:
        assert main(list(argv)) == 0
        return json.loads(capsys.readouterr().out)

    fast = run("eval", str(gfile), *common, "--arena-seed", "7")
    hil = run("hil", str(gfile), "--bus", "virtual:arena7", *common, "--arena-seed", "7")
    assert fast["arena_seed"] == hil["arena_seed"] == 7
    assert {k: hil[k] for k in fast} == fast
    fixed = run("eval", str(gfile), *common)
    assert fixed["arena_seed"] == ARENA_SEED
    assert fixed["final_poses"] != fast["final_poses"]


def test_hil_starts_its_own_broker_and_leaves_nothing_behind(tmp_path):
    """No broker listening: ``run_bench`` starts one, then firmware and plant, and stops all three."""
    import socket

    port = free_port()
    g = _genome(0)
    before = child_pids()
    run = run_bench(g, f"socketcand://127.0.0.1:{port}/own", TrialSpec("original", 1, 120, 5))
    _assert_same(run.result, evaluate(g[None], "original", 1, 120, 5))
    assert child_pids() <= before
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=0.5).close()


def test_hil_evaluator_matches_fast_evaluator():
    """The GA's --evaluator hil: several genomes, uploaded one after the other (ECUReset in between)."""
    gs = np.stack([_genome(s) for s in (0, 3, 10)])
    with HilEvaluator("virtual:heval") as ev:
        got = ev.evaluate(gs, TrialSpec("original", 2, 120, 8, arena_seed=9))
    want = evaluate(gs, "original", 2, 120, 8, arena_seed=9)
    for name in ("fitness", "termination", "final_pose", "exploration", "exploration_centre", "cycles_run"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    assert got.to_json(1) == want.to_json(1)


@pytest.mark.skipif(not socketcan_supported(), reason="kernel SocketCAN (AF_CAN / vcan) not available here")
def test_kernel_socketcan_equals_fast_path():
    g = _genome(10)
    run = run_bench(g, os.environ.get("ROVER_TEST_VCAN", "socketcan:vcan0"), TrialSpec("original", 2, 200, 31))
    _assert_same(run.result, evaluate(g[None], "original", 2, 200, 31))


def test_paced_runs_keep_the_cycle_period_and_the_results():
    """Paced: cycle k starts no earlier than t0 + k periods, and a late answer stretches its cycle: the results
    are the fast path's however loaded the box is."""
    from firmware_model.spec import CYCLE_PERIOD_S

    g = _genome(10)
    run = run_bench(g, "virtual:paced", TrialSpec("original", 1, 25, 13), plant_options={"paced": True})
    _assert_same(run.result, evaluate(g[None], "original", 1, 25, 13))
    assert run.disturbances() == [] and run.safe_stop_answers == 0
    n = run.loop["cycles"]
    # paced: the run cannot be shorter (an upper bound would be a wall-clock assert: a loaded box may stretch it)
    assert run.loop["elapsed_s"] >= (n - 1) * CYCLE_PERIOD_S


def test_realtime_pacing_gives_the_results_or_says_it_was_disturbed():
    """Realtime: a command later than its period is a real disturbance (a loaded box makes one now and then):
    the run is either clean and exactly the fast path's, or reported disturbed -- never different and clean."""
    from firmware_model.spec import CYCLE_PERIOD_S

    g = _genome(10)
    run = run_bench(g, "virtual:realtime", TrialSpec("original", 1, 25, 13), plant_options={"realtime": True})
    assert run.loop["elapsed_s"] >= (run.loop["cycles"] - 1) * CYCLE_PERIOD_S
    if not run.disturbances():
        _assert_same(run.result, evaluate(g[None], "original", 1, 25, 13))


def test_consecutive_runs_on_one_bench_stay_exact():
    """Run, watchdog -> SAFE_STOP (a new run is refused), upload again, run: exact again, whatever the
    previous run left in the E2E alive counters (37 cycles: 148 frames, not a multiple of 15)."""
    from firmware_model.ecu import EcuState
    from firmware_model.errors import LoopLostError
    from hil.bench import HilBench

    g = _genome(0)
    with HilBench("virtual:consecutive") as bench:
        bench.upload(genome.pack(g))
        first = bench.run_plant(TrialSpec("original", 1, 37, 3))
        assert bench.node is not None
        wait_until(lambda: bench.node.ecu.state == EcuState.SAFE_STOP, 10.0, "the watchdog's SAFE_STOP")
        with pytest.raises(LoopLostError, match="SAFE_STOP"):
            bench.run_plant(TrialSpec("original", 1, 10, 3))
        bench.upload(genome.pack(g))
        second = bench.run_plant(TrialSpec("rough", 2, 50, 4))
        assert bench.read_ecu()["faults"]["e2e_sequence"] == 0
    _assert_same(first.result, evaluate(g[None], "original", 1, 37, 3))
    _assert_same(second.result, evaluate(g[None], "rough", 2, 50, 4))
