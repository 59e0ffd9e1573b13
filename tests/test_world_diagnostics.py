"""scripts/world_diagnostics.py (the experiments behind docs/results.md's notes) runs and prints its figures."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from firmware_model.genome import random_genes, save_file

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "world_diagnostics.py"


def _module():
    spec = importlib.util.spec_from_file_location("world_diagnostics", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_both_experiments_print_their_figures(tmp_path: Path, capsys):
    mod = _module()
    run = tmp_path / "seed_01"
    (run / "genomes").mkdir(parents=True)
    save_file(run / "genomes" / "best_gen_000.json", random_genes(np.random.default_rng(2), 1)[0])
    (tmp_path / "seed_01.log").write_text("a log, not a run\n")
    mod.phantom_holes(n=600)
    mod.trial_ends([str(run), str(tmp_path / "seed_01.log")], trials=2, cycles=40)
    out = capsys.readouterr().out
    assert "phantom holes:" in out and out.count("tilt (nose-up pitch") == len(mod.TILT_BINS_DEG)
    assert "1 controllers x 2 trials x 40 cycles" in out and "hole deaths:" in out
