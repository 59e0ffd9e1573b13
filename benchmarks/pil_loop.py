"""Benchmark of processor in the loop: the HIL loop over the broker with the ECU's control step on QEMU mps2-an386,
beside the same loop with the Python ECU, in the same run.

Each path is one trial of up to ``--cycles`` (default 1,000; the trial of genome seed 0 on terrain
``original``, trial seed 1, ends at cycle 521) lock-step cycles through the real bench over a socketcand broker
(``hil.bench.run_bench``: broker, firmware and plant as processes):

* ``python``: the firmware process runs the Python ECU with the model's control step;
* ``qemu``: the whole C ECU on the emulated Cortex-M4 (SLCAN over the board's UART, bridged to the broker).

Printed per path: cycles/s as the plant measures it, latency p50 / p99, frames lost (must be 0), and the
board alone: cycles/s of the control-step server (:class:`firmware.pil.QemuControlStep`: 3 frames in,
1 out, python-can slcan straight to QEMU, no broker, no plant).
The load average is printed with the figures (the box is shared). Bar >= 150 cycles/s, goal >= 400.

    .venv/bin/python benchmarks/pil_loop.py [--cycles 1000] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import time

import numpy as np

from firmware_model import genome
from plant.evaluate import TrialSpec

GENOME_SEED, TERRAIN, TRIAL_SEED = 0, "original", 1
BAR_CYCLES_PER_S, GOAL_CYCLES_PER_S = 150, 400


def _genes() -> np.ndarray:
    return genome.quantize(genome.random_genes(np.random.default_rng(GENOME_SEED)))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loop_run(impl: str, cycles: int) -> dict:
    from hil.bench import run_bench

    spec = f"socketcand://127.0.0.1:{_free_port()}/pil{impl}"
    run = run_bench(_genes(), spec, TrialSpec(TERRAIN, 1, cycles, TRIAL_SEED), firmware_impl=impl)
    loop, pf, ef = run.loop, run.loop["faults"], run.ecu["faults"]
    lost = pf["missed_commands"] + pf["stale_commands"] + pf["command_e2e_errors"]
    lost += ef["missed_cycles"] + ef["e2e_crc"] + ef["e2e_sequence"] + ef["stale_cycles"]
    return {
        "cycles": loop["cycles"],
        "cycles_per_s": loop["cycles_per_s"],
        "p50_ms": 1e3 * loop["latency_s"]["p50"],
        "p99_ms": 1e3 * loop["latency_s"]["p99"],
        "frames_lost": lost,
    }


def board_alone(cycles: int) -> dict:
    from firmware.pil import QemuControlStep
    from firmware_model.perceptron import SensorWords

    step = QemuControlStep()
    try:
        step.activate(tuple(int(g) for g in _genes()))
        words = SensorWords((1500,) * 12, (0, 1, 0, 0, 1, 0), 3000, 2048)
        t0 = time.perf_counter()
        for _ in range(cycles):
            step.step(words)
        dt = time.perf_counter() - t0
    finally:
        step.close()
    return {"cycles": cycles, "cycles_per_s": cycles / dt}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = {
        "load_before": os.getloadavg(),
        "python": loop_run("python", args.cycles),
        "qemu": loop_run("qemu", args.cycles),
        "board_alone": board_alone(args.cycles),
        "load_after": os.getloadavg(),
        "bar_cycles_per_s": BAR_CYCLES_PER_S,
        "goal_cycles_per_s": GOAL_CYCLES_PER_S,
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"load average before {out['load_before'][0]:.2f} {out['load_before'][1]:.2f} {out['load_before'][2]:.2f}")
    for name in ("python", "qemu"):
        r = out[name]
        print(
            f"{name:>6} ECU over the broker: {r['cycles_per_s']:7.1f} cycles/s ({r['cycles']} cycles), "
            f"latency p50 {r['p50_ms']:.2f} ms p99 {r['p99_ms']:.2f} ms, frames lost {r['frames_lost']}"
        )
    b = out["board_alone"]
    print(f" board alone (QemuControlStep, no broker): {b['cycles_per_s']:7.1f} cycles/s ({b['cycles']} cycles)")
    print(f"bar {BAR_CYCLES_PER_S} cycles/s, goal {GOAL_CYCLES_PER_S}")
    print(f"load average after {out['load_after'][0]:.2f} {out['load_after'][1]:.2f} {out['load_after'][2]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
