"""The one spelling of every concept's flag (:data:`FLAGS`) and the helpers that add them to a command's parser.

A concept (an output, a trial count, a trial index, a terrain, a seed, ``--json``, ``-q``, ...) has one flag on
every command: the commands add them through :func:`flag` or the helpers below, never with their own
``add_argument``, and ``tests/test_cli_flag_names.py`` checks every parser of ``rover`` against :data:`FLAGS`.
"""

from __future__ import annotations

import argparse
from typing import Any

from ga_host.ga import MAX_ARENA_SEED
from plant import TERRAIN_NAMES

#: the one spelling of each concept's flag: dest -> (option strings, metavar). Every command adds these flags
#: through :func:`flag` (or the helpers built on it), and tests/test_cli_flag_names.py checks every parser of
#: ``rover`` against this table, so one concept cannot be spelled two ways.
FLAGS: dict[str, tuple[tuple[str, ...], str | None]] = {
    "out": (("-o", "--out"), None),  # the metavar names the kind of output (PNG, DIR, HTML, ...)
    "json": (("--json",), None),
    "quiet": (("-q", "--quiet"), None),
    "verbose": (("-v", "--verbose"), None),
    "terrain": (("--terrain",), "T"),
    "arena_seed": (("--arena-seed",), "N"),
    "seed": (("--seed",), "S"),
    "trials": (("--trials",), "N"),  # a count of trials
    "trial": (("--trial",), "I"),  # one trial's index under the seed
    "cycles": (("--cycles",), "C"),
    "workers": (("--workers",), "W"),
    "scheduler": (("--scheduler",), "ADDR"),
    "timeout": (("--timeout",), "S"),
    "firmware_impl": (("--firmware-impl",), None),
    "run_genome": (("--run-genome",), None),
    "genome": (("--genome",), "GENOME"),
    "bus": (("--bus",), "SPEC"),  # an optional genome (trace replay); a positional one is GENOME too
}
#: spellings kept beside the table's because CONTRACT.md names them: (command, flag)
FLAG_ALIASES: frozenset[tuple[str, str]] = frozenset({("rover firmware run", "--impl")})
#: the help of every genome argument
GENOME_HELP = (
    "genome file (JSON), genome image (rover genome pack) or run directory (its hall-of-fame best, else its last "
    "generation's best; stderr says which)"
)


def flag(p: argparse.ArgumentParser, concept: str, *aliases: str, **kwargs: Any) -> argparse.Action:
    """Add the flag of ``concept`` with its one spelling and metavar (:data:`FLAGS`); ``aliases`` only as
    :data:`FLAG_ALIASES` allows."""
    names, metavar = FLAGS[concept]
    if metavar is not None:
        kwargs.setdefault("metavar", metavar)
    return p.add_argument(*names, *aliases, dest=concept, **kwargs)


def genome_arg(p: argparse.ArgumentParser, help: str = GENOME_HELP) -> None:
    """The positional GENOME of a command that takes one genome (:func:`load_genome` reads it)."""
    p.add_argument("genome", metavar="GENOME", help=help)


def json_arg(p: argparse.ArgumentParser, help: str = "print one JSON object on stdout") -> None:
    """--json: one JSON object on stdout (progress and logs on stderr)."""
    flag(p, "json", action="store_true", help=help)


def verbose_arg(p: argparse.ArgumentParser, help: str) -> None:
    """-v/--verbose."""
    flag(p, "verbose", action="store_true", help=help)


def out_arg(p: argparse.ArgumentParser, metavar: str | None, help: str, **kwargs: Any) -> None:
    """-o/--out: what the command writes (``metavar`` names its kind: PNG, DIR, HTML, ...)."""
    if metavar is not None:
        kwargs["metavar"] = metavar
    flag(p, "out", help=help, **kwargs)


def seed_arg(p: argparse.ArgumentParser, default: int | None, help: str, **kwargs: Any) -> None:
    """--seed S."""
    flag(p, "seed", type=int, default=default, help=help, **kwargs)


