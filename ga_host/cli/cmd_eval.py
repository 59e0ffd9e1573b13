"""``rover eval``: the fast path -- one genome, N trials as one in-process batch (plant + batch firmware, no bus)."""

from __future__ import annotations

import argparse
import sys

from ga_host.cli.common import add_trial_args, load_genome, trial_spec
from ga_host.cli.flags import genome_arg, json_arg, quiet_arg
from ga_host.cli.loop_common import print_trials
from ga_host.cli.registry import Registry, UserError, print_json


def register(reg: Registry) -> None:
    p = reg.command(None, "eval", "fast path: evaluate a genome on N trials (batched, in-process, no bus)", _eval)
    genome_arg(p)
    add_trial_args(p)
    p.add_argument("--max-batch", type=int, default=None, help="split the rovers into plants of at most this size")
    json_arg(p)
    quiet_arg(p)


def _eval(args: argparse.Namespace) -> int:
    spec = trial_spec(args)
    if args.max_batch is not None and args.max_batch < 1:
        raise UserError(f"--max-batch must be >= 1, got {args.max_batch}")
    genes = load_genome(args.genome, "rover eval")
    from ga_host.progress import WorkProgress
    from plant.evaluate import DEFAULT_MAX_BATCH, evaluate, run_json

    if not args.quiet:
        print(
            f"rover eval: {args.trials} trials x {args.cycles} cycles on {args.terrain} (arena {spec.arena_seed}), "
            f"seed {args.seed}",
            file=sys.stderr,
        )
    bar = WorkProgress("rover eval", args.trials * args.cycles, "rover-cycles", quiet=args.quiet)
    try:
        res = evaluate(
            genes.reshape(1, -1),
            args.terrain,
            args.trials,
            args.cycles,
            args.seed,
            max_batch=args.max_batch or DEFAULT_MAX_BATCH,
            progress=bar.add,
            arena_seed=spec.arena_seed,
        )
    finally:
        bar.close()
    obj = run_json(res, spec, genome=args.genome, threshold_q14=int(genes[-1]))
    if args.json:
        print_json(obj)
    else:
        print_trials(obj)  # the same lines as `rover hil` of the same trials
    return 0
