"""``rover render``: arena map with one trial's trajectory and visited squares, as a PNG."""

from __future__ import annotations

import argparse
import sys

from ga_host.cli.common import add_one_trial_args
from ga_host.cli.flags import genome_arg, out_arg
from ga_host.cli.registry import Registry, UserError


def register(reg: Registry) -> None:
    p = reg.command(None, "render", "arena map, trajectory and visited squares of one trial (PNG)", _render)
    genome_arg(p)
    add_one_trial_args(p, cycles_default=3000)
    out_arg(p, "PNG", "output image", required=True)


def _render(args: argparse.Namespace) -> int:
    from ga_host.cli.common import check_out_file, check_run_args, load_genome

    args.trials = 1
    check_run_args(args)
    if args.trial < 0:
        raise UserError(f"--trial must be >= 0, got {args.trial}")
    check_out_file(args.out)
    genes = load_genome(args.genome, "rover render")
    from plant import TERMINATION_NAMES
    from plant.arena import load_terrain
    from plant.render import render_png, trajectory

    terr = load_terrain(args.terrain, args.arena_seed)
    poses, res = trajectory(genes, terr, args.seed, args.trial, args.cycles)
    try:
        render_png(terr, poses, res, args.out)
    except OSError as exc:
        raise UserError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
    print(
        f"wrote {args.out}: trial {args.trial} of seed {args.seed} on {args.terrain} (arena {args.arena_seed}), "
        f"fitness {res.fitness[0]:.4f}, "
        f"{TERMINATION_NAMES[int(res.termination[0])]} after {res.cycles_run[0]} cycles",
        file=sys.stderr,
    )
    return 0
