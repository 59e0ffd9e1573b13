"""Arenas: seeded 60 x 60 m terrains (heightmap + obstacle lists), the obstacle-square count, cached loading.

A terrain is a heightmap on a ``CELL_M`` = 0.1 m grid over the arena plus a ``PAD_M`` margin
(nodes at ``ORIGIN_M + i * CELL_M``), and the obstacle lists the heightmap was built from:

* ``rocks`` (K, 4): x, y, radius, height of the rocks bigger than the wheels can climb
  (height > 0.5 m). They are in the heightmap (the ground sensors see them) *and* are
  pymunk collision circles (touching one = ``crash``).
* climbable stones (height < 0.5 m: MSL climbs about a wheel diameter), the stones of the rough
  patches and the ground's roughness live only in the heightmap: they shake the suspension and
  the ground-sensor readings. ``rough_patches`` (P, 4): x, y, radius, noise amplitude -- cobble
  fields the rover crosses (stones up to 0.45 m) and boulder fields (amplitude 0; stones of
  0.55-0.9 m that tip the rover over).
* ``holes`` (J, 3): x, y, radius disks, heightmap ``HOLE_FLOOR_M`` = -3 m (a wheel over one = ``hole``).
* ``walls`` (M, 5): x0, y0, x1, y1, radius segments just outside the west and north edges
  (pymunk collision segments); the east and south edges are cliffs (the ground ends).

``obstacle_clearance`` is the exact distance (m, capped at 5 m) from each node to the nearest
collision shape (rocks and walls -- what the lateral IR sensors can see; holes are invisible
to them), computed from the same geometry that becomes the pymunk shapes.

Named arenas are built by :mod:`plant.arena` (the terrain recipe); :func:`flat_terrain` builds
hand-made scenes for tests and demos.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from firmware_model.spec import ARENA_SIZE_M, GRID_SQUARE_M, GRID_SQUARES
from plant import clip

CELL_M = 0.1
PAD_M = 6.0
ORIGIN_M = -PAD_M
N_NODES = round((ARENA_SIZE_M + 2 * PAD_M) / CELL_M) + 1  #: 721 nodes per side
INV_CELL = 1.0 / CELL_M  #: metres -> grid coordinates
BILINEAR_TOP = N_NODES - 1.000001  #: bilinear samples clip their grid coordinates to [0, this]: a cell on the map
HOLE_FLOOR_M = -3.0
WALL_HEIGHT_M = 1.5
WALL_RADIUS_M = 0.25
CLEARANCE_CAP_M = 5.0
ARENA_SEED = 2011
_CORNERS = np.array([0, 1, N_NODES, N_NODES + 1])  #: flat offsets of a cell's 4 nodes (bilinear)
BOULDER_FIELD_NOISE_M = 0.0  #: a rough patch with this noise amplitude is a boulder field (the others: cobbles)
OBSTACLE_SQUARE_TARGET = {"original": 37, "rough": 37, "obstacles": 91}


@dataclass(frozen=True, eq=False)
class Terrain:
    """One arena: heightmap, clearance field and obstacle lists (see the module docstring)."""

    name: str
    seed: int
    heights: np.ndarray  #: (N_NODES, N_NODES) float32, [iy, ix]
    obstacle_clearance: np.ndarray  #: (N_NODES, N_NODES) float32, metres, capped
    rocks: np.ndarray  #: (K, 4) x, y, radius, height (collision rocks)
    holes: np.ndarray  #: (J, 3) x, y, radius
    walls: np.ndarray  #: (M, 5) x0, y0, x1, y1, radius
    obstacle_squares: np.ndarray  #: (20, 20) bool [ix, iy]: square covered by a rock or hole
    rough_patches: np.ndarray  #: (P, 4) x, y, radius, noise amplitude (``BOULDER_FIELD_NOISE_M``: a boulder field)

    @property
    def n_obstacle_squares(self) -> int:
        """Squares of the 20 x 20 grid covered by obstacles (paper eq. 3's S_obstacles)."""
        return int(self.obstacle_squares.sum())

    @property
    def boulder_fields(self) -> np.ndarray:
        """(Q, 4) the rough patches that tip the rover over (noise amplitude ``BOULDER_FIELD_NOISE_M``)."""
        return self.rough_patches[self.rough_patches[:, 3] == BOULDER_FIELD_NOISE_M]

    @property
    def cobble_fields(self) -> np.ndarray:
        """(P - Q, 4) the rough patches the rover crosses."""
        return self.rough_patches[self.rough_patches[:, 3] != BOULDER_FIELD_NOISE_M]

    @property
    def heights_flat(self) -> np.ndarray:
        """The heightmap raveled (for ``np.take`` with flat indices ``iy * N_NODES + ix``)."""
        return self.heights.reshape(-1)

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear terrain height (m) at world points (float64 out; points clipped to the map)."""
        return bilinear(self.heights, x, y)

    def height_at_xy(self, xy: np.ndarray) -> np.ndarray:
        """:meth:`height_at` of points given as one (2, ...) float64 array (x row, y row)."""
        return bilinear_xy(self.heights, xy)

    def hazard_distance(self, x: float, y: float) -> float:
        """Distance (m) from a point to the nearest collision shape, hole, cliff edge or dangerous rough patch
        (for start poses)."""
        d = min(ARENA_SIZE_M - float(x), float(y))  # east and south cliffs
        for cx, cy, r, _h in self.rocks:
            d = min(d, float(np.hypot(x - cx, y - cy) - r))
        for cx, cy, r in self.holes:
            d = min(d, float(np.hypot(x - cx, y - cy) - r))
        for x0, y0, x1, y1, r in self.walls:
            d = min(d, float(segment_distance(np.array([x]), np.array([y]), x0, y0, x1, y1)[0] - r))
        for cx, cy, r, _amp in self.boulder_fields:
            d = min(d, float(np.hypot(x - cx, y - cy) - r))
        return d


def bilinear(grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear sample of a node grid at world coordinates (clipped to the grid)."""
    return bilinear_xy(grid, np.stack([np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)]))


