"""What the ``rover`` commands say (issue 24, points 7 and 8): each message once, in words, and true.

A file named once per error; a malformed trace line shown with the form it should have (never python-can's
unpacking error); counters as ``name=N``, never a Python dict; help texts as written (``%`` once, every
analysis named, ``--version`` unwrapped); the bus a command opened named; IPv6 refused naming the right flag;
an empty trace bad input for ``stats`` as for ``replay``; one text form of the same trials for ``eval`` and
``hil``; an ETA that leaves the warm-up out (a fake clock); the report's labels; the README's smoke-run time.
"""

from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from support import rover_bus_serve

from bus.spec import BusSpecError, probe_socketcand
from firmware_model import genome
from firmware_model.spec import GENOME_MAGIC
from ga_host.cli.main import build_parser, main
from ga_host.progress import BarProgress, LogProgress

ROOT = Path(__file__).resolve().parents[1]
ROW = {"generation": 0, "best": 0.5, "mean": 0.3, "best_threshold": 0.3, "mean_threshold": 0.4}


def _err_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    errors = [ln for ln in err if ln.startswith("rover: error:")]
    assert len(errors) == 1, err
    return errors[0]


# -- a file named once ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bad_genomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad_genomes")
    files = {
        "not_json": ("genome.csv", b"a,b\n1,2\n"),
        "wrong_format": ("other.json", b'{"format": "something-else"}'),
        "short_image": ("short.bin", GENOME_MAGIC + b"\0" * 10),
    }
    out = {}
    for key, (name, data) in files.items():
        (d / name).write_bytes(data)
        out[key] = d / name
    return out


GENOME_COMMANDS = {
    "eval": lambda g, tmp: ["eval", g, "--trials", "1", "--cycles", "10"],
    "genome pack": lambda g, tmp: ["genome", "pack", g, "--out", str(tmp / "x.bin")],
    "firmware export": lambda g, tmp: ["firmware", "export", g, "--out", str(tmp / "export")],
    "render": lambda g, tmp: ["render", g, "--out", str(tmp / "x.png")],
    "analyze robustness": lambda g, tmp: ["analyze", "robustness", g, "--trials", "1", "--cycles", "10"],
    "upload": lambda g, tmp: ["upload", g, "--bus", "virtual:nobody"],
}


