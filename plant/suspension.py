"""Analytic rocker-bogie: body height, pitch, roll and joint angles from the terrain under the six wheels.

Closed form per side (side view, x forward, z up; wheel-centre heights z = terrain + r at the
wheels' horizontal positions, which are taken as fixed in the body frame -- a small-angle
simplification):

* bogie (middle and rear wheel): ``beta = atan2(z_mid - z_rear, x_mid - x_rear)``; its pivot is
  the rigid offset (rear wheel -> bogie pivot) rotated by ``beta``;
* rocker (front wheel and bogie pivot): ``rho = atan2(z_front - z_bogie, x_front - x_bogie) - rho0``
  (``rho0`` its nominal angle); the rocker-body pivot is the rigid offset (bogie pivot -> rocker
  pivot) rotated by ``rho``;
* differential: the two rockers turn equal and opposite relative to the body, so the body
  pitch is their mean, ``pitch = (rho_L + rho_R) / 2``, and each rocker sits at
  ``+-(rho_L - rho_R) / 2`` relative to the body;
* roll from the two rocker-pivot heights over the mean wheel track, ``atan2(z_pL - z_pR, 2 * 1.107)``
  (each side's pivot height follows its wheels); body height = mean pivot height minus its
  nominal value (0 on flat ground at z = 0).

Accuracy of the small-angle form: on a uniform slope the pitch is exact at 0 deg and reads
~0.4 deg high at 10 deg, ~1.8 deg high at 20 deg (the wheels' horizontal spacing does not shrink).

Angles in radians, positive pitch = nose up, positive roll = left side up. Limits
(:mod:`plant.rover`): tilt (from pitch and roll) over 45 deg, a bogie more than 35 deg off its
rocker, or a rocker more than 25 deg off the body end the trial as ``tipover``; a wheel over
terrain lower than -1 m (a hole or cliff) anywhere across its width ends it as ``hole``.

The terrain under the wheels: :func:`wheel_heights` (a compiled loop, the rules in :mod:`plant`)
samples the heightmap bilinearly under each wheel centre and, for the hole test, at its two edges.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from plant.rover import (
    BOGIE_LIMIT_DEG,
    BOGIE_PIVOT_XZ,
    FRONT_X_M,
    HOLE_DEPTH_M,
    MIDDLE_X_M,
    N_WHEELS,
    REAR_X_M,
    ROCKER_LIMIT_DEG,
    ROCKER_PIVOT_XZ,
    TIPOVER_TILT_DEG,
    WHEEL_RADIUS_M,
    WHEEL_WIDTH_M,
    WHEEL_XY,
    WHEEL_Z_NOMINAL_M,
)
from plant.terrain import BILINEAR_TOP, INV_CELL, N_NODES, ORIGIN_M

_RB_X = BOGIE_PIVOT_XZ[0] - REAR_X_M  #: rear wheel -> bogie pivot
_RB_Z = BOGIE_PIVOT_XZ[1] - WHEEL_Z_NOMINAL_M
_BP_X = ROCKER_PIVOT_XZ[0] - BOGIE_PIVOT_XZ[0]  #: bogie pivot -> rocker pivot
_BP_Z = ROCKER_PIVOT_XZ[1] - BOGIE_PIVOT_XZ[1]
_FB_X = FRONT_X_M - BOGIE_PIVOT_XZ[0]
_RHO0 = float(np.arctan2(WHEEL_Z_NOMINAL_M - BOGIE_PIVOT_XZ[1], _FB_X))
_PIVOT_Z_FLAT = WHEEL_RADIUS_M + _RB_Z + _BP_Z  #: rocker pivot height on flat ground at z = 0
_TRACK_HALF_M = float(np.mean(np.abs(WHEEL_XY[:, 1])))  #: 1.107 m
_COS_TILT_MIN = float(np.cos(np.deg2rad(TIPOVER_TILT_DEG)))
_BOGIE_LIMIT = float(np.deg2rad(BOGIE_LIMIT_DEG))
_ROCKER_LIMIT = float(np.deg2rad(ROCKER_LIMIT_DEG))
_MR_X = MIDDLE_X_M - REAR_X_M  #: rear wheel -> middle wheel (the bogie's base)
_ROLL_BASE_M = 2.0 * _TRACK_HALF_M


# --- wheels: terrain heights under the six wheels --------------------------------------------
_WHEEL_X = WHEEL_XY[:, 0].copy()
_WHEEL_Y = WHEEL_XY[:, 1].copy()
_NEG_WHEEL_Y = -_WHEEL_Y

_WHEEL_EDGE_M = 0.5 * WHEEL_WIDTH_M  #: the hole test samples each wheel's centre and its edges this far to each side


@njit(cache=True)
def _bilinear_flat(heights_flat: np.ndarray, wx: float, wy: float) -> float:
    gx = min(max((wx - ORIGIN_M) * INV_CELL, 0.0), BILINEAR_TOP)
    gy = min(max((wy - ORIGIN_M) * INV_CELL, 0.0), BILINEAR_TOP)
    ix, iy = np.int64(gx), np.int64(gy)
    fx, fy = gx - ix, gy - iy
    base = iy * N_NODES + ix
    h00 = np.float64(heights_flat[base])
    h01 = np.float64(heights_flat[base + 1])
    h10 = np.float64(heights_flat[base + N_NODES])
    h11 = np.float64(heights_flat[base + N_NODES + 1])
    r0 = h00 * (1 - fx) + h01 * fx
    r1 = h10 * (1 - fx) + h11 * fx
    return r0 * (1 - fy) + r1 * fy


@njit(cache=True)
def wheel_heights(
    heights_flat: np.ndarray, xy: np.ndarray, cs: np.ndarray, rows: np.ndarray, out: np.ndarray, low: np.ndarray
) -> None:
    """(N, 6) bilinear terrain height under each wheel centre of rovers ``rows`` (wheel points fixed in the body
    frame) into ``out``, and the lowest of centre, inner and outer edge (``WHEEL_WIDTH_M`` apart) into ``low``."""
    for i in rows:
        x, y, c, s = xy[0, i], xy[1, i], cs[0, i], cs[1, i]
        for w in range(N_WHEELS):
            wx = (x + c * _WHEEL_X[w]) + s * _NEG_WHEEL_Y[w]
            wy = (y + s * _WHEEL_X[w]) + c * _WHEEL_Y[w]
            h = _bilinear_flat(heights_flat, wx, wy)
            out[i, w] = h
            for e in (-_WHEEL_EDGE_M, _WHEEL_EDGE_M):  # the wheel's axis is the body's y axis
                h = min(h, _bilinear_flat(heights_flat, wx - s * e, wy + c * e))
            low[i, w] = h


class Suspension(NamedTuple):
    """Rocker-bogie state of N rovers (radians, metres)."""

    z_body: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    bogie: np.ndarray  #: (N, 2) left, right: bogie angle relative to its rocker
    rocker: np.ndarray  #: (N, 2) left, right: rocker angle relative to the body
    over_hole: np.ndarray  #: (N,) bool
    over_limit: np.ndarray  #: (N,) bool: tipped over or a suspension limit exceeded


@njit(cache=True)
def _wheels(
    g: np.ndarray, low: np.ndarray, zf: np.ndarray, zr: np.ndarray, dz: np.ndarray, over_hole: np.ndarray
) -> None:
    """(N, 6) terrain heights -> (2, N) front and rear wheel-centre heights, middle - rear; the hole flag from
    ``low`` (the lowest terrain across each wheel's width)."""
    for i in range(g.shape[0]):
        hole = False
        for side in range(2):
            m, r = g[i, 3 * side + 1] + WHEEL_RADIUS_M, g[i, 3 * side + 2] + WHEEL_RADIUS_M
            zf[side, i], zr[side, i], dz[side, i] = g[i, 3 * side] + WHEEL_RADIUS_M, r, m - r
        for w in range(N_WHEELS):
            hole |= low[i, w] < HOLE_DEPTH_M
        over_hole[i] = hole


@njit(cache=True)
def _bogie_pivots(
    zr: np.ndarray, sin_beta: np.ndarray, cos_beta: np.ndarray, zf: np.ndarray, zb: np.ndarray, rise: np.ndarray
) -> None:
    """Bogie pivot heights ``zb = zr + rb_x sin(beta) + rb_z cos(beta)`` and the rocker's rise ``zf - zb``."""
    for side in range(2):
        for i in range(zr.shape[1]):
            b = zr[side, i] + _RB_X * sin_beta[side, i] + _RB_Z * cos_beta[side, i]
            zb[side, i], rise[side, i] = b, zf[side, i] - b


@njit(cache=True)
def _body(
    zb: np.ndarray,
    beta: np.ndarray,
    rho: np.ndarray,
    sin_rho: np.ndarray,
    cos_rho: np.ndarray,
    pitch: np.ndarray,
    z_body: np.ndarray,
    roll_rise: np.ndarray,
    bogie: np.ndarray,
    rocker: np.ndarray,
    over_joint: np.ndarray,
) -> None:
    """Rocker pivots -> pitch, body height, roll rise (left - right pivot), joint angles and their limits."""
    for i in range(zb.shape[1]):
        zp0 = zb[0, i] + _BP_X * sin_rho[0, i] + _BP_Z * cos_rho[0, i]
        zp1 = zb[1, i] + _BP_X * sin_rho[1, i] + _BP_Z * cos_rho[1, i]
        pitch[i] = 0.5 * (rho[0, i] + rho[1, i])
        roll_rise[i] = zp0 - zp1
        z_body[i] = 0.5 * (zp0 + zp1) - _PIVOT_Z_FLAT
        rock = 0.5 * (rho[0, i] - rho[1, i])
        b0, b1 = beta[0, i] - rho[0, i], beta[1, i] - rho[1, i]
        bogie[i, 0], bogie[i, 1] = b0, b1
        rocker[i, 0], rocker[i, 1] = rock * 1.0, rock * -1.0
        over_joint[i] = abs(b0) > _BOGIE_LIMIT or abs(b1) > _BOGIE_LIMIT or abs(rock) > _ROCKER_LIMIT


@njit(cache=True)
def _tilt(cos_pitch: np.ndarray, cos_roll: np.ndarray, over_limit: np.ndarray) -> None:
    """Tipped over (``cos(pitch) cos(roll)`` below cos 45 deg) or a joint past its limit (already in ``over_limit``)."""
    for i in range(cos_pitch.shape[0]):
        over_limit[i] = cos_pitch[i] * cos_roll[i] < _COS_TILT_MIN or over_limit[i]


def solve(ground_z: np.ndarray, low_z: np.ndarray | None = None) -> Suspension:
    """(N, 6) terrain heights under the wheels (order of ``rover.WHEEL_XY``) -> :class:`Suspension`.

    ``low_z`` (N, 6): the lowest terrain across each wheel's width, for the hole test (default ``ground_z``).

    The arithmetic runs in compiled loops; the ``arctan2``, ``sin`` and ``cos`` passes over
    both sides at once ((2, N) arrays) stay numpy's.
    """
    g = np.ascontiguousarray(ground_z, dtype=np.float64)
    n = g.shape[0]
    zf, zr, dz = np.empty((2, n)), np.empty((2, n)), np.empty((2, n))
    over_hole = np.empty(n, dtype=bool)
    _wheels(g, g if low_z is None else np.ascontiguousarray(low_z, dtype=np.float64), zf, zr, dz, over_hole)
    beta = np.arctan2(dz, _MR_X)
    zb, rise = dz, zf  # reused: dz and zf are read before they are written, element by element
    _bogie_pivots(zr, np.sin(beta), np.cos(beta), zf, zb, rise)
    rho = np.arctan2(rise, _FB_X)
    rho -= _RHO0
    pitch, z_body, roll_rise = np.empty(n), np.empty(n), np.empty(n)
    bogie, rocker, over_limit = np.empty((n, 2)), np.empty((n, 2)), np.empty(n, dtype=bool)
    _body(zb, beta, rho, np.sin(rho), np.cos(rho), pitch, z_body, roll_rise, bogie, rocker, over_limit)
    roll = np.arctan2(roll_rise, _ROLL_BASE_M)
    _tilt(np.cos(pitch), np.cos(roll), over_limit)
    return Suspension(z_body, pitch, roll, bogie, rocker, over_hole, over_limit)
