"""``rover report RUN_DIR... --out report.html``: one self-contained HTML page (images inlined)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ga_host.cli.common import MAX_CYCLES, MAX_SEED, announce_genome, check_count, check_out_file
from ga_host.cli.flags import cycles_arg, out_arg, quiet_arg, seed_arg
from ga_host.cli.registry import Registry, UserError


def register(reg: Registry) -> None:
    p = reg.command(
        None,
        "report",
        "one self-contained HTML page: Fig. 4, the run table, the best genome's trajectories and animation",
        _report,
    )
    p.add_argument("dirs", nargs="+", metavar="RUN_DIR", help="run directories of `rover evolve`")
    out_arg(p, "HTML", "output file (default report.html)", default="report.html")
    cycles_arg(p, 1000, "cycles of the trajectories and animation (default 1000)")
    seed_arg(p, 0, "trial seed of the trajectories (default 0)")
    quiet_arg(p)


def _report(args: argparse.Namespace) -> int:
    from firmware_model.genome import GenomeError
    from ga_host.genome_source import run_dir_genome
    from ga_host.halloffame import HallOfFame
    from ga_host.html_report import build_report
    from ga_host.progress import WorkProgress
    from ga_host.rundir import RunDir, RunDirError, atomic_write_text

    check_count("--cycles", args.cycles, 1, MAX_CYCLES)
    check_count("--seed", args.seed, 0, MAX_SEED)
    check_out_file(args.out)
    for d in args.dirs:
        try:
            RunDir(d).read_config()
            HallOfFame.read(d)  # validated before any work: a damaged one is one line, exit 2
        except RunDirError as exc:
            raise UserError(str(exc)) from exc
    announce_genome("rover report", run_dir_genome(args.dirs[0]))  # the pictures' genome: one line if there is none
    bar = WorkProgress("rover report", 5, "steps", quiet=args.quiet)
    names: list[str] = []

    def step(name: str) -> None:
        if names:
            bar.add(1)
        names.append(name)

    try:
        page = build_report(args.dirs, args.cycles, args.seed, step)
        bar.add(1)  # the last step done
    except (RunDirError, GenomeError, ValueError) as exc:
        raise UserError(str(exc)) from exc
    finally:
        bar.close()
    out = Path(args.out)
    try:
        if out.exists() and not out.is_file():  # /dev/stdout, a pipe: written as it is
            out.write_text(page, encoding="utf-8")
        else:  # stopped at any point: the old file or the whole new page (ASCII: non-ASCII as character refs)
            atomic_write_text(out, page.encode("ascii", "xmlcharrefreplace").decode("ascii"))
    except OSError as exc:
        raise UserError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
    print(f"wrote {args.out}: {len(page) // 1024} KiB, {', '.join(names)}", file=sys.stderr)
    return 0
