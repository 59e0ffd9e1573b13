"""The paper's whole experiment, end to end: N runs, Fig. 4, Fig. 5, Fig. 6, the threshold landscape, the
behaviour analysis (on the default arena, the robustness trials), then docs/results.md.

A script over the ``rover`` commands (so it lives in ``ga_host/cli``: nothing outside it imports the CLI).

    python -m ga_host.cli.reproduce [--runs 10] [--generations 100] ... [--runs-dir runs/paper] [--docs docs]

Defaults are the paper's scale. Interrupted? Run the same command again: finished runs
are kept, unfinished ones resume from their checkpoints (same result as unbroken), and
the analyses are recomputed. ``scripts/reproduce.sh`` wraps this module. SIGINT and SIGTERM stop it as
they stop every ``rover`` command (the evolutions it started stopped, their checkpoints intact; exit 130).
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import TextIO

from firmware_model.errors import EXIT_INTERRUPTED, stop_on_signals
from ga_host.cli.main import main as rover
from ga_host.evaluators import default_workers
from ga_host.report import build_results_md, swap_choice
from ga_host.rundir import RunDir


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m ga_host.cli.reproduce", description=__doc__.splitlines()[0], allow_abbrev=False
    )
    p.add_argument("--runs", type=int, default=10, help="evolutionary runs (seeds first-seed..)")
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--generations", type=int, default=100)
    p.add_argument("--population", type=int, default=100)
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--cycles", type=int, default=3000)
    p.add_argument("--robust-trials", type=int, default=100)
    p.add_argument("--robust-cycles", type=int, default=10_000)
    p.add_argument(
        "--robust-arena-seeds",
        metavar="N,N",
        help="arena seeds of the robustness analysis (default: its own, the fixed arena and the next four)",
    )
    p.add_argument("--swap-trials", type=int, default=100)
    p.add_argument("--sweep-trials", type=int, default=100, help="trials per threshold of the threshold sweep")
    p.add_argument("--analysis-seed", type=int, default=1000)
    p.add_argument("--workers", type=int, help="local workers in all (default: all cores)")
    p.add_argument(
        "--parallel-runs",
        type=int,
        help="evolutions at once, each with workers/K processes "
        "(default: as many as workers; 1 with --scheduler). Whole runs in parallel scale better "
        "than splitting one generation, and the results are the same either way.",
    )
    p.add_argument("--scheduler", help="Dask scheduler address")
    p.add_argument("--runs-dir", default="runs/paper")
    p.add_argument("--docs", default="docs", help="where results.md and the figures go")
    p.add_argument("--notes", help="markdown file appended as 'Where ours differs, and why'")
    p.add_argument(
        "--previous",
        metavar="LABEL=FILE",
        help="an earlier results.md whose ours-vs-paper figures go beside the new ones, in a column LABEL",
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="only rewrite results.md from the complete runs and the analyses' JSON already in --docs "
        "(nothing is evolved or recomputed; a missing run or figure is an error)",
    )
    return p


def _check(rc: int, what: str) -> None:
    if rc == EXIT_INTERRUPTED:  # the in-process command was stopped by SIGINT / SIGTERM: so is this script
        raise KeyboardInterrupt
    if rc != 0:
        raise SystemExit(f"reproduce: {what} failed (exit {rc})")


def _run_evolutions(jobs: list[tuple[Path, list[str]]], args: argparse.Namespace) -> None:
    """Run the evolutions: one after another in this process, or K at a time as subprocesses (logs beside)."""
    workers = args.workers or default_workers()
    k = args.parallel_runs or (1 if args.scheduler else workers)
    k = max(1, min(k, len(jobs) or 1))
    ev = ["--scheduler", args.scheduler] if args.scheduler else ["--workers", str(max(1, workers // k))]
    if k == 1:
        for n, (d, argv_run) in enumerate(jobs, 1):
            print(f"reproduce: run {n}/{len(jobs)}: rover {shlex.join(argv_run + ev)}", file=sys.stderr, flush=True)
            _check(rover(argv_run + ev), f"run {d}")
        return
    pending = list(jobs)
    running: list[tuple[Path, subprocess.Popen[bytes], TextIO]] = []
    try:
        _run_parallel(pending, running, k, ev)
    finally:  # an error or SIGINT / SIGTERM: the runs still going stop (they resume on the next invocation)
        for _d, other, other_log in running:
            other.terminate()
            other.wait()
            other_log.close()


def _run_parallel(
    pending: list[tuple[Path, list[str]]],
    running: list[tuple[Path, subprocess.Popen[bytes], TextIO]],
    k: int,
    ev: list[str],
) -> None:
    while pending or running:
        while pending and len(running) < k:
            d, argv_run = pending.pop(0)
            d.parent.mkdir(parents=True, exist_ok=True)
            log = open(d.parent / f"{d.name}.log", "a")  # noqa: SIM115 (closed when the process ends)
            print(f"reproduce: start rover {shlex.join(argv_run + ev)} (log {log.name})", file=sys.stderr, flush=True)
            proc = subprocess.Popen(
                [sys.executable, "-m", "ga_host.cli.main", *argv_run, *ev], stdout=log, stderr=subprocess.STDOUT
            )
            running.append((d, proc, log))
        time.sleep(0.5)
        for item in list(running):
            d, proc, run_log = item
            if proc.poll() is not None:
                run_log.close()
                running.remove(item)
                if proc.returncode != 0:  # the others are stopped by the caller; they resume on the next invocation
                    _check(proc.returncode, f"run {d} (see {run_log.name})")
                print(f"reproduce: {d} done", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    with stop_on_signals():  # the rover command's signal policy
        try:
            return _main(argv)
        except KeyboardInterrupt as exc:
            print(f"reproduce: interrupted{f' ({exc})' if str(exc) else ''}", file=sys.stderr)
            return EXIT_INTERRUPTED


def _main(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    command = "python -m ga_host.cli.reproduce " + shlex.join(sys.argv[1:] if argv is None else argv)
    runs_dir, docs = Path(args.runs_dir), Path(args.docs)
    docs.mkdir(parents=True, exist_ok=True)
    if args.report_only:
        return _write_report(
            args, command, [str(runs_dir / f"seed_{args.first_seed + i:02d}") for i in range(args.runs)]
        )
    dirs, jobs = _evolution_jobs(args, runs_dir)
    t0 = time.perf_counter()
    _run_evolutions(jobs, args)
    seconds = {"evolution": time.perf_counter() - t0, **_analyses(args, dirs, docs)}
    _write_report(args, command, dirs)
    print("reproduce: " + ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items()), file=sys.stderr)
    return 0


def _evolution_jobs(args: argparse.Namespace, runs_dir: Path) -> tuple[list[str], list[tuple[Path, list[str]]]]:
    """Every run's directory, and the ``rover evolve`` arguments of those not complete (new or resumed)."""
    dirs, jobs = [], []
    for i in range(args.runs):
        seed = args.first_seed + i
        d = runs_dir / f"seed_{seed:02d}"
        dirs.append(str(d))
        cp = RunDir(d).read_checkpoint() if (d / "config.json").is_file() else None
        if cp is not None and cp.next_generation >= args.generations:
            print(f"reproduce: {d} complete", file=sys.stderr)
            continue
        argv_run = ["evolve", "--out", str(d), "--generations", str(args.generations), "--progress", "log"]
        if (d / "config.json").is_file():
            argv_run.append("--resume")
        else:
            argv_run += ["--seed", str(seed), "--population", str(args.population)]
            argv_run += ["--trials", str(args.trials), "--cycles", str(args.cycles)]
        jobs.append((d, argv_run))
    return dirs, jobs


