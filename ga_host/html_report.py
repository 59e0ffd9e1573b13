"""``rover report``: one self-contained HTML page of one or several runs (every image inlined as base64).

The page holds Fig. 4 (fitness and threshold by generation, with the hall of fame), the run table, the
best genome's trajectory on each of the three terrains and its animation on the first. The best genome
is what the first run directory stands for on every command (:mod:`ga_host.genome_source`): its hall-of-fame
best, or its last generation's best for a run without one. No external resource is referenced: the file opens
offline in any browser. The pictures are drawn in a scratch directory of this process (``$TMPDIR/rover-report-*``,
:mod:`firmware_model.scratch`): removed when the page is built or the command is stopped, and by the next
report after a SIGKILL.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Callable
from pathlib import Path

import numpy as np

from firmware_model.scratch import scratch_dir
from ga_host.genome_source import run_dir_genome
from ga_host.rundir import RunDir
from plant import TERRAIN_NAMES

Step = Callable[[str], None]  #: told the name of each step as it starts (progress)
REPORT_SCRATCH = "report"  #: the purpose of a report's scratch directory


def best_genome(run_dir: str) -> tuple[np.ndarray, str]:
    """(Q14 genes, what they are) of a run: what a run directory stands for on every command
    (:func:`ga_host.genome_source.run_dir_genome`: its hall of fame, else its last generation's best)."""
    src = run_dir_genome(run_dir)
    return src.genes_q14, src.description


def md_table_html(md: str) -> str:
    """A markdown pipe table (as the analyses write them) as an HTML table; other lines as paragraphs."""
    rows = [ln for ln in md.splitlines() if ln.startswith("|")]
    rest = [ln for ln in md.splitlines() if ln.strip() and not ln.startswith("|")]
    cells = [[html.escape(c.strip()) for c in r.strip("|").split("|")] for r in rows if not set(r) <= set("|-: ")]
    out = ["<table>"]
    for i, row in enumerate(cells):
        tag = "th" if i == 0 else "td"
        out.append("<tr>" + "".join(f"<{tag}>{c}</{tag}>" for c in row) + "</tr>")
    out.append("</table>")
    out += [f"<p>{html.escape(ln)}</p>" for ln in rest]
    return "\n".join(out)


def _img(path: Path, mime: str, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:{mime};base64,{data}">'


def build_report(dirs: list[str], cycles: int, seed: int, step: Step) -> str:
    """The HTML page of ``dirs`` (trajectories and animation over ``cycles`` cycles of trial 0 of ``seed``)."""
    from ga_host.analyses import curves_table, runs_curves
    from ga_host.animation import record_trial, write_animation
    from ga_host.plots import plot_curves
    from ga_host.report import run_table
    from plant.arena import load_terrain
    from plant.render import render_png, trajectory

    parts: list[str] = []
    with scratch_dir(REPORT_SCRATCH) as t:
        step("Fig. 4")
        curves = runs_curves(dirs)
        plot_curves(curves, t / "fig4.png")
        table_md, _ = run_table(dirs)
        curves_md, _ = curves_table(curves)
        genes, what = best_genome(dirs[0])
        arena = RunDir(dirs[0]).params().arena_seed  #: the arena the first run evolved in
        parts += [
            "<h2>Fitness and threshold by generation (Fig. 4)</h2>",
            _img(t / "fig4.png", "image/png", "Fig. 4"),
            md_table_html(curves_md),
            "<h2>Runs</h2>",
            md_table_html(table_md),
            f"<h2>The best genome on the three terrains</h2><p>{html.escape(what)}; trial 0 of seed {seed}, "
            f"{cycles} cycles, arena seed {arena}.</p>",
        ]
        for name in TERRAIN_NAMES:
            step(f"trajectory on {name}")
            terr = load_terrain(name, arena)
            poses, res = trajectory(genes, terr, seed, 0, cycles)
            render_png(terr, poses, res, t / f"{name}.png")
            parts.append(_img(t / f"{name}.png", "image/png", f"trajectory on {name}"))
        step("animation")
        terr = load_terrain(TERRAIN_NAMES[0], arena)
        rec = record_trial(genes, terr, seed, 0, cycles, max(1, cycles // 60))
        write_animation(terr, rec, t / "trial.gif", f"{TERRAIN_NAMES[0]}, seed {seed}, trial 0")
        parts += ["<h2>The trial moving</h2>", _img(t / "trial.gif", "image/gif", "animation")]
    title = "rover-hil report: " + ", ".join(Path(d).name for d in dirs)
    style = (
        "body{font-family:sans-serif;max-width:60em;margin:1em auto;color:#222}"
        "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;padding:2px 6px;font-size:0.9em}"
        "img{max-width:100%;display:block;margin:0.5em 0}"
    )
    return (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f"<style>{style}</style></head><body><h1>{html.escape(title)}</h1>\n" + "\n".join(parts) + "\n</body></html>\n"
    )


__all__ = ["best_genome", "build_report", "md_table_html"]
