"""Actuation: the motor words -> speed and steering commands -> the first-order actuators (wheel speed, corner angle).

The motor words (uint16 Q15, 0..32767, ``firmware_model.spec``): the speed word is the speed neuron's force
level in [0, 1) (paper II.B: the motor neurons "modulate the level of the force which is applied to the
actuators"), speed command ``w / 32768 * VMAX_M_S`` (word 0 = no drive; the rover never reverses); the
steering command ``(2 * w / 32768 - 1) * STEER_MAX_DEG`` (16384 = straight). Words are clipped to 0..32767
first. Calibrated against Fig. 4 (``docs/calibration.md``: the signed speed mapping it replaced capped the
sustained speed at ~0.84 vmax).

Actuators (the motor neurons set force levels, so each responds first-order):
``v += (v_cmd - v) * (1 - exp(-dt / SPEED_TAU_S))`` and likewise the corner-wheel angle
``delta`` with ``STEER_TAU_S`` (values in :mod:`plant.rover`). Compiled (the rules in :mod:`plant`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.spec import CYCLE_PERIOD_S, OUT_FRAC_BITS, OUT_MAX, STEER_MAX_DEG, VMAX_M_S
from plant.motion import DEG2RAD, PT_RAD
from plant.rover import SPEED_TAU_S, STEER_TAU_S

MOTOR_SCALE = 2.0 / (1 << OUT_FRAC_BITS)  #: 2 / 32768: motor word -> [0, 2)
SPEED_ALPHA = float(1.0 - np.exp(-CYCLE_PERIOD_S / SPEED_TAU_S))
STEER_ALPHA = float(1.0 - np.exp(-CYCLE_PERIOD_S / STEER_TAU_S))


@njit(cache=True, inline="always")
def speed_command(word: float) -> float:
    """Motor word 1 (a force level) -> speed command (m/s) in [0, VMAX_M_S), the word clipped to 0..32767 first."""
    return min(max(word, 0.0), float(OUT_MAX)) * MOTOR_SCALE * 0.5 * VMAX_M_S


@njit(cache=True, inline="always")
def steering_command(word: float) -> float:
    """Motor word 2 -> corner-wheel steering command (deg, + = left), the word clipped to 0..32767 first."""
    return (min(max(word, 0.0), float(OUT_MAX)) * MOTOR_SCALE - 1.0) * STEER_MAX_DEG


@njit(cache=True)
def motor_commands_into(motor: np.ndarray, out: np.ndarray) -> None:
    """(N, 2) motor words -> (N, 2) (speed, steering) commands, as :func:`actuate` reads them."""
    for i in range(motor.shape[0]):
        out[i, 0] = speed_command(np.float64(motor[i, 0]))
        out[i, 1] = steering_command(np.float64(motor[i, 1]))


def motor_commands(motor_words: np.ndarray) -> np.ndarray:
    """(N, 2) motor words -> a new (N, 2) float64 array of (speed m/s, steering deg) commands (analyses)."""
    m = np.ascontiguousarray(motor_words).reshape(-1, 2)
    out = np.empty(m.shape)
    motor_commands_into(m, out)
    return out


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
            v_cmd = speed_command(np.float64(motor[i, 0]))
            d_cmd = steering_command(np.float64(motor[i, 1]))
            vd[0, i] += (v_cmd - vd[0, i]) * SPEED_ALPHA
            vd[1, i] += (d_cmd - vd[1, i]) * STEER_ALPHA
        d = abs(vd[1, i]) * DEG2RAD
        d_abs[i] = d
        d_min[i] = min(d, PT_RAD)
