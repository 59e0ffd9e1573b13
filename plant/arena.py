"""The named arenas: the terrain recipe (every generator parameter in one table), the generator, cached loading.

The generator follows the paper's description ("many different rocks, cliffs, holes, walls and
areas of rough surface"); every parameter is in :data:`RECIPE` (``docs/parameters.md`` gives
the reasons). An arena is a name and an **arena seed**; each name's default arena is
``ARENA_SEED``, fixed like the paper's single environment; a trial seed only picks start poses
and noise. Obstacles -- ``RECIPE.holes`` holes first, then rocks and rock fields (overlapping
rocks: one obstacle) -- are added in seeded order until the number of 3 m squares of the
20 x 20 exploration grid they cover reaches the paper's figure (a placement that would
overshoot is skipped), so the counts are exactly 37 / 37 / 91. No passage is narrower than
``RECIPE.min_passage_m`` (the rover's 2.7 m width plus a margin, its point-turn diameter):
obstacles are that far apart (or overlap) and that far from the border
(:func:`passage_violations` checks it):

* ``original``: undulating ground, light roughness (2 cm), cobble and boulder fields, rocks, holes.
* ``rough``: the same obstacles and fields, extra roughness (4 + 3 cm layers), denser cobbles.
* ``obstacles``: ``original`` plus extra rocks, rock fields and holes up to 91 squares.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from firmware_model.spec import ARENA_SIZE_M
from plant import check_terrain
from plant.terrain import (
    ARENA_SEED,
    BOULDER_FIELD_NOISE_M,
    CLEARANCE_CAP_M,
    HOLE_FLOOR_M,
    N_NODES,
    OBSTACLE_SQUARE_TARGET,
    WALL_HEIGHT_M,
    WALL_RADIUS_M,
    Terrain,
    assemble,
    cap_heights,
    disk_squares,
    node_coords,
    segment_distance,
    value_noise,
    window,
)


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
    rock_field_size: tuple[int, int] = (3, 6)  #: rocks of a rock field (overlapping: one obstacle)
    p_hole: float = 0.15  #: each extra placement of ``obstacles``: a hole with this probability ...
    p_rock_field: float = 0.6  #: ... a rock field with this, else a single rock
    hole_radius_m: tuple[float, float] = (1.6, 2.2)  #: wider than the rover's wheel track: it cannot straddle one
    hole_second_lobe_p: float = 0.3  #: irregular holes: a second, overlapping lobe
    holes: int = 3  #: holes of an arena (placed first); ``obstacles`` adds more with probability p_hole
    min_passage_m: float = 4.0  #: obstacles (and the arena border) are this far apart or overlap (one obstacle)
    cobble_fields: int = 10  #: rough patches the rover can cross: cobble fields ...
    cobble_field_radius_m: tuple[float, float] = (3.0, 7.0)
    cobble_field_noise_m: float = 0.05  #: ... on value-noise ground (sd ~0.03 m) ...
    cobble_density_per_m2: float = 0.8  #: ... packed with cobbles (heightmap only) ...
    cobble_radius_m: tuple[float, float] = (0.2, 0.45)
    cobble_height_m: tuple[float, float] = (0.1, 0.45)  #: ... up to just under the 0.5 m climbable limit
    boulder_fields: int = 3  #: boulder fields that tip the rover over (bogie / rocker limits) ...
    boulder_field_radius_m: tuple[float, float] = (2.5, 4.0)
    boulder_density_per_m2: float = 1.0  #: ... packed with boulders (heightmap only, no collision shape) ...
    boulder_radius_m: tuple[float, float] = (0.25, 0.5)
    boulder_height_m: tuple[float, float] = (0.55, 0.9)  #: ... over the climbable limit: one under a wheel tips it
    patch_noise_step_m: float = 0.4  #: spacing of the patches' random heights
    patch_floor_m: float = -0.6  #: roughness never digs deeper than this (a hole is < -1 m)
    rough_extra_m: tuple[float, float] = (0.04, 0.03)  #: ``rough``: extra layers at 0.5 m and 0.2 m ...
    rough_patch_gain: float = 1.5  #: ... and its cobble fields this much denser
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


def _candidate(rng: np.random.Generator, hole: bool, rock: bool) -> tuple[bool, list[tuple[float, ...]]]:
    """One placement: (is_hole, disks) -- a hole (maybe two-lobed; always when ``hole``), a rock field or a rock
    (always one of these when ``rock``)."""
    x, y = rng.uniform(0.0, ARENA_SIZE_M, size=2)
    kind = rng.random()
    if hole or (not rock and kind < RECIPE.p_hole):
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
    rocks: list[tuple[float, ...]] = [(x, y, rng.uniform(*RECIPE.rock_radius_m), rng.uniform(*RECIPE.rock_height_m))]
    while len(rocks) < n:  # each next rock overlaps one already in the field
        px, py, pr, _ = rocks[int(rng.integers(len(rocks)))]
        r = rng.uniform(*RECIPE.rock_radius_m)
        a = rng.uniform(0, 2 * np.pi)
        d = (pr + r) * rng.uniform(0.5, 0.9)
        rocks.append((px + d * np.cos(a), py + d * np.sin(a), r, rng.uniform(*RECIPE.rock_height_m)))
    return False, rocks


def _place_obstacles(
    rng: np.random.Generator,
    target: int,
    rocks: list[tuple[float, ...]],
    holes: list[tuple[float, ...]],
    covered: set[tuple[int, int]],
    n_holes_first: int = 0,
    no_more_holes: bool = False,
) -> None:
    """Add collision rocks and holes (seeded order: ``n_holes_first`` holes first; then rocks only when
    ``no_more_holes``) until exactly ``target`` squares are covered.

    A placement that would overshoot the target or break the gap rule (:func:`_fits`) is
    skipped; ``RuntimeError`` if the target is not reached (never on the tested arena seeds).
    """
    n_holes = 0
    for _ in range(50000):
        if len(covered) >= target:
            return
        is_hole, parts = _candidate(rng, hole=n_holes < n_holes_first, rock=n_holes >= n_holes_first and no_more_holes)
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
    """(x, y, radius, noise amplitude) of the cobble fields, then of the boulder fields (``BOULDER_FIELD_NOISE_M``)."""
    out = []
    for count, radius, amp in (
        (RECIPE.cobble_fields, RECIPE.cobble_field_radius_m, RECIPE.cobble_field_noise_m),
        (RECIPE.boulder_fields, RECIPE.boulder_field_radius_m, BOULDER_FIELD_NOISE_M),
    ):
        for _ in range(count):
            r = rng.uniform(*radius)
            x, y = rng.uniform(r, ARENA_SIZE_M - r, size=2)
            out.append((float(x), float(y), float(r), float(amp)))
    return out


def _patch_rocks(
    rng: np.random.Generator, patches: Sequence[tuple[float, ...]], cobble_gain: float
) -> list[tuple[float, float, float, float]]:
    """The cobbles of the cobble fields and the boulders of the boulder fields (x, y, radius, height), uniform over
    each field's disk (heightmap only: the rover drives over them, and a boulder under a wheel tips it over)."""
    out = []
    for cx, cy, r, amp in patches:
        density, radius, height = (
            (RECIPE.cobble_density_per_m2 * cobble_gain, RECIPE.cobble_radius_m, RECIPE.cobble_height_m)
            if amp != BOULDER_FIELD_NOISE_M
            else (RECIPE.boulder_density_per_m2, RECIPE.boulder_radius_m, RECIPE.boulder_height_m)
        )
        for _ in range(round(density * np.pi * r * r)):
            rho, a = r * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
            out.append(
                (
                    float(cx + rho * np.cos(a)),
                    float(cy + rho * np.sin(a)),
                    rng.uniform(*radius),
                    rng.uniform(*height),
                )
            )
    return out


