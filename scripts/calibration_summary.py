"""The calibration study's table (docs/calibration.md): each candidate model's short evolutions against Fig. 4.

    .venv/bin/python scripts/calibration_summary.py STUDY_DIR [--robustness DIR]

STUDY_DIR holds one directory per arm (``baseline`` = the model before the study, then one per
candidate), each with run directories ``seed_NN`` made by ``rover evolve`` under that arm's model.
Per arm, over its seeds: the best fitness at the last generation (mean, sd, min-max), the mean of the
best over the last ten generations, the best's and the population's threshold at the last generation,
and the generation from which the population's mean threshold stays within 0.05 of its final value
(Fig. 4's "settling"). These are the calibration targets; nothing else is used to choose.

``--robustness DIR``: validation only (never used to choose): DIR/<arm>.json, the ``rover analyze
robustness --json`` output of the arm's final bests, adds the per-terrain fitness and exploration.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path

SETTLE_BAND = 0.05
#: the decision rule of docs/calibration.md: distance to Fig. 4's targets in units of TARGET_SCALE
TARGET_BEST, TARGET_THRESHOLD, TARGET_SCALE = 0.74, 0.30, 0.05
TERRAINS = ("original", "rough", "obstacles")


def _rows(run: Path) -> list[dict[str, float]]:
    with (run / "generations.csv").open() as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def settle_generation(thresholds: list[float], band: float = SETTLE_BAND) -> int:
    """First generation from which every later value stays within ``band`` of the last one."""
    final = thresholds[-1]
    g = len(thresholds) - 1
    while g > 0 and abs(thresholds[g - 1] - final) <= band:
        g -= 1
    return g


def _complete(run: Path) -> bool:
    """A run that has all the generations its config asks for (a run still going is left out)."""
    if not (run / "generations.csv").is_file() or not (run / "config.json").is_file():
        return False
    return len(_rows(run)) >= json.loads((run / "config.json").read_text())["params"]["generations"]


def arm_summary(arm_dir: Path) -> dict[str, object] | None:
    runs = sorted(p for p in arm_dir.glob("seed_*") if _complete(p))
    if not runs:
        return None
    rows = [_rows(r) for r in runs]
    n_gen = min(len(r) for r in rows)
    last = [r[n_gen - 1] for r in rows]
    best = [x["best"] for x in last]
    tail = [statistics.fmean(g["best"] for g in r[n_gen - 10 : n_gen]) for r in rows]
    return {
        "arm": arm_dir.name,
        "seeds": len(runs),
        "generations": n_gen,
        "best_last": statistics.fmean(best),
        "best_last_sd": statistics.stdev(best) if len(best) > 1 else 0.0,
        "best_last_range": (min(best), max(best)),
        "best_tail10": statistics.fmean(tail),
        "mean_last": statistics.fmean(x["mean"] for x in last),
        "best_threshold": statistics.fmean(x["best_threshold"] for x in last),
        "mean_threshold": statistics.fmean(x["mean_threshold"] for x in last),
        "score": abs(statistics.fmean(best) - TARGET_BEST) / TARGET_SCALE
        + abs(statistics.fmean(x["best_threshold"] for x in last) - TARGET_THRESHOLD) / TARGET_SCALE,
        "settle_gen": statistics.median(settle_generation([g["mean_threshold"] for g in r[:n_gen]]) for r in rows),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    p.add_argument("study", type=Path)
    p.add_argument("--robustness", type=Path, help="validation: DIR/<arm>.json from rover analyze robustness --json")
    args = p.parse_args()
    arms = sorted(d for d in args.study.iterdir() if d.is_dir() and any(d.glob("seed_*/generations.csv")))
    arms.sort(key=lambda d: (d.name != "baseline", d.name))
    head = (
        "| arm | seeds x gens | best at last gen (sd; min-max) | best, last 10 gens | mean | thr best / pop "
        "| settles by | score | beats baseline |"
    )
    print(head)
    print("|---" * (head.count("|") - 1) + "|")
    base = arm_summary(arms[0]) if arms and arms[0].name == "baseline" else None
    for d in arms:
        s = arm_summary(d)
        if s is None:
            continue
        beats = "-"
        if base is not None and d.name != "baseline":
            margin = max(float(s["best_last_sd"]), float(base["best_last_sd"]))  # type: ignore[arg-type]
            gain = float(s["best_last"]) - float(base["best_last"])  # type: ignore[arg-type]
            beats = f"{'yes' if gain > margin else 'no'} ({gain:+.3f} vs sd {margin:.3f})"
        lo, hi = s["best_last_range"]  # type: ignore[misc]
        print(
            f"| {s['arm']} | {s['seeds']} x {s['generations']} | {s['best_last']:.3f} ({s['best_last_sd']:.3f}; "
            f"{lo:.3f}-{hi:.3f}) | {s['best_tail10']:.3f} | {s['mean_last']:.3f} | "
            f"{s['best_threshold']:.3f} / {s['mean_threshold']:.3f} | gen {s['settle_gen']:.0f} | {s['score']:.2f} "
            f"| {beats} |"
        )
    if args.robustness:
        print("\nValidation (never used to choose): the arms' final bests on the default arena, Fig. 5's test\n")
        print("| arm | fitness original / rough / obstacles | exploration % original / rough / obstacles |")
        print("|---|---|---|")
        for d in arms:
            f = args.robustness / f"{d.name}.json"
            if not f.is_file():
                continue
            terrains = json.loads(f.read_text())["terrains"]
            cells = [terrains.get(t, {}).get("default_arena") or terrains.get(t) for t in TERRAINS]
            fit = " / ".join("-" if c is None else f"{c['fitness_mean']:.3f}" for c in cells)
            ex = " / ".join("-" if c is None else f"{c['exploration_pct_mean']:.1f}" for c in cells)
            print(f"| {d.name} | {fit} | {ex} |")


if __name__ == "__main__":
    main()
