"""Motion: steering kinematics (wheel speed and corner angle -> forward speed, yaw rate) and one cycle of planar
motion.

Four-wheel (double-Ackermann) steering, ``delta`` = the corner wheels' angle (+ = left), front
wheels at +delta and rear at -delta, turning about a point on the middle axle's line:

* ``|delta| <= 48 deg`` (``POINT_TURN_START_DEG`` = atan(d3 / d1)): turning radius from the
  middle ``R = d3 / tan(delta)``, yaw rate ``omega = v * tan(delta) / d3``, forward speed ``v``;
* ``48 < |delta| <= 90 deg``: blend into a point turn with ``f = (90 - |delta|) / 42``:
  forward speed ``f * v``, ``omega = sign(delta) * v * (f * tan(48 deg) / d3 + (1 - f) / r_pt)``,
  ``r_pt`` = corner wheel distance from the middle (1.59 m); at 90 deg the rover spins in place.

Planar motion is what Chipmunk's integrator would do for a free body: ``p += v (cos, sin) dt``,
``heading += omega dt`` (pymunk then only finds the contacts, :mod:`plant.world`). Compiled (the
rules in :mod:`plant`); the ``tan`` it needs is a numpy pass between :func:`plant.actuators.actuate`
and :func:`move`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.spec import CYCLE_PERIOD_S
from plant.rover import D_FRONT_M, POINT_TURN_RADIUS_M, POINT_TURN_START_DEG

PT_RAD = float(np.deg2rad(POINT_TURN_START_DEG))  #: above this |delta| the rover blends into a point turn
TAN_PT = float(np.tan(PT_RAD))
DEG2RAD = np.pi / 180.0  #: numpy's deg2rad is ``x * (pi / 180)``
_HALF_PI = np.pi / 2
_BLEND_SPAN = np.pi / 2 - PT_RAD
_ACK_PT = TAN_PT / D_FRONT_M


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

    ``|delta| <= 48 deg``: ``omega = v tan(delta) / d3``; beyond, the blend into a point turn (the module
    docstring). Then ``p += fwd (cos, sin) dt``, ``heading += omega dt``. ``tan_d`` = numpy's
    ``tan(min(|delta|, 48 deg))``, ``d_abs`` = ``|delta|`` in radians (both from :func:`plant.actuators.actuate`).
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
