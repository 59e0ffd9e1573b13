"""``rover animate GENOME --out trial.gif``: one trial moving (footprint, ground rays by activation, visited
squares)."""

from __future__ import annotations

import argparse
import sys

from ga_host.cli.common import add_one_trial_args, check_count, check_out_file, check_run_args, load_genome
from ga_host.cli.registry import Registry, UserError


def register(reg: Registry) -> None:
    p = reg.command(None, "animate", "one trial as an animation (.gif, or .mp4 where ffmpeg exists)", _animate)
    p.add_argument("genome", metavar="GENOME", help="JSON genome file, binary genome image or run directory")
    add_one_trial_args(p, cycles_default=600)
    p.add_argument("--every", type=int, default=5, help="one frame every N cycles (default 5)")
    p.add_argument("--out", required=True, metavar="GIF|MP4", help="output animation")


def run_animate(args: argparse.Namespace) -> tuple[int, float]:
    """Write the animation; (frames, fitness of the trial)."""
    from ga_host.animation import AnimationError, record_trial, write_animation
    from plant.arena import load_terrain

    args.trials = 1
    check_run_args(args)
    check_count("--trial", args.trial, 0, 10**9)
    check_count("--every", args.every, 1, 10**6)
    check_out_file(args.out)
    genes = load_genome(args.genome, "rover animate")
    terr = load_terrain(args.terrain, args.arena_seed)
    rec = record_trial(genes, terr, args.seed, args.trial, args.cycles, args.every)
    try:
        n = write_animation(
            terr, rec, args.out, f"{args.terrain} (arena {args.arena_seed}), seed {args.seed}, trial {args.trial}"
        )
    except AnimationError as exc:
        raise UserError(str(exc)) from exc
    except OSError as exc:
        raise UserError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
    return n, 0.0


def _animate(args: argparse.Namespace) -> int:
    n, _ = run_animate(args)
    print(
        f"wrote {args.out}: {n} frames of trial {args.trial} of seed {args.seed} on {args.terrain} "
        f"(arena {args.arena_seed})",
        file=sys.stderr,
    )
    return 0
