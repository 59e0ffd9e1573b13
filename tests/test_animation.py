"""``rover animate``: the requested pixel size (``--size``, ``--dpi``), the cycle counter and the trial's state
drawn in the frames, progress on stderr, the same bytes for the same inputs, one line for bad sizes. Short
trials (tens of cycles), small frames."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from firmware_model.genome import quantize, random_genes, save_file
from ga_host.animation import record_trial
from ga_host.animation_frames import FramePainter, TrialRecording, state_line
from ga_host.cli.main import main
from plant import TERMINATION_NAMES
from plant.arena import load_terrain
from plant.render import trajectory

GENES_REAL = random_genes(np.random.default_rng(11))  #: a genome file holds the real genes ...
GENES = quantize(GENES_REAL)  #: ... the trial runs their integer image


@pytest.fixture(scope="module")
def genome(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("animate") / "g.json"
    save_file(path, GENES_REAL)
    return path


def _gif_frames(path: Path) -> tuple[tuple[int, int], list[np.ndarray]]:
    from PIL import Image

    im = Image.open(path)
    frames = []
    for i in range(im.n_frames):
        im.seek(i)
        frames.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    return im.size, frames


@pytest.mark.parametrize(("size", "dpi"), [(160, 40), (333, 97)])
def test_size_and_dpi_give_the_requested_pixels(genome: Path, tmp_path: Path, size: int, dpi: int) -> None:
    gif = tmp_path / "t.gif"
    argv = ["animate", str(genome), "--cycles", "20", "--every", "10", "--size", str(size), "--dpi", str(dpi)]
    assert main([*argv, "--out", str(gif), "--quiet"]) == 0
    shape, frames = _gif_frames(gif)
    assert shape == (size, size)
    assert len(frames) == 3  # cycles 0 and 10, and the end after cycle 20


def test_the_painter_gives_exact_pixel_sizes_at_awkward_dpis() -> None:
    terr = load_terrain("original")
    rec = record_trial(GENES, terr, 0, 0, 3, 1)
    for size, dpi in ((101, 30), (257, 72), (300, 73)):  # sizes whose inches x dpi is not exact in floats
        assert FramePainter(terr, rec, "", size, dpi).frame(0).shape == (size, size, 3)


def test_the_frames_show_the_cycle_counter_and_the_trials_state() -> None:
    terr = load_terrain("original")
    rec = record_trial(GENES, terr, 0, 2, 40, 10)
    _, res = trajectory(GENES, terr, 0, 2, 40)
    assert list(rec.cycle) == [0, 10, 20, 30, int(res.cycles_run[0])][: len(rec)]
    assert rec.cause == TERMINATION_NAMES[int(res.termination[0])]
    assert not rec.ended[:-1].any() and rec.ended[-1]
    painter = FramePainter(terr, rec, "a title", 240, 48)
    texts = []
    for i in range(len(rec)):
        painter.draw(i)
        texts.append(painter.state_text)
    assert texts[1].startswith("cycle 10/40  running  ") and "m/s" in texts[1] and "steer" in texts[1]
    assert texts[-1].startswith(f"cycle {int(res.cycles_run[0])}/40  ENDED: {rec.cause}")
    assert f"{float(rec.speed[1]):+.2f} m/s" in texts[1] and f"steer {float(rec.steer[1]):+.1f} deg" in texts[1]
    # the text is in the pixels: the band of the state line differs from frame to frame
    top = [painter.frame(i)[: 240 // 8] for i in range(len(rec))]
    assert all(np.any(a != b) for a, b in itertools.pairwise(top))


def test_an_early_end_is_spelled_out() -> None:
    rec = TrialRecording(
        cycle=np.array([0, 5, 7]),
        pose=np.zeros((3, 3)),
        active=np.zeros((3, 12), dtype=bool),
        visited=np.zeros((3, 400), dtype=bool),
        speed=np.array([0.0, 0.25, -0.125]),
        steer=np.array([0.0, -12.5, 3.0]),
        ended=np.array([False, False, True]),
        cause="hole",
        cycles=600,
    )
    assert state_line(rec, 1) == "cycle 5/600  running  +0.25 m/s  steer -12.5 deg"
    assert state_line(rec, 2) == "cycle 7/600  ENDED: hole  -0.12 m/s  steer +3.0 deg"


def test_progress_lines_on_stderr_and_none_when_quiet(genome: Path, tmp_path: Path, capsys) -> None:
    argv = ["animate", str(genome), "--cycles", "20", "--every", "5", "--size", "160", "--dpi", "40"]
    assert main([*argv, "--out", str(tmp_path / "a.gif")]) == 0
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert any(ln.startswith("rover animate: trial 100 % (20/20 cycles)") for ln in lines), lines
    frame_lines = [ln for ln in lines if ln.startswith("rover animate: frames ")]
    assert len(frame_lines) >= 2 and frame_lines[-1].startswith("rover animate: frames 100 % (5/5 frames)"), lines
    assert lines[-1].startswith(f"wrote {tmp_path / 'a.gif'}: 5 frames (160 x 160 px) of trial 0")
    assert main([*argv, "--out", str(tmp_path / "b.gif"), "--quiet"]) == 0
    assert not any("%" in ln for ln in capsys.readouterr().err.splitlines())


def test_the_same_inputs_give_the_same_bytes(genome: Path, tmp_path: Path) -> None:
    argv = ["animate", str(genome), "--cycles", "30", "--every", "10", "--size", "160", "--dpi", "40", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "a.gif")]) == 0
    assert main([*argv, "--out", str(tmp_path / "b.gif")]) == 0
    assert (tmp_path / "a.gif").read_bytes() == (tmp_path / "b.gif").read_bytes()
    assert main([*argv, "--seed", "1", "--out", str(tmp_path / "c.gif")]) == 0  # and other inputs, other bytes
    assert (tmp_path / "c.gif").read_bytes() != (tmp_path / "a.gif").read_bytes()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--size", "10"], "--size must be in 96..2048, got 10"),
        (["--dpi", "0"], "--dpi must be in 20..600, got 0"),
        (["--size", "96", "--dpi", "600"], "use a larger --size or a smaller --dpi"),
    ],
)
def test_bad_sizes_get_one_line(genome: Path, tmp_path: Path, capsys, flags: list[str], message: str) -> None:
    out = tmp_path / "t.gif"
    assert main(["animate", str(genome), "--cycles", "5", *flags, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and "Traceback" not in "".join(err)
    assert not out.exists()
