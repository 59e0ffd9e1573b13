"""Subcommand registry for the ``rover`` CLI and the user-error convention.

Each ``ga_host/cli/cmd_*.py`` module defines ``register(reg: Registry)`` and
adds its commands with ``reg.command("trace", "decode", help=...)``: one module
per command group (``cmd_trace`` holds every ``rover trace`` subcommand) or per
top-level command (``cmd_hil``). Handlers take the parsed ``argparse.Namespace``
and return an exit code.
Every :class:`firmware_model.errors.RoverError` a handler raises becomes one line on stderr and its
family's exit code (``ga_host.cli.main``); :class:`UserError` is the CLI's own bad-input error (exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any, Protocol

from firmware_model.errors import BadInputError

Handler = Callable[[argparse.Namespace], int | None]

#: the one description of each command group
GROUP_HELPS: dict[str, str] = {
    "analyze": "the paper's analyses: robustness on three terrains (Fig. 5), threshold swap (Fig. 6), "
    "the threshold landscape (threshold-sweep), how controllers drive (behaviour)",
    "bus": "the CAN bus: socketcand broker, the packaged DBC",
    "firmware": "the ECU firmware model: footprint, and running it on a bus",
    "genome": "genome files (JSON) and firmware images (binary)",
    "plant": "the plant (world and rover) on a bus",
    "trace": "CAN traces in every python-can format: decode, statistics, replay against a fresh ECU, record",
}


def _literal(text: str) -> str:
    """``text`` as an argparse ``help=`` shows it as written: argparse %-formats a help string (``%(default)s``),
    not a description, so one plain text serves both and a ``%`` is never doubled in either."""
    return text.replace("%", "%%")


class UserError(BadInputError):
    """Bad input from the user found by the CLI itself: one clear line, exit code 2."""


class SubcommandAdder(Protocol):
    """What ``ArgumentParser.add_subparsers()`` returns, as far as the registry uses it (argparse has no public
    name for that class)."""

    def add_parser(
        self, name: str, *, help: str | None = ..., description: str | None = ...
    ) -> argparse.ArgumentParser: ...


class Registry:
    """Holds the top-level parser and lazily created command groups."""

    def __init__(self, parser: argparse.ArgumentParser) -> None:
        self._sub: SubcommandAdder = parser.add_subparsers(dest="command", metavar="COMMAND")
        self._groups: dict[str, SubcommandAdder] = {}

    def group(self, name: str, help: str) -> SubcommandAdder:
        """The subparsers of command group ``name`` (created on first use)."""
        if name not in self._groups:
            p = self._sub.add_parser(name, help=_literal(help), description=help)
            sub: SubcommandAdder = p.add_subparsers(dest="subcommand", metavar="SUBCOMMAND")
            p.set_defaults(_group_parser=p)
            self._groups[name] = sub
        return self._groups[name]

    def command(
        self,
        group: str | None,
        name: str,
        help: str,
        handler: Handler,
        group_help: str = "",
    ) -> argparse.ArgumentParser:
        """Add ``rover [GROUP] NAME``; returns its parser for the caller's arguments."""
        help_text = GROUP_HELPS.get(group or "", group_help or f"{group} commands")
        sub = self._sub if group is None else self.group(group, help_text)
        p = sub.add_parser(name, help=_literal(help), description=help)
        p.set_defaults(_handler=handler)
        return p


def print_json(obj: Any) -> None:
    """The one JSON object a ``--json`` command prints on stdout."""
    json.dump(obj, sys.stdout, indent=2, sort_keys=True)
    sys.stdout.write("\n")
    sys.stdout.flush()
