"""The shared ending of the analysis commands (plot, robustness, threshold swap): files, then stdout."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TYPE_CHECKING

from ga_host.cli.registry import UserError, print_json

if TYPE_CHECKING:
    from ga_host.results import AnalysisResult


def finish_analysis(
    args: argparse.Namespace, res: AnalysisResult, md: str, csv: str, plot: Callable[[str], None]
) -> int:
    """Write the PNG (``plot(path)``) and the .md/.csv/.json tables beside ``args.out``, then print
    one JSON object (``--json``: the result's ``to_json()`` and the paths) or the markdown table and
    the paths written."""
    from ga_host.analyses import write_outputs

    obj = res.to_json()
    try:
        paths = write_outputs(args.out, obj, md, csv)
        plot(args.out)
    except OSError as exc:
        raise UserError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
    if args.json:
        print_json({**obj, "outputs": paths})
    else:
        print(md, end="")
        print(f"wrote {paths['png']} and its table {paths['table_md']}")
    return 0
