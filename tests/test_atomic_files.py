"""Atomic writes never follow a planted symlink (issue 23, point 6): the one helper
(:mod:`firmware_model.atomic_file`) and every writer routed through it -- run directories, the hall of
fame, the ECU's flash file. A symlink planted at the old predictable temporary name (``.NAME.tmp``), at a
temporary name the helper happens to draw, or at the target itself never leads a write to its victim."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from support import GOOD

from firmware_model import atomic_file
from firmware_model.atomic_file import atomic_write_text
from ga_host.evaluators import InProcessEvaluator
from ga_host.evolution import evolve
from ga_host.ga import GAParams
from ga_host.halloffame import HOF_FILE, HallOfFame
from ga_host.rundir import RunDir
from hil.flash_file import read_flash, write_flash

VICTIM_TEXT = "the victim's own content\n"
P = GAParams(population=4, offspring=2, generations=2, trials=1, cycles=30, seed=5)


def _victim(tmp_path: Path, name: str = "victim.txt") -> Path:
    outside = tmp_path / "elsewhere"
    outside.mkdir(exist_ok=True)
    victim = outside / name
    victim.write_text(VICTIM_TEXT)
    return victim


def _plant(link: Path, victim: Path) -> None:
    link.symlink_to(victim)


def _no_temp_left(directory: Path) -> None:
    assert not [p.name for p in directory.iterdir() if p.name.endswith(".tmp") and not p.is_symlink()]


def test_planted_symlinks_at_the_temp_name_and_the_target_are_not_followed(tmp_path: Path) -> None:
    d = tmp_path / "dir"
    d.mkdir()
    target = d / "out.json"
    v_tmp, v_target = _victim(tmp_path, "v1"), _victim(tmp_path, "v2")
    _plant(d / ".out.json.tmp", v_tmp)  # the name the writers used before
    _plant(target, v_target)
    atomic_write_text(target, "new\n")
    assert v_tmp.read_text() == VICTIM_TEXT and v_target.read_text() == VICTIM_TEXT
    assert not target.is_symlink() and target.read_text() == "new\n"
    _no_temp_left(d)


def test_a_symlink_at_the_drawn_temp_name_is_skipped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """O_EXCL | O_NOFOLLOW: even a symlink at exactly the name drawn is neither followed nor reused."""
    d = tmp_path / "dir"
    d.mkdir()
    target, victim = d / "f.txt", _victim(tmp_path)
    planted = d / ".f.txt.guessed.tmp"
    _plant(planted, victim)
    names = iter([planted, planted])
    real = atomic_file.temp_name
    monkeypatch.setattr(atomic_file, "temp_name", lambda t: next(names, None) or real(t))
    atomic_write_text(target, "mine\n")
    assert victim.read_text() == VICTIM_TEXT and target.read_text() == "mine\n"
    assert planted.is_symlink()  # left as it was


def test_a_failed_write_leaves_no_temp_file_and_the_target_as_it_was(tmp_path: Path) -> None:
    d = tmp_path / "dir"
    d.mkdir()
    target = d / "flash.json"
    target.mkdir()  # a directory where the file goes: os.replace fails
    with pytest.raises(OSError):
        atomic_write_text(target, "x")
    assert target.is_dir() and sorted(p.name for p in d.iterdir()) == ["flash.json"]


def test_run_directory_and_hall_of_fame_writers_follow_no_planted_symlink(tmp_path: Path) -> None:
    """A run, then symlinks at every file's old temp name, then a resume that rewrites them all."""
    out = tmp_path / "run"
    evolve(RunDir(out), P, InProcessEvaluator())
    victims = []
    for f in [p for p in out.rglob("*") if p.is_file()]:
        v = _victim(tmp_path, f"v_{len(victims)}")
        _plant(f.with_name(f".{f.name}.tmp"), v)
        victims.append(v)
    grown = GAParams(**{**P.to_dict(), "generations": 3})
    evolve(RunDir(out), grown, InProcessEvaluator(), resume=True)
    assert all(v.read_text() == VICTIM_TEXT for v in victims)
    hof = HallOfFame.read(out)
    assert hof is not None and len(hof.history) == 3
    assert len(RunDir(out).read_rows()) == 3 and RunDir(out).read_checkpoint() is not None
    # and at the files' own names: the link is replaced, its target left alone
    run = RunDir(out)
    cp = run.read_checkpoint()
    assert cp is not None
    writers = {
        "checkpoint.json": lambda: run.write_checkpoint(cp),
        "config.json": lambda: run.write_config(grown, "fast"),
        HOF_FILE: lambda: hof.write(run),
    }
    for name, write in writers.items():
        v = _victim(tmp_path, f"own_{name}")
        (out / name).unlink()
        _plant(out / name, v)
        write()
        assert v.read_text() == VICTIM_TEXT and not (out / name).is_symlink()
    assert run.read_checkpoint() is not None and HallOfFame.read(out) is not None
    _no_temp_left(out)


