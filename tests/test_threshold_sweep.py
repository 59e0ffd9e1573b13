"""``rover analyze threshold-sweep``: each swept case is exactly the genome evaluated with that threshold."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware_model.genome import quantize, random_genes, save_file
from firmware_model.spec import THRESHOLD_GENE
from ga_host.analyses import with_threshold
from ga_host.cli.main import main
from ga_host.evaluators import InProcessEvaluator
from ga_host.threshold_sweep import threshold_sweep, threshold_sweep_table
from plant.evaluate import evaluate


def _controllers(n: int = 2) -> list[tuple[str, np.ndarray]]:
    genes = random_genes(np.random.default_rng(8), n)
    genes[:, 20] = -1.0  # drive forward, so the threshold matters
    return [(f"c{i}", g) for i, g in enumerate(genes)]


def test_each_case_is_the_genome_with_that_threshold():
    ctrl = _controllers()
    th = (0.2, 0.3, 0.6)
    res = threshold_sweep(ctrl, InProcessEvaluator(), thresholds=th, trials=3, cycles=150, seed=4, arena_seed=9)
    for i, (_, g) in enumerate(ctrl):
        direct = evaluate(quantize(np.stack([with_threshold(g, t) for t in th])), "original", 3, 150, 4, arena_seed=9)
        assert res.controllers[i].fitness == direct.mean_fitness.tolist()
        assert res.controllers[i].own_threshold == float(g[THRESHOLD_GENE])
        best = th[int(np.argmax(direct.mean_fitness))]
        assert res.controllers[i].best_threshold == best
    for j, row in enumerate(res.summary):
        f = [c.fitness[j] for c in res.controllers]
        assert row.fitness_mean == pytest.approx(np.mean(f))
        fractions = list(row.fractions.values())
        assert sum(fractions) == pytest.approx(1.0)
    md, csv = threshold_sweep_table(res)
    assert md.count("\n| 0.") == 3 and csv.count("\n") == 4


def test_thresholds_are_checked():
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        threshold_sweep(_controllers(1), InProcessEvaluator(), thresholds=(0.2, 1.5), trials=1, cycles=1)


def test_cli_writes_figure_and_tables(tmp_path: Path, capsys):
    _label, g = _controllers(1)[0]
    save_file(tmp_path / "g.json", g)
    out = tmp_path / "sweep.png"
    argv = ["analyze", "threshold-sweep", str(tmp_path / "g.json"), "--thresholds", "0.25,0.5"]
    rc = main([*argv, "--trials", "2", "--cycles", "60", "--workers", "1", "--quiet", "--json", "--out", str(out)])
    assert rc == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["thresholds"] == [0.25, 0.5] and obj["terrain"] == "original"
    assert out.stat().st_size > 0 and (tmp_path / "sweep.md").is_file() and (tmp_path / "sweep.csv").is_file()


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--thresholds", "0.2,abc"], "is not a number"),
        (["--thresholds", "0.2,1.2"], "outside [0, 1]"),
        (["--thresholds", "0.2,0.2"], "repeated"),
        (["--terrain", "moon"], "unknown terrain"),
        (["--trials", "0"], "--trials"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys, extra, needle):
    save_file(tmp_path / "g.json", _controllers(1)[0][1])
    rc = main(["analyze", "threshold-sweep", str(tmp_path / "g.json"), "--out", str(tmp_path / "s.png"), *extra])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and "Traceback" not in err
