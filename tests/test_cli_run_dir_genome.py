"""A run directory as a genome, the same way on every command (issue 24, point 3): one resolver
(``ga_host.genome_source``), the hall-of-fame best (else the last generation's best), said on stderr; an empty
directory, one without ``config.json`` and a run without a genome are one line, exit 2, nothing written.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest
from support import GOOD

from bus.isotp_link import UdsEcuEndpoint
from firmware_model import genome
from firmware_model.ecu import Ecu, Flash
from firmware_model.uds_server import UdsServer
from ga_host.cli.main import main
from ga_host.evaluators import InProcessEvaluator
from ga_host.evolution import evolve
from ga_host.ga import GAParams
from ga_host.halloffame import HOF_FILE, HOF_GENOME
from ga_host.rundir import RunDir

#: a small run whose hall of fame is not its last generation's best
P = GAParams(population=4, offspring=2, generations=3, trials=1, cycles=30, seed=2)


@pytest.fixture(scope="module")
def dirs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A run, the same run without its hall of fame, an empty directory, one without config.json, and a run
    directory with its config but no genome yet."""
    d = tmp_path_factory.mktemp("rundirs")
    run = d / "run"
    evolve(RunDir(run), P, InProcessEvaluator())
    old = d / "old_run"
    shutil.copytree(run, old)
    (old / HOF_FILE).unlink()
    (old / HOF_GENOME).unlink()
    (d / "empty").mkdir()
    (d / "noconf").mkdir()
    (d / "noconf" / "notes.txt").write_text("not a run\n")
    (d / "nogenome").mkdir()
    shutil.copy(run / "config.json", d / "nogenome" / "config.json")
    return {"run": run, "old": old, "empty": d / "empty", "noconf": d / "noconf", "nogenome": d / "nogenome"}


def _hof_q14(run: Path) -> np.ndarray:
    return genome.quantize(genome.load_file(run / HOF_GENOME))


def test_the_hall_of_fame_differs_from_the_last_best_here(dirs: dict[str, Path]) -> None:
    """Sanity: the fixture's run is one where the two choices are different genomes (else the tests below could
    not tell them apart)."""
    run = RunDir(dirs["run"])
    last = genome.quantize(run.load_best_genome(run.last_generation()))
    assert not np.array_equal(_hof_q14(dirs["run"]), last)


def test_one_resolver_hall_of_fame_then_last_best(dirs: dict[str, Path]) -> None:
    from ga_host.genome_source import LAST_BEST, resolve_genome

    run = dirs["run"]
    src = resolve_genome(run)
    np.testing.assert_array_equal(src.genes_q14, _hof_q14(run))
    assert src.run_dir and "the hall-of-fame best" in src.description and HOF_FILE in src.description
    last = resolve_genome(run, LAST_BEST)
    gen = RunDir(run).last_generation()
    np.testing.assert_array_equal(last.genes_q14, genome.quantize(RunDir(run).load_best_genome(gen)))
    assert f"the last generation's best (generation {gen}" in last.description and last.label == f"run@{gen}"
    old = resolve_genome(dirs["old"])  # a run from before the hall of fame: its last best, and it says why
    assert "the last generation's best" in old.description and "no hall of fame" in old.description


@pytest.fixture
def ecu_bus() -> Iterator[tuple[Ecu, str]]:
    bus = can.Bus(interface="virtual", channel="rundir-upload", receive_own_messages=False)
    ecu = Ecu(Flash(active_image=GOOD))
    endpoint = UdsEcuEndpoint(bus, UdsServer(ecu)).start()
    try:
        yield ecu, "virtual:rundir-upload"
    finally:
        endpoint.stop()
        bus.shutdown()


SWEEP = ["analyze", "threshold-sweep", "GENOME", "--thresholds", "0.3", "--trials", "1", "--cycles", "10"]
ROBUST = ["analyze", "robustness", "GENOME", "--terrains", "original", "--arena-seeds", "2011", "--trials", "1"]
#: every command that takes a genome: (name, argv with GENOME for the genome and OUT for an output path)
COMMANDS: list[tuple[str, list[str]]] = [
    ("eval", ["eval", "GENOME", "--trials", "1", "--cycles", "20", "-q", "--json"]),
    ("hil", ["hil", "GENOME", "--bus", "virtual:rundir-hil", "--trials", "1", "--cycles", "10", "-q", "--json"]),
    ("genome pack", ["genome", "pack", "GENOME", "-o", "OUT.img"]),
    ("firmware export", ["firmware", "export", "GENOME", "-o", "OUT"]),
    ("render", ["render", "GENOME", "--cycles", "20", "-o", "OUT.png"]),
    ("animate", ["animate", "GENOME", "--cycles", "10", "--every", "5", "--size", "128", "-o", "OUT.gif", "-q"]),
    ("analyze behaviour", ["analyze", "behaviour", "GENOME", "--trials", "1", "--cycles", "20", "-o", "OUT.png", "-q"]),
    ("analyze threshold-sweep", [*SWEEP, "--workers", "1", "-o", "OUT.png", "-q"]),
    ("analyze robustness", [*ROBUST, "--cycles", "10", "--workers", "1", "-o", "OUT.png", "-q"]),
]


