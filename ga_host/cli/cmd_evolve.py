"""``rover evolve``: the paper's GA into a run directory, resumable, on local workers or a Dask cluster."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from firmware_model.errors import BadInputError
from ga_host.cli.common import bus_arg, check_new_dir
from ga_host.cli.flags import (
    arena_seed_arg,
    cycles_arg,
    json_arg,
    out_arg,
    quiet_arg,
    scheduler_arg,
    seed_arg,
    terrain_arg,
    trials_arg,
    workers_arg,
)
from ga_host.cli.registry import Registry, UserError, print_json

if TYPE_CHECKING:
    from ga_host.ga import GAParams

#: CLI flag -> GAParams field (every flag defaults to None: "the paper's value" or "the stored run's")
PARAM_FLAGS = {
    "population": int,
    "offspring": int,
    "mutation_rate": float,
    "mutation_size": float,
    "generations": int,
    "trials": int,
    "cycles": int,
    "terrain": str,
    "seed": int,
    "arena_seed": int,
}


def register(reg: Registry) -> None:
    p = reg.command(
        None, "evolve", "the paper's GA (II.B) into a run directory; defaults are the paper's values", run_evolve
    )
    out_arg(
        p,
        "DIR",
        "run directory (must be new or empty unless --resume; created once the inputs are valid)",
        required=True,
    )
    p.add_argument("--generations", type=int, metavar="G", help="generations (default 100; may grow on --resume)")
    p.add_argument("--population", type=int, metavar="P", help="population size (default 100)")
    p.add_argument(
        "--offspring",
        type=int,
        metavar="K",
        help="offspring per selected parent; the best P/K reproduce (default 5: best 20 of 100)",
    )
    p.add_argument("--mutation-rate", type=float, metavar="R", help="per-gene mutation probability (default 0.1)")
    p.add_argument("--mutation-size", type=float, metavar="D", help="a mutation adds U[-D, D] (default 1.0)")
    trials_arg(p, None, "trials per individual and generation (default 10)")
    cycles_arg(p, None, "sensory-motor cycles per trial (default 3000)")
    terrain_arg(p, None, "original | rough | obstacles (default original)")
    seed_arg(p, None, "run seed (default 0)")
    arena_seed_arg(p)
    workers_arg(p)
    scheduler_arg(p)
    p.add_argument(
        "--evaluator",
        default="fast",
        metavar="KIND",
        help="fast (batched plant, default) or a plug-in evaluator (an entry point of the group rover_hil.evaluators, "
        "e.g. hil)",
    )
    bus_arg(p)  # for an evaluator that runs over CAN
    p.add_argument("--resume", action="store_true", help="continue DIR from its checkpoint")
    p.add_argument(
        "--force", action="store_true", help="start afresh: replace DIR if it is a run directory (never anything else)"
    )
    p.add_argument(
        "--progress",
        choices=("auto", "bar", "log", "none"),
        default="auto",
        help="stderr progress: tqdm bar, one line per generation, or nothing (default: auto)",
    )
    quiet_arg(p, "no progress on stderr (as --progress none)")
    json_arg(p, "print the final summary as one JSON object")


def resolve_params(args: argparse.Namespace) -> GAParams:
    """The GAParams of this invocation: the paper's defaults, or the stored run's on --resume."""
    from ga_host.ga import GAParams
    from ga_host.rundir import RunDir, RunDirError, check_same_run

    asked = {k: getattr(args, k) for k in PARAM_FLAGS}
    if args.resume:
        run = RunDir(args.out)
        try:
            stored = run.params()
            check_same_run(stored, asked, str(args.out))
        except RunDirError as exc:
            raise UserError(str(exc)) from exc
        merged = stored.to_dict()
        if asked["generations"] is not None:
            merged["generations"] = asked["generations"]
        params = GAParams(**merged)
    else:
        params = GAParams(**{k: v for k, v in asked.items() if v is not None})
    try:
        params.validate()
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    from ga_host.cli.common import MAX_CYCLES, MAX_TRIALS, check_count

    check_count("--population", params.population, 1, MAX_TRIALS)
    check_count("--trials", params.trials, 1, MAX_TRIALS)
    check_count("--cycles", params.cycles, 1, MAX_CYCLES)
    check_count("--generations", params.generations, 1, MAX_TRIALS)
    return params


def run_evolve(args: argparse.Namespace) -> int:
    from ga_host.evaluators import default_workers, evaluator_names, make_evaluator
    from ga_host.evolution import evolve
    from ga_host.progress import make_progress
    from ga_host.rundir import RunDir, RunDirError

    params = resolve_params(args)
    if args.evaluator not in evaluator_names():
        raise UserError(f"unknown evaluator {args.evaluator!r} (available: {', '.join(evaluator_names())})")
    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if args.quiet and args.progress not in ("auto", "none"):
        raise UserError(f"-q/--quiet and --progress {args.progress} exclude each other (-q is --progress none)")
    run = RunDir(args.out)
    if args.force and args.resume:
        raise UserError("--force and --resume exclude each other")
    replace = args.force and run.path.is_dir() and run.config_path.is_file()
    if not args.resume and not replace and run.path.exists() and (not run.path.is_dir() or any(run.path.iterdir())):
        raise UserError(
            f"{run.path} already exists and is not empty (--resume continues it; --force replaces a run directory)"
        )
    if not args.resume:
        check_new_dir(run.path)
    # every input is valid: now connect (a Dask scheduler, worker processes), and only then create or replace DIR
    try:
        evaluator = make_evaluator(
            args.evaluator,
            workers=workers,
            scheduler=args.scheduler,
            terrains=((params.terrain, params.arena_seed),),
            bus=args.bus,
        )
    except OSError as exc:  # includes TimeoutError: Dask scheduler unreachable
        if args.scheduler:
            raise UserError(f"--scheduler {args.scheduler}: cannot connect to a Dask scheduler: {exc}") from exc
        raise UserError(f"cannot start the {args.evaluator} evaluator: {exc.strerror or exc}") from exc
    except BadInputError:  # SchedulerError: one line, exit 2
        raise
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    try:
        with evaluator:
            if replace:
                import shutil

                shutil.rmtree(run.path)
                print(f"rover evolve: --force: removed the old run {run.path}", file=sys.stderr)
            if not args.resume:
                try:
                    run.path.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise UserError(
                        f"--out {run.path}: cannot create the run directory ({exc.strerror or exc})"
                    ) from exc
            summary = evolve(
                run,
                params,
                evaluator,
                resume=args.resume,
                evaluator_name=args.evaluator,
                progress=make_progress("none" if args.quiet else args.progress),
            )
    except RunDirError as exc:
        raise UserError(str(exc)) from exc
    except OSError as exc:  # an unwritable run directory, a full disk (ENOSPC, EFBIG), a file where a dir goes
        where = exc.filename or run.path
        raise UserError(f"{run.path}: cannot write {where}: {exc.strerror or exc}") from exc
    out = summary.to_dict()
    out["workers"] = None if args.scheduler else workers
    out["scheduler"] = args.scheduler
    if args.json:
        print_json(out)
    else:
        print(
            f"{summary.out}: {summary.generations} generations, best {summary.best:.4f} mean {summary.mean:.4f} "
            f"threshold {summary.best_threshold:.3f}; mean {summary.seconds_per_generation:.2f} s/generation"
        )
        h = summary.hall_of_fame
        if h is not None:
            print(
                f"hall of fame: generation {h['generation']}, validation fitness {h['validation_fitness']:.4f} "
                f"(its generation's trials {h['generation_fitness']:.4f}): {h['genome']}"
            )
    return 0
