"""Benchmark: seconds per paper-scale GA generation (100 genomes x 10 trials x 3000 cycles on `original`).

Measures the evaluation of one generation -- the only costly part of a GA step -- with
the in-process evaluator (``--workers 1``) and with a persistent local process pool over
all cores, after one warm-up generation (pool start, terrain build). Each repeat uses a
fresh random population and trial seed, as a real run would. Prints every repeat, the
medians and the ratio; goal <= 3 s per generation on a 2-core box, bar <= 12 s.

    .venv/bin/python benchmarks/generation.py [--repeats 3] [--population 100] [--trials 10] [--cycles 3000]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from firmware_model.genome import quantize
from ga_host.evaluator_pool import PoolEvaluator
from ga_host.evaluators import Evaluator, InProcessEvaluator, default_workers
from ga_host.ga import initial_population, make_generators
from plant.evaluate import TrialSpec


def _cpu_seconds(ev: object) -> float:
    """CPU seconds (user + system) of this process and of the evaluator's pool workers (Linux /proc)."""
    total = time.process_time()
    pool = getattr(ev, "_pool", None)
    tick = os.sysconf("SC_CLK_TCK")
    for pid in getattr(pool, "_processes", {}) or {}:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except OSError:
            pass
    return total


def time_generations(workers: int, args: argparse.Namespace) -> tuple[list[float], float, list[float]]:
    """(per-repeat wall seconds, warm-up seconds incl. pool start, per-repeat CPU seconds of all processes)."""
    rng, _ = make_generators(args.seed)

    def spec(seed: int) -> TrialSpec:
        return TrialSpec(args.terrain, args.trials, args.cycles, seed)

    t0 = time.perf_counter()
    ev: Evaluator = InProcessEvaluator() if workers == 1 else PoolEvaluator(workers, (args.terrain,), args.start_method)
    with ev:
        ev.evaluate(quantize(initial_population(rng, args.population)), spec(1))
        warm = time.perf_counter() - t0
        times, cpus = [], []
        for rep in range(args.repeats):
            genomes = quantize(initial_population(rng, args.population))
            c, t = _cpu_seconds(ev), time.perf_counter()
            res = ev.evaluate(genomes, spec(100 + rep))
            times.append(time.perf_counter() - t)
            cpus.append(_cpu_seconds(ev) - c)
            print(
                f"  workers={workers} repeat {rep}: {times[-1]:.2f} s wall, {cpus[-1]:.2f} s CPU "
                f"(mean cycles run {np.mean(res.cycles_run):.0f}, best {res.mean_fitness.max():.3f}, "
                f"load {os.getloadavg()[0]:.1f})",
                file=sys.stderr,
                flush=True,
            )
    return times, warm, cpus


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--population", type=int, default=100)
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--cycles", type=int, default=3000)
    p.add_argument("--terrain", default="original")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=default_workers(), help="the 'all cores' figure (default: all)")
    p.add_argument(
        "--start-method",
        choices=("forkserver", "spawn", "fork"),
        help="pool start method (default: the evaluator's, forkserver)",
    )
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    out = {
        "population": args.population,
        "trials": args.trials,
        "cycles": args.cycles,
        "terrain": args.terrain,
        "repeats": args.repeats,
        "results": {},
    }
    for w in sorted({1, args.workers}):
        times, warm, cpus = time_generations(w, args)
        out["results"][str(w)] = {
            "median_s": statistics.median(times),
            "runs_s": times,
            "warmup_s": warm,
            "median_cpu_s": statistics.median(cpus),
            "cpu_s": cpus,
        }
    one = out["results"]["1"]["median_s"]
    alln = out["results"][str(args.workers)]["median_s"]
    out["speedup"] = one / alln
    out["load_average_1min_end"] = os.getloadavg()[0]
    rover_cycles = args.population * args.trials * args.cycles
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(
            f"generation = {args.population} genomes x {args.trials} trials x {args.cycles} cycles "
            f"({rover_cycles:,} rover-cycles max) on {args.terrain}"
        )
        for w, r in out["results"].items():
            print(
                f"workers={w}: median {r['median_s']:.2f} s/generation over {args.repeats} "
                f"(runs {', '.join(f'{t:.2f}' for t in r['runs_s'])}; warm-up incl. start {r['warmup_s']:.2f} s); "
                f"CPU {r['median_cpu_s']:.2f} s/generation"
            )
        print(
            f"speedup workers={args.workers} vs 1: {out['speedup']:.2f}x; "
            f"100 generations at workers={args.workers}: {100 * alln / 60:.1f} min (goal <= 3 s/gen, bar <= 12); "
            f"load average {out['load_average_1min_end']:.1f} (wall figures assume an otherwise idle box)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
