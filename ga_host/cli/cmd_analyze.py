"""``rover analyze robustness|threshold-swap|threshold-sweep|behaviour``: the paper's Fig. 5 and Fig. 6 tests,
the threshold landscape and the controllers' behaviour on their trajectories, PNG + table + JSON."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

from ga_host.cli.common import (
    MAX_ARENA_SEED,
    MAX_CYCLES,
    MAX_SEED,
    MAX_TRIALS,
    announce_genome,
    arena_seed,
    check_count,
    check_out_file,
)
from ga_host.cli.flags import (
    arena_seed_arg,
    cycles_arg,
    json_arg,
    out_arg,
    quiet_arg,
    run_genome_arg,
    scheduler_arg,
    seed_arg,
    terrain_arg,
    trials_arg,
    workers_arg,
)
from ga_host.cli.outputs import finish_analysis
from ga_host.cli.registry import Registry, UserError

if TYPE_CHECKING:
    from ga_host.evaluators import Evaluator
    from ga_host.progress import PartsBar
    from ga_host.results import AnalysisResult

Result = TypeVar("Result", bound="AnalysisResult")


def _evaluator_args(p: argparse.ArgumentParser) -> None:
    seed_arg(p, 1000, "trial seed (default 1000)")
    workers_arg(p)
    scheduler_arg(p)
    json_arg(p, "print the result as one JSON object")
    quiet_arg(p)


def _controllers_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "paths",
        nargs="+",
        metavar="GENOME",
        help="genome files/images or run directories (which genome of a run: --run-genome; stderr says which)",
    )
    run_genome_arg(p)


def _trials_args(p: argparse.ArgumentParser, per: str, cycles: int) -> None:
    trials_arg(p, 100, f"trials per {per} (default 100)")
    cycles_arg(p, cycles, f"cycles per trial (default {cycles})")


def _out_arg(p: argparse.ArgumentParser, default: str, what: str) -> None:
    out_arg(p, "PNG", f"{what} (default {default}); table beside it as .md/.csv/.json", default=default)


def register(reg: Registry) -> None:
    p = reg.command(
        "analyze",
        "robustness",
        "Fig. 5: best controller(s) from random poses on original, rough and obstacles; mean fitness, exploration %",
        run_robustness,
    )
    p.set_defaults(analysis="robustness")
    _controllers_arg(p)
    _trials_args(p, "terrain", 10_000)
    p.add_argument(
        "--terrains",
        default="original,rough,obstacles",
        metavar="T,T",
        help="comma-separated terrains (default original,rough,obstacles)",
    )
    p.add_argument(
        "--arena-seeds",
        metavar="N,N",
        help="comma-separated arena seeds to report over (default: the fixed arena and the next four, "
        "ARENA_SEED..ARENA_SEED+4)",
    )
    arena_seed_arg(p, "the --arena-seeds")
    _out_arg(p, "robustness.png", "bar plot")
    _evaluator_args(p)

    p = reg.command(
        "analyze",
        "threshold-swap",
        "Fig. 6: best of generation G with its own threshold and with "
        "the best threshold of generation H, and the reverse",
        run_threshold_swap,
    )
    p.set_defaults(analysis="threshold-swap")
    p.add_argument("dir", metavar="DIR", help="run directory")
    p.add_argument("--gen", type=int, required=True, metavar="G", help="generation of the individual")
    p.add_argument("--threshold-of", type=int, required=True, metavar="H", help="generation whose threshold to use")
    trials_arg(p, 100, "trials per case (default 100)")
    cycles_arg(p, None, "cycles per trial (default: the run's)")
    terrain_arg(p, None, "terrain (default: the run's)")
    arena_seed_arg(p, "the run's arena")
    _out_arg(p, "threshold_swap.png", "figure")
    _evaluator_args(p)
    _register_sweep(reg)
    _register_behaviour(reg)


def _register_behaviour(reg: Registry) -> None:
    p = reg.command(
        "analyze",
        "behaviour",
        "how and where the controllers' trials end, hazard sightings, turn bias, coverage over time, "
        "phantom-hole and false-rock rates, on the fast path's own trajectories",
        run_behaviour,
    )
    p.set_defaults(analysis="behaviour")
    _controllers_arg(p)
    _trials_args(p, "controller", 10_000)
    terrain_arg(p, "original", "terrain (default original)")
    arena_seed_arg(p, "the terrain's fixed arena")
    _out_arg(p, "behaviour.png", "figure")
    seed_arg(p, 1000, "trial seed (default 1000, as robustness)")
    json_arg(p, "print the result as one JSON object")
    quiet_arg(p)


def run_behaviour(args: argparse.Namespace) -> int:
    """``rover analyze behaviour``: one in-process batch of every controller's trials, observed cycle by cycle."""
    from ga_host.behaviour import behaviour, behaviour_table, plot_behaviour
    from ga_host.progress import WorkProgress
    from plant import check_terrain

    _check_sizes(args.trials, args.cycles, args.seed)
    check_out_file(args.out)
    check_terrain(args.terrain)
    controllers = _controllers(args)
    total = len(controllers) * args.trials * args.cycles
    if not args.quiet:
        print(
            f"rover analyze behaviour: {len(controllers)} controller(s) x {args.trials} trials x {args.cycles} cycles",
            file=sys.stderr,
            flush=True,
        )
    bar = WorkProgress("rover analyze behaviour", total, "rover-cycles", quiet=args.quiet)
    try:
        run = behaviour(
            controllers,
            terrain=args.terrain,
            trials=args.trials,
            cycles=args.cycles,
            seed=args.seed,
            arena_seed=arena_seed(args),
            progress=bar.add,
        )
    finally:
        bar.close()
    md, csv = behaviour_table(run)
    return finish_analysis(args, run, md, csv, lambda out: plot_behaviour(run, out))


