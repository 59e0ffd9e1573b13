"""Arena maps: heightmap shading, rocks, holes, walls, one trial's trajectory and visited squares (matplotlib)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.perceptron import controller_step_batch, threshold_counts_batch, weights_with_bias_q14
from firmware_model.spec import ARENA_SIZE_M, GRID_SQUARE_M, GRID_SQUARES
from plant import TERMINATION_NAMES
from plant.terrain import CELL_M, N_NODES, ORIGIN_M, Terrain
from plant.world import BatchPlant, TrialResults

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure


def trajectory(
    genome_q14: np.ndarray, terrain: Terrain, seed: int, trial: int, cycles: int
) -> tuple[np.ndarray, TrialResults]:
    """Run one trial (N = 1, the same code as the batch) -> ((cycles_run + 1, 3) poses, results)."""
    g = np.asarray(genome_q14, dtype=np.int16).reshape(1, -1)
    prepared = (weights_with_bias_q14(g), threshold_counts_batch(g))
    plant = BatchPlant(terrain, seed, np.array([trial]), cycles)
    poses = [plant.pose[0].copy()]
    for _ in range(cycles):
        if plant.done[0]:
            break
        plant.step(controller_step_batch(plant.sense(), g, prepared))
        poses.append(plant.pose[0].copy())
    return np.array(poses), plant.results()


def _legend_handles() -> list[Artist]:
    """The legend's entries (one per kind of thing on the map); the legend sits beside the arena, never over it."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    return [
        Line2D([], [], color="magenta", lw=1.2, label="trajectory"),
        Line2D([], [], marker="o", color="white", markeredgecolor="black", ls="", label="start"),
        Line2D([], [], marker="X", color="magenta", markeredgecolor="black", ls="", label="end"),
        Patch(facecolor="yellow", alpha=0.25, label="visited square"),
        Patch(fill=False, hatch="//", edgecolor="0.3", label="obstacle square"),
        Line2D([], [], marker="o", ls="", mfc="none", color="red", label="rock"),
        Line2D([], [], marker="o", ls="", mfc="none", color="black", label="hole"),
        Line2D([], [], color="0.15", lw=3, label="wall"),
        Line2D([], [], marker="o", ls="", mfc="none", color="darkorange", label="cobble field"),
        Line2D([], [], marker="o", ls="", mfc="none", color="purple", label="boulder field"),
    ]


def arena_figure(terrain: Terrain, poses: np.ndarray, result: TrialResults, title: str = "") -> Figure:
    """The map as a matplotlib figure: the arena axes first (``fig.axes[0]``), the colour bar right of it and
    the legend right of the colour bar, both outside the arena (constrained layout keeps them apart)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    fig = Figure(figsize=(10.4, 8), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)  # no pyplot: nothing global, nothing to close
    ax = fig.add_subplot()
    extent = (ORIGIN_M, ORIGIN_M + (N_NODES - 1) * CELL_M) * 2
    shade = np.clip(terrain.heights, -0.6, 1.6)
    img = ax.imshow(
        shade, origin="lower", extent=extent, cmap="gist_earth", vmin=-0.6, vmax=1.6, interpolation="nearest"
    )
    fig.colorbar(img, ax=ax, fraction=0.046, pad=0.02, label="terrain height (m; holes at -3 m shown as -0.6)")
    visited = result.visited[0].reshape(GRID_SQUARES, GRID_SQUARES)
    for ix in range(GRID_SQUARES):
        for iy in range(GRID_SQUARES):
            if terrain.obstacle_squares[ix, iy]:
                ax.add_patch(
                    Rectangle(
                        (ix * GRID_SQUARE_M, iy * GRID_SQUARE_M),
                        GRID_SQUARE_M,
                        GRID_SQUARE_M,
                        fill=False,
                        hatch="//",
                        edgecolor="0.3",
                        linewidth=0.0,
                    )
                )
            if visited[ix, iy]:
                ax.add_patch(
                    Rectangle(
                        (ix * GRID_SQUARE_M, iy * GRID_SQUARE_M),
                        GRID_SQUARE_M,
                        GRID_SQUARE_M,
                        color="yellow",
                        alpha=0.25,
                        linewidth=0,
                    )
                )
    for x, y, r, _h in terrain.rocks:
        ax.add_patch(Circle((x, y), r, fill=False, edgecolor="red", linewidth=1.0))
    for x, y, r in terrain.holes:
        ax.add_patch(Circle((x, y), r, fill=False, edgecolor="black", linewidth=0.8, linestyle="--"))
    for x0, y0, x1, y1, _r in terrain.walls:
        ax.plot([x0, x1], [y0, y1], color="0.15", linewidth=3)
    for fields, color in ((terrain.cobble_fields, "darkorange"), (terrain.boulder_fields, "purple")):
        for x, y, r, _amp in fields:
            ax.add_patch(Circle((x, y), r, fill=False, edgecolor=color, linewidth=0.9, linestyle=":"))
    ax.plot(poses[:, 0], poses[:, 1], color="magenta", linewidth=1.2)
    ax.plot(*poses[0, :2], marker="o", color="white", markeredgecolor="black")
    ax.plot(*poses[-1, :2], marker="X", color="magenta", markeredgecolor="black", markersize=9)
    ax.set_xlim(-1.5, ARENA_SIZE_M + 1.5)
    ax.set_ylim(-1.5, ARENA_SIZE_M + 1.5)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    cause = TERMINATION_NAMES[int(result.termination[0])]
    ax.set_title(
        title
        or f"{terrain.name}: fitness {result.fitness[0]:.3f}, "
        f"exploration {100 * result.exploration[0]:.1f} %, {cause} after {result.cycles_run[0]} cycles"
    )
    fig.legend(handles=_legend_handles(), loc="outside right upper", fontsize=8, title="map")
    return fig


def render_png(terrain: Terrain, poses: np.ndarray, result: TrialResults, out: str | Path, title: str = "") -> None:
    """Draw the arena and one trajectory to a PNG file (:func:`arena_figure`)."""
    arena_figure(terrain, poses, result, title).savefig(out)
