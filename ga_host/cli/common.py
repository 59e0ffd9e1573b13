"""Argument checks and loaders the ``rover`` commands share (one definition each).

Every check raises :class:`ga_host.cli.registry.UserError` (a :class:`firmware_model.errors.BadInputError`):
one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ga_host.cli.flags import arena_seed_arg, cycles_arg, flag, seed_arg, terrain_arg, trials_arg
from ga_host.cli.registry import UserError
from ga_host.ga import MAX_ARENA_SEED
from plant import TERRAIN_NAMES

if TYPE_CHECKING:  # plant.evaluate imports pymunk: only where a command runs trials
    from ga_host.genome_source import GenomeSource
    from plant.evaluate import TrialSpec


#: the largest run a command accepts (beyond these a typo, not an experiment: memory is rovers x cycles)
MAX_TRIALS = 100_000
MAX_CYCLES = 10_000_000
MAX_SEED = 2**63 - 1


def check_count(flag: str, value: int, lo: int, hi: int) -> None:
    """``lo <= value <= hi`` or one UserError line naming the flag and the range."""
    if not lo <= value <= hi:
        raise UserError(f"{flag} must be in {lo}..{hi}, got {value}")


def arena_seed(args: argparse.Namespace) -> int:
    """The checked ``--arena-seed`` (the terrains' fixed arena when absent); one UserError line when bad."""
    from plant.terrain import ARENA_SEED

    value = getattr(args, "arena_seed", None)
    if value is None:
        return ARENA_SEED
    check_count("--arena-seed", value, 0, MAX_ARENA_SEED)
    return int(value)


def add_one_trial_args(p: argparse.ArgumentParser, cycles_default: int) -> None:
    """--terrain / --arena-seed / --seed / --trial / --cycles: one trial (trial I of seed S, as in ``rover eval``)."""
    terrain_arg(p)
    arena_seed_arg(p)
    seed_arg(p, 0, "trial seed (default 0)")
    flag(p, "trial", type=int, default=0, help="trial index under the seed (default 0): trial I of 'rover eval'")
    cycles_arg(p, cycles_default, f"cycles to run (default {cycles_default})")


def add_trial_args(p: argparse.ArgumentParser, trials_default: int = 10) -> None:
    """--terrain / --arena-seed / --trials / --cycles / --seed: which trials (trial i of seed S is the same
    everywhere)."""
    terrain_arg(p)
    arena_seed_arg(p)
    trials_arg(p, trials_default, f"number of trials (default {trials_default})")
    cycles_arg(p, 3000, "sensory-motor cycles per trial (default 3000)")
    seed_arg(p, 0, "trial seed: picks start poses and noise (default 0)")


def check_run_args(args: argparse.Namespace) -> None:
    """Shared validation of --terrain / --arena-seed / --trials / --cycles / --seed (one clear line on error);
    ``args.arena_seed`` is the arena's seed afterwards (the fixed arena when the flag was absent)."""
    if args.terrain not in TERRAIN_NAMES:
        raise UserError(f"unknown terrain {args.terrain!r}; choose from {', '.join(TERRAIN_NAMES)}")
    args.arena_seed = arena_seed(args)
    check_count("--trials", args.trials, 1, MAX_TRIALS)
    check_count("--cycles", args.cycles, 1, MAX_CYCLES)
    check_count("--seed", args.seed, 0, MAX_SEED)


def trial_spec(args: argparse.Namespace) -> TrialSpec:
    """The checked trial arguments as a :class:`plant.evaluate.TrialSpec`."""
    from plant.evaluate import TrialSpec

    check_run_args(args)
    return TrialSpec(args.terrain, args.trials, args.cycles, args.seed, args.arena_seed)


def load_genome(path: str, command: str = "rover", run_genome: str | None = None) -> np.ndarray:
    """GENOME argument -> int16 Q14 genes, or a one-line error naming the problem (:func:`ga_host.genome_source.
    resolve_genome`, the one resolver). A run directory stands for its hall-of-fame best (else its last
    generation's best; ``run_genome`` may say ``LAST_BEST``); which genome that is goes to stderr
    (``command: run dir X: the hall-of-fame best (...)``)."""
    from ga_host.genome_source import HALL_OF_FAME, resolve_genome

    src = resolve_genome(path, run_genome or HALL_OF_FAME)  # GenomeError / RunDirError: one line, exit 2
    announce_genome(command, src)
    return src.genes_q14


def announce_genome(command: str, src: GenomeSource) -> None:
    """The line on stderr saying which genome a run directory stood for (nothing for a file: it is what it says)."""
    if src.run_dir:
        print(f"{command}: {src.description}", file=sys.stderr)


def load_genome_image(path: str, command: str = "rover") -> bytes:
    """GENOME|IMG argument -> the bytes a UDS download sends: an image as it is (the ECU's verification decides),
    a genome file or run directory resolved (:func:`load_genome`'s rules, said on stderr) and packed."""
    from ga_host.genome_source import run_genome_image

    image, src = run_genome_image(path)
    if src is not None:
        announce_genome(command, src)
    return image


def check_new_dir(path: str | Path, flag: str = "--out") -> Path:
    """An output directory argument, checked without creating anything: an existing writable directory, or one
    that can be created (its nearest existing ancestor is a writable directory, no file on the way)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UserError(f"{flag} {path}: exists and is not a directory")
    ancestor = p
    while not ancestor.exists():
        if ancestor.is_symlink():
            raise UserError(f"{flag} {path}: {str(ancestor)!r} is a dangling symbolic link")
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UserError(f"{flag} {path}: {str(ancestor)!r} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise UserError(f"{flag} {path}: {str(ancestor)!r} is not writable")
    return p


def check_out_file(path: str, flag: str = "--out") -> Path:
    """An output file argument: its directory exists and is writable, and it is not itself a directory."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise UserError(f"{flag} {path}: is a directory")
    if not parent.is_dir():
        raise UserError(f"{flag} {path}: no such directory {str(parent)!r}")
    if not os.access(parent, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise UserError(f"{flag} {path}: not writable")
    return p


def check_trace_file(path: str) -> None:
    """A trace file argument: a format the project reads (``bus.trace_formats``, one line why not) and an
    existing file."""
    from bus.trace_formats import trace_format

    p = Path(path)
    trace_format(p)  # TraceError: one line, exit 2
    if not p.is_file():
        raise UserError(f"{path}: no such trace file")


def trace_input(path: str) -> str:
    """A trace argument as a file python-can can read: ``-`` spools a candump log from stdin to a temporary
    ``.log`` file (removed at exit); anything else is checked by :func:`check_trace_file`."""
    if path != "-":
        check_trace_file(path)
        return path
    import atexit
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".log", prefix="rover-stdin-", delete=False) as fh:
        for line in sys.stdin:
            fh.write(line)
    atexit.register(os.unlink, fh.name)
    return fh.name


#: the help of ``--bus``: every spec form (bus/spec.py's table) and python-can's own flags
BUS_HELP = (
    "bus spec: virtual[:CH], socketcan:IFACE, socketcand://HOST:PORT/CH, INTERFACE[:CH][?KEY=VALUE&...] "
    "(python-can's interface, channel, can.Bus keyword arguments); or python-can's own flags -i/-c/--bus-kwargs "
    "(default: python-can configuration, else virtual)"
)


class _BusSpecAction(argparse.Action):
    """``--bus SPEC``: kept as given (the one parser, ``bus.spec``, checks it when the bus opens), written in its
    canonical form when it parses (``socketcand:CH?host=H&port=P`` -> ``socketcand://H:P/CH``)."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: str | None = None
    ) -> None:
        from bus.spec import BusSpecError, parse_spec

        if getattr(namespace, "_bus_parts", None):
            raise argparse.ArgumentError(self, "give either --bus SPEC or -i/-c/--bus-kwargs, not both")
        try:
            spec = parse_spec(values).to_spec()
        except BusSpecError:
            spec = values  # reported, one line, where the command opens the bus (before it creates anything)
        namespace.bus = spec
        namespace._bus_given = True


class _BusPartAction(argparse.Action):
    """``-i`` / ``-c`` / ``--bus-kwargs``: python-can's own form, folded into ``args.bus`` as one spec string
    (``bus.spec.spec_from_parts``), so every process of a command gets the same bus."""

    def __call__(
        self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: str | None = None
    ) -> None:
        from bus.spec import BusSpecError, spec_from_parts

        if getattr(namespace, "_bus_given", False):
            raise argparse.ArgumentError(self, "give either --bus SPEC or -i/-c/--bus-kwargs, not both")
        parts = dict(getattr(namespace, "_bus_parts", None) or {})
        parts[self.dest] = values
        namespace._bus_parts = parts
        try:
            namespace.bus = spec_from_parts(
                parts.get("bus_interface"), parts.get("bus_channel"), parts.get("bus_kwargs", ())
            )
        except BusSpecError as exc:
            raise argparse.ArgumentError(self, str(exc)) from exc


def bus_arg(p: argparse.ArgumentParser) -> None:
    """--bus SPEC, or python-can's ``-i INTERFACE -c CHANNEL --bus-kwargs KEY=VALUE ...``: ``args.bus`` is the
    spec string either way (None when absent: python-can's configuration, else virtual)."""
    flag(p, "bus", action=_BusSpecAction, help=BUS_HELP)
    p.add_argument(
        "-i",
        "--interface",
        dest="bus_interface",
        metavar="INTERFACE",
        action=_BusPartAction,
        help="python-can interface (as can.logger's -i)",
    )
    p.add_argument(
        "-c",
        "--channel",
        dest="bus_channel",
        metavar="CHANNEL",
        action=_BusPartAction,
        help="python-can channel (as can.logger's -c; without -i: the configured interface, else virtual)",
    )
    p.add_argument(
        "--bus-kwargs",
        metavar="KEY=VALUE",
        nargs="+",
        action=_BusPartAction,
        help="can.Bus keyword arguments, e.g. host=127.0.0.1 port=29536 for -i socketcand (as can.logger's)",
    )
