"""Animations of one trial: the rover's footprint moving over the arena, its 12 ground rays coloured by
activation (the thresholded ground input the firmware sees), the visited squares filling in, the cycle
counter and the trial's state (running, or ended and why; speed; steering) in every frame.

The trial runs through the same code as every evaluation (``BatchPlant`` N = 1 + the batch firmware) and is
recorded every ``every`` cycles plus its final state (:func:`record_trial`); the frames are drawn by
:mod:`ga_host.animation_frames` (the arena once, the moving parts per frame) and written as a .gif by
Pillow with one palette for all frames, or as an .mp4 by ``ffmpeg`` (only where that binary exists).
The same inputs give the same bytes.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from firmware_model.perceptron import (
    controller_step_batch,
    inputs_q12_batch,
    threshold_counts_batch,
    weights_with_bias_q14,
)
from ga_host.animation_frames import DEFAULT_DPI, DEFAULT_FPS, DEFAULT_SIZE_PX, FramePainter, TrialRecording
from plant import TERMINATION_NAMES
from plant.rover import N_GROUND_RAYS
from plant.terrain import Terrain
from plant.world import BatchPlant

ANIMATION_SUFFIXES = (".gif", ".mp4")
END_HOLD_S = 2.0  #: the last frame (the trial's end) stays this long
GIF_COLOURS = 255  #: one palette for every frame (Pillow's median cut over a few sample frames)


class AnimationError(ValueError):
    """An animation that cannot be written as asked (suffix, missing ffmpeg, a size too small for its text)."""


def record_trial(
    genome_q14: np.ndarray,
    terrain: Terrain,
    seed: int,
    trial: int,
    cycles: int,
    every: int,
    progress: Callable[[int], None] | None = None,
) -> TrialRecording:
    """Run one trial; at every ``every``-th cycle and once after the last keep the cycle, pose, ground inputs
    (active: the firmware's input is 1 -- a hole or a count at the threshold), visited squares, forward speed,
    steering and whether it has ended. ``progress(n)`` hears of every ``n`` cycles run."""
    g = np.asarray(genome_q14, dtype=np.int16).reshape(1, -1)
    prepared = (weights_with_bias_q14(g), threshold_counts_batch(g))
    plant = BatchPlant(terrain, seed, np.array([trial]), cycles)
    rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, float, float]] = []
    active = np.zeros(N_GROUND_RAYS, dtype=bool)

    def keep(c: int) -> None:
        rows.append((c, plant.pose[0].copy(), active, plant.visited[0].copy(), plant.forward[0], plant.delta[0]))

    report_every = max(1, cycles // 100)
    c = 0
    while c < cycles and not plant.done[0]:
        sensed = plant.sense()
        active = inputs_q12_batch(sensed, prepared[1])[0, :N_GROUND_RAYS] > 0  # the firmware's own
        if c % every == 0:
            keep(c)
        plant.step(controller_step_batch(sensed, g, prepared))
        c += 1
        if progress is not None and c % report_every == 0:
            progress(report_every)
    if progress is not None and c % report_every:
        progress(c % report_every)
    keep(c)  # the end: the pose after the last cycle (a crash, a hole, a tip-over or the time-out)
    n = len(rows)
    ended = np.zeros(n, dtype=bool)
    ended[-1] = True
    return TrialRecording(
        cycle=np.array([r[0] for r in rows]),
        pose=np.array([r[1] for r in rows]),
        active=np.array([r[2] for r in rows]),
        visited=np.array([r[3] for r in rows]),
        speed=np.array([r[4] for r in rows]),
        steer=np.array([r[5] for r in rows]),
        ended=ended,
        cause=TERMINATION_NAMES[int(plant.termination[0])],
        cycles=int(cycles),
    )


def check_animation_out(out: str | Path) -> str:
    """The suffix of ``out`` if this box can write it (.gif; .mp4 with ffmpeg), else :class:`AnimationError`."""
    suffix = Path(out).suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise AnimationError(f"{out}: use .gif (or .mp4 where ffmpeg is installed)")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise AnimationError(f"{out}: .mp4 needs ffmpeg, which is not installed here; use .gif")
    return suffix


def write_animation(
    terrain: Terrain,
    rec: TrialRecording,
    out: str | Path,
    title: str = "",
    fps: int = DEFAULT_FPS,
    size: int = DEFAULT_SIZE_PX,
    dpi: float = DEFAULT_DPI,
    progress: Callable[[int], None] | None = None,
) -> int:
    """Draw the recorded frames to ``out`` (.gif, or .mp4 with ffmpeg), ``size`` x ``size`` pixels with text
    at ``dpi``; ``progress(1)`` after every frame drawn. Returns the number of frames."""
    suffix = check_animation_out(out)
    try:
        painter = FramePainter(terrain, rec, title, size, dpi)
    except ValueError as exc:
        raise AnimationError(str(exc)) from exc
    hold = max(1, round(END_HOLD_S * fps))

    def frames() -> Iterator[np.ndarray]:  # drawn as the writer takes them: one frame in memory at a time
        for i in range(len(rec)):
            yield painter.frame(i)
            if progress is not None:
                progress(1)

    if suffix == ".gif":
        palette_from = [painter.frame(i) for i in sorted({0, len(rec) // 2, len(rec) - 1})]
        _write_gif(frames(), palette_from, len(rec), Path(out), fps, hold)
    else:
        _write_mp4(frames(), Path(out), fps, hold)
    return len(rec)


def _write_gif(
    frames: Iterator[np.ndarray], palette_from: list[np.ndarray], n: int, out: Path, fps: int, hold: int
) -> None:
    """One palette (median cut over ``palette_from``) for all ``n`` frames: no flicker, no per-frame colour
    search; Pillow stores each frame as its change from the one before."""
    from PIL import Image

    palette = Image.fromarray(np.concatenate(palette_from, axis=0)).quantize(
        colors=GIF_COLOURS, method=Image.Quantize.MEDIANCUT
    )
    images = (Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames)
    step_ms = round(1000 / fps)
    durations = [step_ms] * (n - 1) + [step_ms * hold]
    first = next(images)
    first.save(out, save_all=True, append_images=images, duration=durations, loop=0, optimize=False)


def _write_mp4(frames: Iterator[np.ndarray], out: Path, fps: int, hold: int) -> None:
    """Raw RGB frames piped to ffmpeg (H.264, yuv420p; odd sizes padded by a pixel); the last one held."""
    first = next(frames)
    h, w = first.shape[:2]
    ffmpeg = shutil.which("ffmpeg") or "ffmpeg"
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}"]
    cmd += ["-r", str(fps), "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p"]
    cmd += ["-vcodec", "libx264", "-an", str(out)]
    with subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        assert proc.stdin is not None and proc.stderr is not None
        try:
            last = first
            proc.stdin.write(first.tobytes())
            for f in frames:
                proc.stdin.write(f.tobytes())
                last = f
            for _ in range(hold - 1):
                proc.stdin.write(last.tobytes())
            proc.stdin.close()
        except BrokenPipeError:
            pass  # ffmpeg stopped early: its own message follows
        err = proc.stderr.read().decode(errors="replace").strip()
        if proc.wait() != 0:
            raise OSError(f"ffmpeg failed: {err.splitlines()[-1] if err else f'exit {proc.returncode}'}")
