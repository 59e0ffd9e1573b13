"""Sensing: the IR sensor models and the proprioceptive words, vectorised over rovers (12 ground rays against the
heightmap, 6 lateral cones, measured speed and wheel position) -> the integer sensor words.

Ground sensors (the paper's 12, with a Sharp GP2Y0A700's range): each ray leaves the mast head and is marched
against the heightmap in ``RAY_STEPS`` = 12 horizontal steps of ``RAY_STEP_M`` = 0.25 m from
``RAY_U0_M`` = 0.7 m to 3.45 m (nearest node, 0.1 m); the first step below the terrain brackets
the hit, which is then placed by linear interpolation of the height gap (features shorter than
a step along the ray can slip between samples; collision rocks are >= 1.1 m across). The
down angle of ray j is ``45 deg - pitch * cos(az_j) - roll * sin(az_j)`` (the mast tilts with
the body). A ray returns only down to ``GROUND_REACH_BELOW_M`` = 0.4 m below ground level (slant
``D_REACH_M`` = 3.68 m, paper II.A): no hit within it (holes, cliffs, a tilted body looking past the
ground) = no return = count 0. A hit at slant distance d reads ``r = 1 - d / D_REACH_M`` (linear in
range over the ray's reach, as the paper's ODE ray reports its contact depth: 0 at the reach, 1 at the
mast; calibrated against Fig. 4, ``docs/calibration.md``), plus noise ``GROUND_NOISE_SIGMA * n``
(counter-based, :mod:`plant.noise`). Flat ground: d = 3.11 m, r = 0.154; a 0.5 m rock face cutting d
to 2.4 m: r = 0.35.

Lateral sensors (Sharp GP2Y3A003-like, binary): each is a 3 m cone of 33 deg; it fires
when any collision shape (rock or wall; holes are invisible to it) intrudes. The cone is
covered by ``LATERAL_POINTS`` disks (2 rays x 4 ranges, radius ``LATERAL_DISK_M``) tested
against the terrain's exact clearance field (distance to the same geometry that makes the
pymunk shapes). One gather per disk, 48 per rover, only for rovers with a shape within
reach of their centre (one look-up each).

The words (``firmware_model.spec``; rounding half-up, ``floor(x + 0.5)``, never banker's, so
the words are the same on every platform):

* ground count (uint12): reading r in [0, 1] -> ``floor(r * 4095 + 0.5)``; a real return is
  never 0 (clipped to >= 1), 0 means "no return" (hole, cliff, out of reach);
* lateral bit: 0 / 1;
* speed word (uint12): ``floor((v / VMAX_M_S + 1) / 2 * 4095 + 0.5)`` clipped to 0..4095;
* wheel word (uint12): ``floor((angle / STEER_MAX_DEG + 1) / 2 * 4095 + 0.5)`` clipped.

How it is computed: compiled loops (the rules in :mod:`plant`) that stop each ray at its
first step below the terrain (the same result as marching all the steps); the
transcendentals they need (``sin(pitch)``, ``tan`` and ``cos`` of the down angles) are
vectorised numpy passes in :meth:`plant.world.BatchPlant.sense`. Positions and headings
enter as (2, N) arrays (x, y) and (cos, sin). The kernels run over ``rows``, the indices of
the live rovers (terminated rovers are compacted out of the work; their outputs are left as
they are: zeros for freshly allocated outputs).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.spec import ADC_MAX, STEER_MAX_DEG, VMAX_M_S
from plant.rover import (
    GROUND_AZIMUTH_DEG,
    GROUND_DOWN_DEG,
    GROUND_NOISE_SIGMA,
    GROUND_RANGE_MAX_CM,
    GROUND_REACH_BELOW_M,
    LATERAL_AXIS_DEG,
    LATERAL_MOUNT_XY,
    LATERAL_OPENING_DEG,
    LATERAL_RANGE_M,
    MAST_HEIGHT_M,
    MAST_X_M,
    N_GROUND_RAYS,
    N_LATERAL_SENSORS,
)
from plant.terrain import CELL_M, INV_CELL, N_NODES, ORIGIN_M

# --- ground rays ----------------------------------------------------------------------------
RAY_U0_M = 0.7  #: first march step (horizontal from the mast): the ray is 1.5 m above ground there
RAY_STEP_M = 0.25
RAY_STEPS = 12  #: last step 3.45 m: past the reach's horizontal extent (2.6 m at 45 deg, 3.2 m at 30 deg)
U_F32 = (RAY_U0_M + RAY_STEP_M * np.arange(RAY_STEPS)).astype(np.float32)  #: march steps (m)
U_CELLS_F32 = (U_F32 / CELL_M).astype(np.float32)  #: march steps (cells)
_U_F64 = U_F32.astype(np.float64)
AZ_RAD = np.deg2rad(GROUND_AZIMUTH_DEG)
COS_AZ, SIN_AZ = np.cos(AZ_RAD), np.sin(AZ_RAD)
_NEG_SIN_AZ = -SIN_AZ
DOWN_RAD = float(np.deg2rad(GROUND_DOWN_DEG))
D_MAX_M = GROUND_RANGE_MAX_CM / 100.0  #: the paper's "maximum reach of five and half meters"
#: slant reach: on flat ground a ray returns down to GROUND_REACH_BELOW_M below ground level (3.68 m)
D_REACH_M = float((MAST_HEIGHT_M + GROUND_REACH_BELOW_M) / np.sin(np.deg2rad(GROUND_DOWN_DEG)))
assert D_REACH_M <= D_MAX_M
_MARGIN_M = float(U_F32[-1]) + 0.3
MAST_LO_M, MAST_HI_M = ORIGIN_M + _MARGIN_M, ORIGIN_M + (N_NODES - 1) * CELL_M - _MARGIN_M


@njit(cache=True)
def ground_down(
    pitch: np.ndarray, roll: np.ndarray, rows: np.ndarray, lo: int, hi: int, down: np.ndarray, pitch_out: np.ndarray
) -> None:
    """The 12 rays' down angles ``45 deg - pitch cos(az) - roll sin(az)`` of rovers ``rows[lo:hi]`` into rows 0..
    of ``down``, their pitch into ``pitch_out`` (for numpy's ``tan``, ``cos`` and ``sin``).

    The rovers' own arrays are indexed by rover, the ray scratch by k - lo: a batch is
    sensed in cache-sized chunks of its live rovers.
    """
    for k in range(lo, hi):
        i = rows[k]
        p, r = pitch[i], roll[i]
        pitch_out[k - lo] = p
        for j in range(N_GROUND_RAYS):
            down[k - lo, j] = DOWN_RAD - p * COS_AZ[j] - r * SIN_AZ[j]


@njit(cache=True)
def ground_march(
    heights_flat: np.ndarray,
    xy: np.ndarray,
    cs: np.ndarray,
    z_body: np.ndarray,
    rows: np.ndarray,
    lo: int,
    hi: int,
    sin_pitch: np.ndarray,
    tan_down: np.ndarray,
    cos_down: np.ndarray,
    slant: np.ndarray,
    has_return: np.ndarray,
) -> None:
    """Slant range (m) and return flag of the 12 rays of rovers ``rows[lo:hi]`` into rows 0.. of ``slant`` /
    ``has_return`` (the per-ray inputs ``sin_pitch``, ``tan_down``, ``cos_down`` are indexed by k - lo too).

    Per ray: march the ``RAY_STEPS`` steps (nearest node, float32 as the heightmap) until the first
    step at or below the terrain; place the hit by linear interpolation of the height gap
    from the step before (no interpolation when the first step is already below); no step
    below, or a hit farther than ``D_REACH_M`` = no return (the range then reads the first step / the hit).
    """
    for k in range(lo, hi):
        i, r = rows[k], k - lo
        x, y, c, s = xy[0, i], xy[1, i], cs[0, i], cs[1, i]
        # mast origin clipped so every march sample stays on the map, as nearest-node coordinates
        mx = min(max(x + c * MAST_X_M, MAST_LO_M), MAST_HI_M)
        my = min(max(y + s * MAST_X_M, MAST_LO_M), MAST_HI_M)
        ox = np.float32((mx - ORIGIN_M) * INV_CELL + 0.5)
        oy = np.float32((my - ORIGIN_M) * INV_CELL + 0.5)
        z0 = np.float32(z_body[i] + MAST_HEIGHT_M + MAST_X_M * sin_pitch[r])
        for j in range(N_GROUND_RAYS):
            dx = np.float32(c * COS_AZ[j] + s * _NEG_SIN_AZ[j])
            dy = np.float32(s * COS_AZ[j] + c * SIN_AZ[j])
            slope = np.float32(tan_down[r, j])
            first = -1
            g_prev = np.float32(0.0)
            gap = np.float32(0.0)
            for q in range(RAY_STEPS):
                ix = np.int32(U_CELLS_F32[q] * dx + ox)
                iy = np.int32(U_CELLS_F32[q] * dy + oy)
                gap = (z0 - heights_flat[iy * N_NODES + ix]) - U_F32[q] * slope
                if gap <= 0:
                    first = q
                    break
                g_prev = gap
            if first > 0:
                g0 = np.float64(g_prev)
                denom = g0 - np.float64(gap)
                frac = g0 / denom * RAY_STEP_M if denom > 0 else 0.0
                u_hit = _U_F64[first - 1] + frac
            else:  # below at step 0, or no step below: the first step, not interpolated
                u_hit = _U_F64[0] + 0.0
            d = u_hit / cos_down[r, j]
            slant[r, j] = d
            has_return[r, j] = first >= 0 and d <= D_REACH_M


@njit(cache=True)
def ground_counts(
    slant: np.ndarray, has_return: np.ndarray, rows: np.ndarray, lo: int, hi: int, noise: np.ndarray, counts: np.ndarray
) -> None:
    """Slant ranges + unit noise -> uint12 ground counts of rovers ``rows[lo:hi]`` (0 where there is no return).

    ``slant`` and ``has_return`` are indexed by k - lo, ``noise`` and ``counts`` by rover.

    Reading ``r = clip((D_REACH_M - d) / D_REACH_M, 0, 1)``, plus ``sigma * noise``, clipped again,
    then ``clip(floor(r * 4095 + 0.5), 1, 4095)``.
    """
    for k in range(lo, hi):
        i = rows[k]
        for j in range(N_GROUND_RAYS):
            if not has_return[k - lo, j]:
                counts[i, j] = 0
                continue
            r = min(max((D_REACH_M - slant[k - lo, j]) / D_REACH_M, 0.0), 1.0)
            r = min(max(r + GROUND_NOISE_SIGMA * noise[i, j], 0.0), 1.0)
            counts[i, j] = np.int32(min(max(np.floor(r * ADC_MAX + 0.5), 1.0), float(ADC_MAX)))


# --- lateral cones ----------------------------------------------------------------------------
LATERAL_DISK_M = 0.45
_RANGES = np.array([0.45, 1.15, 1.85, LATERAL_RANGE_M - LATERAL_DISK_M])
_SPREAD = np.deg2rad(np.array([-LATERAL_OPENING_DEG / 4, LATERAL_OPENING_DEG / 4]))
_ang = np.deg2rad(LATERAL_AXIS_DEG)[:, None, None] + _SPREAD[None, :, None]  # (6, 2, 1)
_PX = (LATERAL_MOUNT_XY[:, 0, None, None] + _RANGES[None, None, :] * np.cos(_ang)).reshape(-1)
_PY = (LATERAL_MOUNT_XY[:, 1, None, None] + _RANGES[None, None, :] * np.sin(_ang)).reshape(-1)
_NEG_PY = -_PY
LATERAL_POINTS = _PX.size // N_LATERAL_SENSORS  #: 8 disks per sensor
LATERAL_POINTS_XY = np.stack([_PX, _PY], axis=1)  #: (48, 2) body-frame disk centres, sensor-major
#: farthest any disk reaches from the rover centre (+ nearest-node rounding of both look-ups)
LATERAL_REACH_M = float(np.max(np.hypot(_PX, _PY)) + LATERAL_DISK_M + 2 * CELL_M)
# the clearance field is float32: numpy compared it with these thresholds in float32
_REACH_F32 = np.float32(LATERAL_REACH_M)
_DISK_F32 = np.float32(LATERAL_DISK_M)
_DISK_ORIGIN = ORIGIN_M - 0.5 * CELL_M  #: nearest-node offset of the disk look-ups


@njit(cache=True)
def lateral_bits_into(
    clear_flat: np.ndarray, xy: np.ndarray, cs: np.ndarray, rows: np.ndarray, out: np.ndarray
) -> None:
    """(N, 6) int32 lateral bits of rovers ``rows``: 1 when any of a sensor's 8 disks is nearer a shape than its radius.

    Only rovers with a collision shape within ``LATERAL_REACH_M`` of their centre (one
    clearance look-up) test their disks; the others read zeros.
    """
    top = N_NODES - 1
    for i in rows:
        x, y, c, s = xy[0, i], xy[1, i], cs[0, i], cs[1, i]
        cx = min(max(int((x - ORIGIN_M) * INV_CELL + 0.5), 0), top)
        cy = min(max(int((y - ORIGIN_M) * INV_CELL + 0.5), 0), top)
        for q in range(N_LATERAL_SENSORS):
            out[i, q] = 0
        if not clear_flat[cy * N_NODES + cx] < _REACH_F32:
            continue
        for q in range(N_LATERAL_SENSORS):
            for p in range(q * LATERAL_POINTS, (q + 1) * LATERAL_POINTS):
                gx = (((c * _PX[p] + s * _NEG_PY[p]) + x) - _DISK_ORIGIN) * INV_CELL
                gy = (((s * _PX[p] + c * _PY[p]) + y) - _DISK_ORIGIN) * INV_CELL
                ix = min(max(int(gx), 0), top)
                iy = min(max(int(gy), 0), top)
                if clear_flat[iy * N_NODES + ix] < _DISK_F32:
                    out[i, q] = 1
                    break


# --- proprioception: measured speed and wheel position ----------------------------------------
_HALF_ADC = 0.5 * ADC_MAX


@njit(cache=True)
def proprio_words(forward: np.ndarray, delta: np.ndarray, speed: np.ndarray, wheel: np.ndarray) -> None:
    """Measured forward speed and corner angle -> uint12 speed and wheel words (``floor(x + 0.5)``, clipped)."""
    for i in range(forward.shape[0]):
        a = (forward[i] / VMAX_M_S + 1.0) * _HALF_ADC
        speed[i] = np.int32(min(max(np.floor(a + 0.5), 0.0), float(ADC_MAX)))
        b = (delta[i] / STEER_MAX_DEG + 1.0) * _HALF_ADC
        wheel[i] = np.int32(min(max(np.floor(b + 0.5), 0.0), float(ADC_MAX)))
