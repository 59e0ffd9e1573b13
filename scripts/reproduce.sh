#!/usr/bin/env bash
# Regenerate docs/results.md and its figures from real runs: the paper's experiment at full scale
# (10 runs x 100 generations x 100 individuals x 10 trials x 3000 cycles, then robustness 100 x 10,000
# cycles on three terrains, then the threshold swap). Safe to re-run after an interruption: finished
# runs are kept, unfinished ones resume from their checkpoints. Extra arguments go to
# `python -m ga_host.cli.reproduce` (e.g. --runs 2 --generations 5 --trials 2 --cycles 200 for a smoke run).
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
exec "$PY" -m ga_host.cli.reproduce "$@"
