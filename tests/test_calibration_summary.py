"""scripts/calibration_summary.py: the study's table is the runs' own figures (means over seeds, settling)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "calibration_summary.py"
COLUMNS = "generation,best,mean,std,best_threshold,mean_threshold,seconds"


def _run_dir(path: Path, bests: list[float], thresholds: list[float], generations: int) -> None:
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps({"params": {"generations": generations}}))
    rows = [f"{g},{b},{b / 2},0.1,{t},{t},5.0" for g, (b, t) in enumerate(zip(bests, thresholds, strict=True))]
    (path / "generations.csv").write_text("\n".join([COLUMNS, *rows]) + "\n")


def test_table_means_over_seeds_and_leaves_unfinished_runs_out(tmp_path: Path) -> None:
    n = 12
    thr_a = [0.6] * 4 + [0.32, 0.31, 0.30, 0.29, 0.30, 0.31, 0.30, 0.30]  # within 0.05 of 0.30 from gen 4 on
    _run_dir(tmp_path / "baseline" / "seed_01", [0.1 * g / n for g in range(n)], thr_a, n)
    _run_dir(tmp_path / "baseline" / "seed_02", [0.3] * n, [0.5] * 10 + [0.2, 0.2], n)
    _run_dir(tmp_path / "force" / "seed_01", [0.5] * 5, [0.3] * 5, n)  # still running: left out
    out = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path)], capture_output=True, text=True, check=True)
    rows = [r for r in out.stdout.splitlines() if r.startswith("| baseline")]
    assert len(rows) == 1 and "force" not in out.stdout
    best_last = (0.1 * (n - 1) / n + 0.3) / 2
    assert f"| 2 x {n} | {best_last:.3f} (" in rows[0]
    assert "| gen 7 |" in rows[0]  # the median of the settling generations 4 and 10
