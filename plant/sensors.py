"""IR sensor models, vectorised over rovers: 12 ground rays against the heightmap, 6 lateral cones.

Ground sensors (Sharp GP2Y0A700-like): each ray leaves the mast head and is marched
against the heightmap in ``RAY_STEPS`` = 14 horizontal steps of ``RAY_STEP_M`` = 0.25 m from
``RAY_U0_M`` = 0.7 m to 3.95 m (nearest node, 0.1 m); the first step below the terrain brackets
the hit, which is then placed by linear interpolation of the height gap (features shorter than
a step along the ray can slip between samples; collision rocks are >= 1.1 m across). The
down angle of ray j is ``45 deg - pitch * cos(az_j) - roll * sin(az_j)`` (the mast tilts with
the body). Slant
distance d -> voltage ``V = 265 / d_cm + 0.10`` (the datasheet fit over 105..553 cm) ->
reading ``r = (V - V(553)) / (V(105) - V(553))`` in [0, 1] (1 closer than 105 cm), plus
noise ``GROUND_NOISE_SIGMA * n`` (counter-based, :mod:`plant.noise`). No hit within
553 cm (holes, cliffs, beyond the march) = no return = count 0. Flat ground: d = 3.11 m,
r = 0.18; a rock cutting d to 2.4 m: r = 0.31.

How the march is computed (the result is the same as marching all 14 steps of every ray):
for many rays (``_TWO_STAGE_MIN_RAYS``) steps 0..7 go first and steps 8..13 only for the rays
not yet below the terrain (97 % are below by step 7), and the first step below is found
from the flags as a bit pattern (:func:`_first_below`); positions and headings enter as
(2, N) arrays (x, y) and (cos, sin) so both coordinates share each numpy pass.

Lateral sensors (Sharp GP2Y3A003-like, binary): each is a 3 m cone of 33 deg; it fires
when any collision shape (rock or wall; holes are invisible to it) intrudes. The cone is
covered by ``LATERAL_POINTS`` disks (2 rays x 4 ranges, radius ``LATERAL_DISK_M``) tested
against the terrain's exact clearance field (distance to the same geometry that makes the
pymunk shapes). One gather per disk, 48 per rover, only for rovers with a shape within
reach of their centre (one look-up each); no per-rover Python.
"""

from __future__ import annotations

import numpy as np

from plant import clip
from plant.rover import (
    GROUND_AZIMUTH_DEG,
    GROUND_DOWN_DEG,
    GROUND_RANGE_MAX_CM,
    GROUND_RANGE_MIN_CM,
    LATERAL_AXIS_DEG,
    LATERAL_MOUNT_XY,
    LATERAL_OPENING_DEG,
    LATERAL_RANGE_M,
    MAST_HEIGHT_M,
    MAST_X_M,
    N_GROUND_RAYS,
    N_LATERAL_SENSORS,
)
from plant.terrain import CELL_M, N_NODES, ORIGIN_M, Terrain

RAY_U0_M = 0.7  #: first march step (horizontal from the mast): the ray is 1.5 m above ground there
RAY_STEP_M = 0.25
RAY_STEPS = 14  #: last step 3.95 m: past the 5.53 m slant reach at 45 deg (3.91 m)
_U = (RAY_U0_M + RAY_STEP_M * np.arange(RAY_STEPS)).astype(np.float32)
_U_CELLS = (_U / CELL_M).astype(np.float32)
_AZ = np.deg2rad(GROUND_AZIMUTH_DEG)
_COS_AZ, _SIN_AZ = np.cos(_AZ), np.sin(_AZ)
_SIN_AZ_SIGNED = np.stack([-_SIN_AZ, _SIN_AZ])[:, None, :]  #: (2, 1, 12): -sa for x, +sa for y
_DOWN = np.deg2rad(GROUND_DOWN_DEG)
D_MAX_M = GROUND_RANGE_MAX_CM / 100.0
_MARGIN_M = float(_U[-1]) + 0.3
_MAST_LO, _MAST_HI = ORIGIN_M + _MARGIN_M, ORIGIN_M + (N_NODES - 1) * CELL_M - _MARGIN_M
_U64 = _U.astype(np.float64)
_POW2_F32 = (2.0 ** np.arange(RAY_STEPS)).astype(np.float32)
_LOWEST_BIT = np.array([0] + [(v & -v).bit_length() - 1 for v in range(1, 1 << RAY_STEPS)], dtype=np.intp)
_BITS_SEARCH_MIN_RAYS = 256  #: from this many rays on, _first_below uses the bit form instead of argmax
_TWO_STAGE_MIN_RAYS = 256  #: from this many rays on, steps >= _STAGE1_STEPS are marched only where needed
_STAGE1_STEPS = 8  #: on flat ground a ray is below the terrain at step 6 or 7 (97 % of rays on the arenas)
D_MIN_M = GROUND_RANGE_MIN_CM / 100.0


