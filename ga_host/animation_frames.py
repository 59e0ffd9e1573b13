"""The frames of ``rover animate``: one trial's recording drawn as RGB pixel arrays, fast.

The arena (terrain shading, axes, title) is drawn once and kept as a raster; each frame restores that
raster and draws only the moving parts on it (matplotlib blitting: ``copy_from_bbox`` / ``restore_region``
/ ``draw_artist`` on an Agg canvas): the path, the rover's footprint and heading, its 12 ground rays
coloured by the firmware's ground input (the visited squares join the raster when they change); the state
line (cycle counter, running or ended and why, speed, steering) is stamped from cached glyph rasters. No
pyplot: nothing global, nothing left open.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.spec import ARENA_SIZE_M, GRID_SQUARES
from plant.rover import (
    BODY_CENTER_X_M,
    BODY_LENGTH_M,
    BODY_WIDTH_M,
    GROUND_AZIMUTH_DEG,
    GROUND_DOWN_DEG,
    MAST_HEIGHT_M,
    MAST_X_M,
)
from plant.terrain import CELL_M, N_NODES, ORIGIN_M, Terrain

DEFAULT_SIZE_PX, DEFAULT_DPI = 480, 80  #: the frame's width = height in pixels; dots per inch (text and lines)
DEFAULT_FPS = 10
RAY_REACH_M = MAST_HEIGHT_M / np.tan(np.radians(GROUND_DOWN_DEG))  #: flat-ground distance mast -> ray's footprint
MARGIN_M = 1.5  #: the view beyond the arena's edges
FONT_PT = 9.0  #: text size (points: a larger --dpi gives larger text in the same pixels)
MIN_ARENA_SHARE = 0.4  #: the arena must keep this share of the frame's width and height after the text
RAY_ACTIVE, RAY_QUIET = "#ff2020", "white"  #: ground input 1 (a hole, or a count at the threshold) / 0
ENDED_RGB, RUNNING_RGB = (192, 0, 0), (0, 0, 0)  #: the state line's colour


@dataclass(frozen=True)
class TrialRecording:
    """One trial sampled every ``every`` cycles, plus its final state: per frame the cycle, the pose
    (x, y, heading), the 12 ground inputs (True = the firmware's input is 1), the visited squares, the body's
    forward speed (m/s) and the corner-wheel angle (deg, + = left), and whether the trial has ended (then
    ``cause``: crash, hole, tipover, or timeout once all cycles ran)."""

    cycle: np.ndarray  #: (F,) int
    pose: np.ndarray  #: (F, 3)
    active: np.ndarray  #: (F, 12) bool
    visited: np.ndarray  #: (F, GRID_SQUARES**2) bool
    speed: np.ndarray  #: (F,) m/s
    steer: np.ndarray  #: (F,) deg
    ended: np.ndarray  #: (F,) bool
    cause: str  #: how the trial ended (its last frame)
    cycles: int  #: cycles asked for

    def __len__(self) -> int:
        return len(self.cycle)


def state_line(rec: TrialRecording, i: int) -> str:
    """Frame ``i``'s state line: ``cycle 120/600  running  0.21 m/s  steer -12.5 deg``."""
    state = f"ENDED: {rec.cause}" if rec.ended[i] else "running"
    return (
        f"cycle {int(rec.cycle[i])}/{rec.cycles}  {state}  {float(rec.speed[i]):+.2f} m/s  "
        f"steer {float(rec.steer[i]):+.1f} deg"
    )


def arena_box(size: int, dpi: float) -> tuple[float, float, float, float]:
    """The arena axes' (left, bottom, width, height) in fractions of a ``size`` px frame at ``dpi``: room for the
    title and state lines above and the tick labels left and below; ValueError when too little is left."""
    font_px = FONT_PT * dpi / 72.0
    left, bottom, top, right = 3.6 * font_px, 2.4 * font_px, 3.4 * font_px, 1.0 * font_px
    width, height = 1 - (left + right) / size, 1 - (bottom + top) / size
    if min(width, height) < MIN_ARENA_SHARE:
        raise ValueError(
            f"{size} px at {dpi:g} dpi leaves the arena {100 * min(width, height):.0f} % of the frame beside the "
            "text; use a larger --size or a smaller --dpi"
        )
    return left / size, bottom / size, width, height


class GlyphStamp:
    """Monospaced text stamped from cached glyph rasters (each character drawn by matplotlib once), for the state
    line that changes every frame: matplotlib would lay out and rasterise its 50 glyphs anew each time."""

    FAMILY = "DejaVu Sans Mono"  #: shipped with matplotlib

    def __init__(self, dpi: float, points: float) -> None:
        self.dpi, self.points = dpi, points
        font_px = points * dpi / 72.0
        self.advance = 0.602 * font_px  #: DejaVu Sans Mono's advance width: 1233/2048 em
        self.cell_w, self.cell_h = int(np.ceil(self.advance + 2)), int(np.ceil(1.35 * font_px))
        self._cache: dict[tuple[str, bool], np.ndarray] = {}

    def _glyph(self, ch: str, bold: bool) -> np.ndarray:
        """The character's coverage (cell_h, cell_w) in 0..1, drawn by matplotlib on its own small canvas."""
        key = (ch, bold)
        if key not in self._cache:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            fig = Figure(figsize=(self.cell_w / self.dpi, self.cell_h / self.dpi), dpi=self.dpi, facecolor="white")
            canvas = FigureCanvasAgg(fig)
            fig.text(
                0.0,
                0.27,
                ch,
                family=self.FAMILY,
                fontsize=self.points,
                weight="bold" if bold else "normal",
                va="baseline",
            )
            canvas.draw()
            grey = np.asarray(canvas.buffer_rgba())[: self.cell_h, : self.cell_w, 0].astype(np.float32)
            self._cache[key] = 1.0 - grey / 255.0
        return self._cache[key]

    def stamp(self, rgb: np.ndarray, text: str, top: int, colour: tuple[int, int, int], bold: bool) -> None:
        """Blend ``text`` into the (H, W, 3) uint8 image ``rgb``, centred, its cells' top at row ``top``."""
        width = rgb.shape[1]
        x0 = (width - len(text) * self.advance) / 2
        ink = np.array(colour, dtype=np.float32)
        for k, ch in enumerate(text):
            if ch == " ":
                continue
            x = round(x0 + k * self.advance)
            cover = self._glyph(ch, bold)[: max(0, rgb.shape[0] - top), : max(0, width - x)]
            if x < 0 or not cover.size:
                continue
            region = rgb[top : top + cover.shape[0], x : x + cover.shape[1]]
            a = cover[..., None]
            region[:] = (region * (1.0 - a) + ink * a + 0.5).astype(np.uint8)


class FramePainter:
    """Draws frame ``i`` of a recording on a ``size`` x ``size`` pixel canvas at ``dpi`` (:meth:`frame`)."""

    def __init__(self, terrain: Terrain, rec: TrialRecording, title: str, size: int, dpi: float) -> None:
        from matplotlib import patheffects
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Polygon

        self.rec, self.size = rec, int(size)
        inches = self.size / dpi
        self.fig = fig = Figure(figsize=(inches, inches), dpi=dpi)
        self.canvas = FigureCanvasAgg(fig)
        if self.canvas.get_width_height() != (self.size, self.size):  # float inches * dpi fell short of a pixel
            fig.set_size_inches((self.size + 0.5) / dpi, (self.size + 0.5) / dpi)
        font_px = FONT_PT * dpi / 72.0
        self.ax = ax = fig.add_axes(arena_box(self.size, dpi))
        extent = (ORIGIN_M, ORIGIN_M + (N_NODES - 1) * CELL_M) * 2
        ax.imshow(
            np.clip(terrain.heights, -0.6, 1.6), origin="lower", extent=extent, cmap="gist_earth", vmin=-0.6, vmax=1.6
        )
        for x0, y0, x1, y1, _r in terrain.walls:
            ax.plot([x0, x1], [y0, y1], color="0.15", linewidth=2)
        ax.set_xlim(-MARGIN_M, ARENA_SIZE_M + MARGIN_M)
        ax.set_ylim(-MARGIN_M, ARENA_SIZE_M + MARGIN_M)
        ax.set_aspect("auto")
        ax.tick_params(labelsize=FONT_PT * 0.85, length=3, pad=2)
        fig.text(0.5, 1 - 0.9 * font_px / self.size, title or terrain.name, ha="center", va="top", fontsize=FONT_PT)
        outline = [patheffects.withStroke(linewidth=3.2, foreground="black")]
        self.cover = ax.imshow(
            np.zeros((GRID_SQUARES, GRID_SQUARES, 4)),
            origin="lower",
            extent=(0, ARENA_SIZE_M, 0, ARENA_SIZE_M),
            interpolation="nearest",
            animated=True,
        )
        (self.path,) = ax.plot([], [], color="magenta", lw=1.6, animated=True)
        self.rays = LineCollection([], linewidths=1.6, path_effects=outline, animated=True, zorder=5)
        ax.add_collection(self.rays)
        self.ray_tips = ax.scatter([], [], s=16, edgecolors="black", linewidths=0.8, animated=True, zorder=6)
        self.body = Polygon(np.zeros((5, 2)), closed=True, facecolor="white", edgecolor="black", lw=1.4)
        self.body.set_animated(True)
        self.body.set_zorder(7)
        ax.add_patch(self.body)
        self._stamp = GlyphStamp(dpi, FONT_PT)
        self._state_top = round(1.85 * font_px)  #: the state line's row, under the title
        self.state_text = ""  #: the state line of the frame drawn last
        self.canvas.draw()  # everything static, once
        self._arena = self.canvas.copy_from_bbox(fig.bbox)  #: the arena raster
        self._squares: bytes | None = None  #: the visited squares painted on ``self._background``
        self._background = self._arena
        half_l, half_w = BODY_LENGTH_M / 2, BODY_WIDTH_M / 2  # the footprint, its nose marking the heading
        nose = [half_l + 0.6, 0.0]
        corners = [[half_l, half_w], nose, [half_l, -half_w], [-half_l, -half_w], [-half_l, half_w]]
        self._outline = np.array(corners) + np.array([BODY_CENTER_X_M, 0.0])
        self._azimuth = np.radians(GROUND_AZIMUTH_DEG)
        self._yellow = np.array([1.0, 1.0, 0.0, 0.35])

    def draw(self, i: int) -> None:
        """Put frame ``i``'s picture on the canvas: the arena raster with the visited squares (redrawn only when
        they change), then the moving parts; its state line in ``state_text`` (:meth:`frame` stamps it)."""
        rec = self.rec
        x, y, h = rec.pose[i]
        rot = np.array([[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]])
        self.body.set_xy(self._outline @ rot.T + [x, y])
        mast = np.array([x, y]) + rot @ [MAST_X_M, 0.0]
        tips = mast + RAY_REACH_M * np.stack([np.cos(h + self._azimuth), np.sin(h + self._azimuth)], axis=1)
        colours = [RAY_ACTIVE if a else RAY_QUIET for a in rec.active[i]]
        self.rays.set_segments([np.array([mast, tip]) for tip in tips])
        self.rays.set_colors(colours)
        self.ray_tips.set_offsets(tips)
        self.ray_tips.set_facecolor(colours)
        self.path.set_data(rec.pose[: i + 1, 0], rec.pose[: i + 1, 1])
        self.state_text = state_line(rec, i)
        squares = rec.visited[i].tobytes()
        if squares != self._squares:  # a square more visited (a few dozen times a trial): a new background
            seen = rec.visited[i].reshape(GRID_SQUARES, GRID_SQUARES).T  # squares (ix, iy) -> rows y, columns x
            self.cover.set_data(np.where(seen[..., None], self._yellow, 0.0))
            self.canvas.restore_region(self._arena)
            self.ax.draw_artist(self.cover)
            self._background, self._squares = self.canvas.copy_from_bbox(self.fig.bbox), squares
        self.canvas.restore_region(self._background)
        for artist in (self.path, self.rays, self.ray_tips, self.body):
            self.ax.draw_artist(artist)

    def frame(self, i: int) -> np.ndarray:
        """Frame ``i`` as a (size, size, 3) uint8 RGB array, the state line stamped above the arena."""
        self.draw(i)
        rgb = np.asarray(self.canvas.buffer_rgba())[: self.size, : self.size, :3].copy()
        ended = bool(self.rec.ended[i])
        self._stamp.stamp(rgb, self.state_text, self._state_top, ENDED_RGB if ended else RUNNING_RGB, bold=ended)
        return rgb
