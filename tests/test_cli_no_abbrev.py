"""No prefix matching of long flags anywhere (issue 24, point 1): an abbreviation is a usage error, never
another flag's meaning (``rover eval g.json --trial 3`` once ran 3 *trials*)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from ga_host.cli.main import build_parser, main
from ga_host.cli.reproduce import _parser as reproduce_parser


def _all_parsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    found = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found.extend(_all_parsers(sub))
    return found


def test_every_parser_refuses_abbreviations() -> None:
    parsers = [*_all_parsers(build_parser()), reproduce_parser()]
    assert len(parsers) > 30  # every command and group, not only the top level
    assert [p.prog for p in parsers if p.allow_abbrev] == []


@pytest.mark.parametrize(
    "argv",
    [
        ["eval", "GENOME", "--trial", "3"],  # --trials
        ["eval", "GENOME", "--cyc", "10"],  # --cycles
        ["render", "GENOME", "--terr", "rough", "--out", "x.png"],  # --terrain
    ],
)
def test_an_abbreviated_flag_is_one_usage_line_exit_2(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [str(tmp_path / "g.json") if a == "GENOME" else a for a in argv]  # refused before any file is read
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unrecognized arguments" in err[0] and argv[2] in err[0]
