"""Entry point of ``rover``: builds the parser from every ``cmd_*`` module and dispatches."""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import platform
import sys
from typing import Any, NoReturn

from bus.mf4_support import defer as defer_mf4_support
from firmware_model.errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, RoverError, stop_on_signals
from ga_host import cli as cli_pkg
from ga_host.cli.registry import Registry

defer_mf4_support()  # python-can without asammdf until a .mf4 trace is named: 0.7 s of every start (bus.mf4_support)

#: the distributions whose versions ``rover --version`` shows (they decide the numbers and the bus)
VERSION_DISTS = ("numpy", "pymunk", "python-can", "cantools", "can-isotp", "udsoncan", "matplotlib", "tqdm")


def version_text() -> str:
    """``rover-hil X (python Y; numpy Z, ...)``: one line, read from the installed metadata."""
    from importlib import metadata

    def ver(dist: str) -> str:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"

    deps = ", ".join(f"{d} {ver(d)}" for d in VERSION_DISTS)
    return f"rover-hil {ver('rover-hil')} (python {platform.python_version()}; {deps})"


class VersionAction(argparse.Action):
    """``--version``: :func:`version_text` on stdout as one line, exit 0. argparse's own ``version`` action
    re-wraps the text to the terminal's width, which broke the list of versions mid-entry."""

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> NoReturn:
        print(version_text())
        parser.exit(0)


class RoverArgumentParser(argparse.ArgumentParser):
    """argparse with the project's conventions: a usage error is one line on stderr, exit 2; no prefix matching
    of long flags (``--trial`` is not ``--trials``), on every subcommand's parser too (they share this class)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The full ``rover`` parser, every subcommand registered (their parsers share its class)."""
    parser = RoverArgumentParser(
        prog="rover",
        description="rover-hil: evolved Mars-rover controller as flight software on a bench "
        "(fixed-point firmware, pymunk plant, CAN/UDS bus, GA host).",
    )
    parser.add_argument(
        "--version", action=VersionAction, nargs=0, help="the package's and its key dependencies' versions"
    )
    reg = Registry(parser)
    for mod in sorted(m.name for m in pkgutil.iter_modules(cli_pkg.__path__) if m.name.startswith("cmd_")):
        importlib.import_module(f"ga_host.cli.{mod}").register(reg)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``rover``; returns the process exit code.

    The one signal policy of every command (README, "Exit codes"): SIGINT and SIGTERM both stop the command
    cleanly (:func:`firmware_model.errors.stop_on_signals`: its ``finally`` blocks stop children and remove
    temporary directories), then one line on stderr and exit 130. Commands install no handlers of their own."""
    with stop_on_signals():
        try:
            return _run(argv)
        except KeyboardInterrupt as exc:  # SIGINT / SIGTERM (an Interrupted) or a KeyboardInterrupt of our own
            print(f"rover: interrupted{f' ({exc})' if str(exc) else ''}", file=sys.stderr)
            return EXIT_INTERRUPTED


def _run(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "_handler", None)
    if handler is None:
        (getattr(args, "_group_parser", None) or parser).print_help(sys.stderr)
        return EXIT_BAD_INPUT
    try:
        rc = handler(args)
    except RoverError as exc:  # every user-visible failure: one line, the family's exit code
        print(f"rover: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # stdout closed early (`rover ... | head`): stop quietly, as Unix tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