def _analyses(args: argparse.Namespace, dirs: list[str], docs: Path) -> dict[str, float]:
    """Fig. 4 to the behaviour analysis into ``docs``; the seconds each took."""
    ev = (["--scheduler", args.scheduler] if args.scheduler else []) + (
        ["--workers", str(args.workers)] if args.workers else []
    )
    #: robustness and behaviour: the same trials (Fig. 5's test)
    robust = [
        "--trials",
        str(args.robust_trials),
        "--cycles",
        str(args.robust_cycles),
        "--seed",
        str(args.analysis_seed),
    ]
    arenas = ["--arena-seeds", args.robust_arena_seeds] if args.robust_arena_seeds else []
    best_dir, last, mid = swap_choice(dirs)
    swap = [best_dir, "--gen", str(last), "--threshold-of", str(mid), "--trials", str(args.swap_trials)]
    #: the paper's controllers: each run's last generation's best (not the hall of fame the commands default to)
    last_best = ["--run-genome", "last-best"]
    robust += last_best
    sweep = [*dirs, *last_best, "--trials", str(args.sweep_trials), "--cycles", str(args.cycles)]
    seed = ["--seed", str(args.analysis_seed)]
    steps = {
        "plot": ["plot", *dirs, "--out", str(docs / "fig4_fitness.png")],
        "robustness": [
            "analyze",
            "robustness",
            *dirs,
            *robust,
            *arenas,
            *ev,
            "--out",
            str(docs / "fig5_robustness.png"),
        ],
        "threshold-swap": [
            "analyze",
            "threshold-swap",
            *swap,
            *seed,
            *ev,
            "--out",
            str(docs / "fig6_threshold_swap.png"),
        ],
        "threshold-sweep": [
            "analyze",
            "threshold-sweep",
            *sweep,
            *seed,
            *ev,
            "--out",
            str(docs / "fig7_threshold_sweep.png"),
        ],
        "behaviour": ["analyze", "behaviour", *dirs, *robust, "--out", str(docs / "fig8_behaviour.png")],
    }
    seconds = {}
    for name, argv in steps.items():
        t = time.perf_counter()
        _check(rover(argv), name)
        seconds[name] = time.perf_counter() - t
    return seconds


#: the analyses' JSON the page is built from (``--report-only`` needs them all)
FIGURES = ("fig4_fitness", "fig5_robustness", "fig6_threshold_swap", "fig7_threshold_sweep", "fig8_behaviour")


def _write_report(args: argparse.Namespace, command: str, dirs: list[str]) -> int:
    """docs/results.md from the runs and the figures' JSON in ``args.docs``."""
    docs = Path(args.docs)
    if args.report_only:
        missing = [d for d in dirs if not (Path(d) / "config.json").is_file()]
        missing += [str(docs / f"{f}.json") for f in FIGURES if not (docs / f"{f}.json").is_file()]
        if missing:
            print(f"reproduce: error: --report-only needs {', '.join(missing)}", file=sys.stderr)
            return 2
    notes = Path(args.notes).read_text() if args.notes else ""
    previous = None
    if args.previous:
        label, _, path = args.previous.partition("=")
        previous = (label, Path(path).read_text())
    (docs / "results.md").write_text(build_results_md(dirs, docs, command, notes, previous))
    print(f"reproduce: wrote {docs / 'results.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
