"""Side-by-side speed of two checkouts (a baseline and this one): every figure as a ratio measured in one run.

Each figure is measured in a fresh process of each checkout (its own ``.venv/bin/python``,
its own code), repeats interleaved baseline, new, baseline, new, ...; the medians and the
ratio new / baseline (speed; > 1 = faster) are printed, with the load average. The box may
be shared: the ratios, not the absolute figures, are what counts.

Figures (``--only`` picks some):

* ``fast``: fast path N = 1000 in one process (plant + batch firmware, set-up included), rover-cycles/s;
* ``scaling``: per-rover-cycle cost of N = 5000 over N = 1000 (the cycles, not the set-up; 1.0 = linear),
  and bytes per rover
  (numpy + Python heap traced by ``tracemalloc`` at N = 5000, and the process's RSS growth);
* ``n1``: the N = 1 (HIL) plant, sense + step only (the controller runs outside the timer), cycles/s;
* ``fastflat``: the fast path N = 1000 on an open flat scene (the code without the arena's obstacles);
* ``n1flat``: the N = 1 loop on an open flat scene with a fixed motor command: the plant's code alone, without
  the named arena's obstacles (which decide how often a rover is in the pymunk Space), cycles/s;
* ``generation``: ``benchmarks/generation.py`` (100 x 10 x 3000 on ``original``, all cores and one process);
* ``hil``: ``benchmarks/hil_loop.py``: closed loop over ``virtual`` and over the broker (three processes).

Baseline: a ``git worktree`` of the baseline commit with its own venv, e.g.

    git worktree add ../base 2e49008 && (cd ../base && python3 -m venv .venv && .venv/bin/pip install -e .)
    .venv/bin/python benchmarks/compare.py --baseline ../base [--repeats 3] [--only fast,n1]

Exit codes: 0 done; 2 bad arguments (a checkout without ``.venv/bin/python``); 1 a figure's measurement failed
(the others are still printed).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_COMMON = """
import json, sys, time
import numpy as np
from firmware_model.genome import quantize, random_genes
from firmware_model.perceptron import controller_step_batch, threshold_counts_batch, weights_with_bias_q14
from plant.arena import load_terrain
from plant.world import BatchPlant
terr = load_terrain("original")

def batch(n, cycles, seed=0):
    g = quantize(random_genes(np.random.default_rng(seed), n))
    t0 = time.perf_counter()
    plant = BatchPlant(terr, seed, np.arange(n) % 10, cycles)
    prep = (weights_with_bias_q14(g), threshold_counts_batch(g))
    t1 = time.perf_counter()
    for _ in range(cycles):
        plant.step(controller_step_batch(plant.sense(), g, prep))
    t2 = time.perf_counter()
    return t2 - t0, t2 - t1, plant  # wall with set-up, wall of the cycles

batch(50, 5)  # warm-up: terrain cache, compiled kernels loaded
"""

SNIPPETS = {
    "fast": _COMMON
    + """
n, cycles = 1000, int(sys.argv[1])
wall, _, _ = batch(n, cycles)
print(json.dumps({"fast_n1000_rover_cycles_per_s": n * cycles / wall}))
""",
    "scaling": _COMMON
    + """
import tracemalloc
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * 4096
cycles = int(sys.argv[1])
_, w1, _ = batch(1000, cycles)
_, w5, _ = batch(5000, cycles)
per1000 = w1 / (1000 * cycles)  # the cycles only: set-up (start poses, bodies) is per batch, not per cycle
per5000 = w5 / (5000 * cycles)
r0 = rss()
tracemalloc.start()  # memory in a run of its own: tracing slows every allocation
_, _, plant = batch(5000, 5)
peak = tracemalloc.get_traced_memory()[1]
tracemalloc.stop()
grow = rss() - r0
print(json.dumps({"n5000_per_rover_cost_over_n1000": per5000 / per1000,
                  "bytes_per_rover_traced": peak / 5000, "bytes_per_rover_rss": max(0, grow) / 5000}))
""",
    "n1": _COMMON
    + """
