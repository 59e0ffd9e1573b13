"""The plant's numpy reference forms: what the compiled kernels are checked against, bit for bit, and nothing else.

The plant computes the stages of a cycle in compiled loops (``plant.sensors``, ``plant.actuators``,
``plant.motion``, ...). The numpy passes below are the forms those loops replaced, kept only to check
them (``test_plant_kernels.py``) and to state the models in array form for other tests:

* sensing: :func:`reading_at` (slant distance -> noise-free reading), the sensor words
  (:func:`ground_counts`, :func:`speed_word`, :func:`wheel_word`); the ray march, the lateral
  disks and the noise hash are in ``test_plant_kernels.py`` itself;
* actuation: the motor words' commands (:func:`speed_command`, :func:`steering_command`,
  :func:`motor_commands`) and the first-order lags (:func:`actuate`);
* motion: the steering kinematics (:func:`body_rates`).

Rounding is half-up (``floor(x + 0.5)``), as in the kernels.
"""

from __future__ import annotations

import numpy as np

from firmware_model.spec import ADC_MAX, OUT_MAX, STEER_MAX_DEG, VMAX_M_S
from plant import clip
from plant.actuators import MOTOR_SCALE, SPEED_ALPHA, STEER_ALPHA
from plant.motion import PT_RAD, TAN_PT
from plant.rover import D_FRONT_M, POINT_TURN_RADIUS_M
from plant.sensors import D_REACH_M


# --- sensing ---------------------------------------------------------------------------------
def reading_at(d_m: np.ndarray) -> np.ndarray:
    """Slant distance (m) -> normalised reading in [0, 1] (noise-free): linear over the ray's reach."""
    d = np.asarray(d_m, dtype=np.float64)
    return clip((D_REACH_M - d) / D_REACH_M, 0.0, 1.0)


def _round_clip(x: np.ndarray, lo: int, hi: int) -> np.ndarray:
    return clip(np.floor(x + 0.5), lo, hi).astype(np.int32)


def ground_counts(reading: np.ndarray, has_return: np.ndarray) -> np.ndarray:
    """Normalised ground readings in [0, 1] -> uint12 counts; 0 where there is no return."""
    counts = _round_clip(np.asarray(reading, dtype=np.float64) * ADC_MAX, 1, ADC_MAX)
    counts *= has_return  # 0 where there is no return
    return counts


def speed_word(v_m_s: np.ndarray) -> np.ndarray:
    """Measured forward speed (m/s, signed) -> uint12 proprioceptive speed word."""
    return _round_clip((np.asarray(v_m_s, dtype=np.float64) / VMAX_M_S + 1.0) * (0.5 * ADC_MAX), 0, ADC_MAX)


def wheel_word(angle_deg: np.ndarray) -> np.ndarray:
    """Measured corner-wheel steering angle (deg, signed, + = left) -> uint12 wheel-position word."""
    a = np.asarray(angle_deg, dtype=np.float64)
    return _round_clip((a / STEER_MAX_DEG + 1.0) * (0.5 * ADC_MAX), 0, ADC_MAX)


# --- actuation -------------------------------------------------------------------------------


def speed_command(motor_word: np.ndarray) -> np.ndarray:
    """Motor word 1 (uint16 Q15, a force level) -> speed command in [0, VMAX_M_S) m/s."""
    w = clip(np.asarray(motor_word, dtype=np.float64), 0, OUT_MAX)
    return w * MOTOR_SCALE * 0.5 * VMAX_M_S


def steering_command(motor_word: np.ndarray) -> np.ndarray:
    """Motor word 2 (uint16 Q15) -> steering command in [-STEER_MAX_DEG, +STEER_MAX_DEG) degrees (+ = left)."""
    w = clip(np.asarray(motor_word, dtype=np.float64), 0, OUT_MAX)
    return (w * MOTOR_SCALE - 1.0) * STEER_MAX_DEG


def motor_commands(motor_words: np.ndarray) -> np.ndarray:
    """(N, 2) motor words -> (N, 2) (:func:`speed_command`, :func:`steering_command`) in one pass."""
    w = clip(np.asarray(motor_words, dtype=np.float64), 0, OUT_MAX)
    return np.stack([speed_command(w[:, 0]), steering_command(w[:, 1])], axis=1)


def actuate(v: np.ndarray, delta_deg: np.ndarray, v_cmd: np.ndarray, delta_cmd_deg: np.ndarray) -> None:
    """One cycle of the first-order actuators, in place on ``v`` (m/s) and ``delta_deg``."""
    v += (v_cmd - v) * SPEED_ALPHA
    delta_deg += (delta_cmd_deg - delta_deg) * STEER_ALPHA


# --- motion ----------------------------------------------------------------------------------
def body_rates(v: np.ndarray, delta_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wheel speed and corner angle -> (forward speed m/s, yaw rate rad/s) of the body."""
    d = np.deg2rad(np.abs(delta_deg))
    sign = np.sign(delta_deg)
    f = clip((np.pi / 2 - d) / (np.pi / 2 - PT_RAD), 0.0, 1.0)
    ack = np.tan(np.minimum(d, PT_RAD)) / D_FRONT_M
    k = np.where(d <= PT_RAD, ack, f * (TAN_PT / D_FRONT_M) + (1.0 - f) / POINT_TURN_RADIUS_M)
    forward = v * np.where(d <= PT_RAD, 1.0, f)
    return forward, sign * v * k
