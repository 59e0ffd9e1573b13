"""Actuators and steering kinematics: motor commands -> wheel speed, corner-wheel angle, body velocity.

Actuators (the motor neurons set force levels, so each responds first-order):
``v += (v_cmd - v) * (1 - exp(-dt / SPEED_TAU_S))`` and likewise the corner-wheel angle
``delta`` with ``STEER_TAU_S`` (values in :mod:`plant.rover`).

Four-wheel (double-Ackermann) steering, ``delta`` = the corner wheels' angle (+ = left), front
wheels at +delta and rear at -delta, turning about a point on the middle axle's line:

* ``|delta| <= 48 deg`` (``POINT_TURN_START_DEG`` = atan(d3 / d1)): turning radius from the
  middle ``R = d3 / tan(delta)``, yaw rate ``omega = v * tan(delta) / d3``, forward speed ``v``;
* ``48 < |delta| <= 90 deg``: blend into a point turn with ``f = (90 - |delta|) / 42``:
  forward speed ``f * v``, ``omega = sign(delta) * v * (f * tan(48 deg) / d3 + (1 - f) / r_pt)``,
  ``r_pt`` = corner wheel distance from the middle (1.59 m); at 90 deg the rover spins in place.
"""

from __future__ import annotations

import numpy as np

from firmware_model.spec import CYCLE_PERIOD_S
from plant import clip
from plant.rover import D_FRONT_M, POINT_TURN_RADIUS_M, POINT_TURN_START_DEG, SPEED_TAU_S, STEER_TAU_S

SPEED_ALPHA = float(1.0 - np.exp(-CYCLE_PERIOD_S / SPEED_TAU_S))
STEER_ALPHA = float(1.0 - np.exp(-CYCLE_PERIOD_S / STEER_TAU_S))
_PT = np.deg2rad(POINT_TURN_START_DEG)
_TAN_PT = float(np.tan(_PT))


def actuate(v: np.ndarray, delta_deg: np.ndarray, v_cmd: np.ndarray, delta_cmd_deg: np.ndarray) -> None:
    """One cycle of the first-order actuators, in place on ``v`` (m/s) and ``delta_deg``."""
    v += (v_cmd - v) * SPEED_ALPHA
    delta_deg += (delta_cmd_deg - delta_deg) * STEER_ALPHA


_ALPHAS = np.array([[SPEED_ALPHA], [STEER_ALPHA]])


def actuate_both(v_delta: np.ndarray, cmd: np.ndarray) -> None:
    """:func:`actuate` on a (2, N) array of rows (v, delta) with (2, N) commands (v_cmd, delta_cmd): one pass."""
    v_delta += (cmd - v_delta) * _ALPHAS


def body_rates(v: np.ndarray, delta_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wheel speed and corner angle -> (forward speed m/s, yaw rate rad/s) of the body."""
    d = np.deg2rad(np.abs(delta_deg))
    sign = np.sign(delta_deg)
    f = clip((np.pi / 2 - d) / (np.pi / 2 - _PT), 0.0, 1.0)
    ack = np.tan(np.minimum(d, _PT)) / D_FRONT_M
    k = np.where(d <= _PT, ack, f * (_TAN_PT / D_FRONT_M) + (1.0 - f) / POINT_TURN_RADIUS_M)
    forward = v * np.where(d <= _PT, 1.0, f)
    return forward, sign * v * k
