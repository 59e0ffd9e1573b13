"""The reproduction pipeline at toy scale: runs -> Fig. 4/5/6 -> docs/results.md from the real data."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from ga_host.cli.reproduce import main as reproduce


def test_reproduce_toy_scale_writes_results_from_the_runs(tmp_path: Path):
    runs, docs = tmp_path / "runs", tmp_path / "docs"
    notes = tmp_path / "notes.md"
    notes.write_text("Toy scale: nothing to compare.\n")
    earlier = tmp_path / "earlier.md"  # an earlier page: its "ours" column goes beside the new one, by quantity
    quantities = [  # rows of the page before the default-arena rows; "gone" is a quantity the new table lacks
        "best fitness, final generation (mean of runs)",
        *(f"robustness fitness on `{t}` (2 x 50 cycles, mean over 2 arenas)" for t in ("original", "rough")),
        "exploration on `obstacles` (eq. 3, footprint, mean over 2 arenas)",
        "gone",
    ]
    rows = [f"| {q} | p | old{i} | within |" for i, q in enumerate(quantities)]
    earlier.write_text("# x\n\n## Ours beside the paper\n\n| quantity | paper | ours | v |\n|---|---|---|---|\n")
    earlier.write_text(earlier.read_text() + "\n".join(rows) + "\n\n## Fig. 4\n| not | this |\n")
    argv = [
        "--runs",
        "2",
        "--generations",
        "2",
        "--population",
        "10",
        "--trials",
        "2",
        "--cycles",
        "50",
        "--robust-trials",
        "2",
        "--robust-cycles",
        "50",
        "--robust-arena-seeds",
        "2011,5",
        "--swap-trials",
        "2",
        "--sweep-trials",
        "2",
        "--previous",
        f"before issue 12={earlier}",
        "--workers",
        "1",
        "--parallel-runs",
        "2",
        "--runs-dir",
        str(runs),
        "--docs",
        str(docs),
        "--notes",
        str(notes),
    ]
    assert reproduce(argv) == 0
    assert "evolve gen 1 (2/2)" in (runs / "seed_02.log").read_text()  # the two runs ran as subprocesses
    md = (docs / "results.md").read_text()
    for fig in ("fig4_fitness", "fig5_robustness", "fig6_threshold_swap", "fig7_threshold_sweep", "fig8_behaviour"):
        assert (docs / f"{fig}.png").read_bytes()[:4] == b"\x89PNG"
        assert f"]({fig}.png)" in md
    # the numbers in the page are the runs' numbers
    for seed in (1, 2):
        with open(runs / f"seed_{seed:02d}" / "generations.csv") as fh:
            last = list(csv.DictReader(fh))[-1]
        assert f"| seed_{seed:02d} | {seed} | 2 | {float(last['best']):.3f} |" in md
    rob = json.loads((docs / "fig5_robustness.json").read_text())
    assert f"{rob['terrains']['obstacles']['fitness_mean']:.3f}" in md
    assert rob["arena_seeds"] == [2011, 5] and set(rob["terrains"]["original"]["arenas"]) == {"2011", "5"}
    assert "mean over 2 arenas" in md  # the ours-vs-paper rows say which figure they use
    assert "| 0.69–0.79 |" in md and "41.8 %" in md and "Toy scale" in md
    beh = json.loads((docs / "fig8_behaviour.json").read_text())
    assert beh["analysis"] == "behaviour" and "## How the controllers drive" in md
    assert f"| seed_01@1 | {beh['controllers'][0]['ends']['survived']} |" in md
    table = md.split("## Ours beside the paper")[1].split("##")[0]
    assert "| quantity | paper | ours | before issue 12 | ours vs paper |" in table
    # the paper's rows on the paper's setting: the default arena beside the paper, the arenas' mean beside it
    fit = rob["terrains"]["original"]
    default_row = next(r for r in table.splitlines() if "robustness fitness on `original`" in r and "default" in r)
    assert "default arena 2011: the paper's setting" in default_row and "| ~0.50 |" in default_row
    assert f"| {fit['default_arena']['fitness_mean']:.3f} (sd " in default_row
    over_row = next(r for r in table.splitlines() if "robustness fitness on `original` (2 x 50 cycles, mean" in r)
    assert "| — (new layouts) |" in over_row and "of the default arena" in over_row
    # the earlier page's figures stand in the rows of the same quantity; the new rows have none
    assert all(f"| old{i} |" in table for i in range(4)) and "| old4 |" not in table and "| not |" not in table
    assert f"{fit['fitness_mean']:.3f}" in over_row and "| old1 |" in over_row
    assert "| old0 |" in next(r for r in table.splitlines() if r.startswith("| best fitness, final"))
    assert "|  |" in default_row  # no earlier figure for the default arena
    # a second invocation keeps the finished runs (no re-evolution) and rewrites the page
    before = (runs / "seed_01" / "generations.csv").read_text()
    assert reproduce(argv) == 0
    assert (runs / "seed_01" / "generations.csv").read_text() == before
    # --report-only rewrites the page from what is there, recomputing nothing; a missing figure is an error
    (docs / "results.md").unlink()
    stamp = (docs / "fig5_robustness.json").stat().st_mtime_ns
    assert reproduce([*argv, "--report-only"]) == 0
    assert "## How the controllers drive" in (docs / "results.md").read_text()
    assert (docs / "fig5_robustness.json").stat().st_mtime_ns == stamp
    (docs / "fig8_behaviour.json").unlink()
    assert reproduce([*argv, "--report-only"]) == 2


def test_swap_choice_picks_the_largest_threshold_change(tmp_path):
    """Fig. 6 goes to the run and early generation whose best's threshold differs most from the final one."""
    from ga_host.report import swap_choice
    from ga_host.rundir import RunDir

    def run(name: str, thresholds: list[float]) -> str:
        rows = [
            {
                "generation": g,
                "best": 0.5,
                "mean": 0.3,
                "std": 0.1,
                "best_threshold": t,
                "mean_threshold": t,
                "seconds": 1.0,
            }
            for g, t in enumerate(thresholds)
        ]
        d = tmp_path / name
        d.mkdir()
        RunDir(d).write_rows(rows)
        return str(d)

    flat = run("flat", [0.3] * 10)
    moving = run("moving", [0.3, 0.8, 0.9, 0.7, 0.4, 0.95, 0.25, 0.25, 0.25, 0.25])  # gen 5 is past half
    assert swap_choice([flat, moving]) == (moving, 9, 2)
    assert swap_choice([flat]) == (flat, 9, 0)
