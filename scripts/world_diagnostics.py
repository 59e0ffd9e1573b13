"""Why the robustness and exploration figures are what they are: the experiments behind docs/results.md's notes.

    .venv/bin/python scripts/world_diagnostics.py docs/runs/seed_*      # ~1 min on 2 cores

1. Phantom holes: rovers at 20,000 random poses of the default `original` arena, more than 6 m from
   every hole and the border: the share whose ground rays get no return (read 0, "hole") although no
   hole is near, by body tilt. The paper's 0.4 m reach below ground level is used up by ~8 deg of
   nose-up pitch (or roll, for the side rays): on stones and cobbles the rover "sees" holes.
2. Where the 10,000-cycle trials of the runs' final bests end on the default arena (30 trials each):
   causes, hole deaths at the east/south cliffs against the interior holes, exploration of the
   trials that ran all cycles against those that ended early.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from firmware_model.genome import load_file, quantize
from plant.arena import load_terrain
from plant.evaluate import evaluate
from plant.world import BatchPlant

TILT_BINS_DEG = ((0, 3), (3, 6), (6, 9), (9, 90))


def phantom_holes(n: int = 20_000) -> None:
    """Experiment 1 (see the module docstring)."""
    terr = load_terrain("original")
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(8, 52, n), rng.uniform(8, 52, n), rng.uniform(-np.pi, np.pi, n)])
    far = np.array([min(np.hypot(x - h[0], y - h[1]) - h[2] for h in terr.holes) > 6 for x, y, _ in poses])
    plant = BatchPlant(terr, 0, np.arange(n), 10, start_poses=poses)
    no_return = plant.sense().ground == 0  # a ground count is 0 exactly when its ray got no return
    ok = far & ~plant.over_limit
    phantom = no_return[ok].any(axis=1)
    tilt = np.degrees(np.maximum(plant.pitch, np.abs(plant.roll)))[ok]
    print(f"phantom holes: {100 * phantom.mean():.1f} % of {ok.sum()} rovers away from holes see one")
    for lo, hi in TILT_BINS_DEG:
        m = (tilt >= lo) & (tilt < hi)
        print(
            f"  tilt (nose-up pitch or |roll|) {lo}-{hi} deg: {100 * m.mean():.1f} % of rovers, "
            f"{100 * phantom[m].mean():.1f} % of them see a phantom hole"
        )


def trial_ends(run_dirs: list[str], trials: int = 30, cycles: int = 10_000) -> None:
    """Experiment 2 (see the module docstring)."""
    genomes = []
    run_dirs = [d for d in run_dirs if Path(d, "genomes").is_dir()]  # (a shell glob may bring the runs' logs)
    for d in run_dirs:
        last = sorted(Path(d, "genomes").glob("best_gen_*.json"))[-1]
        genomes.append(np.asarray(load_file(last), dtype=np.float64).reshape(-1))
    r = evaluate(quantize(np.stack(genomes)), "original", trials, cycles, 1000)
    term = r.termination.ravel()
    counts = np.bincount(term, minlength=4)
    print(f"{len(run_dirs)} controllers x {trials} trials x {cycles} cycles on original (default arena):")
    print(f"  ends: timeout {counts[0]}, crash {counts[1]}, hole {counts[2]}, tipover {counts[3]}")
    pose = r.final_pose.reshape(-1, 3)[term == 2]
    cliff = (pose[:, 0] > 57) | (pose[:, 1] < 3)
    print(f"  hole deaths: {int(cliff.sum())} at the east/south cliffs, {int((~cliff).sum())} at interior holes")
    full = term == 0
    ex, fit, ran = r.exploration.ravel(), r.fitness.ravel(), r.cycles_run.ravel()
    for label, m in (("that ran all cycles", full), ("that ended early", ~full)):
        if not m.any():
            print(f"  no trials {label}")
            continue
        print(
            f"  trials {label}: {m.sum()}, exploration (footprint) {100 * ex[m].mean():.1f} %, "
            f"fitness {fit[m].mean():.3f}, mean cycles run {ran[m].mean():.0f}"
        )


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(f"usage: {sys.argv[0]} RUN_DIR [RUN_DIR ...]")
    phantom_holes()
    trial_ends(sys.argv[1:])
