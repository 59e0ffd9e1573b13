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
terrain lower than -1 m (a hole or cliff) ends it as ``hole``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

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
    WHEEL_XY,
    WHEEL_Z_NOMINAL_M,
)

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
_ROCKER_SIGNS = np.array([1.0, -1.0])  #: left, right rocker = +-rock (exact: a product by +-1)


class Suspension(NamedTuple):
    """Rocker-bogie state of N rovers (radians, metres)."""

    z_body: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    bogie: np.ndarray  #: (N, 2) left, right: bogie angle relative to its rocker
    rocker: np.ndarray  #: (N, 2) left, right: rocker angle relative to the body
    over_hole: np.ndarray  #: (N,) bool
    over_limit: np.ndarray  #: (N,) bool: tipped over or a suspension limit exceeded


def _sides(zf: np.ndarray, zm: np.ndarray, zr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both sides at once: (2, N) wheel-centre heights (row 0 left, 1 right) -> beta, rho, pivot height."""
    beta = np.arctan2(zm - zr, MIDDLE_X_M - REAR_X_M)
    zb = zr + _RB_X * np.sin(beta) + _RB_Z * np.cos(beta)
    rho = np.arctan2(zf - zb, _FB_X) - _RHO0
    zp = zb + _BP_X * np.sin(rho) + _BP_Z * np.cos(rho)
    return beta, rho, zp


def solve(ground_z: np.ndarray) -> Suspension:
    """(N, 6) terrain heights under the wheels (order of ``rover.WHEEL_XY``) -> :class:`Suspension`."""
    g = np.ascontiguousarray(ground_z, dtype=np.float64)
    wz = g + WHEEL_RADIUS_M
    # (3, 2, N): front / middle / rear x left / right x rover, each (2, N) block contiguous
    w = np.ascontiguousarray(wz.reshape(-1, 2, 3).transpose(2, 1, 0))
    beta, rho, zp = _sides(w[0], w[1], w[2])
    pitch = 0.5 * (rho[0] + rho[1])
    roll = np.arctan2(zp[0] - zp[1], 2.0 * _TRACK_HALF_M)
    z_body = 0.5 * (zp[0] + zp[1]) - _PIVOT_Z_FLAT
    rock = 0.5 * (rho[0] - rho[1])
    bogie = beta - rho  # (2, N)
    tilt_cos = np.cos(pitch) * np.cos(roll)
    over_limit = (
        (tilt_cos < _COS_TILT_MIN) | (np.abs(bogie) > _BOGIE_LIMIT).any(axis=0) | (np.abs(rock) > _ROCKER_LIMIT)
    )
    low = np.zeros((g.shape[0], 8), dtype=bool)  # the 6 wheels' flags + 2 pad bytes: one word per rover
    np.less(g, HOLE_DEPTH_M, out=low[:, :N_WHEELS])
    over_hole = low.view(np.uint64)[:, 0] != 0  # = any(axis=1)
    return Suspension(z_body, pitch, roll, bogie.T, np.multiply.outer(rock, _ROCKER_SIGNS), over_hole, over_limit)
