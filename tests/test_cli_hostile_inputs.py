"""Hostile inputs through the real ``rover`` CLI (subprocesses): one line on stderr, the documented exit code,
never a traceback, and a run directory left untouched by a refused resume (issue 16, point 7)."""

from __future__ import annotations

import json
import resource
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from firmware_model.errors import EXIT_BAD_INPUT
from firmware_model.genome import MAX_GENOME_FILE_BYTES, random_genes, save_file

ROVER = [sys.executable, "-m", "ga_host.cli.main"]
EVOLVE = ["--population", "10", "--trials", "1", "--cycles", "20", "--workers", "1", "--progress", "none"]
TIMEOUT_S = 120


def rover(*args: str | Path, cwd: Path, preexec: Callable[[], None] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*ROVER, *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        preexec_fn=preexec,
        env={"PYTHONPATH": str(Path(__file__).resolve().parents[1]), "PATH": "/usr/bin:/bin"},
    )


@pytest.fixture(scope="module")
def base_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 2-generation run directory (copied by each case that edits one)."""
    d = tmp_path_factory.mktemp("hostile") / "run"
    proc = rover("evolve", "--out", d, "--generations", "2", *EVOLVE, cwd=d.parent)
    assert proc.returncode == 0, proc.stderr
    return d


def good_genome(d: Path) -> dict:
    import numpy as np

    p = d / "g.json"
    save_file(p, random_genes(np.random.default_rng(1)))
    return json.loads(p.read_text())


# --- genome files: `rover eval FILE` ----------------------------------------------------------------
def genome_bytes(d: Path, data: bytes) -> list[str | Path]:
    p = d / "genome.json"
    p.write_bytes(data)
    return ["eval", p, "--trials", "1", "--cycles", "5"]


def g_utf16(d: Path) -> list[str | Path]:
    return genome_bytes(d, json.dumps(good_genome(d)).encode("utf-16"))


def g_latin1(d: Path) -> list[str | Path]:
    return genome_bytes(d, json.dumps(good_genome(d)).replace('"rover-genome"', '"r\xf6ver"').encode("latin-1"))


def g_huge_int_digits(d: Path) -> list[str | Path]:
    obj = good_genome(d)
    obj["threshold"] = "BIG"
    return genome_bytes(d, json.dumps(obj).replace('"BIG"', "9" * 5000).encode())


def g_huge_int_value(d: Path) -> list[str | Path]:
    obj = good_genome(d)
    obj["threshold"] = 10**400
    return genome_bytes(d, json.dumps(obj).encode())


def g_deep_nesting(d: Path) -> list[str | Path]:
    depth = MAX_GENOME_FILE_BYTES // 2 - 1
    return genome_bytes(d, b"[" * depth + b"]" * depth)


def g_deep_weights(d: Path) -> list[str | Path]:
    obj = good_genome(d)
    obj["weights"] = "NEST"
    text = json.dumps(obj).replace('"NEST"', "[" * 20000 + "]" * 20000)
    return genome_bytes(d, text.encode())


def g_sparse_1gb(d: Path) -> list[str | Path]:
    p = d / "sparse.json"
    with open(p, "wb") as fh:
        fh.truncate(1 << 30)  # sparse: no disk used; refused from its size before a byte is read
    return ["eval", p, "--trials", "1", "--cycles", "5"]


def g_directory(d: Path) -> list[str | Path]:
    (d / "adir").mkdir()
    return ["eval", d / "adir", "--trials", "1", "--cycles", "5"]


# --- traces: `rover trace stats|decode FILE` ---------------------------------------------------------
def t_garbage_blf(d: Path) -> list[str | Path]:
    p = d / "garbage.blf"
    p.write_bytes(bytes(range(256)) * 20)
    return ["trace", "decode", p]


def t_short_blf(d: Path) -> list[str | Path]:
    p = d / "short.blf"
    p.write_bytes(b"LOGG\x90")
    return ["trace", "stats", p]


def t_sparse_log(d: Path) -> list[str | Path]:
    p = d / "sparse.log"
    with open(p, "wb") as fh:
        fh.truncate(1 << 30)
    return ["trace", "stats", p]


def t_bad_middle_line(d: Path) -> list[str | Path]:
    p = d / "mid.log"
    p.write_text("(1.000000) vcan0 123#DEADBEEF\nnot a frame\n(1.100000) vcan0 124#0102\n")
    return ["trace", "stats", p]


def t_not_utf8(d: Path) -> list[str | Path]:
    p = d / "bin.log"
    p.write_bytes(b"(1.000000) vcan0 123#DEADBEEF\n\xff\xfe\x00garbage\n")
    return ["trace", "decode", p]


# --- run directories: `rover evolve --resume` ----------------------------------------------------------
def run_copy(base: Path, d: Path) -> Path:
    run = d / "run"
    shutil.copytree(base, run)
    return run


def edit_checkpoint(edit: Callable[[dict], object]) -> Callable[[Path, Path], list[str | Path]]:
    def case(base: Path, d: Path) -> list[str | Path]:
        run = run_copy(base, d)
        cp = run / "checkpoint.json"
        obj = json.loads(cp.read_text())
        cp.write_text(json.dumps(edit(obj)))  # an edit returns the new JSON value (None: null)
        return ["evolve", "--out", run, "--resume", "--generations", "3", *EVOLVE]

    return case


def _set(key: str, value: object) -> Callable[[dict], dict]:
    return lambda obj: {**obj, key: value}


def _gene(obj: dict) -> dict:
    obj["population_q14"][3][7] = 99999
    return obj


def _rows_cut(obj: dict) -> dict:
    return {**obj, "rows": obj["rows"][:1]}


def _rng_bad(obj: dict) -> dict:
    obj["rng_ga"]["state"]["state"] = "zero"
    return obj


def _rng_other(obj: dict) -> dict:
    obj["rng_trials"]["bit_generator"] = "MT19937"
    return obj


def _row_generation(obj: dict) -> dict:
    obj["rows"][1]["generation"] = 0
    return obj


def c_checkpoint_dir(base: Path, d: Path) -> list[str | Path]:
    run = run_copy(base, d)
    (run / "checkpoint.json").unlink()
    (run / "checkpoint.json").mkdir()
    return ["evolve", "--out", run, "--resume", "--generations", "3", *EVOLVE]


def c_last_population_file(base: Path, d: Path) -> list[str | Path]:
    run = run_copy(base, d)
    shutil.rmtree(run / "last_population")
    (run / "last_population").write_text("a file where the directory goes\n")
    return ["evolve", "--out", run, "--resume", "--generations", "3", *EVOLVE]


def c_unwritable(base: Path, d: Path) -> list[str | Path]:
    (d / "plainfile").write_text("x\n")  # root ignores permissions: a file as the parent is unwritable for all
    return ["evolve", "--out", d / "plainfile" / "run", "--generations", "1", *EVOLVE]


def c_disk_full(base: Path, d: Path) -> list[str | Path]:
    return ["evolve", "--out", d / "small", "--generations", "2", *EVOLVE]


def _file_size_limit() -> None:  # pragma: no cover - runs in the child: writes past 4 KiB fail with EFBIG
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))


FILE_CASES: dict[str, Callable[[Path], list[str | Path]]] = {
    "genome utf-16": g_utf16,
    "genome latin-1": g_latin1,
    "genome 5000-digit integer": g_huge_int_digits,
    "genome 10**400": g_huge_int_value,
    "genome 32k-deep nesting": g_deep_nesting,
    "genome 20k-deep weights": g_deep_weights,
    "genome sparse 1 GB": g_sparse_1gb,
    "genome directory": g_directory,
    "trace garbage blf": t_garbage_blf,
    "trace short blf": t_short_blf,
    "trace sparse 1 GB log": t_sparse_log,
    "trace bad middle line": t_bad_middle_line,
    "trace not utf-8": t_not_utf8,
}

RUN_CASES: dict[str, Callable[[Path, Path], list[str | Path]]] = {
    "checkpoint null": edit_checkpoint(lambda obj: None),
    "checkpoint list": edit_checkpoint(lambda obj: [1, 2, 3]),
    "checkpoint next_generation -5": edit_checkpoint(_set("next_generation", -5)),
    "checkpoint next_generation 99": edit_checkpoint(_set("next_generation", 99)),
    "checkpoint next_generation true": edit_checkpoint(_set("next_generation", True)),
    "checkpoint rows cut to 1": edit_checkpoint(_rows_cut),
    "checkpoint row generation repeated": edit_checkpoint(_row_generation),
    "checkpoint gene 99999": edit_checkpoint(_gene),
    "checkpoint population a string": edit_checkpoint(_set("population_q14", "x")),
    "checkpoint bad rng state": edit_checkpoint(_rng_bad),
    "checkpoint other rng": edit_checkpoint(_rng_other),
    "checkpoint a directory": c_checkpoint_dir,
    "last_population a file": c_last_population_file,
    "run directory unwritable": c_unwritable,
}


def check_one_line(proc: subprocess.CompletedProcess, code: int) -> None:
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("rover: error: ")]
    assert len(errors) == 1 and len(lines) == 1, proc.stderr
    assert proc.returncode == code, (proc.returncode, proc.stderr)


@pytest.mark.parametrize("case", sorted(FILE_CASES))
def test_hostile_file_one_line(case: str, tmp_path: Path) -> None:
    check_one_line(rover(*FILE_CASES[case](tmp_path), cwd=tmp_path), EXIT_BAD_INPUT)


def tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("case", sorted(RUN_CASES))
def test_hostile_run_directory_one_line(case: str, base_run: Path, tmp_path: Path) -> None:
    argv = RUN_CASES[case](base_run, tmp_path)
    run = tmp_path / "run"
    before = tree(run) if run.is_dir() else None
    check_one_line(rover(*argv, cwd=tmp_path), EXIT_BAD_INPUT)
    if before is not None and case.startswith("checkpoint"):
        assert tree(run) == before, "a refused checkpoint must leave the run directory as it was"


def test_disk_full_one_line(tmp_path: Path) -> None:
    """EFBIG (RLIMIT_FSIZE 4 KiB, SIGXFSZ ignored): a write of the checkpoint fails -> one line, exit 2."""
    proc = rover(*c_disk_full(tmp_path, tmp_path), cwd=tmp_path, preexec=_file_size_limit)
    check_one_line(proc, EXIT_BAD_INPUT)
    assert "File too large" in proc.stderr


def test_truncated_trace_keeps_earlier_frames(tmp_path: Path) -> None:
    """A last line cut in its timestamp, channel or id: a warning naming it, exit 0, the earlier frames kept."""
    whole = "(1.000000) vcan0 123#DEADBEEF\n(1.100000) vcan0 124#0102\n"
    for cut in ("(1.2", "(1.200000) vca", "(1.200000) vcan0 12", "(1.200000) vcan0 125#01A"):
        p = tmp_path / "cut.log"
        p.write_text(whole + cut)
        proc = rover("trace", "decode", p, "--json", cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert "Traceback" not in proc.stderr
        assert "line 3" in proc.stderr and "cut short" in proc.stderr, proc.stderr
        frames = json.loads(proc.stdout)["frames"]
        assert [f["id"] for f in frames] == [0x123, 0x124]
    p.write_text(whole + "(1.200000) vcan0 125#0102")  # complete frame, only the newline missing: kept
    proc = rover("trace", "decode", p, "--json", cwd=tmp_path)
    assert proc.returncode == 0 and "cut short" not in proc.stderr
    assert [f["id"] for f in json.loads(proc.stdout)["frames"]] == [0x123, 0x124, 0x125]
