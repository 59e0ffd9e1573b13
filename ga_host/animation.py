"""Animations of one trial: the rover's footprint moving over the arena, its 12 ground rays coloured by
activation (the thresholded ground input the firmware sees), the visited squares filling in.

The trial runs through the same code as every evaluation (``BatchPlant`` N = 1 + the batch firmware);
frames are drawn with matplotlib and written by its Pillow writer (.gif) or ffmpeg (.mp4, only where an
``ffmpeg`` binary exists).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.perceptron import (
    controller_step_batch,
    inputs_q12_batch,
    threshold_counts_batch,
    weights_with_bias_q14,
)
from firmware_model.spec import ARENA_SIZE_M, GRID_SQUARES
from plant.rover import GROUND_AZIMUTH_DEG, GROUND_DOWN_DEG, MAST_HEIGHT_M, MAST_X_M, N_GROUND_RAYS
from plant.terrain import CELL_M, N_NODES, ORIGIN_M, Terrain
from plant.world import BatchPlant

if TYPE_CHECKING:
    from matplotlib.artist import Artist

ANIMATION_SUFFIXES = (".gif", ".mp4")
ROVER_LENGTH_M, ROVER_WIDTH_M = 2.9, 2.7
RAY_REACH_M = MAST_HEIGHT_M / np.tan(np.radians(GROUND_DOWN_DEG))  #: flat-ground footprint of a ray


class AnimationError(ValueError):
    """An animation that cannot be written as asked (suffix, missing ffmpeg)."""


def record_trial(
    genome_q14: np.ndarray, terrain: Terrain, seed: int, trial: int, cycles: int, every: int
) -> dict[str, np.ndarray]:
    """Run one trial; every ``every`` cycles keep the pose, the ground inputs (active: the firmware's input
    is 1 -- a hole or a count at the threshold) and the visited squares."""
    g = np.asarray(genome_q14, dtype=np.int16).reshape(1, -1)
    prepared = (weights_with_bias_q14(g), threshold_counts_batch(g))
    plant = BatchPlant(terrain, seed, np.array([trial]), cycles)
    poses, active, visited = [], [], []
    for c in range(cycles):
        if plant.done[0]:
            break
        sensed = plant.sense()
        if c % every == 0:
            poses.append(plant.pose[0].copy())
            active.append(inputs_q12_batch(sensed, prepared[1])[0, :N_GROUND_RAYS] > 0)  # the firmware's own
            visited.append(plant.visited[0].copy())
        plant.step(controller_step_batch(sensed, g, prepared))
    return {"pose": np.array(poses), "active": np.array(active), "visited": np.array(visited)}


def write_animation(
    terrain: Terrain, rec: dict[str, np.ndarray], out: str | Path, title: str = "", fps: int = 10
) -> int:
    """Draw the recorded frames to ``out`` (.gif, or .mp4 with ffmpeg); returns the number of frames."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise AnimationError(f"{out}: use .gif (or .mp4 where ffmpeg is installed)")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise AnimationError(f"{out}: .mp4 needs ffmpeg, which is not installed here; use .gif")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.patches import Polygon

    fig, ax = plt.subplots(figsize=(4.5, 4.5), dpi=64)
    extent = (ORIGIN_M, ORIGIN_M + (N_NODES - 1) * CELL_M) * 2
    shade = np.clip(terrain.heights, -0.6, 1.6)[::4, ::4]  # 0.4 m cells: smooth enough for a GIF palette
    ax.imshow(shade, origin="lower", extent=extent, cmap="gist_earth", vmin=-0.6, vmax=1.6)
    ax.set_xlim(-1.5, ARENA_SIZE_M + 1.5)
    ax.set_ylim(-1.5, ARENA_SIZE_M + 1.5)
    ax.set_title(title or terrain.name, fontsize=9)
    squares = np.zeros((GRID_SQUARES, GRID_SQUARES))
    cover = ax.imshow(
        squares.T, origin="lower", extent=(0, ARENA_SIZE_M, 0, ARENA_SIZE_M), cmap="autumn_r", vmin=0, vmax=1, alpha=0.0
    )
    body = Polygon(np.zeros((4, 2)), closed=True, facecolor="white", edgecolor="black", lw=1)
    ax.add_patch(body)
    (path,) = ax.plot([], [], color="magenta", lw=1)
    n_rays = len(GROUND_AZIMUTH_DEG)
    rays = ax.scatter(np.zeros(n_rays), np.zeros(n_rays), s=22, c="k", edgecolors="black", linewidths=0.5, zorder=5)
    corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [ROVER_LENGTH_M / 2, ROVER_WIDTH_M / 2]
    az = np.radians(GROUND_AZIMUTH_DEG)
    pose, active, visited = rec["pose"], rec["active"], rec["visited"]

    def draw(i: int) -> tuple[Artist, ...]:
        x, y, h = pose[i]
        rot = np.array([[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]])
        body.set_xy(corners @ rot.T + [x, y])
        mast = np.array([x, y]) + rot @ [MAST_X_M, 0.0]
        pts = mast + RAY_REACH_M * np.stack([np.cos(h + az), np.sin(h + az)], axis=1)
        rays.set_offsets(pts)
        rays.set_color(["yellow" if a else "black" for a in active[i]])
        path.set_data(pose[: i + 1, 0], pose[: i + 1, 1])
        v = visited[i].reshape(GRID_SQUARES, GRID_SQUARES).astype(float)
        cover.set_data(v.T)
        cover.set_alpha(np.where(v.T > 0, 0.35, 0.0))
        return body, rays, path, cover

    anim = animation.FuncAnimation(fig, draw, frames=len(pose), blit=False)
    writer = animation.PillowWriter(fps=fps) if suffix == ".gif" else animation.FFMpegWriter(fps=fps)
    try:
        anim.save(str(out), writer=writer)
    finally:
        plt.close(fig)
    return len(pose)