def volts_at(d_m: np.ndarray) -> np.ndarray:
    """The GP2Y0A700 fit V = 265 / d_cm + 0.10 (valid 105..553 cm)."""
    return 265.0 / (np.asarray(d_m) * 100.0) + 0.10


V_FAR = float(volts_at(np.array(D_MAX_M)))
V_NEAR = float(volts_at(np.array(D_MIN_M)))


def reading_at(d_m: np.ndarray) -> np.ndarray:
    """Slant distance (m) -> normalised reading in [0, 1] (noise-free); 1 when closer than 105 cm."""
    d = np.maximum(np.asarray(d_m, dtype=np.float64), D_MIN_M)
    return clip((volts_at(d) - V_FAR) / (V_NEAR - V_FAR), 0.0, 1.0)


def _first_below(below: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First march step below the terrain of each ray, and whether there is one, from (K, M) flags.

    Exactly ``below.argmax(axis=0)`` (0 when no step is below) and ``below.any(axis=0)``.
    For many rays the K <= 14 flags of a ray become one integer ``sum_k flag_k * 2**k``
    (a float32 matrix-vector product: every partial sum is an integer < 2**14, exact in any
    order) and the index is a table look-up of its lowest set bit -- argmax over axis 0
    loops per ray and cost ~5x more at N = 1000.
    """
    if below.shape[1] < _BITS_SEARCH_MIN_RAYS:
        first = below.argmax(axis=0)
        return first, below.take(first * below.shape[1] + np.arange(below.shape[1]))
    bits = (_POW2_F32 @ below.astype(np.float32)).astype(np.int32)
    return _LOWEST_BIT.take(bits), bits > 0


def _march(
    terrain: Terrain, steps: slice, dxy: np.ndarray, oxy: np.ndarray, z0: np.ndarray, slope: np.ndarray
) -> np.ndarray:
    """(k, M) height of the rays above the terrain at march ``steps`` (nearest node); per-ray inputs (2, M) / (M,)."""
    g = np.multiply.outer(_U_CELLS[steps], dxy)  # (k, 2, M)
    g += oxy
    ixy = g.astype(np.int32)
    idx = ixy[:, 1] * N_NODES
    idx += ixy[:, 0]
    gap = terrain.heights_flat.take(idx)  # terrain heights ...
    np.subtract(z0, gap, out=gap)
    gap -= np.multiply.outer(_U[steps], slope)  # ... -> ray height above the terrain
    return gap


def ground_ranges_xy(
    terrain: Terrain, xy: np.ndarray, cs: np.ndarray, z_body: np.ndarray, pitch: np.ndarray, roll: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Slant range (m) of the 12 ground rays of N rovers and whether each returned ((N, 12), (N, 12) bool),
    for positions ``xy`` = (x, y) and headings ``cs`` = (cos, sin) as (2, N) arrays.

    x and y go through each step as one array. The march arrays are laid out (step, ray) so
    every elementwise pass runs over N x 12 contiguous values.
    """
    n = xy.shape[1]
    m = n * N_GROUND_RAYS
    # origins clipped so that every march sample stays on the map (PAD_M > mast offset + last step)
    mxy = clip(xy + cs * MAST_X_M, _MAST_LO, _MAST_HI)
    z0 = (z_body + MAST_HEIGHT_M + MAST_X_M * np.sin(pitch)).astype(np.float32)
    # ray directions (c ca - s sa, s ca + c sa), written as sums: a - b is a + (-b) exactly
    dxy = cs[:, :, None] * _COS_AZ
    dxy += cs[::-1, :, None] * _SIN_AZ_SIGNED
    dxy = dxy.astype(np.float32).reshape(2, m)
    down = _DOWN - pitch[:, None] * _COS_AZ - roll[:, None] * _SIN_AZ  # (N, 12), contiguous
    slope = np.tan(down).astype(np.float32).reshape(m)
    oxy = np.repeat(((mxy - ORIGIN_M) * (1.0 / CELL_M) + 0.5).astype(np.float32), N_GROUND_RAYS, axis=1)  # nearest
    z0 = np.repeat(z0, N_GROUND_RAYS)
    if m < _TWO_STAGE_MIN_RAYS:
        gap = _march(terrain, slice(None), dxy, oxy, z0, slope)
    else:  # most rays are below the terrain by step 7: march the last steps only for the others
        gap = np.empty((RAY_STEPS, m), dtype=np.float32)
        gap[:_STAGE1_STEPS] = _march(terrain, slice(0, _STAGE1_STEPS), dxy, oxy, z0, slope)
        rest = np.flatnonzero(~(gap[:_STAGE1_STEPS] <= 0).any(axis=0))
        gap[_STAGE1_STEPS:] = 1.0  # never read for rays already below (their first step is earlier)
        if rest.size:
            gap[_STAGE1_STEPS:, rest] = _march(
                terrain, slice(_STAGE1_STEPS, None), dxy[:, rest], oxy[:, rest], z0[rest], slope[rest]
            )
    first, hit = _first_below(gap <= 0)
    after = first > 0
    prev = first - after  # the step before the first (step 0 itself when that is the first)
    at = np.arange(m)
    flat = gap.reshape(-1)
    g1 = flat.take(first * m + at).astype(np.float64)
    at += prev * m
    g0 = flat.take(at).astype(np.float64)
    denom = g0 - g1
    inside = after & (denom > 0)
    frac = np.divide(g0, denom, out=np.zeros(m), where=inside)
    frac *= RAY_STEP_M
    u_hit = _U64.take(prev)
    u_hit += frac  # + 0.0 where not inside (exact)
    slant = u_hit.reshape(n, N_GROUND_RAYS) / np.cos(down)
    has_return = hit.reshape(n, N_GROUND_RAYS) & (slant <= D_MAX_M)
    return slant, has_return


# --- lateral cones as disks of the clearance field ------------------------------------------
LATERAL_DISK_M = 0.45
_RANGES = np.array([0.45, 1.15, 1.85, LATERAL_RANGE_M - LATERAL_DISK_M])
_SPREAD = np.deg2rad(np.array([-LATERAL_OPENING_DEG / 4, LATERAL_OPENING_DEG / 4]))
_ang = np.deg2rad(LATERAL_AXIS_DEG)[:, None, None] + _SPREAD[None, :, None]  # (6, 2, 1)
_PX = (LATERAL_MOUNT_XY[:, 0, None, None] + _RANGES[None, None, :] * np.cos(_ang)).reshape(-1)
_PY = (LATERAL_MOUNT_XY[:, 1, None, None] + _RANGES[None, None, :] * np.sin(_ang)).reshape(-1)
LATERAL_POINTS = _PX.size // N_LATERAL_SENSORS  #: 8 disks per sensor
assert LATERAL_POINTS == 8, "lateral_bits_xy reads a sensor's disk flags as one 8-byte word"
LATERAL_POINTS_XY = np.stack([_PX, _PY], axis=1)  #: (48, 2) body-frame disk centres, sensor-major
_PY_SIGNED = np.stack([-_PY, _PY])[:, None, :]  #: (2, 1, 48): -py for x, +py for y
#: farthest any disk reaches from the rover centre (+ nearest-node rounding of both look-ups)
LATERAL_REACH_M = float(np.max(np.hypot(_PX, _PY)) + LATERAL_DISK_M + 2 * CELL_M)


def lateral_bits_xy(terrain: Terrain, xy: np.ndarray, cs: np.ndarray) -> np.ndarray:
    """(N, 6) int32 lateral bits (1: a rock or wall in the cone) of rovers at (2, N) positions ``xy``, headings ``cs``.

    Only rovers with a collision shape within ``LATERAL_REACH_M`` of their centre (one
    clearance look-up each) have their 48 disks tested; the others read all zeros.
    """
    n = xy.shape[1]
    clear = terrain.obstacle_clearance.reshape(-1)
    out = np.zeros((n, N_LATERAL_SENSORS), dtype=np.int32)
    cxy = clip(((xy - ORIGIN_M) * (1.0 / CELL_M) + 0.5).astype(np.int64), 0, N_NODES - 1)
    cell = cxy[1] * N_NODES
    cell += cxy[0]
    idx = np.flatnonzero(clear.take(cell) < LATERAL_REACH_M)
    if not idx.size:
        return out
    csi = cs[:, idx, None]
    gxy = csi * _PX  # disk centres (c px - s py + x, s px + c py + y), as sums: a - b is a + (-b) exactly
    gxy += csi[::-1] * _PY_SIGNED
    gxy += xy[:, idx, None]
    gxy -= ORIGIN_M - 0.5 * CELL_M
    gxy *= 1.0 / CELL_M
    ixy = clip(gxy.astype(np.int32), 0, N_NODES - 1)
    cells = ixy[1] * N_NODES
    cells += ixy[0]
    near = clear.take(cells) < LATERAL_DISK_M  # (k, 48) bool, sensor-major
    # any of a sensor's 8 disks: its 8 flag bytes read as one word (= any(axis=2), without a per-row loop)
    out[idx] = near.reshape(idx.size, N_LATERAL_SENSORS, LATERAL_POINTS).view(np.uint64)[:, :, 0] != 0
    return out
