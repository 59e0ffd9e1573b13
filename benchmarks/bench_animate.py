"""``rover animate`` before and after: the whole command, old code and new, in fresh processes, interleaved.

The baseline is a checkout of the old code: ``--baseline DIR``, or by default a temporary ``git worktree`` of
``--baseline-rev`` (default: where this branch left ``main``, ``git merge-base HEAD main``), removed afterwards.
Each round runs, one after the other: the baseline's ``rover animate`` (its defaults), this checkout's at its
defaults, and this checkout's at the baseline's frame (``--size 288 --dpi 64``); after one untimed warm-up
each (numba's on-disk cache, the font cache). Every process gets ``PYTHONPATH`` = its checkout. Printed: the
medians of wall time and of the child's CPU time (user + sys: less hostage to a loaded box than the wall
clock), the ratios baseline / new (> 1 = faster) and the load average before and after.

    nice -n 19 .venv/bin/python benchmarks/bench_animate.py [--repeats 3] [--cycles 700] [--genome G]

Exit codes: 0 done; 1 a run failed; 2 bad arguments.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OLD_FRAME = ["--size", "288", "--dpi", "64"]  #: the baseline's fixed frame: 4.5 in at 64 dpi


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True, text=True).stdout.strip()


def _run(tree: Path, argv: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) of one ``rover`` process of ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "ga_host.cli.main", *argv], cwd=tree, env=env, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise RuntimeError(f"{tree}: rover {' '.join(argv)} exited {r.returncode}: {r.stderr.decode()[-400:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} CPUs"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], allow_abbrev=False)
    ap.add_argument("--baseline", type=Path, help="a checkout of the old code (default: a worktree of the rev)")
    ap.add_argument("--baseline-rev", default=None, help="the old code's commit (default: merge-base HEAD main)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cycles", type=int, default=700, help="the README's animate command: 700")
    ap.add_argument("--trial", type=int, default=5)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--genome", type=Path, default=ROOT / "docs" / "runs" / "seed_01", help="genome or run dir")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.cycles < 1 or not args.genome.exists():
        print("bench_animate: --repeats and --cycles must be >= 1 and --genome must exist", file=sys.stderr)
        return 2
    made = None
    if args.baseline is None:
        rev = args.baseline_rev or _git("merge-base", "HEAD", "main")
        made = Path(tempfile.mkdtemp(prefix="bench-animate-base-")) / "tree"
        _git("worktree", "add", "--detach", str(made), rev)
        args.baseline = made
        print(f"baseline: {rev[:10]} in a temporary worktree", file=sys.stderr)
    elif not (args.baseline / "ga_host" / "animation.py").is_file():
        print(f"bench_animate: {args.baseline}: not a rover-hil checkout", file=sys.stderr)
        return 2
    out = Path(tempfile.mkdtemp(prefix="bench-animate-"))
    common = ["animate", str(args.genome.resolve()), "--trial", str(args.trial), "--cycles", str(args.cycles)]
    common += ["--every", str(args.every)]
    cases = {
        "baseline (its default, 288 px)": (args.baseline, [*common, "--out", str(out / "old.gif")]),
        "new, default frame": (ROOT, [*common, "--out", str(out / "new.gif"), "--quiet"]),
        "new, the baseline's frame": (ROOT, [*common, *OLD_FRAME, "--out", str(out / "new288.gif"), "--quiet"]),
    }
    print(f"before: {_load()}")
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in cases}
    try:
        for tree, case_argv in cases.values():  # warm-up: numba's cache, matplotlib's font cache
            _run(tree, case_argv)
        for r in range(args.repeats):
            for name, (tree, case_argv) in cases.items():
                times[name].append(_run(tree, case_argv))
                wall, cpu = times[name][-1]
                print(f"  round {r + 1}: {name}: {wall:.2f} s wall, {cpu:.2f} s CPU", file=sys.stderr, flush=True)
    except RuntimeError as exc:
        print(f"bench_animate: {exc}", file=sys.stderr)
        return 1
    finally:
        if made is not None:
            _git("worktree", "remove", "--force", str(made))
            shutil.rmtree(made.parent, ignore_errors=True)
    from PIL import Image

    med = {name: (statistics.median(w for w, _ in t), statistics.median(c for _, c in t)) for name, t in times.items()}
    base_wall, base_cpu = med["baseline (its default, 288 px)"]
    gifs = dict(zip(cases, ("old.gif", "new.gif", "new288.gif"), strict=True))
    print(f"rover {' '.join(common)} (median of {args.repeats})")
    for name, (wall, cpu) in med.items():
        with Image.open(out / gifs[name]) as im:
            what = f"{im.n_frames} frames {im.size[0]}x{im.size[1]} px, {(out / gifs[name]).stat().st_size} B"
        ratio = "" if wall == base_wall else f"  speed-up x{base_wall / wall:.2f} wall, x{base_cpu / cpu:.2f} CPU"
        print(f"  {name:32s} {wall:7.2f} s wall {cpu:7.2f} s CPU  ({what}){ratio}")
    print(f"after: {_load()}")
    shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