cycles = int(sys.argv[1])
g = quantize(random_genes(np.random.default_rng(0), 1))
prep = (weights_with_bias_q14(g), threshold_counts_batch(g))
spent, done, trial = 0.0, 0, 0
while done < cycles:
    plant = BatchPlant(terr, 1, np.array([trial]), cycles)
    trial += 1
    motor = np.array([[16384, 16384]], dtype=np.int32)
    while done < cycles and not plant.done[0]:
        t = time.perf_counter()
        w = plant.sense()
        plant.step(motor)
        spent += time.perf_counter() - t
        motor = controller_step_batch(w, g, prep)
        done += 1
print(json.dumps({"n1_plant_cycles_per_s": done / spent}))
""",
    "fastflat": _COMMON
    + """
from plant.terrain import flat_terrain
terr = flat_terrain()
n, cycles = 1000, int(sys.argv[1])
wall, _, _ = batch(n, cycles)
print(json.dumps({"fast_flat_rover_cycles_per_s": n * cycles / wall}))
""",
    "n1flat": _COMMON
    + """
from plant.terrain import flat_terrain
cycles = int(sys.argv[1])
plant = BatchPlant(flat_terrain(), 1, np.array([0]), cycles, start_poses=np.array([[30.0, 30.0, 0.0]]))
motor = np.array([[20000, 17000]], dtype=np.int32)  # a slow left circle: stays on the open scene, never ends
t = time.perf_counter()
for _ in range(cycles):
    plant.sense()
    plant.step(motor)
