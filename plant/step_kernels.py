"""Compiled (numba) kernels of the plant's step side: words, actuators, planar motion, accounting.

The same rules as :mod:`plant.kernels`: the exact floating-point operations of the numpy
passes they replaced, in the same order; transcendentals (``tan``, ``cos``, ``sin``) stay in
numpy between the kernels; no ``fastmath``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.spec import (
    ADC_MAX,
    CYCLE_PERIOD_S,
    FITNESS_STEER_ZERO_DEG,
    GRID_SQUARE_M,
    GRID_SQUARES,
    OUT_FRAC_BITS,
    OUT_MAX,
    STEER_MAX_DEG,
    VMAX_M_S,
)
from plant.rover import (
    BODY_CENTER_X_M,
    BODY_LENGTH_M,
    BODY_WIDTH_M,
    D_FRONT_M,
    POINT_TURN_RADIUS_M,
    POINT_TURN_START_DEG,
    SPEED_TAU_S,
    STEER_TAU_S,
)

# --- words and actuators ----------------------------------------------------------------------
MOTOR_SCALE = 2.0 / (1 << OUT_FRAC_BITS)  #: 2 / 32768: motor word -> [0, 2)
SPEED_ALPHA = float(1.0 - np.exp(-CYCLE_PERIOD_S / SPEED_TAU_S))
STEER_ALPHA = float(1.0 - np.exp(-CYCLE_PERIOD_S / STEER_TAU_S))
PT_RAD = float(np.deg2rad(POINT_TURN_START_DEG))
TAN_PT = float(np.tan(PT_RAD))
_DEG2RAD = np.pi / 180.0  #: numpy's deg2rad is ``x * (pi / 180)``
_HALF_PI = np.pi / 2
_BLEND_SPAN = np.pi / 2 - PT_RAD
_ACK_PT = TAN_PT / D_FRONT_M
_HALF_ADC = 0.5 * ADC_MAX


@njit(cache=True)
def proprio_words(forward: np.ndarray, delta: np.ndarray, speed: np.ndarray, wheel: np.ndarray) -> None:
    """Measured forward speed and corner angle -> uint12 speed and wheel words (``floor(x + 0.5)``, clipped)."""
    for i in range(forward.shape[0]):
        a = (forward[i] / VMAX_M_S + 1.0) * _HALF_ADC
        speed[i] = np.int32(min(max(np.floor(a + 0.5), 0.0), float(ADC_MAX)))
        b = (delta[i] / STEER_MAX_DEG + 1.0) * _HALF_ADC
        wheel[i] = np.int32(min(max(np.floor(b + 0.5), 0.0), float(ADC_MAX)))


@njit(cache=True)
def actuate(motor: np.ndarray, done: np.ndarray, vd: np.ndarray, d_abs: np.ndarray, d_min: np.ndarray) -> None:
    """Motor words (N, 2) -> commands -> first-order actuators on ``vd`` = (v, delta) rows, in place.

    Terminated rovers are set to rest. Also writes ``|delta|`` in radians and its minimum with
    the point-turn angle (the argument of numpy's ``tan`` in the steering kinematics).
    """
    for i in range(motor.shape[0]):
        if done[i]:
            vd[0, i] = 0.0
            vd[1, i] = 0.0
        else:
            v_cmd = (min(max(np.float64(motor[i, 0]), 0.0), float(OUT_MAX)) * MOTOR_SCALE - 1.0) * VMAX_M_S
            d_cmd = (min(max(np.float64(motor[i, 1]), 0.0), float(OUT_MAX)) * MOTOR_SCALE - 1.0) * STEER_MAX_DEG
            vd[0, i] += (v_cmd - vd[0, i]) * SPEED_ALPHA
            vd[1, i] += (d_cmd - vd[1, i]) * STEER_ALPHA
        d = abs(vd[1, i]) * _DEG2RAD
        d_abs[i] = d
        d_min[i] = min(d, PT_RAD)


@njit(cache=True)
def move(
    vd: np.ndarray,
    d_abs: np.ndarray,
    tan_d: np.ndarray,
    xy: np.ndarray,
    cs: np.ndarray,
    heading: np.ndarray,
    forward: np.ndarray,
) -> None:
    """Steering kinematics (forward speed, yaw rate) and one cycle of planar motion, in place.

    ``|delta| <= 48 deg``: ``omega = v tan(delta) / d3``; beyond, the blend into a point turn
    (:mod:`plant.motion`). Then ``p += fwd (cos, sin) dt``, ``heading += omega dt``.
    """
    for i in range(forward.shape[0]):
        v, delta, d = vd[0, i], vd[1, i], d_abs[i]
        sign = 1.0 if delta > 0 else (-1.0 if delta < 0 else 0.0)  # np.sign (+0 for +-0)
        f = min(max((_HALF_PI - d) / _BLEND_SPAN, 0.0), 1.0)
        if d <= PT_RAD:
            k = tan_d[i] / D_FRONT_M
            fwd = v * 1.0
        else:
            k = f * _ACK_PT + (1.0 - f) / POINT_TURN_RADIUS_M
            fwd = v * f
        omega = sign * v * k
        forward[i] = fwd
        xy[0, i] += fwd * cs[0, i] * CYCLE_PERIOD_S
        xy[1, i] += fwd * cs[1, i] * CYCLE_PERIOD_S
        heading[i] += omega * CYCLE_PERIOD_S


# --- end of a cycle: fitness term, exploration squares -----------------------------------------
_INV_VMAX = 1.0 / VMAX_M_S
_INV_STEER_ZERO = 1.0 / FITNESS_STEER_ZERO_DEG
_INV_SQUARE = 1.0 / GRID_SQUARE_M


_FOOT_HX, _FOOT_HY = 0.5 * BODY_LENGTH_M, 0.5 * BODY_WIDTH_M  #: the footprint rectangle's half sides
_HALF_SQUARE = 0.5 * GRID_SQUARE_M


@njit(cache=True)
def visit(
    xy: np.ndarray, cs: np.ndarray, i: int, obstacle_flat: np.ndarray, visited: np.ndarray, centre: np.ndarray
) -> None:
    """Mark the exploration squares (``ix * 20 + iy``) rover i's footprint touches in ``visited`` and the one under
    its centre in ``centre``; obstacle squares are never marked (paper eq. 3 leaves them out).

    Footprint: the ``BODY_LENGTH_M`` x ``BODY_WIDTH_M`` rectangle (centred ``BODY_CENTER_X_M`` ahead of the
    rover's reference point); a square is touched when the two overlap with positive area (separating axes:
    the grid's two and the rectangle's two).
    """
    top = GRID_SQUARES - 1
    x, y, c, s = xy[0, i], xy[1, i], cs[0, i], cs[1, i]
    sx = min(max(int(x * _INV_SQUARE), 0), top)
    sy = min(max(int(y * _INV_SQUARE), 0), top)
    if not obstacle_flat[sx * GRID_SQUARES + sy]:
        centre[i, sx * GRID_SQUARES + sy] = True
    fx, fy = x + c * BODY_CENTER_X_M, y + s * BODY_CENTER_X_M
    ac, as_ = abs(c), abs(s)
    ex = _FOOT_HX * ac + _FOOT_HY * as_  # half extents of the rectangle's bounding box
    ey = _FOOT_HX * as_ + _FOOT_HY * ac
    sq_u = _HALF_SQUARE * (ac + as_)  # a square's half extent along either rectangle axis
    for ix in range(
        max(int(np.floor((fx - ex) * _INV_SQUARE)), 0), min(int(np.floor((fx + ex) * _INV_SQUARE)), top) + 1
    ):
        qx = (ix + 0.5) * GRID_SQUARE_M - fx
        if abs(qx) >= _HALF_SQUARE + ex:
            continue
        for iy in range(
            max(int(np.floor((fy - ey) * _INV_SQUARE)), 0), min(int(np.floor((fy + ey) * _INV_SQUARE)), top) + 1
        ):
            k = ix * GRID_SQUARES + iy
            if visited[i, k] or obstacle_flat[k]:
                continue
            qy = (iy + 0.5) * GRID_SQUARE_M - fy
            if abs(qy) >= _HALF_SQUARE + ey:
                continue
            if abs(qx * c + qy * s) >= _FOOT_HX + sq_u or abs(qy * c - qx * s) >= _FOOT_HY + sq_u:
                continue
            visited[i, k] = True


@njit(cache=True)
def visit_all(
    xy: np.ndarray, cs: np.ndarray, obstacle_flat: np.ndarray, visited: np.ndarray, centre: np.ndarray
) -> None:
    """:func:`visit` for every rover."""
    for i in range(xy.shape[1]):
        visit(xy, cs, i, obstacle_flat, visited, centre)


@njit(cache=True)
def account(
    forward: np.ndarray,
    delta: np.ndarray,
    xy: np.ndarray,
    cs: np.ndarray,
    was_live: np.ndarray,
    done: np.ndarray,
    fitness_sum: np.ndarray,
    cycles_run: np.ndarray,
    obstacle_flat: np.ndarray,
    visited: np.ndarray,
    centre: np.ndarray,
) -> None:
    """Per rover: one more cycle run if live at the cycle's start; if still alive, the fitness term and the visit.

    Fitness term (paper eq. 2): ``clip(fwd / VMAX, 0, 1) * clip(1 - |delta| / 30 deg, 0, 1)``.
    """
    for i in range(forward.shape[0]):
        if was_live[i]:
            cycles_run[i] += 1
        if done[i]:
            continue
        sp = min(max(forward[i] * _INV_VMAX, 0.0), 1.0)
        st = min(max(1.0 - abs(delta[i]) * _INV_STEER_ZERO, 0.0), 1.0)
        fitness_sum[i] += sp * st
        visit(xy, cs, i, obstacle_flat, visited, centre)


@njit(cache=True)
def any_ended(live: np.ndarray, crashed: np.ndarray, over_hole: np.ndarray, over_limit: np.ndarray) -> bool:
    """True when a rover live at the cycle's start crashed, is over a hole or past a limit (it ends now)."""
    for i in range(live.shape[0]):  # noqa: SIM110 (a loop numba compiles; no generator)
        if live[i] and (crashed[i] or over_hole[i] or over_limit[i]):
            return True
    return False