def _add_patches(
    h: np.ndarray, X: np.ndarray, Y: np.ndarray, patches: Sequence[tuple[float, ...]], rng: np.random.Generator
) -> None:
    """Value-noise roughness inside each cobble field, tapered to zero over its outer 30 %."""
    noise = value_noise(rng, RECIPE.patch_noise_step_m)
    for cx, cy, r, amp in patches:
        if amp == BOULDER_FIELD_NOISE_M:
            continue
        sy, sx = window(cx, cy, r)
        d = np.hypot(X[sy, sx] - cx, Y[sy, sx] - cy) / r
        taper = np.clip((1.0 - d) / 0.3, 0.0, 1.0)
        h[sy, sx] += np.maximum(amp * taper * noise[sy, sx], RECIPE.patch_floor_m)


def generate_terrain(name: str, seed: int = ARENA_SEED) -> Terrain:
    """Build the named arena from ``seed`` (same seed -> same bytes on every machine)."""
    check_terrain(name)
    # independent streams: ground, layout, roughness and extra obstacles never shift each other
    ss = np.random.SeedSequence([seed, 0x7E77A1])
    ground_ss, layout_ss, rough_ss, extra_ss, patch_ss = ss.spawn(5)
    coords = node_coords()
    X, Y = np.meshgrid(coords, coords)  # [iy, ix]

    g = np.random.default_rng(ground_ss)
    h = np.zeros((N_NODES, N_NODES))
    for _ in range(RECIPE.undulations):  # gentle undulation
        k = 2 * np.pi / g.uniform(*RECIPE.undulation_wavelength_m)
        a = g.uniform(0, 2 * np.pi)
        h += g.uniform(*RECIPE.undulation_amp_m) * np.sin(k * (np.cos(a) * X + np.sin(a) * Y) + g.uniform(0, 2 * np.pi))
    h += RECIPE.background_rough_m * value_noise(g, 0.5)
    small = [_small_rock(g) for _ in range(RECIPE.small_rocks)]

    rocks: list[tuple[float, ...]] = []
    holes: list[tuple[float, ...]] = []
    covered: set[tuple[int, int]] = set()
    _place_obstacles(
        np.random.default_rng(layout_ss), OBSTACLE_SQUARE_TARGET["original"], rocks, holes, covered, RECIPE.holes, True
    )
    if name == "obstacles":
        xr = np.random.default_rng(extra_ss)
        _place_obstacles(xr, OBSTACLE_SQUARE_TARGET["obstacles"], rocks, holes, covered)
        small += [_small_rock(xr) for _ in range(RECIPE.extra_small_rocks)]
    pr = np.random.default_rng(patch_ss)
    patches = _rough_patches(pr)
    gain = 1.0
    if name == "rough":
        rough_rng = np.random.default_rng(rough_ss)
        h += RECIPE.rough_extra_m[0] * value_noise(rough_rng, 0.5) + RECIPE.rough_extra_m[1] * value_noise(
            rough_rng, 0.2
        )
        gain = RECIPE.rough_patch_gain
    _add_patches(h, X, Y, patches, pr)
    stones = np.zeros_like(h)  # climbable stones lie side by side: the highest one counts, they do not stack
    for cx, cy, r, hh in small + _patch_rocks(pr, patches, gain):
        sy, sx = window(cx, cy, r)
        np.maximum(stones[sy, sx], cap_heights(X[sy, sx], Y[sy, sx], cx, cy, r, hh), out=stones[sy, sx])
    h += stones
    for cx, cy, r, hh in rocks:  # collision rocks: spherical-ish caps on the ground beneath them
        sy, sx = window(cx, cy, r)
        h[sy, sx] += cap_heights(X[sy, sx], Y[sy, sx], cx, cy, r, hh)
    for cx, cy, r in holes:
        sy, sx = window(cx, cy, r)
        inside = (X[sy, sx] - cx) ** 2 + (Y[sy, sx] - cy) ** 2 < r * r
        h[sy, sx][inside] = HOLE_FLOOR_M
    walls = [
        (-0.3, -0.3, -0.3, ARENA_SIZE_M + 0.3, WALL_RADIUS_M),
        (-0.3, ARENA_SIZE_M + 0.3, ARENA_SIZE_M + 0.3, ARENA_SIZE_M + 0.3, WALL_RADIUS_M),
    ]
    h[(X > ARENA_SIZE_M) | (Y < 0.0)] = HOLE_FLOOR_M  # cliffs east and south
    clear = np.full((N_NODES, N_NODES), CLEARANCE_CAP_M)
    for x0, y0, x1, y1, wr in walls:
        d = segment_distance(X, Y, x0, y0, x1, y1) - wr
        h[(d < 0) & (-0.3 - wr <= Y)] = WALL_HEIGHT_M
        np.minimum(clear, d, out=clear)
    h[(X < -0.3 - WALL_RADIUS_M) | (Y > ARENA_SIZE_M + 0.3 + WALL_RADIUS_M)] = HOLE_FLOOR_M
    for cx, cy, r, _hh in rocks:
        sy, sx = window(cx, cy, r + CLEARANCE_CAP_M)
        d = np.hypot(X[sy, sx] - cx, Y[sy, sx] - cy) - r
        np.minimum(clear[sy, sx], d, out=clear[sy, sx])
    return assemble(name, seed, h, clear, rocks, holes, walls, covered, patches)


def _small_rock(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A climbable rock (x, y, radius, height), heightmap only."""
    x, y = rng.uniform(0.0, ARENA_SIZE_M, 2)
    return (float(x), float(y), rng.uniform(*RECIPE.small_rock_radius_m), rng.uniform(*RECIPE.small_rock_height_m))


@functools.lru_cache(maxsize=16)
def load_terrain(name: str, seed: int = ARENA_SEED) -> Terrain:
    """The named arena, built once per process (cached)."""
    return generate_terrain(name, seed)