def _register_sweep(reg: Registry) -> None:
    from ga_host.threshold_sweep import SWEEP_THRESHOLDS

    p = reg.command(
        "analyze",
        "threshold-sweep",
        "the threshold landscape: controllers' fitness with their threshold gene swept, weights fixed",
        run_threshold_sweep,
    )
    p.set_defaults(analysis="threshold-sweep")
    _controllers_arg(p)
    p.add_argument(
        "--thresholds",
        default=",".join(f"{t:g}" for t in SWEEP_THRESHOLDS),
        metavar="T,T",
        help=f"comma-separated thresholds in [0, 1] (default {','.join(f'{t:g}' for t in SWEEP_THRESHOLDS)})",
    )
    _trials_args(p, "threshold", 3000)
    terrain_arg(p, "original", "terrain (default original)")
    arena_seed_arg(p, "the terrain's fixed arena")
    _out_arg(p, "threshold_sweep.png", "figure")
    _evaluator_args(p)


def _comma_list(flag: str, text: str, convert: Callable[[str], Any], kind: str, noun: str) -> list[Any]:
    """``text`` split on commas, each item ``convert``ed (else: "is not KIND"), no item twice (else: "a NOUN is
    repeated") -- the one parser of the analyses' list options."""
    out = []
    for item in text.split(","):
        try:
            out.append(convert(item.strip()))
        except ValueError:
            raise UserError(f"{flag} {text!r}: {item.strip()!r} is not {kind}") from None
    if len(set(out)) != len(out):
        raise UserError(f"{flag} {text!r}: a {noun} is repeated")
    return out


def _thresholds(text: str) -> tuple[float, ...]:
    out = _comma_list("--thresholds", text, float, "a number", "threshold")
    for t in out:
        if not 0.0 <= t <= 1.0:
            raise UserError(f"--thresholds {text!r}: {t:g} is outside [0, 1]")
    return tuple(out)


def run_threshold_sweep(args: argparse.Namespace) -> int:
    from ga_host.plots import plot_threshold_sweep
    from ga_host.threshold_sweep import threshold_sweep, threshold_sweep_table
    from plant import TERRAIN_NAMES
    from plant.terrain import ARENA_SEED

    _check_sizes(args.trials, args.cycles, args.seed)
    check_out_file(args.out)
    if args.terrain not in TERRAIN_NAMES:
        raise UserError(f"unknown terrain {args.terrain!r} (choose from {', '.join(TERRAIN_NAMES)})")
    thresholds = _thresholds(args.thresholds)
    arena = ARENA_SEED if args.arena_seed is None else arena_seed(args)
    controllers = _controllers(args)
    return _run_analysis(
        args,
        (args.terrain,),
        (arena,),
        f"{len(controllers)} controller(s) x {len(thresholds)} thresholds x {args.trials} trials",
        lambda ev, bar: threshold_sweep(
            controllers,
            ev,
            thresholds=thresholds,
            trials=args.trials,
            cycles=args.cycles,
            seed=args.seed,
            terrain=args.terrain,
            arena_seed=arena,
            progress=bar,
        ),
        threshold_sweep_table,
        plot_threshold_sweep,
    )


def _evaluator(args: argparse.Namespace, terrains: tuple[str, ...], arena_seeds: tuple[int, ...]) -> Evaluator:
    from ga_host.evaluators import default_workers, make_evaluator, terrain_arenas

    terrains_warm = terrain_arenas(terrains, arena_seeds)

    workers = default_workers() if args.workers is None else args.workers
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    try:
        return make_evaluator("fast", workers=workers, scheduler=args.scheduler, terrains=terrains_warm)
    except OSError as exc:
        raise UserError(f"--scheduler {args.scheduler}: cannot connect to a Dask scheduler: {exc}") from exc


def _parts_progress(args: argparse.Namespace, what: str) -> PartsBar:
    from ga_host.progress import PartsBar

    name = f"rover analyze {args.analysis}"
    if not args.quiet:
        print(f"{name}: {what}", file=sys.stderr, flush=True)
    return PartsBar(name, args.quiet)


