"""Fast-path speed: rover-cycles per second of plant + batch firmware in one process.

Runs N = 1, 100, 1000 rovers (random genomes from the paper's ranges, trial i = rover i mod 10
on ``--terrain``, as the GA's G x T batch would) for ``--cycles`` cycles, ``--repeats`` times,
and prints the median wall time, rover-cycles/s (raw = N x cycles stepped, live = cycles of
rovers not yet terminated; also per CPU-second of this process, which other load on the box
disturbs less) and the N=1000 / N=1 per-rover-cycle speed-up.

    .venv/bin/python benchmarks/fast_path.py [--cycles 1000] [--repeats 3] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time

import numpy as np

from firmware_model.genome import quantize, random_genes
from firmware_model.perceptron import controller_step_batch, threshold_counts_batch, weights_with_bias_q14
from plant.arena import load_terrain
from plant.world import BatchPlant


def one_run(n: int, cycles: int, terrain: str, seed: int) -> tuple[float, int, int, float]:
    """(wall s, raw rover-cycles, live rover-cycles, CPU s) of one batch of n rovers, set-up included."""
    terr = load_terrain(terrain)
    genomes = quantize(random_genes(np.random.default_rng(seed), n))
    t0 = time.perf_counter()
    c0 = time.process_time()
    plant = BatchPlant(terr, seed, np.arange(n) % 10, cycles)
    prepared = (weights_with_bias_q14(genomes), threshold_counts_batch(genomes))
    for _ in range(cycles):  # no early stop: every run steps all cycles (terminated rovers still cost)
        plant.step(controller_step_batch(plant.sense(), genomes, prepared))
    wall = time.perf_counter() - t0
    return wall, n * cycles, int(plant.cycles_run.sum()), time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--terrain", default="original")
    ap.add_argument("--sizes", default="1,100,1000")
    ap.add_argument("--profile", action="store_true", help="cProfile one N=1000 run, print the top entries")
    args = ap.parse_args()
    load_terrain(args.terrain)
    rates = {}
    for n in (int(s) for s in args.sizes.split(",")):
        runs = [one_run(n, args.cycles, args.terrain, seed) for seed in range(args.repeats)]
        wall = statistics.median(r[0] for r in runs)
        raw = statistics.median(r[1] / r[0] for r in runs)
        live = statistics.median(r[2] / r[0] for r in runs)
        live_frac = statistics.median(r[2] / r[1] for r in runs)
        cpu = statistics.median(r[1] / r[3] for r in runs)
        rates[n] = raw
        print(
            f"N={n:5d}: {wall:7.3f} s median of {args.repeats} | {raw:11,.0f} rover-cycles/s raw "
            f"| {live:11,.0f} live ({100 * live_frac:.0f}% of rover-cycles live) | {cpu:11,.0f} per CPU-second"
        )
    if 1 in rates and 1000 in rates:
        print(f"N=1000 / N=1 per-rover-cycle speed-up: {rates[1000] / rates[1]:.1f}x")
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        one_run(1000, args.cycles, args.terrain, 0)
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(20)


if __name__ == "__main__":
    main()