def bilinear_xy(grid: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """:func:`bilinear` at points given as one (2, ...) float64 array (x row, y row): x and y in one pass each."""
    gxy = clip((xy - ORIGIN_M) * INV_CELL, 0.0, BILINEAR_TOP)
    ixy = gxy.astype(np.int64)
    fxy = gxy - ixy
    base = ixy[1] * N_NODES
    base += ixy[0]
    h = grid.reshape(-1).take(base + _CORNERS.reshape((4,) + (1,) * base.ndim)).astype(np.float64)  # h00 h01 h10 h11
    one_minus = 1 - fxy
    rows = h[0::2] * one_minus[0] + h[1::2] * fxy[0]  # (h00, h10) * (1 - fx) + (h01, h11) * fx
    return rows[0] * one_minus[1] + rows[1] * fxy[1]


def segment_distance(px: np.ndarray, py: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    dx, dy = x1 - x0, y1 - y0
    t = np.clip(((px - x0) * dx + (py - y0) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
    return np.hypot(px - (x0 + t * dx), py - (y0 + t * dy))


def node_coords() -> np.ndarray:
    return ORIGIN_M + CELL_M * np.arange(N_NODES)


def window(cx: float, cy: float, reach: float) -> tuple[slice, slice]:
    lo_x = max(0, int(np.floor((cx - reach - ORIGIN_M) / CELL_M)))
    hi_x = min(N_NODES, int(np.ceil((cx + reach - ORIGIN_M) / CELL_M)) + 1)
    lo_y = max(0, int(np.floor((cy - reach - ORIGIN_M) / CELL_M)))
    hi_y = min(N_NODES, int(np.ceil((cy + reach - ORIGIN_M) / CELL_M)) + 1)
    return slice(lo_y, hi_y), slice(lo_x, hi_x)


def value_noise(rng: np.random.Generator, step_m: float) -> np.ndarray:
    """Unit-variance-ish smooth noise on the node grid: normals every ``step_m``, bilinear in between."""
    s = step_m / CELL_M
    n_coarse = int(np.ceil(N_NODES / s)) + 2
    coarse = rng.standard_normal((n_coarse, n_coarse))
    g = np.arange(N_NODES) / s
    i0 = g.astype(np.int64)
    f = g - i0
    rows = coarse[i0] * (1 - f)[:, None] + coarse[i0 + 1] * f[:, None]
    return rows[:, i0] * (1 - f)[None, :] + rows[:, i0 + 1] * f[None, :]


def cap_heights(X: np.ndarray, Y: np.ndarray, cx: float, cy: float, r: float, hh: float) -> np.ndarray:
    """Height of a rock's spherical-ish cap (radius ``r``, height ``hh``) at the nodes ``X``, ``Y`` (0 outside)."""
    d2 = ((X - cx) ** 2 + (Y - cy) ** 2) / (r * r)
    return hh * np.sqrt(np.clip(1.0 - d2, 0.0, None))


def disk_squares(cx: float, cy: float, r: float) -> set[tuple[int, int]]:
    """Exploration squares (ix, iy) inside the arena that a disk overlaps."""
    out = set()
    lo_x, hi_x = int(np.floor((cx - r) / GRID_SQUARE_M)), int(np.floor((cx + r) / GRID_SQUARE_M))
    lo_y, hi_y = int(np.floor((cy - r) / GRID_SQUARE_M)), int(np.floor((cy + r) / GRID_SQUARE_M))
    for ix in range(max(0, lo_x), min(GRID_SQUARES - 1, hi_x) + 1):
        for iy in range(max(0, lo_y), min(GRID_SQUARES - 1, hi_y) + 1):
            nx = min(max(cx, ix * GRID_SQUARE_M), (ix + 1) * GRID_SQUARE_M)
            ny = min(max(cy, iy * GRID_SQUARE_M), (iy + 1) * GRID_SQUARE_M)
            if (nx - cx) ** 2 + (ny - cy) ** 2 < r * r:
                out.add((ix, iy))
    return out


def assemble(
    name: str,
    seed: int,
    h: np.ndarray,
    clear: np.ndarray,
    rocks: Sequence[tuple[float, ...]],
    holes: Sequence[tuple[float, ...]],
    walls: Sequence[tuple[float, ...]],
    covered: Iterable[tuple[int, int]],
    patches: Iterable[tuple[float, ...]] = (),
) -> Terrain:
    """The :class:`Terrain` of a generated or hand-built arena (arrays in their stored dtypes and shapes)."""
    squares = np.zeros((GRID_SQUARES, GRID_SQUARES), dtype=bool)
    for ix, iy in covered:
        squares[ix, iy] = True
    return Terrain(
        name=name,
        seed=seed,
        heights=np.ascontiguousarray(h, dtype=np.float32),
        obstacle_clearance=np.ascontiguousarray(np.clip(clear, 0.0, CLEARANCE_CAP_M), dtype=np.float32),
        rocks=np.array(rocks, dtype=np.float64).reshape(-1, 4),
        holes=np.array(holes, dtype=np.float64).reshape(-1, 3),
        walls=np.array(walls, dtype=np.float64).reshape(-1, 5),
        obstacle_squares=squares,
        rough_patches=np.array(list(patches), dtype=np.float64).reshape(-1, 4),
    )


def flat_terrain(
    height_fn: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    rocks: Iterable[tuple[float, ...]] = (),
    holes: Iterable[tuple[float, ...]] = (),
    walls: Iterable[tuple[float, ...]] = (),
    name: str = "scene",
) -> Terrain:
    """A hand-built scene: heights from ``height_fn(X, Y)`` (default flat 0) plus the given obstacles.

    For tests and demos: rocks ``(x, y, r, h)``, holes ``(x, y, r)``, walls ``(x0, y0, x1, y1, r)``.
    No cliffs: the map ends at ``-PAD_M`` / ``60 + PAD_M`` with flat ground.
    """
    coords = node_coords()
    X, Y = np.meshgrid(coords, coords)
    h = np.zeros_like(X) if height_fn is None else np.asarray(height_fn(X, Y), dtype=np.float64) * np.ones_like(X)
    clear = np.full((N_NODES, N_NODES), CLEARANCE_CAP_M)
    for cx, cy, r, hh in rocks:
        h = h + cap_heights(X, Y, cx, cy, r, hh)
        np.minimum(clear, np.hypot(X - cx, Y - cy) - r, out=clear)
    for cx, cy, r in holes:
        h[(X - cx) ** 2 + (Y - cy) ** 2 < r * r] = HOLE_FLOOR_M
    for x0, y0, x1, y1, wr in walls:
        d = segment_distance(X, Y, x0, y0, x1, y1) - wr
        h[d < 0] = WALL_HEIGHT_M
        np.minimum(clear, d, out=clear)
    covered: set[tuple[int, int]] = set()
    rocks, holes, walls = list(rocks), list(holes), list(walls)
    for o in rocks + holes:
        covered |= disk_squares(o[0], o[1], o[2])
    return assemble(name, 0, h, clear, list(rocks), list(holes), list(walls), covered)