def _run_analysis(
    args: argparse.Namespace,
    terrains: tuple[str, ...],
    arenas: tuple[int, ...],
    what: str,
    compute: Callable[[Evaluator, PartsBar], Result],
    table: Callable[[Result], tuple[str, str]],
    plot: Callable[[Result, str], None],
) -> int:
    """The shape every analysis command shares: an evaluator warmed for (terrain, arena), a progress bar,
    ``compute(evaluator, progress)``, both closed whatever happens, then the table, the figure and the output."""
    with _evaluator(args, terrains, arenas) as ev:
        bar = _parts_progress(args, what)
        try:
            res = compute(ev, bar)
        finally:
            bar.close()
    md, csv = table(res)
    return finish_analysis(args, res, md, csv, lambda out: plot(res, out))


def _controllers(args: argparse.Namespace) -> list[tuple[str, Any]]:
    """The controllers named on the command line (genome files, images, run directories), or a usage error."""
    from ga_host.analyses import load_controllers

    sources = load_controllers(args.paths, args.run_genome)  # GenomeError / RunDirError: one line, exit 2
    for src in sources:
        announce_genome(f"rover analyze {args.analysis}", src)
    return [(src.label, src.genes) for src in sources]


def _check_sizes(trials: int, cycles: int | None, seed: int = 0) -> None:
    check_count("--seed", seed, 0, MAX_SEED)
    check_count("--trials", trials, 1, MAX_TRIALS)
    if cycles is not None:
        check_count("--cycles", cycles, 1, MAX_CYCLES)


def _arena_seeds(args: argparse.Namespace) -> tuple[int, ...]:
    """The robustness run's arena seeds: --arena-seed N (just that one), --arena-seeds LIST, or the default five."""
    from ga_host.robustness import ROBUSTNESS_ARENA_SEEDS

    if args.arena_seed is not None and args.arena_seeds is not None:
        raise UserError("--arena-seed and --arena-seeds exclude each other (--arena-seed N is --arena-seeds N)")
    if args.arena_seed is not None:
        return (arena_seed(args),)
    if args.arena_seeds is None:
        return ROBUSTNESS_ARENA_SEEDS
    seeds = _comma_list("--arena-seeds", args.arena_seeds, int, "an integer", "seed")
    for seed in seeds:
        check_count("--arena-seeds", seed, 0, MAX_ARENA_SEED)
    return tuple(seeds)


def run_robustness(args: argparse.Namespace) -> int:
    from ga_host.plots import plot_robustness
    from ga_host.robustness import robustness, robustness_table
    from plant import TERRAIN_NAMES

    _check_sizes(args.trials, args.cycles, args.seed)
    check_out_file(args.out)
    terrains = tuple(t.strip() for t in args.terrains.split(",") if t.strip())
    bad = [t for t in terrains if t not in TERRAIN_NAMES]
    if bad or not terrains:
        raise UserError(f"unknown terrain {bad[0] if bad else '(none)'!r} (choose from {', '.join(TERRAIN_NAMES)})")
    seeds = _arena_seeds(args)
    controllers = _controllers(args)
    return _run_analysis(
        args,
        terrains,
        seeds,
        f"{len(controllers)} controller(s) x {args.trials} trials x {len(terrains)} terrains x {len(seeds)} arenas",
        lambda ev, bar: robustness(
            controllers,
            ev,
            trials=args.trials,
            cycles=args.cycles,
            seed=args.seed,
            terrains=terrains,
            arena_seeds=seeds,
            progress=bar,
        ),
        robustness_table,
        plot_robustness,
    )


def run_threshold_swap(args: argparse.Namespace) -> int:
    from ga_host.analyses import runs_curves, threshold_swap, threshold_swap_table
    from ga_host.plots import plot_threshold_swap
    from ga_host.rundir import RunDir, RunDirError
    from plant import TERRAIN_NAMES

    _check_sizes(args.trials, args.cycles, args.seed)
    check_out_file(args.out)
    if args.terrain is not None and args.terrain not in TERRAIN_NAMES:
        raise UserError(f"unknown terrain {args.terrain!r} (choose from {', '.join(TERRAIN_NAMES)})")
    asked_arena = None if args.arena_seed is None else arena_seed(args)
    run = RunDir(args.dir)
    try:
        params = run.params()
        for flag, g in (("--gen", args.gen), ("--threshold-of", args.threshold_of)):
            if not run.best_genome_path(g).is_file():
                raise RunDirError(
                    f"{flag} {g}: {run.path} has no best genome for generation {g} (it has 0..{run.last_generation()})"
                )
        curves = runs_curves([args.dir])
    except (RunDirError, ValueError) as exc:
        raise UserError(str(exc)) from exc
    arena = params.arena_seed if asked_arena is None else asked_arena
    return _run_analysis(
        args,
        (args.terrain or params.terrain,),
        (arena,),
        f"4 cases x {args.trials} trials",
        lambda ev, bar: threshold_swap(
            run,
            args.gen,
            args.threshold_of,
            ev,
            trials=args.trials,
            cycles=args.cycles,
            seed=args.seed,
            terrain=args.terrain,
            arena_seed=arena,
            progress=bar,
        ),
        threshold_swap_table,
        lambda res, out: plot_threshold_swap(res, curves, out),
    )