def terrain_arg(p: argparse.ArgumentParser, default: str | None = "original", help: str | None = None) -> None:
    """--terrain T (one of the paper's three)."""
    flag(p, "terrain", default=default, help=help or f"one of {', '.join(TERRAIN_NAMES)} (default {default})")


def trials_arg(p: argparse.ArgumentParser, default: int | None, help: str) -> None:
    """--trials N: how many trials."""
    flag(p, "trials", type=int, default=default, help=help)


def cycles_arg(p: argparse.ArgumentParser, default: int | None, help: str) -> None:
    """--cycles C: sensory-motor cycles per trial."""
    flag(p, "cycles", type=int, default=default, help=help)


def workers_arg(p: argparse.ArgumentParser) -> None:
    """--workers W: local worker processes."""
    flag(p, "workers", type=int, help="local worker processes (default: all cores)")


def scheduler_arg(p: argparse.ArgumentParser) -> None:
    """--scheduler ADDR: a Dask scheduler, checked as the arguments are parsed (one line naming the flag, exit 2,
    before anything is created)."""
    flag(
        p,
        "scheduler",
        type=_scheduler_address,
        help="Dask scheduler address [tcp://]HOST:PORT (e.g. tcp://127.0.0.1:8786); checked, then connected to, "
        "before anything is written",
    )


def _scheduler_address(text: str) -> str:
    from ga_host.evaluator_dask import SchedulerAddressError, parse_scheduler_address

    try:
        return parse_scheduler_address(text)
    except SchedulerAddressError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def run_genome_arg(p: argparse.ArgumentParser) -> None:
    """--run-genome hall-of-fame|last-best: which genome of a run directory (the analyses' choice)."""
    from ga_host.genome_source import HALL_OF_FAME, LAST_BEST, RUN_GENOME_CHOICES

    flag(
        p,
        "run_genome",
        choices=RUN_GENOME_CHOICES,
        default=HALL_OF_FAME,
        help=f"which genome a run directory stands for: {HALL_OF_FAME} (default, as on every command: the "
        f"hall-of-fame best, else the last generation's best) or {LAST_BEST} (the last generation's best, the "
        "paper's 'best controller from the last generation of each run')",
    )


def arena_seed_arg(p: argparse.ArgumentParser, what: str = "the named terrain's fixed arena") -> None:
    """--arena-seed N: which arena of the named terrain (default: its fixed arena, ``plant.terrain.ARENA_SEED``)."""
    flag(
        p,
        "arena_seed",
        type=int,
        default=None,
        help=f"arena seed 0..{MAX_ARENA_SEED}: another layout of the named terrain (default: {what})",
    )


def quiet_arg(p: argparse.ArgumentParser, help: str = "no progress on stderr") -> None:
    """-q/--quiet: no progress on stderr (results and errors still print)."""
    flag(p, "quiet", action="store_true", help=help)


def firmware_impl_arg(p: argparse.ArgumentParser, *aliases: str) -> None:
    """--firmware-impl: which implementation the ECU's control step runs (``hil.firmware_impl.IMPLS``)."""
    from hil.firmware_impl import DEFAULT_IMPL, IMPLS

    flag(
        p,
        "firmware_impl",
        *aliases,
        choices=IMPLS,
        default=DEFAULT_IMPL,
        help=f"the ECU's firmware: {' | '.join(IMPLS)} (default {DEFAULT_IMPL}: the Python model; c: the C control "
        "step, host-built; qemu: the whole ECU in C on the emulated Cortex-M4, QEMU mps2-an386, over SLCAN, "
        "QEMU dying with this process); identical results",
    )


def timeout_arg(p: argparse.ArgumentParser, default: Any, help: str) -> None:
    """--timeout S: seconds to wait for the ECU."""
    flag(p, "timeout", type=float, default=default, help=help)
