"""Arenas: seeded 60 x 60 m terrains (heightmap + obstacle lists), the obstacle-square count, cached loading.

A terrain is a heightmap on a ``CELL_M`` = 0.1 m grid over the arena plus a ``PAD_M`` margin
(nodes at ``ORIGIN_M + i * CELL_M``), and the obstacle lists the heightmap was built from:

* ``rocks`` (K, 4): x, y, radius, height of the rocks bigger than the wheels can climb
  (height > 0.5 m). They are in the heightmap (the ground sensors see them) *and* are
  pymunk collision circles (touching one = ``crash``).
* small rocks (height <= 0.35 m, MSL climbs about a wheel diameter) and roughness live only
  in the heightmap: they shake the suspension and the ground-sensor readings.
* ``holes`` (J, 3): x, y, radius disks, heightmap ``HOLE_FLOOR_M`` = -3 m (a wheel over one = ``hole``).
* ``walls`` (M, 5): x0, y0, x1, y1, radius segments just outside the west and north edges
  (pymunk collision segments); the east and south edges are cliffs (the ground ends).

``obstacle_clearance`` is the exact distance (m, capped at 5 m) from each node to the nearest
collision shape (rocks and walls -- what the lateral IR sensors can see; holes are invisible
to them), computed from the same geometry that becomes the pymunk shapes.

Named terrains (the paper's three tests). **Each name is one fixed arena** (arena seed
``ARENA_SEED``), like the paper's single environment; a trial seed only picks start poses
and noise. Obstacles are added in seeded order until the number of 3 m squares of the
20 x 20 exploration grid they cover reaches the paper's figure (an obstacle that would
overshoot is skipped), so the counts are exactly 37 / 37 / 91:

* ``original``: undulating ground, light roughness (2 cm), rocks and holes.
* ``rough``: the same obstacles, roughness x3 (6 cm) plus a finer 3 cm layer.
* ``obstacles``: ``original`` plus extra rocks and holes up to 91 squares.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from firmware_model.spec import ARENA_SIZE_M, GRID_SQUARE_M, GRID_SQUARES
from plant import check_terrain, clip

CELL_M = 0.1
PAD_M = 6.0
ORIGIN_M = -PAD_M
N_NODES = round((ARENA_SIZE_M + 2 * PAD_M) / CELL_M) + 1  #: 721 nodes per side
HOLE_FLOOR_M = -3.0
WALL_HEIGHT_M = 1.5
WALL_RADIUS_M = 0.25
CLEARANCE_CAP_M = 5.0
ARENA_SEED = 2011
_CORNERS = np.array([0, 1, N_NODES, N_NODES + 1])  #: flat offsets of a cell's 4 nodes (bilinear)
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
    rough_patches: np.ndarray  #: (P, 4) x, y, radius, amplitude of the rough patches (heightmap only)

    @property
    def n_obstacle_squares(self) -> int:
        """Squares of the 20 x 20 grid covered by obstacles (paper eq. 3's S_obstacles)."""
        return int(self.obstacle_squares.sum())

    @property
    def dangerous_patches(self) -> np.ndarray:
        """(Q, 4) the rough patches rough enough to tip the rover over."""
        return self.rough_patches[self.rough_patches[:, 3] >= RECIPE.dangerous_patch_amp_m]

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
            d = min(d, float(_segment_distance(np.array([x]), np.array([y]), x0, y0, x1, y1)[0] - r))
        for cx, cy, r, _amp in self.dangerous_patches:
            d = min(d, float(np.hypot(x - cx, y - cy) - r))
        return d


def bilinear(grid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear sample of a node grid at world coordinates (clipped to the grid)."""
    return bilinear_xy(grid, np.stack([np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)]))


def bilinear_xy(grid: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """:func:`bilinear` at points given as one (2, ...) float64 array (x row, y row): x and y in one pass each."""
    gxy = clip((xy - ORIGIN_M) * (1.0 / CELL_M), 0.0, N_NODES - 1.000001)
    ixy = gxy.astype(np.int64)
    fxy = gxy - ixy
    base = ixy[1] * N_NODES
    base += ixy[0]
    h = grid.reshape(-1).take(base + _CORNERS.reshape((4,) + (1,) * base.ndim)).astype(np.float64)  # h00 h01 h10 h11
    one_minus = 1 - fxy
    rows = h[0::2] * one_minus[0] + h[1::2] * fxy[0]  # (h00, h10) * (1 - fx) + (h01, h11) * fx
    return rows[0] * one_minus[1] + rows[1] * fxy[1]


def _segment_distance(px: np.ndarray, py: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    dx, dy = x1 - x0, y1 - y0
    t = np.clip(((px - x0) * dx + (py - y0) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
    return np.hypot(px - (x0 + t * dx), py - (y0 + t * dy))


def _node_coords() -> np.ndarray:
    return ORIGIN_M + CELL_M * np.arange(N_NODES)


def _window(cx: float, cy: float, reach: float) -> tuple[slice, slice]:
    lo_x = max(0, int(np.floor((cx - reach - ORIGIN_M) / CELL_M)))
    hi_x = min(N_NODES, int(np.ceil((cx + reach - ORIGIN_M) / CELL_M)) + 1)
    lo_y = max(0, int(np.floor((cy - reach - ORIGIN_M) / CELL_M)))
    hi_y = min(N_NODES, int(np.ceil((cy + reach - ORIGIN_M) / CELL_M)) + 1)
    return slice(lo_y, hi_y), slice(lo_x, hi_x)


def _value_noise(rng: np.random.Generator, step_m: float) -> np.ndarray:
    """Unit-variance-ish smooth noise on the node grid: normals every ``step_m``, bilinear in between."""
    s = step_m / CELL_M
    n_coarse = int(np.ceil(N_NODES / s)) + 2
    coarse = rng.standard_normal((n_coarse, n_coarse))
    g = np.arange(N_NODES) / s
    i0 = g.astype(np.int64)
    f = g - i0
    rows = coarse[i0] * (1 - f)[:, None] + coarse[i0 + 1] * f[:, None]
    return rows[:, i0] * (1 - f)[None, :] + rows[:, i0 + 1] * f[None, :]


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


@dataclass(frozen=True)
class TerrainRecipe:
    """Every parameter of the named arenas' generator, in one table (``docs/parameters.md`` gives the reasons).

    Lengths in metres. ``(lo, hi)`` pairs are uniform ranges drawn per item from the arena seed.
    """

    undulations: int = 4  #: sines of gentle ground undulation ...
    undulation_amp_m: tuple[float, float] = (0.1, 0.2)  #: ... of this amplitude ...
    undulation_wavelength_m: tuple[float, float] = (15.0, 40.0)  #: ... and wavelength
    background_rough_m: float = 0.02  #: value-noise roughness everywhere (0.5 m scale)
    small_rocks: int = 260  #: climbable rocks (heightmap only; MSL climbs about a wheel diameter) ...
    small_rock_radius_m: tuple[float, float] = (0.2, 0.5)
    small_rock_height_m: tuple[float, float] = (0.08, 0.35)
    rock_radius_m: tuple[float, float] = (0.5, 1.3)  #: collision rocks (pymunk circles), several sizes ...
    rock_height_m: tuple[float, float] = (0.6, 1.5)  #: ... all taller than the 0.5 m climbable limit
    rock_field_size: tuple[int, int] = (2, 5)  #: rocks of a rock field (overlapping: one obstacle)
    p_hole: float = 0.15  #: each placement: a hole with this probability ...
    p_rock_field: float = 0.5  #: ... a rock field with this, else a single rock
    hole_radius_m: tuple[float, float] = (1.6, 2.2)  #: wider than the rover's wheel track: it cannot straddle one
    hole_second_lobe_p: float = 0.3  #: irregular holes: a second, overlapping lobe
    min_holes: int = 2  #: holes placed first (each arena has at least this many)
    min_passage_m: float = 4.0  #: obstacles (and the arena border) are this far apart or overlap (one obstacle)
    mild_patches: int = 8  #: rough patches the rover can cross ...
    mild_patch_radius_m: tuple[float, float] = (3.0, 6.0)
    mild_patch_amp_m: float = 0.15  #: ... value-noise amplitude (sd ~0.1 m, peaks ~0.3 m: under the climb limit)
    dangerous_patches: int = 3  #: rough patches that tip the rover over (bogie / rocker limits) ...
    dangerous_patch_radius_m: tuple[float, float] = (2.5, 4.0)
    dangerous_patch_amp_m: float = 0.45  #: ... value-noise amplitude (sd ~0.3 m, peaks over 0.6 m)
    patch_noise_step_m: float = 0.4  #: spacing of the patches' random heights
    patch_floor_m: float = -0.6  #: roughness never digs deeper than this (a hole is < -1 m)
    rough_extra_m: tuple[float, float] = (0.04, 0.03)  #: ``rough``: extra layers at 0.5 m and 0.2 m ...
    rough_patch_gain: float = 1.5  #: ... and its mild patches this much rougher
    extra_small_rocks: int = 200  #: ``obstacles``: extra climbable rocks besides the extra collision obstacles


RECIPE = TerrainRecipe()


def _arena_gap(x: float, y: float, r: float) -> float:
    """Distance from a disk to the arena border (walls west and north, cliffs east and south)."""
    return min(x, y, ARENA_SIZE_M - x, ARENA_SIZE_M - y) - r


def passage_violations(disks: np.ndarray, min_passage_m: float = RECIPE.min_passage_m) -> list[str]:
    """Pairs of obstacle disks (x, y, r) closer than ``min_passage_m`` without overlapping, and disks nearer the
    border than that: every such gap is a passage too narrow for the rover (empty list: none)."""
    out = []
    d = np.asarray(disks, dtype=np.float64).reshape(-1, 3)
    for i, (x, y, r) in enumerate(d):
        if _arena_gap(x, y, r) < min_passage_m:
            out.append(f"disk {i} at ({x:.1f}, {y:.1f}) r {r:.2f}: {_arena_gap(x, y, r):.2f} m from the border")
        gaps = np.hypot(d[i + 1 :, 0] - x, d[i + 1 :, 1] - y) - r - d[i + 1 :, 2]
        for j in np.flatnonzero((gaps > 0) & (gaps < min_passage_m)):
            out.append(f"disks {i} and {i + 1 + j}: gap {gaps[j]:.2f} m")
    return out


def _fits(parts: list[tuple[float, float, float]], same_kind: np.ndarray, other_kind: np.ndarray) -> bool:
    """The gap rule for new disks: the border and other obstacles ``min_passage_m`` away; disks of the same kind
    may instead overlap (they join one obstacle); a rock never touches a hole."""
    gap_min = RECIPE.min_passage_m
    for k, (x, y, r) in enumerate(parts):
        if _arena_gap(x, y, r) < gap_min:
            return False
        same_kind = np.vstack([same_kind, np.array(parts[:k], dtype=np.float64).reshape(-1, 3)])
        if same_kind.size:
            g = np.hypot(same_kind[:, 0] - x, same_kind[:, 1] - y) - r - same_kind[:, 2]
            if np.any((g > 0) & (g < gap_min)):
                return False
        if other_kind.size and np.any(
            np.hypot(other_kind[:, 0] - x, other_kind[:, 1] - y) - r - other_kind[:, 2] < gap_min
        ):
            return False
    return True


def _candidate(rng: np.random.Generator, hole: bool) -> tuple[bool, list[tuple[float, ...]]]:
    """One placement: (is_hole, disks) -- a hole (maybe two-lobed; always when ``hole``), a rock field or a rock."""
    x, y = rng.uniform(0.0, ARENA_SIZE_M, size=2)
    kind = rng.random()
    if hole or kind < RECIPE.p_hole:
        r = rng.uniform(*RECIPE.hole_radius_m)
        holes = [(x, y, r)]
        if rng.random() < RECIPE.hole_second_lobe_p:
            a = rng.uniform(0, 2 * np.pi)
            holes.append((x + 0.8 * r * np.cos(a), y + 0.8 * r * np.sin(a), r * rng.uniform(0.6, 0.9)))
        return True, holes  # type: ignore[return-value]
    n = (
        int(rng.integers(RECIPE.rock_field_size[0], RECIPE.rock_field_size[1] + 1))
        if kind < (RECIPE.p_hole + RECIPE.p_rock_field)
        else 1
    )
    rocks = [(x, y, rng.uniform(*RECIPE.rock_radius_m), rng.uniform(*RECIPE.rock_height_m))]
    while len(rocks) < n:  # each next rock overlaps one already in the field
        px, py, pr, _ = rocks[int(rng.integers(len(rocks)))]
        r = rng.uniform(*RECIPE.rock_radius_m)
        a = rng.uniform(0, 2 * np.pi)
        d = (pr + r) * rng.uniform(0.5, 0.9)
        rocks.append((px + d * np.cos(a), py + d * np.sin(a), r, rng.uniform(*RECIPE.rock_height_m)))
    return False, rocks


def _place_obstacles(
    rng: np.random.Generator, target: int, rocks: list, holes: list, covered: set[tuple[int, int]], min_holes: int = 0
) -> None:
    """Add collision rocks and holes (seeded order, ``min_holes`` holes first) until exactly ``target`` squares are
    covered.

    A placement that would overshoot the target or break the gap rule (:func:`_fits`) is
    skipped; ``RuntimeError`` if the target is not reached (never on the tested arena seeds).
    """
    n_holes = 0
    for _ in range(50000):
        if len(covered) >= target:
            return
        is_hole, parts = _candidate(rng, hole=n_holes < min_holes)
        new = set()
        for p in parts:
            new |= disk_squares(p[0], p[1], p[2])
        if len(covered | new) > target:
            continue
        rock_disks = np.array([r[:3] for r in rocks], dtype=np.float64).reshape(-1, 3)
        hole_disks = np.array(holes, dtype=np.float64).reshape(-1, 3)
        same, other = (hole_disks, rock_disks) if is_hole else (rock_disks, hole_disks)
        if not _fits([p[:3] for p in parts], same, other):  # type: ignore[misc]
            continue
        covered |= new
        n_holes += is_hole
        (holes if is_hole else rocks).extend(parts)
    raise RuntimeError(f"obstacle placement did not reach {target} squares (reached {len(covered)})")


def _rough_patches(rng: np.random.Generator) -> list[tuple[float, float, float, float]]:
    """(x, y, radius, amplitude) of the mild and the dangerous rough patches."""
    out = []
    for count, radius, amp in (
        (RECIPE.mild_patches, RECIPE.mild_patch_radius_m, RECIPE.mild_patch_amp_m),
        (RECIPE.dangerous_patches, RECIPE.dangerous_patch_radius_m, RECIPE.dangerous_patch_amp_m),
    ):
        for _ in range(count):
            r = rng.uniform(*radius)
            x, y = rng.uniform(r, ARENA_SIZE_M - r, size=2)
            out.append((float(x), float(y), float(r), float(amp)))
    return out


def _add_patches(
    h: np.ndarray, X: np.ndarray, Y: np.ndarray, patches: list, rng: np.random.Generator, gain: float
) -> None:
    """Value-noise roughness inside each patch, tapered to zero over its outer 30 % (mild ones times ``gain``)."""
    noise = _value_noise(rng, RECIPE.patch_noise_step_m)
    for cx, cy, r, amp in patches:
        sy, sx = _window(cx, cy, r)
        d = np.hypot(X[sy, sx] - cx, Y[sy, sx] - cy) / r
        taper = np.clip((1.0 - d) / 0.3, 0.0, 1.0)
        a = amp * (gain if amp <= RECIPE.mild_patch_amp_m else 1.0)
        h[sy, sx] += np.maximum(a * taper * noise[sy, sx], RECIPE.patch_floor_m)


def generate_terrain(name: str, seed: int = ARENA_SEED) -> Terrain:
    """Build the named arena from ``seed`` (same seed -> same bytes on every machine)."""
    check_terrain(name)
    # independent streams: ground, layout, roughness and extra obstacles never shift each other
    ss = np.random.SeedSequence([seed, 0x7E77A1])
    ground_ss, layout_ss, rough_ss, extra_ss, patch_ss = ss.spawn(5)
    coords = _node_coords()
    X, Y = np.meshgrid(coords, coords)  # [iy, ix]

    g = np.random.default_rng(ground_ss)
    h = np.zeros((N_NODES, N_NODES))
    for _ in range(RECIPE.undulations):  # gentle undulation
        k = 2 * np.pi / g.uniform(*RECIPE.undulation_wavelength_m)
        a = g.uniform(0, 2 * np.pi)
        h += g.uniform(*RECIPE.undulation_amp_m) * np.sin(k * (np.cos(a) * X + np.sin(a) * Y) + g.uniform(0, 2 * np.pi))
    h += RECIPE.background_rough_m * _value_noise(g, 0.5)
    small = [_small_rock(g) for _ in range(RECIPE.small_rocks)]

    rocks: list = []
    holes: list = []
    covered: set[tuple[int, int]] = set()
    _place_obstacles(
        np.random.default_rng(layout_ss), OBSTACLE_SQUARE_TARGET["original"], rocks, holes, covered, RECIPE.min_holes
    )
    if name == "obstacles":
        xr = np.random.default_rng(extra_ss)
        _place_obstacles(xr, OBSTACLE_SQUARE_TARGET["obstacles"], rocks, holes, covered)
        small += [_small_rock(xr) for _ in range(RECIPE.extra_small_rocks)]
    pr = np.random.default_rng(patch_ss)
    patches = _rough_patches(pr)
    gain = 1.0
    if name == "rough":
        r = np.random.default_rng(rough_ss)
        h += RECIPE.rough_extra_m[0] * _value_noise(r, 0.5) + RECIPE.rough_extra_m[1] * _value_noise(r, 0.2)
        gain = RECIPE.rough_patch_gain
    _add_patches(h, X, Y, patches, pr, gain)
    for cx, cy, r, hh in small + rocks:  # spherical-ish caps
        sy, sx = _window(cx, cy, r)
        d2 = ((X[sy, sx] - cx) ** 2 + (Y[sy, sx] - cy) ** 2) / (r * r)
        cap = hh * np.sqrt(np.clip(1.0 - d2, 0.0, None))
        h[sy, sx] = np.maximum(h[sy, sx], h[sy, sx] + cap)
    for cx, cy, r in holes:
        sy, sx = _window(cx, cy, r)
        inside = (X[sy, sx] - cx) ** 2 + (Y[sy, sx] - cy) ** 2 < r * r
        h[sy, sx][inside] = HOLE_FLOOR_M
    walls = [
        (-0.3, -0.3, -0.3, ARENA_SIZE_M + 0.3, WALL_RADIUS_M),
        (-0.3, ARENA_SIZE_M + 0.3, ARENA_SIZE_M + 0.3, ARENA_SIZE_M + 0.3, WALL_RADIUS_M),
    ]
    h[(X > ARENA_SIZE_M) | (Y < 0.0)] = HOLE_FLOOR_M  # cliffs east and south
    clear = np.full((N_NODES, N_NODES), CLEARANCE_CAP_M)
    for x0, y0, x1, y1, wr in walls:
        d = _segment_distance(X, Y, x0, y0, x1, y1) - wr
        h[(d < 0) & (-0.3 - wr <= Y)] = WALL_HEIGHT_M
        np.minimum(clear, d, out=clear)
    h[(X < -0.3 - WALL_RADIUS_M) | (Y > ARENA_SIZE_M + 0.3 + WALL_RADIUS_M)] = HOLE_FLOOR_M
    for cx, cy, r, _hh in rocks:
        sy, sx = _window(cx, cy, r + CLEARANCE_CAP_M)
        d = np.hypot(X[sy, sx] - cx, Y[sy, sx] - cy) - r
        np.minimum(clear[sy, sx], d, out=clear[sy, sx])
    return _assemble(name, seed, h, clear, rocks, holes, walls, covered, patches)


def _small_rock(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A climbable rock (x, y, radius, height), heightmap only."""
    x, y = rng.uniform(0.0, ARENA_SIZE_M, 2)
    return (float(x), float(y), rng.uniform(*RECIPE.small_rock_radius_m), rng.uniform(*RECIPE.small_rock_height_m))


def _assemble(
    name: str,
    seed: int,
    h: np.ndarray,
    clear: np.ndarray,
    rocks: list,
    holes: list,
    walls: list,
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


@functools.lru_cache(maxsize=8)
def load_terrain(name: str, seed: int = ARENA_SEED) -> Terrain:
    """The named arena, built once per process (cached)."""
    return generate_terrain(name, seed)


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
    coords = _node_coords()
    X, Y = np.meshgrid(coords, coords)
    h = np.zeros_like(X) if height_fn is None else np.asarray(height_fn(X, Y), dtype=np.float64) * np.ones_like(X)
    clear = np.full((N_NODES, N_NODES), CLEARANCE_CAP_M)
    for cx, cy, r, hh in rocks:
        d2 = ((X - cx) ** 2 + (Y - cy) ** 2) / (r * r)
        h = h + hh * np.sqrt(np.clip(1.0 - d2, 0.0, None))
        np.minimum(clear, np.hypot(X - cx, Y - cy) - r, out=clear)
    for cx, cy, r in holes:
        h[(X - cx) ** 2 + (Y - cy) ** 2 < r * r] = HOLE_FLOOR_M
    for x0, y0, x1, y1, wr in walls:
        d = _segment_distance(X, Y, x0, y0, x1, y1) - wr
        h[d < 0] = WALL_HEIGHT_M
        np.minimum(clear, d, out=clear)
    covered: set[tuple[int, int]] = set()
    rocks, holes, walls = list(rocks), list(holes), list(walls)
    for o in rocks + holes:
        covered |= disk_squares(o[0], o[1], o[2])
    return _assemble(name, 0, h, clear, list(rocks), list(holes), list(walls), covered)