@pytest.mark.parametrize("kind", ["not_json", "wrong_format", "short_image"])
@pytest.mark.parametrize("command", sorted(GENOME_COMMANDS))
def test_a_genome_error_names_its_file_once(
    command: str, kind: str, bad_genomes: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if command == "upload" and kind == "short_image":
        pytest.skip("upload sends an image as it is: the ECU refuses it")
    path = str(bad_genomes[kind])
    assert main(GENOME_COMMANDS[command](path, tmp_path)) == 2
    line = _err_line(capsys)
    assert line.count(path) == 1, line  # was "genome.csv: genome.csv is not JSON"
    assert line.count(Path(path).name) == 1, line


@pytest.mark.parametrize("command", ["eval", "genome pack", "render"])
def test_a_directory_that_is_no_run_is_named_once(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "not_a_run"
    d.mkdir()
    assert main(GENOME_COMMANDS[command](str(d), tmp_path)) == 2
    line = _err_line(capsys)
    assert line.count(str(d)) == 1 and "not a run directory" in line, line  # was "D: a directory, ... (D is not ...)"


def test_a_genome_error_keeps_its_kind_when_the_file_is_named(bad_genomes: dict[str, Path]) -> None:
    with pytest.raises(genome.ImageLengthError, match=re.escape(str(bad_genomes["short_image"]))):
        genome.load_any_q14(bad_genomes["short_image"])


@pytest.mark.parametrize("command", ["decode", "stats", "replay"])
def test_a_malformed_trace_line_is_named_once_in_words(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """can-utils' log2long (and candump without -L) write `(TIME) CHANNEL ID [DLC] DATA`: python-can's candump
    reader failed on it with 'too many values to unpack (expected 3)'."""
    trace = tmp_path / "long.log"
    trace.write_text("(1.000000)  vcan0  110   [8]  00 00 00 00 00 00 00 00\n")
    assert main(["trace", command, str(trace)]) == 2
    line = _err_line(capsys)
    assert "unpack" not in line and "expected 3" not in line, line
    assert "candump -L" in line and "log2long" in line and "line 1" in line, line
    assert line.count(str(trace)) == 1, line  # was "long.log: cannot read trace: trace long.log: ..."


# -- counters in words --------------------------------------------------------------------------------------


def test_replay_summary_says_the_faults_in_words() -> None:
    from hil.replay import ReplayReport

    rep = ReplayReport(ecu_state="SAFE_STOP", ecu_faults={"e2e_crc": 2, "stale_cycles": 0, "watchdog_trips": 1})
    text = rep.summary()
    assert "{" not in text and "'" not in text, text
    assert "faults e2e_crc=2 watchdog_trips=1" in text
    assert "faults none" in ReplayReport(ecu_faults={"e2e_crc": 0}).summary()


def _stderr_after_sigint(proc: subprocess.Popen[str], ready: str) -> str:
    """Wait (bounded) for the ``ready`` line on stderr, stop the process with SIGINT, return all of stderr."""
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:  # ends at EOF: the process died
        seen.append(line)
        if ready in line:
            break
    else:
        proc.wait(timeout=60)
        pytest.fail(f"no {ready!r} line: {''.join(seen)}")
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=60)
    return "".join(seen) + rest


@pytest.fixture(scope="module")
def firmware_run_stderr(tmp_path_factory: pytest.TempPathFactory) -> str:
    """``rover firmware run`` without --bus (and no python-can configuration), stopped by SIGINT."""
    d = tmp_path_factory.mktemp("fw_run")
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    env.update(PYTHONPATH=str(ROOT), HOME=str(d), XDG_STATE_HOME=str(d))
    proc = subprocess.Popen(
        [sys.executable, "-m", "ga_host.cli.main", "firmware", "run", "--flash", str(d / "flash.json")],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=d,  # no can.ini here
    )
    try:
        return _stderr_after_sigint(proc, "Ctrl-C stops")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)


def test_firmware_run_stop_line_has_no_dict(firmware_run_stderr: str) -> None:
    stop = [ln for ln in firmware_run_stderr.splitlines() if ln.startswith("rover firmware: stopped")]
    assert len(stop) == 1, firmware_run_stderr
    assert "{" not in stop[0] and "'" not in stop[0], stop[0]
    assert "faults none" in stop[0] and "heartbeats=" in stop[0], stop[0]


def test_firmware_run_names_the_bus_it_opened(firmware_run_stderr: str) -> None:
    start = [ln for ln in firmware_run_stderr.splitlines() if "Ctrl-C stops" in ln]
    assert "default bus" not in start[0] and "ECU on virtual:rover " in start[0], start[0]


def test_the_default_bus_is_named_from_python_cans_configuration(monkeypatch: pytest.MonkeyPatch) -> None:
    from bus.spec import default_bus_text

    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "bench7")
    assert default_bus_text().startswith("virtual:bench7 (python-can's configuration")


def test_bus_serve_says_its_counters_once_in_words() -> None:
    proc = rover_bus_serve()
    try:
        err = _stderr_after_sigint(proc, "rover bus: serving")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert "{" not in err, err  # was the counters dict twice: the broker's log line and the CLI's stop line
    stopped = [ln for ln in err.splitlines() if "stopped" in ln]
    assert [ln for ln in stopped if "counters" in ln] == ["rover bus: stopped; counters none"], err


# -- help texts -----------------------------------------------------------------------------------------------


def _parsers() -> Iterator[tuple[str, object]]:
    import argparse

    todo = [("rover", build_parser())]
    while todo:
        name, p = todo.pop()
        yield name, p
        for action in p._actions:  # argparse has no public walk of its subparsers
            if isinstance(action, argparse._SubParsersAction):
                todo += [(f"{name} {n}", sub) for n, sub in action.choices.items()]


def test_no_help_text_shows_a_doubled_percent(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "200")
    helps = {name: p.format_help() for name, p in _parsers()}  # type: ignore[attr-defined]
    assert len(helps) > 30
    assert not [n for n, h in helps.items() if "%%" in h]  # `rover analyze robustness --help` said "exploration %%"
    assert "mean fitness, exploration %" in helps["rover analyze"]
    assert "mean fitness, exploration %" in helps["rover analyze robustness"]


