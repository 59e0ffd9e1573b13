"""Nothing is created until the inputs are valid (issue 24, point 6): a bad ``--scheduler`` address is one line
naming the flag (exit 2) as the arguments are parsed; a scheduler where nothing listens is one line (exit 2) at
once; and neither, nor any other bad input of a command that writes, leaves a run directory or a file behind.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from ga_host.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
BAD_ADDRESSES = ["foo", "host:notaport", "tcp://127.0.0.1:99999", "tcp://127.0.0.1:0", "", "udp://h:1", "tcp://:1"]
BAD_ADDRESSES += ["tcp://[::1", "tcp://::1:8786", "127.0.0.1:-5"]


def _rover(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return int(exc.code or 0)


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _tree(d: Path) -> set[Path]:
    return set(d.rglob("*"))


@pytest.fixture
def genome_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    g = tmp_path_factory.mktemp("genome") / "g.json"
    assert main(["genome", "random", "--seed", "3", "--out", str(g)]) == 0
    return str(g)


@pytest.mark.parametrize(
    "text, canonical",
    [
        ("127.0.0.1:8786", "tcp://127.0.0.1:8786"),
        ("tcp://127.0.0.1:8786", "tcp://127.0.0.1:8786"),
        ("tcp://[::1]:8786", "tcp://[::1]:8786"),
        ("tls://sched.example:443", "tls://sched.example:443"),
        ("localhost:1", "tcp://localhost:1"),
    ],
)
def test_good_addresses_parse(text: str, canonical: str) -> None:
    from ga_host.evaluator_dask import parse_scheduler_address

    assert parse_scheduler_address(text) == canonical


@pytest.mark.parametrize("text", BAD_ADDRESSES)
def test_bad_addresses_are_refused_by_the_parser(text: str) -> None:
    from ga_host.evaluator_dask import SchedulerAddressError, parse_scheduler_address

    with pytest.raises(SchedulerAddressError):
        parse_scheduler_address(text)


def _scheduler_commands(out: Path, genome: str) -> list[list[str]]:
    """Every command with --scheduler, set to write into ``out``."""
    return [
        ["evolve", "--out", str(out / "run"), "--generations", "1", "--population", "4", "--offspring", "2"],
        ["analyze", "robustness", genome, "--trials", "1", "--cycles", "5", "--out", str(out / "r.png")],
        ["analyze", "threshold-sweep", genome, "--trials", "1", "--cycles", "5", "--out", str(out / "s.png")],
    ]


@pytest.mark.parametrize("address", BAD_ADDRESSES)
def test_a_bad_scheduler_address_is_one_line_naming_the_flag_and_creates_nothing(
    address: str, tmp_path: Path, genome_file: str, capsys: pytest.CaptureFixture[str]
) -> None:
    for argv in _scheduler_commands(tmp_path, genome_file):
        assert _rover([*argv, "--scheduler", address]) == 2, argv
        line = _one_line(capsys.readouterr().err)
        assert "--scheduler" in line and "invalid literal" not in line, line
        assert _tree(tmp_path) == set(), f"rover {' '.join(argv)} left {_tree(tmp_path)}"


def test_a_scheduler_where_nothing_listens_is_one_line_at_once_and_creates_nothing(
    refused_port: int, tmp_path: Path, genome_file: str, capsys: pytest.CaptureFixture[str]
) -> None:
    address = f"tcp://127.0.0.1:{refused_port}"
    for argv in _scheduler_commands(tmp_path, genome_file):
        assert _rover([*argv, "--scheduler", address]) == 2, argv
        assert _tree(tmp_path) == set(), f"rover {' '.join(argv)} left {_tree(tmp_path)}"
        line = _one_line(capsys.readouterr().err)
        assert f"--scheduler {address}: cannot reach a Dask scheduler: nothing listens there" in line, line


def test_evolve_force_keeps_the_old_run_when_the_scheduler_cannot_be_reached(
    refused_port: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    small = ["--generations", "1", "--population", "4", "--offspring", "2", "--trials", "1", "--cycles", "10"]
    assert main(["evolve", "--out", str(run), *small, "--workers", "1", "-q"]) == 0
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    capsys.readouterr()
    argv = ["evolve", "--out", str(run), *small, "--force", "--scheduler", f"127.0.0.1:{refused_port}", "-q"]
    assert _rover(argv) == 2
    assert "cannot reach a Dask scheduler" in _one_line(capsys.readouterr().err)
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before  # not removed, not touched


def test_a_real_process_shows_the_flag_not_a_python_error(tmp_path: Path) -> None:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "ga_host.cli.main",
            "evolve",
            "--out",
            str(tmp_path / "run"),
            "--scheduler",
            "h:notaport",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert r.returncode == 2
    line = _one_line(r.stderr)
    assert "argument --scheduler: 'h:notaport': port 'notaport' is not a number 1..65535" in line
    assert not (tmp_path / "run").exists()


def _late_bad_inputs(t: Path, genome: str, empty: str, a_file: str) -> list[list[str]]:
    """Commands that write, each with one bad input the command finds after its output's own checks."""
    evolve = ["evolve", "--generations", "1", "--population", "4", "--offspring", "2", "--trials", "1"]
    return [
        [*evolve, "--out", str(t / "new" / "run"), "--evaluator", "nosuch"],
        [*evolve, "--out", str(t / "run"), "--workers", "0"],
        [*evolve, "--out", str(t / "run"), "-q", "--progress", "bar"],
        [*evolve, "--out", str(t / "run"), "--force", "--resume"],
        [*evolve, "--out", str(Path(a_file) / "run")],
        ["plot", empty, "--out", str(t / "p.png")],
        ["report", empty, "--out", str(t / "r.html")],
        ["render", empty, "--out", str(t / "m.png")],
        ["animate", empty, "--out", str(t / "a.gif")],
        ["genome", "pack", empty, "--out", str(t / "g.img")],
        ["firmware", "export", empty, "--out", str(t / "fw")],
        ["firmware", "export", genome, "--out", str(Path(a_file) / "fw")],
        ["analyze", "behaviour", empty, "--out", str(t / "b.png")],
        ["analyze", "robustness", genome, "--workers", "0", "--out", str(t / "r.png")],
        ["analyze", "threshold-swap", empty, "--gen", "0", "--threshold-of", "0", "--out", str(t / "w.png")],
        ["hil", empty, "--bus", "virtual:inputs-first", "--trace", str(t / "t.log")],
        ["hil", genome, "--bus", "nosuchiface:0", "--trace", str(t / "t.log")],
    ]


def test_every_writing_command_checks_its_inputs_before_it_creates_anything(
    tmp_path_factory: pytest.TempPathFactory, genome_file: str, capsys: pytest.CaptureFixture[str]
) -> None:
    fixtures = tmp_path_factory.mktemp("inputs")
    (fixtures / "empty").mkdir()
    (fixtures / "a_file").write_text("a file, not a directory\n")
    out = tmp_path_factory.mktemp("out")
    failures = []
    for argv in _late_bad_inputs(out, genome_file, str(fixtures / "empty"), str(fixtures / "a_file")):
        rc = _rover(argv)
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        left = _tree(out) | (_tree(fixtures) - {fixtures / "empty", fixtures / "a_file"})
        if rc != 2 or len(lines) != 1 or left:
            failures.append(f"rover {' '.join(argv)}: rc {rc}, stderr {err!r}, left {sorted(map(str, left))}")
    assert not failures, "\n".join(failures)
