"""Argument checks and loaders the ``rover`` commands share (one definition each).

Every check raises :class:`ga_host.cli.registry.UserError` (a :class:`firmware_model.errors.BadInputError`):
one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ga_host.cli.registry import UserError
from plant import TERRAIN_NAMES

if TYPE_CHECKING:  # plant.evaluate imports pymunk: only where a command runs trials
    from plant.evaluate import TrialSpec


def add_trial_args(p: argparse.ArgumentParser, trials_default: int = 10) -> None:
    """--terrain / --trials / --cycles / --seed: which trials (trial i of seed S is the same everywhere)."""
    p.add_argument("--terrain", default="original", help=f"one of {', '.join(TERRAIN_NAMES)} (default original)")
    p.add_argument("--trials", type=int, default=trials_default, help=f"number of trials (default {trials_default})")
    p.add_argument("--cycles", type=int, default=3000, help="sensory-motor cycles per trial (default 3000)")
    p.add_argument("--seed", type=int, default=0, help="trial seed: picks start poses and noise (default 0)")


def check_run_args(args: argparse.Namespace) -> None:
    """Shared validation of --terrain / --trials / --cycles / --seed (one clear line on error)."""
    if args.terrain not in TERRAIN_NAMES:
        raise UserError(f"unknown terrain {args.terrain!r}; choose from {', '.join(TERRAIN_NAMES)}")
    if args.trials < 1:
        raise UserError(f"--trials must be >= 1, got {args.trials}")
    if args.cycles < 1:
        raise UserError(f"--cycles must be >= 1, got {args.cycles}")
    if args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")


def trial_spec(args: argparse.Namespace) -> TrialSpec:
    """The checked trial arguments as a :class:`plant.evaluate.TrialSpec`."""
    from plant.evaluate import TrialSpec

    check_run_args(args)
    return TrialSpec(args.terrain, args.trials, args.cycles, args.seed)


def load_genome(path: str) -> np.ndarray:
    """GENOME argument -> int16 Q14 genes, or a UserError naming the problem."""
    from firmware_model.genome import GenomeError, load_any_q14

    try:
        return load_any_q14(path)
    except GenomeError as exc:
        raise UserError(f"{path}: {exc}") from exc


def check_trace_file(path: str) -> None:
    """A trace file argument: a supported extension and an existing file."""
    from bus.trace import TRACE_SUFFIXES

    p = Path(path)
    if p.suffix.lower() not in TRACE_SUFFIXES:
        raise UserError(f"{path}: unsupported trace extension (use {', '.join(TRACE_SUFFIXES)})")
    if not p.is_file():
        raise UserError(f"{path}: no such trace file")


def bus_arg(p: argparse.ArgumentParser) -> None:
    """--bus SPEC (python-can's configuration, else virtual, when absent)."""
    p.add_argument(
        "--bus",
        help="bus spec: virtual[:CH], socketcan:IFACE, socketcand://HOST:PORT/CH, IFACE:CH "
        "(default: python-can configuration, else virtual)",
    )
