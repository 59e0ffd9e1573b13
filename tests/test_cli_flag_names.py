"""One concept, one flag, on every command (issue 24, point 1): every parser of ``rover`` against the table of
``ga_host/cli/flags.py`` (``FLAGS``: concept -> option strings and metavar).

A command that spells a concept its own way (``--impl`` beside ``--firmware-impl``, ``--output`` beside
``--out``, ``--trials`` without its metavar, a trial index called ``--trials``) fails here, with the commands
named.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from collections.abc import Iterator

import pytest

from ga_host.cli.flags import FLAG_ALIASES, FLAGS
from ga_host.cli.main import build_parser

#: other spellings of the table's concepts that no command may use (beside FLAG_ALIASES)
SYNONYMS: dict[str, tuple[str, ...]] = {
    "out": ("--output", "--out-file", "--outdir", "--output-dir", "--dest"),
    "json": ("--as-json", "--format", "--output-format"),
    "quiet": ("--silent", "--no-progress"),
    "verbose": ("--verbosity", "--debug"),
    "terrain": ("--arena", "--world", "--map"),
    "arena_seed": ("--arena-id", "--layout-seed"),
    "seed": ("--random-seed", "--rng-seed", "--trial-seed"),
    "trials": ("--n-trials", "--num-trials", "--ntrials", "--trial-count", "-n"),
    "trial": ("--trial-index", "--index"),
    "cycles": ("--cycle", "--n-cycles", "--steps"),
    "workers": ("--jobs", "-j", "--processes"),
    "scheduler": ("--dask", "--cluster", "--address"),
    "firmware_impl": ("--impl", "--implementation", "--control-step"),
    "genome": ("--genome-file", "--image"),
    "bus": ("--bus-spec", "--can"),
}
#: flags one trailing ``s`` apart that are two concepts on purpose (the README's flag paragraph)
PLURAL_PAIRS = {("--trial", "--trials"), ("--terrain", "--terrains"), ("--arena-seed", "--arena-seeds")}


def _parsers() -> Iterator[tuple[str, argparse.ArgumentParser]]:
    def walk(p: argparse.ArgumentParser, name: str) -> Iterator[tuple[str, argparse.ArgumentParser]]:
        yield name, p
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sub_name, sub in a.choices.items():
                    yield from walk(sub, f"{name} {sub_name}")

    yield from walk(build_parser(), "rover")


def _options() -> list[tuple[str, argparse.Action]]:
    """(command, action) of every optional flag of every parser (not --help, not the subcommand choosers)."""
    return [
        (name, a)
        for name, p in _parsers()
        for a in p._actions
        if a.option_strings and not isinstance(a, (argparse._HelpAction, argparse._VersionAction))
    ]


def _spelling(command: str, action: argparse.Action) -> tuple[str, ...]:
    return tuple(s for s in action.option_strings if (command, s) not in FLAG_ALIASES)


def test_the_table_covers_the_commands() -> None:
    """Sanity: the walk reaches every command group's subcommands, and the table's concepts are used."""
    names = {name for name, _ in _parsers()}
    assert {"rover eval", "rover analyze robustness", "rover firmware run", "rover uds scan", "rover trace replay"} <= (
        names
    )
    used = {a.dest for _, a in _options()}
    assert set(FLAGS) <= used, f"concepts in FLAGS no command uses: {sorted(set(FLAGS) - used)}"


def test_every_concept_has_its_one_spelling_and_metavar_on_every_command() -> None:
    bad = []
    for command, a in _options():
        if a.dest not in FLAGS:
            continue
        names, metavar = FLAGS[a.dest]
        if _spelling(command, a) != names:
            bad.append(f"{command}: {'/'.join(a.option_strings)} for {a.dest} (the table: {'/'.join(names)})")
        if metavar is not None and a.metavar != metavar:
            bad.append(f"{command}: {'/'.join(a.option_strings)} metavar {a.metavar!r} (the table: {metavar!r})")
    assert not bad, "\n".join(bad)


def test_no_flag_means_two_things_and_no_concept_has_two_flags() -> None:
    """Across all commands: one option string -> one dest, one dest -> one spelling (aliases aside)."""
    dests_of: dict[str, set[str]] = defaultdict(set)
    spellings_of: dict[str, dict[tuple[str, ...], list[str]]] = defaultdict(lambda: defaultdict(list))
    for command, a in _options():
        for s in a.option_strings:
            dests_of[s].add(a.dest)
        spellings_of[a.dest][_spelling(command, a)].append(command)
    two_meanings = {s: sorted(d) for s, d in dests_of.items() if len(d) > 1}
    assert not two_meanings, f"one flag, several concepts: {two_meanings}"
    two_spellings = {d: dict(sp) for d, sp in spellings_of.items() if len(sp) > 1}
    assert not two_spellings, f"one concept, several spellings: {two_spellings}"


def test_no_command_uses_another_spelling_of_a_concept() -> None:
    bad = []
    for command, a in _options():
        for concept, others in SYNONYMS.items():
            for s in a.option_strings:
                kept_alias = (command, s) in FLAG_ALIASES and a.dest == concept  # beside the table's spelling
                if s in others and not kept_alias:
                    bad.append(f"{command}: {s} (dest {a.dest}) is another spelling of {'/'.join(FLAGS[concept][0])}")
    assert not bad, "\n".join(bad)


def test_flags_one_letter_apart_are_documented_pairs() -> None:
    """``--trial`` (an index) and ``--trials`` (a count) are both fine because they are in the pair table; a new
    ``--cycle`` beside ``--cycles`` is not."""
    flags = {s for _, a in _options() for s in a.option_strings if s.startswith("--")}
    pairs = {(s, s + "s") for s in flags if s + "s" in flags}
    assert pairs <= PLURAL_PAIRS, f"undocumented singular/plural flags: {sorted(pairs - PLURAL_PAIRS)}"


@pytest.mark.parametrize(
    "argv, dest, value",
    [
        (["firmware", "run", "--impl", "c"], "firmware_impl", "c"),  # CONTRACT.md's spelling, kept
        (["firmware", "run", "--firmware-impl", "c"], "firmware_impl", "c"),  # the one hil has
        (["evolve", "-o", "d", "-q"], "quiet", True),
        (["render", "g.json", "-o", "m.png", "--trial", "3"], "trial", 3),
        (["analyze", "behaviour", "d", "--run-genome", "last-best"], "run_genome", "last-best"),
    ],
)
def test_the_new_siblings_and_the_kept_alias_parse(argv: list[str], dest: str, value: object) -> None:
    assert getattr(build_parser().parse_args(argv), dest) == value
