"""Accounting, at the end of a cycle: who ended it, the fitness term, the exploration squares.

Termination (:meth:`plant.world.BatchPlant.step` sets the codes, crash > hole > tipover):
:func:`any_ended` says whether a rover live at the cycle's start crashed, is over a hole or past a limit.

Fitness (paper eq. 2): per cycle ``Sp * St`` with ``Sp = clip(forward speed / VMAX, 0, 1)``
and ``St = clip(1 - |wheel angle| / 30 deg, 0, 1)``, added while the rover is alive at the
end of the cycle; per-trial fitness = sum / S (S = the trial's planned cycles), so
F = mean over trials. Exploration (eq. 3): the 3 m squares (``ix * 20 + iy``) the rover's
footprint (2.9 x 2.7 m) touched, obstacle squares left out, / (``N_GRID_SQUARES`` = 400 - the
terrain's obstacle squares); the centre-point figure (squares under the rover's centre) beside it.
Compiled (the rules in :mod:`plant`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.spec import FITNESS_STEER_ZERO_DEG, GRID_SQUARE_M, GRID_SQUARES, VMAX_M_S
from plant.rover import BODY_CENTER_X_M, BODY_LENGTH_M, BODY_WIDTH_M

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