def test_the_analyze_description_names_every_analysis(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "200")
    parsers = dict(_parsers())
    names = [n.split()[-1] for n in parsers if n.startswith("rover analyze ")]
    assert sorted(names) == ["behaviour", "robustness", "threshold-swap", "threshold-sweep"]
    for text in (parsers["rover analyze"].description, parsers["rover"].format_help()):  # type: ignore[attr-defined]
        flat = " ".join(str(text).split())
        assert "threshold-sweep" in flat and "behaviour" in flat and "Fig. 5" in flat, flat


def test_version_is_one_line_on_a_narrow_terminal(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("COLUMNS", "60")
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and out.startswith("rover-hil ") and "tqdm " in out, out


# -- IPv6 -----------------------------------------------------------------------------------------------------


def test_bus_serve_refuses_ipv6_naming_its_flag(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bus", "serve", "--host", "::1", "--port", "0"]) == 2
    line = _err_line(capsys)
    assert "--host ::1" in line and "IPv4 only" in line and "--host 127.0.0.1" in line, line


def test_hil_refuses_an_ipv6_broker_naming_its_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    g = tmp_path / "g.json"
    assert main(["genome", "random", "--seed", "1", "--out", str(g)]) == 0
    capsys.readouterr()
    rc = main(["hil", str(g), "--bus", "socketcand://[::1]:29536/can0", "--trials", "1", "--cycles", "5", "-q"])
    line = _err_line(capsys)
    assert rc == 2, line  # was exit 1: "could not start a broker on ::1:29536"
    assert "--bus socketcand://[::1]:29536/can0" in line and "socketcand://127.0.0.1:29536/can0" in line, line


def test_the_unreachable_broker_hint_gives_the_flags_of_that_address(refused_port: int) -> None:
    with pytest.raises(BusSpecError) as other_host:
        probe_socketcand("127.0.0.2", refused_port)
    assert f"'rover bus serve --host 127.0.0.2 --port {refused_port}'" in str(other_host.value)
    with pytest.raises(BusSpecError) as default_host:
        probe_socketcand("127.0.0.1", refused_port)
    assert f"'rover bus serve --port {refused_port}'" in str(default_host.value)
    with pytest.raises(BusSpecError) as ipv6:
        probe_socketcand("::1", refused_port)
    assert "IPv4 only" in str(ipv6.value) and f"127.0.0.1:{refused_port}" in str(ipv6.value), ipv6.value


# -- an empty trace -------------------------------------------------------------------------------------------


def test_an_empty_trace_is_bad_input_for_stats_as_for_replay(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    trace = tmp_path / "empty.log"
    trace.write_text("")
    lines = {}
    for command in ("stats", "replay"):
        assert main(["trace", command, str(trace)]) == 2, command
        lines[command] = _err_line(capsys)
    assert lines["stats"] == lines["replay"] == f"rover: error: {trace}: empty trace (no frames)"


# -- the same trials, the same lines --------------------------------------------------------------------------


def test_eval_and_hil_print_the_same_trials_the_same_way(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    g = tmp_path / "g.json"
    assert main(["genome", "random", "--seed", "3", "--out", str(g)]) == 0
    trials = ["--trials", "2", "--cycles", "40", "--seed", "5", "-q"]
    capsys.readouterr()
    assert main(["eval", str(g), *trials]) == 0
    ev = capsys.readouterr().out.splitlines()
    assert main(["hil", str(g), *trials]) == 0
    hil = capsys.readouterr().out.splitlines()
    assert len(ev) == 5 and ev[0].startswith("fitness     ") and ev[-1].startswith("  trial   1: fitness ")
    assert hil[: len(ev)] == ev  # same fields and decimals; then the plant, ECU and loop lines
    assert hil[len(ev)].startswith("plant: ")


# -- the ETA --------------------------------------------------------------------------------------------------


class FakeClock:
    """Seconds that move only when the test says so."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _eta_lines(progress_cls: type, clock: FakeClock, times: list[float]) -> list[str]:
    buf = io.StringIO()
    progress = progress_cls(buf, clock=clock)
    progress.start(total=10, initial=0)
    lines = []
    for g, dt in enumerate(times):
        clock.now += dt
        progress.update({**ROW, "generation": g})
        lines.append(buf.getvalue().replace("\r", "\n").strip().splitlines()[-1])
    progress.close()
    return lines


def test_the_eta_leaves_the_first_generations_warm_up_out() -> None:
    """Generation 0 takes 10 s (workers start, kernels load), the others 1 s: 10 generations take 19 s."""
    lines = _eta_lines(LogProgress, FakeClock(), [10.0, 1.0, 1.0])
    assert lines[0].endswith("10.00 s/gen eta <=90 s"), lines[0]  # only an upper bound after the warm-up
    assert lines[1].endswith("1.00 s/gen eta 8 s"), lines[1]  # was 5.50 s/gen eta 44 s: 5x too high
    assert lines[2].endswith("1.00 s/gen eta 7 s"), lines[2]


def test_the_bar_shows_the_same_eta_not_tqdms() -> None:
    clock, buf = FakeClock(), io.StringIO()
    bar = BarProgress(buf, clock=clock)
    bar.start(total=10, initial=0)
    for dt in (10.0, 1.0):
        clock.now += dt
        bar.update(ROW)
    bar.close()  # draws the bar as it stands (tqdm skips redraws within its own 0.1 s)
    last = buf.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert "2/10" in last and "1.00 s/gen eta 8 s" in last, last
    assert "<" not in last and "it/s" not in last and "gen/s" not in last, last  # no tqdm rate or remaining


def test_a_resumed_session_starts_its_rate_afresh() -> None:
    clock = FakeClock()
    buf = io.StringIO()
    log = LogProgress(buf, clock=clock)
    log.start(total=10, initial=6)
    for dt in (8.0, 2.0):
        clock.now += dt
        log.update(ROW)
    last = buf.getvalue().strip().splitlines()[-1]
    assert "(8/10)" in last and last.endswith("2.00 s/gen eta 4 s"), last


# -- the report's labels --------------------------------------------------------------------------------------


def test_report_labels_name_the_generation_and_evolves_statistic(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from ga_host.report import run_table
    from ga_host.rundir import RunDir

    run = tmp_path / "run"
    flags = ["--population", "5", "--trials", "1", "--cycles", "20", "--workers", "1", "--progress", "none"]
    assert main(["evolve", "--out", str(run), "--generations", "3", *flags]) == 0
    said = re.search(r"; mean (\d+\.\d\d) s/generation$", capsys.readouterr().out.splitlines()[0])
    assert said, "evolve's summary line names its statistic"
    rows = RunDir(run).read_rows()
    rows[0]["seconds"] = 10.0  # a warm-up: the mean and the median differ
    RunDir(run).write_rows(rows)
    table, data = run_table([str(run)])
    head = table.splitlines()[0]
    assert "gen 50" not in head and "best's threshold (gen 2)" in head, head  # a 3-generation run's last
    assert "mean s / generation (as `rover evolve`)" in head, head
    mean = sum(r["seconds"] for r in rows) / len(rows)
    assert data["sec_per_gen"] == [pytest.approx(mean)]  # was the median (the warm-up left out)
    assert f"| {mean:.2f} |" in table.splitlines()[2]


def test_evolve_and_report_print_the_same_seconds_per_generation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from ga_host.report import run_table

    run = tmp_path / "run"
    flags = ["--population", "5", "--trials", "1", "--cycles", "20", "--workers", "1", "--progress", "none"]
    assert main(["evolve", "--out", str(run), "--generations", "2", *flags]) == 0
    said = re.search(r"; mean (\d+\.\d\d) s/generation$", capsys.readouterr().out.splitlines()[0])
    assert said is not None
    assert f"| {said.group(1)} |" in run_table([str(run)])[0].splitlines()[2]


# -- the README's smoke run -----------------------------------------------------------------------------------


def test_the_readme_smoke_run_claims_the_measured_time() -> None:
    """Measured: 65 s (issue 24, an idle two-core machine), 127 s and 142 s on a shared one; the README said 15 s."""
    readme = (ROOT / "README.md").read_text()
    claim = re.search(r"--docs /tmp/smoke-docs\s+# smoke run, ~(\d+) s", readme)
    assert claim is not None and int(claim.group(1)) >= 60, claim