print(json.dumps({"n1_flat_cycles_per_s": cycles / (time.perf_counter() - t)}))
""",
}

#: figure key -> (label, unit, higher is better)
FIGURES = {
    "fast_n1000_rover_cycles_per_s": ("fast path N = 1000, one process", "rover-cycles/s", True),
    "n5000_per_rover_cost_over_n1000": ("N = 5000 per-rover cost / N = 1000", "x", False),
    "bytes_per_rover_traced": ("memory per rover (numpy + Python heap, N = 5000)", "B", False),
    "bytes_per_rover_rss": ("memory per rover (RSS growth, N = 5000)", "B", False),
    "n1_plant_cycles_per_s": ("N = 1 plant, sense + step", "cycles/s", True),
    "fast_flat_rover_cycles_per_s": ("fast path N = 1000 on an open flat scene", "rover-cycles/s", True),
    "n1_flat_cycles_per_s": ("N = 1 plant on an open flat scene (the code, not the world)", "cycles/s", True),
    "generation_all_cores_s": ("generation 100 x 10 x 3000, all cores", "s", False),
    "generation_one_process_s": ("generation 100 x 10 x 3000, one process", "s", False),
    "hil_virtual_cycles_per_s": ("HIL closed loop over virtual", "cycles/s", True),
    "hil_broker_cycles_per_s": ("HIL closed loop over the broker (3 processes)", "cycles/s", True),
}


def _python(tree: Path) -> str:
    return str(tree / ".venv" / "bin" / "python")


def _run(tree: Path, args: list[str], timeout: float) -> str:
    env = dict(os.environ, PYTHONPATH=str(tree))
    p = subprocess.run(
        [_python(tree), *args], cwd=tree, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    if p.returncode != 0:
        raise RuntimeError(f"{tree}: {' '.join(args[:2])} failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    return p.stdout


def measure(tree: Path, what: str, args: argparse.Namespace) -> dict[str, float]:
    """One repeat of one figure group in a fresh process of ``tree``."""
    if what in SNIPPETS:
        cycles = {"n1": 10 * args.cycles, "n1flat": 10 * args.cycles}.get(what, args.cycles)
        return json.loads(_run(tree, ["-c", SNIPPETS[what], str(cycles)], 1800).strip().splitlines()[-1])
    if what == "generation":
        out = json.loads(_run(tree, ["benchmarks/generation.py", "--repeats", "1", "--json"], 3600))
        res = out["results"]
        allc = max(res, key=int)
        return {"generation_all_cores_s": res[allc]["median_s"], "generation_one_process_s": res["1"]["median_s"]}
    if what == "hil":
        out = json.loads(
            _run(tree, ["benchmarks/hil_loop.py", "--cycles", str(args.hil_cycles), "--repeat", "1", "--json"], 1800)
        )
        return {
            "hil_virtual_cycles_per_s": out["virtual"]["cycles_per_s"],
            "hil_broker_cycles_per_s": out["broker"]["cycles_per_s"],
        }
    raise ValueError(what)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("--baseline", type=Path, required=True, help="checkout of the baseline commit (with .venv)")
    ap.add_argument("--new", type=Path, default=ROOT, help="checkout to compare (default: this one)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cycles", type=int, default=300, help="cycles of the N = 1000 runs (N = 1: x10)")
    ap.add_argument("--hil-cycles", type=int, default=3000)
    ap.add_argument("--only", default="fast,fastflat,scaling,n1,n1flat,generation,hil")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--json-out", type=Path, help="also write the JSON object to this file")
    args = ap.parse_args(argv)
    groups = [g for g in args.only.split(",") if g]
    bad = [g for g in groups if g not in (*SNIPPETS, "generation", "hil")]
    trees = {"baseline": args.baseline.resolve(), "new": args.new.resolve()}
    missing = [str(t) for t in trees.values() if not Path(_python(t)).exists()]
    if bad or missing or args.repeats < 1:
        print(
            f"compare: bad arguments: {'unknown figures ' + ','.join(bad) if bad else ''}"
            f"{' no .venv/bin/python in ' + ', '.join(missing) if missing else ''}"
            f"{' --repeats must be >= 1' if args.repeats < 1 else ''}",
            file=sys.stderr,
        )
        return 2
    runs: dict[str, dict[str, list[float]]] = {"baseline": {}, "new": {}}
    failed: list[str] = []
    for g in groups:
        before = {side: {k: list(v) for k, v in r.items()} for side, r in runs.items()}
        try:
            for rep in range(args.repeats):
                for side, tree in trees.items():  # interleaved: baseline, new, baseline, new, ...
                    for k, v in measure(tree, g, args).items():
                        runs[side].setdefault(k, []).append(v)
                    print(
                        f"  {g} repeat {rep} {side} done (load {os.getloadavg()[0]:.1f})", file=sys.stderr, flush=True
                    )
        except (RuntimeError, subprocess.TimeoutExpired) as e:  # report it, go on with the other figures
            print(f"compare: {g}: measurement failed: {e}", file=sys.stderr)
            failed.append(g)
            runs = before  # a figure counts only with every repeat on both sides
    rows = []
    for k, (label, unit, higher) in FIGURES.items():
        if k not in runs["new"] or k not in runs["baseline"]:
            continue
        b, n = statistics.median(runs["baseline"][k]), statistics.median(runs["new"][k])
        speed = (n / b if higher else b / n) if b and n else float("nan")
        rows.append(
            {
                "figure": k,
                "label": label,
                "unit": unit,
                "baseline": b,
                "new": n,
                "ratio_new_over_baseline": n / b if b else float("nan"),
                "speedup": speed,
                "baseline_runs": runs["baseline"][k],
                "new_runs": runs["new"][k],
            }
        )
    load = os.getloadavg()
    doc = {
        "baseline": str(trees["baseline"]),
        "new": str(trees["new"]),
        "repeats": args.repeats,
        "load_average": load,
        "cores": os.cpu_count(),
        "figures": rows,
        "failed": failed,
    }
    if args.json_out is not None:
        args.json_out.write_text(json.dumps(doc, indent=2) + "\n")
    if args.json:
        print(json.dumps(doc, indent=2))
        return 1 if failed else 0
    print(f"baseline {trees['baseline']}  vs  new {trees['new']}: medians of {args.repeats} interleaved repeats")
    print(f"{'figure':52s} {'baseline':>12s} {'new':>12s} {'unit':>14s} {'speed-up':>9s}")
    for r in rows:
        print(f"{r['label']:52s} {r['baseline']:12,.3f} {r['new']:12,.3f} {r['unit']:>14s} {r['speedup']:8.2f}x")
    print(
        "(speed-up: new over baseline for rates, baseline over new for costs; "
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores)"
    )
    if failed:
        print(f"compare: failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
