"""``rover plot``: Fig. 4, max and mean fitness and the threshold by generation of one or several runs."""

from __future__ import annotations

import argparse

from ga_host.cli.outputs import finish_analysis
from ga_host.cli.registry import Registry, UserError


def register(reg: Registry) -> None:
    p = reg.command(
        None, "plot", "Fig. 4: max/mean fitness and threshold by generation (several runs: mean + band)", run_plot
    )
    p.add_argument("dirs", nargs="+", metavar="DIR", help="run directories of `rover evolve`")
    p.add_argument(
        "--out",
        default="fitness.png",
        metavar="PNG",
        help="figure (default fitness.png); the table goes beside it as .md/.csv/.json",
    )
    p.add_argument("--title", help="figure title")
    p.add_argument("--json", action="store_true", help="print the averaged curves as one JSON object")


def run_plot(args: argparse.Namespace) -> int:
    from ga_host.analyses import curves_table, runs_curves
    from ga_host.cli.common import check_out_file
    from ga_host.plots import plot_curves
    from ga_host.rundir import RunDirError

    check_out_file(args.out)
    try:
        res = runs_curves(args.dirs)
    except (RunDirError, ValueError) as exc:
        raise UserError(str(exc)) from exc
    md, csv = curves_table(res)
    return finish_analysis(args, res, md, csv, lambda out: plot_curves(res, out, args.title))
