"""``rover eval``: the fast path -- one genome, N trials as one in-process batch (plant + batch firmware, no bus)."""

from __future__ import annotations

import argparse
import sys

from ga_host.cli.registry import Registry, UserError, print_json

TERRAINS = ("original", "rough", "obstacles")


def register(reg: Registry) -> None:
    p = reg.command(None, "eval", "fast path: evaluate a genome on N trials (batched, in-process, no bus)", _eval)
    p.add_argument("genome", metavar="GENOME", help="JSON genome file or binary genome image")
    p.add_argument("--terrain", default="original", help=f"one of {', '.join(TERRAINS)} (default original)")
    p.add_argument("--trials", type=int, default=10, help="number of trials (default 10)")
    p.add_argument("--cycles", type=int, default=3000, help="sensory-motor cycles per trial (default 3000)")
    p.add_argument("--seed", type=int, default=0, help="trial seed: picks start poses and noise (default 0)")
    p.add_argument("--max-batch", type=int, default=None, help="split the rovers into plants of at most this size")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def check_run_args(args: argparse.Namespace) -> None:
    """Shared validation of --terrain / --trials / --cycles / --seed (one clear line on error)."""
    if args.terrain not in TERRAINS:
        raise UserError(f"unknown terrain {args.terrain!r}; choose from {', '.join(TERRAINS)}")
    if args.trials < 1:
        raise UserError(f"--trials must be >= 1, got {args.trials}")
    if args.cycles < 1:
        raise UserError(f"--cycles must be >= 1, got {args.cycles}")
    if args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")


def load_genome(path: str):
    """GENOME argument -> int16 Q14 genes, or a UserError naming the problem."""
    from firmware_model.genome import GenomeError, load_any_q14

    try:
        return load_any_q14(path)
    except GenomeError as exc:
        raise UserError(f"{path}: {exc}") from exc


def _eval(args: argparse.Namespace) -> int:
    check_run_args(args)
    if args.max_batch is not None and args.max_batch < 1:
        raise UserError(f"--max-batch must be >= 1, got {args.max_batch}")
    genes = load_genome(args.genome)
    import numpy as np

    from plant import TERMINATION_NAMES
    from plant.evaluate import DEFAULT_MAX_BATCH, evaluate, get_terrain

    print(f"rover eval: {args.trials} trials x {args.cycles} cycles on {args.terrain}, seed {args.seed}",
          file=sys.stderr)
    res = evaluate(genes.reshape(1, -1), args.terrain, args.trials, args.cycles, args.seed,
                   max_batch=args.max_batch or DEFAULT_MAX_BATCH)
    terr = get_terrain(args.terrain)
    causes = [TERMINATION_NAMES[int(c)] for c in res.termination[0]]
    obj = {
        "genome": args.genome,
        "terrain": args.terrain,
        "seed": args.seed,
        "cycles": args.cycles,
        "n_trials": args.trials,
        "fitness": float(res.fitness[0].mean()),
        "trials": [float(f) for f in res.fitness[0]],
        "exploration": float(res.exploration[0].mean()),
        "exploration_trials": [float(e) for e in res.exploration[0]],
        "terminations": res.termination_counts(0),
        "causes": causes,
        "cycles_run": [int(c) for c in res.cycles_run[0]],
        "final_poses": [[float(v) for v in p] for p in res.final_pose[0]],
        "obstacle_squares": terr.n_obstacle_squares,
        "threshold_q14": int(genes[-1]),
    }
    if args.json:
        print_json(obj)
        return 0
    t = obj["terminations"]
    print(f"fitness     {obj['fitness']:.4f}  (paper eq. 2, mean of {args.trials} trials)")
    print(f"exploration {100 * obj['exploration']:.1f} %  (eq. 3; {400 - terr.n_obstacle_squares} free squares)")
    print("terminated  " + ", ".join(f"{k} {v}" for k, v in t.items()))
    for i in range(args.trials):
        x, y, h = obj["final_poses"][i]
        print(f"  trial {i:3d}: fitness {obj['trials'][i]:.4f}  {causes[i]:8s} after {obj['cycles_run'][i]:5d} cycles"
              f"  at ({x:5.1f}, {y:5.1f}) m, heading {np.degrees(h) % 360:5.1f} deg")
    return 0