def test_generations_csv_append_refuses_a_planted_symlink(tmp_path: Path) -> None:
    out = tmp_path / "run"
    evolve(RunDir(out), P, InProcessEvaluator())
    run, victim = RunDir(out), _victim(tmp_path)
    run.csv_path.unlink()
    _plant(run.csv_path, victim)
    row = {"generation": 9, "best": 0.0, "mean": 0.0, "std": 0.0, "best_threshold": 0.0}
    with pytest.raises(OSError):
        run.append_row({**row, "mean_threshold": 0.0, "seconds": 0.0})
    assert victim.read_text() == VICTIM_TEXT


def test_flash_file_writer_follows_no_planted_symlink(tmp_path: Path) -> None:
    d = tmp_path / "state"
    d.mkdir()
    flash = d / "flash.json"
    v_tmp, v_flash = _victim(tmp_path, "v_tmp"), _victim(tmp_path, "v_flash")
    _plant(d / ".flash.json.tmp", v_tmp)
    write_flash(flash, GOOD, 1, 0.0)
    assert v_tmp.read_text() == VICTIM_TEXT and read_flash(flash)[:2] == (GOOD, 1)
    flash.unlink()
    _plant(flash, v_flash)
    write_flash(flash, None, 2, 0.0)
    assert v_flash.read_text() == VICTIM_TEXT and not flash.is_symlink() and read_flash(flash)[:2] == (None, 2)
    _no_temp_left(d)
    assert oct(flash.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_the_writers_have_one_helper() -> None:
    """No other module of the project creates a ``.NAME.tmp`` file of its own."""
    root = Path(__file__).resolve().parents[1]
    own_temp = ("atomic_file.py", "build.py")  #: the helper; the compiler's output (mkstemp beside it)
    offenders = []
    for pkg in ("firmware_model", "plant", "bus", "hil", "ga_host"):
        for src in (root / pkg).rglob("*.py"):
            text = src.read_text()
            if src.name not in own_temp and ('.tmp"' in text or "os.replace(" in text):
                offenders.append(str(src.relative_to(root)))
    assert offenders == []


def test_resume_removes_what_a_killed_writer_left(tmp_path: Path) -> None:
    """A SIGKILL between creating a temporary file and renaming it leaves ``.NAME.<random>.tmp``; the resumed
    run removes those (a planted symlink of such a name: the link only) and nothing else."""
    out = tmp_path / "run"
    evolve(RunDir(out), P, InProcessEvaluator())
    victim = _victim(tmp_path)
    stale = [out / ".checkpoint.json.0123456789abcdef.tmp", out / "genomes" / ".best_gen_001.json.fedcba9876543210.tmp"]
    for f in stale:
        f.write_text("half written")
    _plant(out / ".config.json.00112233445566ff.tmp", victim)
    keep = out / "notes.tmp"
    keep.write_text("the user's")
    evolve(RunDir(out), GAParams(**{**P.to_dict(), "generations": 3}), InProcessEvaluator(), resume=True)
    assert not any(f.exists() for f in stale) and not (out / ".config.json.00112233445566ff.tmp").is_symlink()
    assert victim.read_text() == VICTIM_TEXT and keep.read_text() == "the user's"
