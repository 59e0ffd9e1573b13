"""The arena seed is carried through the whole tool: the fast path, the JSON, the evaluators, the commands, the
robustness analysis over several arenas (its figures, table, plot and report rows) and the threshold swap
(issue 12).

Everything here is small (a few trials of tens of cycles): the point is that the arena seed is carried and
that the figures over arenas are what the per-arena figures say, not the plant's physics.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from firmware_model.genome import quantize, random_genes, save_file
from ga_host.cli.main import main
from ga_host.evaluators import InProcessEvaluator, Job
from ga_host.robustness import ROBUSTNESS_ARENA_SEEDS, robustness, robustness_table
from plant.arena import load_terrain
from plant.evaluate import EvalResult, TrialSpec, evaluate, run_json
from plant.terrain import ARENA_SEED

FIELDS = ("fitness", "termination", "exploration", "exploration_centre", "final_pose", "cycles_run")


def _genomes(n: int, seed: int = 3) -> np.ndarray:
    return quantize(random_genes(np.random.default_rng(seed), n))


def _same(a: EvalResult, b: EvalResult) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS)


def test_the_default_arena_is_the_fixed_one_and_another_seed_is_another_arena():
    g = _genomes(2)
    fixed = evaluate(g, "original", 2, 120, 5)
    assert _same(fixed, evaluate(g, "original", 2, 120, 5, arena_seed=ARENA_SEED))
    other = evaluate(g, "original", 2, 120, 5, arena_seed=ARENA_SEED + 1)
    assert not _same(fixed, other)
    assert not np.array_equal(load_terrain("original").heights, load_terrain("original", ARENA_SEED + 1).heights)
    assert _same(other, evaluate(g, "original", 2, 120, 5, max_batch=1, arena_seed=ARENA_SEED + 1))


def test_json_carries_the_arena_and_both_exploration_figures_and_round_trips():
    g = _genomes(3)
    res = evaluate(g, "obstacles", 3, 150, 2, arena_seed=7)
    spec = TrialSpec("obstacles", 3, 150, 2, arena_seed=7)
    obj = json.loads(json.dumps(run_json(res, spec, g=1)))
    keys = list(obj)
    assert obj["arena_seed"] == 7 and keys.index("arena_seed") == keys.index("terrain") + 1
    assert obj["obstacle_squares"] == load_terrain("obstacles", 7).n_obstacle_squares
    assert obj["exploration_centre_trials"] == res.exploration_centre[1].tolist()
    assert obj["exploration_centre"] == float(res.exploration_centre[1].mean())
    back = EvalResult.from_json(obj)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(back, f)[0], getattr(res, f)[1], err_msg=f)
    both = EvalResult.concat([back, EvalResult.from_json(run_json(res, spec, g=2))])
    np.testing.assert_array_equal(both.exploration_centre, res.exploration_centre[1:])
    assert TrialSpec("original", 1, 1, 0).to_json()["arena_seed"] == ARENA_SEED


def test_evaluators_carry_the_arena_seed_of_a_job():
    g = _genomes(3)
    jobs = [Job(g, TrialSpec("rough", 2, 60, 4, arena_seed=9)), (g[:2], TrialSpec("rough", 2, 60, 4))]  # fixed arena
    got = InProcessEvaluator().evaluate_many(jobs)
    assert _same(got[0], evaluate(g, "rough", 2, 60, 4, arena_seed=9))
    assert _same(got[1], evaluate(g[:2], "rough", 2, 60, 4))
    assert _same(InProcessEvaluator().evaluate(g, TrialSpec("rough", 2, 60, 4, arena_seed=9)), got[0])


def _controllers() -> list[tuple[str, np.ndarray]]:
    from firmware_model.genome import dequantize

    return [(f"c{i}", dequantize(q)) for i, q in enumerate(_genomes(2, seed=10))]


def test_robustness_over_arenas_is_the_per_arena_figures_summarised():
    seeds = (ARENA_SEED, 5, 6)
    res = robustness(_controllers(), InProcessEvaluator(), trials=2, cycles=80, seed=3, terrains=("original",),
                     arena_seeds=seeds)  # fmt: skip
    r = res.terrains["original"]
    assert res.arena_seeds == list(seeds) and list(r.arenas) == list(seeds)
    for seed in seeds:  # every arena's figures are that arena's own evaluation
        one = evaluate(quantize(np.stack([c[1] for c in _controllers()])), "original", 2, 80, 3, arena_seed=seed)
        a = r.arenas[seed]
        assert a.fitness.mean == pytest.approx(float(one.fitness.mean(axis=1).mean()), abs=1e-15)
        assert a.controllers["c1"].exploration_centre_pct == pytest.approx(
            100 * float(one.exploration_centre[1].mean()), abs=1e-12
        )
    for i, (key, f) in enumerate(r.figures()):
        means = np.array([r.arenas[s].figures()[i][1].mean for s in seeds])
        assert f.mean == pytest.approx(means.mean(), abs=1e-12), key
        assert f.arena_std == pytest.approx(means.std(), abs=1e-12)
        assert (f.arena_min, f.arena_max) == (means.min(), means.max())
    assert r.exploration_pct.arena_std > 0  # the arenas differ: a spread to report
    assert r.default_arena == r.arenas[ARENA_SEED]
    md, table = robustness_table(res)
    assert "mean over arenas" in md and f"arena {ARENA_SEED}" in md and f"| original | {ARENA_SEED} (default) |" in md
    rows = list(csv.DictReader(io.StringIO(table)))
    assert [row["arena_seed"] for row in rows] == ["all", *map(str, seeds)]
    assert float(rows[0]["exploration_centre_pct_mean"]) == r.exploration_centre_pct.mean
    assert float(rows[2]["fitness_mean"]) == r.arenas[5].fitness.mean


def test_robustness_defaults_to_five_arenas_the_fixed_one_first():
    assert tuple(ARENA_SEED + i for i in range(5)) == ROBUSTNESS_ARENA_SEEDS
    import inspect

    assert inspect.signature(robustness).parameters["arena_seeds"].default == ROBUSTNESS_ARENA_SEEDS


def test_cli_robustness_arena_seed_is_that_one_arena_and_plot_and_report_show_the_spread(tmp_path: Path, capsys):
    gfile = tmp_path / "g.json"
    save_file(gfile, _controllers()[0][1])
    base = ["analyze", "robustness", str(gfile), "--trials", "2", "--cycles", "60", "--terrains", "original",
            "--workers", "1", "-q"]  # fmt: skip
    assert main([*base, "--arena-seed", "6", "--out", str(tmp_path / "one.png")]) == 0
    one = json.loads((tmp_path / "one.json").read_text())
    assert one["arena_seeds"] == [6] and one["terrains"]["original"]["default_arena"] is None
    assert main([*base, "--arena-seeds", f"{ARENA_SEED},6", "--out", str(tmp_path / "two.png")]) == 0
    capsys.readouterr()
    two = json.loads((tmp_path / "two.json").read_text())
    assert two["terrains"]["original"]["arenas"]["6"] == one["terrains"]["original"]["arenas"]["6"]
    assert (tmp_path / "two.png").read_bytes()[:4] == b"\x89PNG"
    from ga_host.report import comparison_table
    from ga_host.robustness_results import RobustnessResult

    data = {"final_best": [0.7], "threshold_gen50": [0.3], "gen50": [50], "final_threshold": [0.3]}
    robust = RobustnessResult.from_json(two)
    lines = comparison_table(data, robust, None).splitlines()
    row = next(line for line in lines if "robustness fitness" in line and "mean over" in line)
    r = two["terrains"]["original"]
    assert "mean over 2 arenas" in row and f"{r['fitness_mean']:.3f} (sd {r['fitness_arena_std']:.3f}" in row
    expl = next(line for line in lines if "exploration on" in line and "mean over" in line)
    assert f"centre square {r['exploration_centre_pct_mean']:.1f} %" in expl
    paper_row = next(line for line in lines if "robustness fitness" in line and "the paper's setting" in line)
    assert f"| {r['default_arena']['fitness_mean']:.3f} (sd " in paper_row  # the paper's row: its one arena


def test_cli_eval_render_animate_take_the_arena_seed(tmp_path: Path, capsys):
    gfile = tmp_path / "g.json"
    save_file(gfile, _controllers()[1][1])
    assert main(["eval", str(gfile), "--trials", "2", "--cycles", "60", "--arena-seed", "8", "-q"]) == 0
    out = capsys.readouterr().out
    res = evaluate(quantize(_controllers()[1][1])[None], "original", 2, 60, 0, arena_seed=8)
    want = f"exploration {100 * res.exploration[0].mean():.1f} % (footprint; centre "
    assert want + f"{100 * res.exploration_centre[0].mean():.1f} %)" in out
    pngs = []
    for arena in ("8", str(ARENA_SEED)):
        png = tmp_path / f"map{arena}.png"
        assert main(["render", str(gfile), "--cycles", "20", "--arena-seed", arena, "--out", str(png)]) == 0
        assert f"(arena {arena})" in capsys.readouterr().err
        pngs.append(png.read_bytes())
    assert pngs[0] != pngs[1]  # another arena drawn
    gif = tmp_path / "a.gif"
    assert main(["animate", str(gfile), "--cycles", "10", "--every", "5", "--arena-seed", "8", "--out", str(gif)]) == 0
    assert "(arena 8)" in capsys.readouterr().err and gif.read_bytes()[:3] == b"GIF"


def test_evolve_and_threshold_swap_use_the_runs_arena(tmp_path: Path, capsys):
    run = tmp_path / "run"
    argv = ["evolve", "--out", str(run), "--generations", "2", "--population", "5", "--offspring", "5",
            "--trials", "1", "--cycles", "40", "--arena-seed", "9", "--workers", "1", "--progress", "none"]  # fmt: skip
    assert main(argv) == 0
    from ga_host.rundir import RunDir

    params = RunDir(run).params()
    assert params.arena_seed == 9
    row = json.loads((run / "checkpoint.json").read_text())["rows"][1]
    best = quantize(RunDir(run).load_best_genome(1))[None]
    again = evaluate(best, "original", 1, 40, int(row["trial_seed"]), arena_seed=9)
    assert float(again.mean_fitness[0]) == row["best"] > 0  # the generation ran in arena 9 ...
    fixed = evaluate(best, "original", 1, 40, int(row["trial_seed"]))
    assert not _same(fixed, again)  # ... not in the fixed arena
    out = tmp_path / "swap.png"
    swap = ["analyze", "threshold-swap", str(run), "--gen", "1", "--threshold-of", "0", "--trials", "2",
            "--workers", "1", "-q", "--out", str(out)]  # fmt: skip
    assert main(swap) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert res["arena_seed"] == 9 and all("exploration_centre_pct" in c for c in res["cases"])
    assert "exploration_centre_pct" in out.with_suffix(".csv").read_text().splitlines()[0]
    assert main([*swap[:-2], "--arena-seed", str(ARENA_SEED), "--out", str(out)]) == 0
    assert json.loads(out.with_suffix(".json").read_text())["arena_seed"] == ARENA_SEED
    capsys.readouterr()
