"""Progress on stderr: one line per step off a terminal, nothing with --quiet, never on stdout."""

from __future__ import annotations

import io
import json

import pytest

from ga_host.cli.main import main
from ga_host.progress import WorkProgress


def test_work_progress_lines_are_tenths_and_end_at_100() -> None:
    s = io.StringIO()
    p = WorkProgress("job", 1000, "units", stream=s)
    for _ in range(100):
        p.add(10)
    p.close()
    p.close()  # idempotent
    lines = s.getvalue().splitlines()
    assert [ln.split()[1] for ln in lines] == [str(k) for k in range(10, 101, 10)]
    odd = io.StringIO()  # a total that is no multiple of 10, one unit at a time: each tenth once (not 9 % then 10 %)
    p = WorkProgress("frames", 141, "frames", stream=odd)
    for _ in range(141):
        p.add(1)
    assert [ln.split()[1] for ln in odd.getvalue().splitlines()] == [str(k) for k in range(10, 101, 10)]
    q = io.StringIO()
    p = WorkProgress("job", 10, "units", quiet=True, stream=q)
    p.add(10)
    p.close()
    assert q.getvalue() == ""


@pytest.fixture(scope="module")
def genome_file(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("progress") / "g.json"
    assert main(["genome", "random", "--seed", "2", "--out", str(path)]) == 0
    return str(path)


@pytest.mark.parametrize(
    "argv",
    [
        ["eval", "{g}", "--trials", "2", "--cycles", "300"],
        ["hil", "{g}", "--bus", "virtual:progress", "--trials", "2", "--cycles", "40"],
        ["analyze", "robustness", "{g}", "--trials", "2", "--cycles", "40", "--workers", "1", "--out", "{d}/r.png"],
    ],
)
def test_long_commands_report_progress_and_quiet_silences_it(argv, genome_file, tmp_path, capsys) -> None:
    args = [a.replace("{g}", genome_file).replace("{d}", str(tmp_path)) for a in argv]
    assert main([*args, "--json"]) == 0
    out, err = capsys.readouterr()
    json.loads(out)  # stdout holds the one JSON object only
    assert "100 %" in err
    assert main([*args, "--json", "--quiet"]) == 0
    out, err = capsys.readouterr()
    json.loads(out)
    assert "%" not in err
