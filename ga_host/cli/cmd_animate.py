"""``rover animate GENOME --out trial.gif``: one trial moving (footprint, ground rays by activation, visited
squares, the cycle counter and the trial's state), with progress on stderr."""

from __future__ import annotations

import argparse
import sys

from ga_host.animation_frames import DEFAULT_DPI, DEFAULT_SIZE_PX  # light: no matplotlib, no plant.world
from ga_host.cli.common import add_one_trial_args, check_count, check_out_file, check_run_args, load_genome
from ga_host.cli.flags import genome_arg, out_arg, quiet_arg
from ga_host.cli.registry import Registry, UserError

MIN_SIZE_PX, MAX_SIZE_PX = 96, 2048
MIN_DPI, MAX_DPI = 20, 600


def register(reg: Registry) -> None:
    p = reg.command(None, "animate", "one trial as an animation (.gif, or .mp4 where ffmpeg exists)", _animate)
    genome_arg(p)
    add_one_trial_args(p, cycles_default=600)
    p.add_argument("--every", type=int, default=5, help="one frame every N cycles (default 5), and the last")
    p.add_argument(
        "--size",
        type=int,
        default=DEFAULT_SIZE_PX,
        metavar="PX",
        help=f"frame width = height in pixels, {MIN_SIZE_PX}..{MAX_SIZE_PX} (default {DEFAULT_SIZE_PX})",
    )
    p.add_argument(
        "--dpi",
        type=int,
        default=DEFAULT_DPI,
        help=f"dots per inch, {MIN_DPI}..{MAX_DPI}: larger = larger text and lines in the same pixels "
        f"(default {DEFAULT_DPI})",
    )
    out_arg(p, "GIF|MP4", "output animation", required=True)
    quiet_arg(p)


def run_animate(args: argparse.Namespace) -> int:
    """Write the animation; the number of frames."""
    from ga_host.animation import AnimationError, check_animation_out, record_trial, write_animation
    from ga_host.animation_frames import arena_box
    from ga_host.progress import WorkProgress
    from plant.arena import load_terrain

    args.trials = 1
    check_run_args(args)
    check_count("--trial", args.trial, 0, 10**9)
    check_count("--every", args.every, 1, 10**6)
    check_count("--size", args.size, MIN_SIZE_PX, MAX_SIZE_PX)
    check_count("--dpi", args.dpi, MIN_DPI, MAX_DPI)
    check_out_file(args.out)
    try:
        check_animation_out(args.out)
        arena_box(args.size, args.dpi)
    except (AnimationError, ValueError) as exc:
        raise UserError(str(exc)) from exc
    genes = load_genome(args.genome, "rover animate")
    terr = load_terrain(args.terrain, args.arena_seed)
    trial_bar = WorkProgress("rover animate: trial", args.cycles, "cycles", quiet=args.quiet)
    rec = record_trial(genes, terr, args.seed, args.trial, args.cycles, args.every, progress=trial_bar.add)
    trial_bar.add(args.cycles - trial_bar.done)  # a trial that ended early is done too
    trial_bar.close()
    frame_bar = WorkProgress("rover animate: frames", len(rec), "frames", quiet=args.quiet)
    try:
        return write_animation(
            terr,
            rec,
            args.out,
            f"{args.terrain} (arena {args.arena_seed}), seed {args.seed}, trial {args.trial}",
            size=args.size,
            dpi=args.dpi,
            progress=frame_bar.add,
        )
    except AnimationError as exc:
        raise UserError(str(exc)) from exc
    except OSError as exc:
        raise UserError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
    finally:
        frame_bar.close()


def _animate(args: argparse.Namespace) -> int:
    n = run_animate(args)
    print(
        f"wrote {args.out}: {n} frames ({args.size} x {args.size} px) of trial {args.trial} of seed {args.seed} "
        f"on {args.terrain} (arena {args.arena_seed})",
        file=sys.stderr,
    )
    return 0
