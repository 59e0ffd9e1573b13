"""``rover plot``: Fig. 4, max and mean fitness and the threshold by generation of one or several runs."""

from __future__ import annotations

import argparse

from ga_host.cli.flags import json_arg, out_arg
from ga_host.cli.outputs import finish_analysis
from ga_host.cli.registry import Registry, UserError


def register(reg: Registry) -> None:
    p = reg.command(
        None, "plot", "Fig. 4: max/mean fitness and threshold by generation (several runs: mean + band)", run_plot
    )
    p.add_argument("dirs", nargs="+", metavar="DIR", help="run directories of `rover evolve`")
    out_arg(p, "PNG", "figure (default fitness.png); the table goes beside it as .md/.csv/.json", default="fitness.png")
    p.add_argument("--title", help="figure title")
    json_arg(p, "print the averaged curves as one JSON object")
    p.add_argument(
        "--allow-mixed",
        action="store_true",
        help="average runs that differ in population, offspring, mutation, trials, cycles, terrain, arena or "
        "generations done (refused by default); says on stderr what was mixed and cut to the shortest run",
    )


def run_plot(args: argparse.Namespace) -> int:
    import sys

    from ga_host.analyses import curves_table, runs_curves
    from ga_host.cli.common import check_out_file
    from ga_host.plots import plot_curves
    from ga_host.rundir import RunDirError

    check_out_file(args.out)
    try:
        res = runs_curves(args.dirs, allow_mixed=args.allow_mixed)
    except (RunDirError, ValueError) as exc:
        hint = " (--allow-mixed averages them anyway)" if str(exc).startswith("runs unlike") else ""
        raise UserError(f"{exc}{hint}") from exc
    for what in res.mixed:
        print(f"rover plot: --allow-mixed: {what}", file=sys.stderr)
    md, csv = curves_table(res)
    return finish_analysis(args, res, md, csv, lambda out: plot_curves(res, out, args.title))