def _argv(template: list[str], genome_arg: str, out: Path) -> list[str]:
    return [genome_arg if a == "GENOME" else a.replace("OUT", str(out)) for a in template]


@pytest.mark.parametrize("name, template", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_every_genome_command_takes_a_run_dir_as_its_hall_of_fame_best(
    name: str, template: list[str], dirs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The run directory and its hall-of-fame genome file give the same result; stderr names the genome taken."""
    run = dirs["run"]
    assert main(_argv(template, str(run), tmp_path / "a")) == 0
    cap = capsys.readouterr()
    said = [ln for ln in cap.err.splitlines() if "run dir" in ln]
    assert len(said) == 1 and f"run dir {run}: the hall-of-fame best ({HOF_FILE}: generation" in said[0], cap.err
    assert main(_argv(template, str(run / HOF_GENOME), tmp_path / "b")) == 0
    cap_file = capsys.readouterr()
    assert "run dir" not in cap_file.err
    if "--json" in template:  # the same trials: the same numbers
        a, b = json.loads(cap.out), json.loads(cap_file.out)
        assert a["fitness"] == b["fitness"] and a["trials"] == b["trials"]
    else:
        outs_a = sorted(tmp_path.glob("a*"))
        assert outs_a, f"{name} wrote nothing"
        for pa in outs_a:
            pb = tmp_path / ("b" + pa.name[1:])
            if pa.is_dir():
                for fa in sorted(pa.rglob("*")):
                    if fa.is_file():
                        assert fa.read_bytes() == (pb / fa.relative_to(pa)).read_bytes(), fa
            elif name.startswith("analyze"):  # the figures and tables carry the label: the numbers must agree
                if pa.suffix == ".json":
                    label_a, label_b = "run@hof", Path(HOF_GENOME).stem
                    assert pa.read_text().replace(label_a, label_b) == pb.read_text(), pa
            else:
                assert pa.read_bytes() == pb.read_bytes(), pa


def test_upload_takes_a_run_dir_and_downloads_its_hall_of_fame_best(
    dirs: dict[str, Path], ecu_bus: tuple[Ecu, str], capsys: pytest.CaptureFixture[str]
) -> None:
    ecu, spec = ecu_bus
    assert main(["upload", str(dirs["run"]), "--bus", spec]) == 0
    assert "the hall-of-fame best" in capsys.readouterr().err
    assert ecu.flash.active_image == genome.pack(_hof_q14(dirs["run"]))


def test_the_analyses_last_best_is_a_named_choice(dirs: dict[str, Path], tmp_path: Path, capsys) -> None:
    argv = ["analyze", "behaviour", str(dirs["run"]), "--trials", "1", "--cycles", "20", "-q", "--json"]
    assert main([*argv, "-o", str(tmp_path / "h.png")]) == 0
    hof = json.loads(capsys.readouterr().out)
    assert main([*argv, "-o", str(tmp_path / "l.png"), "--run-genome", "last-best"]) == 0
    cap = capsys.readouterr()
    last = json.loads(cap.out)
    gen = RunDir(dirs["run"]).last_generation()
    assert "the last generation's best" in cap.err
    assert [c["label"] for c in hof["controllers"]] == ["run@hof"]
    assert [c["label"] for c in last["controllers"]] == [f"run@{gen}"]


BAD = {
    "empty": "not a usable run directory: an empty directory",
    "noconf": "not a usable run directory: not a run directory (no config.json",
    "nogenome": "not a usable run directory: no genome yet",
}
UPLOAD = ("upload", ["upload", "GENOME", "--bus", "virtual:rundir-none", "--timeout", "0.2"])
TRACE_REPLAY = ("trace replay", ["trace", "replay", "TRACE", "--genome", "GENOME"])


@pytest.mark.parametrize("kind", sorted(BAD))
@pytest.mark.parametrize(
    "name, template", [*COMMANDS, UPLOAD, TRACE_REPLAY], ids=lambda v: v if isinstance(v, str) else ""
)
def test_a_dir_that_is_no_usable_run_is_one_line_and_writes_nothing(
    name: str, template: list[str], kind: str, dirs: dict[str, Path], tmp_path: Path, capsys
) -> None:
    trace = tmp_path / "t.log"
    trace.write_text("(1.000000) can0 110#0000000000000000\n")
    argv = [str(trace) if a == "TRACE" else a for a in _argv(template, str(dirs[kind]), tmp_path / "out")]
    before = set(tmp_path.iterdir())
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and f"{dirs[kind]}: {BAD[kind]}" in lines[0], lines
    assert set(tmp_path.iterdir()) == before, f"{name} left {sorted(set(tmp_path.iterdir()) - before)}"


def test_a_damaged_hall_of_fame_is_one_line_not_a_silent_fallback(
    dirs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    shutil.copytree(dirs["run"], run)
    (run / HOF_FILE).write_text('{"best": 1}')
    assert main(["eval", str(run), "--trials", "1", "--cycles", "5", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and HOF_FILE in err[0]


def test_report_says_which_genome_its_pictures_show(
    dirs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.html"
    assert main(["report", str(dirs["run"]), "--cycles", "20", "-o", str(out), "-q"]) == 0
    err = capsys.readouterr().err
    assert f"rover report: run dir {dirs['run']}: the hall-of-fame best" in err
    assert "the hall-of-fame best" in out.read_text()
