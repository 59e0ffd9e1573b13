"""Word <-> physical conversions at the plant's edge: the one place the plant turns integers into SI and back.

The firmware sees only integer words (``firmware_model.spec``). This module owns
their physical meaning on the plant side:

* ground count (uint12): normalised sensor reading r in [0, 1] -> ``floor(r * 4095 + 0.5)``;
  a real return is never 0 (clipped to >= 1), 0 means "no return" (hole, cliff, out of reach).
* lateral bit: 0 / 1.
* speed word (uint12): ``floor((v / VMAX_M_S + 1) / 2 * 4095 + 0.5)`` clipped to 0..4095.
* wheel word (uint12): ``floor((angle / STEER_MAX_DEG + 1) / 2 * 4095 + 0.5)`` clipped.
* motor words (uint16 Q15, 0..32767): speed command ``(2 * w / 32768 - 1) * VMAX_M_S``,
  steering command ``(2 * w / 32768 - 1) * STEER_MAX_DEG`` (word 16384 = stop / straight).

Rounding is half-up (``floor(x + 0.5)``), never banker's rounding, so the words are
the same on every platform.
"""

from __future__ import annotations

import numpy as np

from firmware_model.spec import ADC_MAX, OUT_FRAC_BITS, OUT_MAX, STEER_MAX_DEG, VMAX_M_S
from plant import clip

_MOTOR_SCALE = 2.0 / (1 << OUT_FRAC_BITS)  #: 2 / 32768
_COMMAND_RANGE = np.array([VMAX_M_S, STEER_MAX_DEG])  #: motor word 1, 2 full scale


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


def proprio_words(v_m_s: np.ndarray, angle_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`speed_word`, :func:`wheel_word`) of (N,) float64 arrays, computed as one (2, N) pass."""
    a = np.empty((2, v_m_s.shape[0]))
    np.divide(v_m_s, VMAX_M_S, out=a[0])
    np.divide(angle_deg, STEER_MAX_DEG, out=a[1])
    a += 1.0
    a *= 0.5 * ADC_MAX
    w = _round_clip(a, 0, ADC_MAX)
    return w[0], w[1]


def speed_command(motor_word: np.ndarray) -> np.ndarray:
    """Motor word 1 (uint16 Q15) -> speed command in [-VMAX_M_S, +VMAX_M_S) m/s."""
    w = clip(np.asarray(motor_word, dtype=np.float64), 0, OUT_MAX)
    return (w * _MOTOR_SCALE - 1.0) * VMAX_M_S


def steering_command(motor_word: np.ndarray) -> np.ndarray:
    """Motor word 2 (uint16 Q15) -> steering command in [-STEER_MAX_DEG, +STEER_MAX_DEG) degrees (+ = left)."""
    w = clip(np.asarray(motor_word, dtype=np.float64), 0, OUT_MAX)
    return (w * _MOTOR_SCALE - 1.0) * STEER_MAX_DEG


def motor_commands(motor_words: np.ndarray) -> np.ndarray:
    """(N, 2) motor words -> (N, 2) (:func:`speed_command`, :func:`steering_command`) in one pass."""
    w = clip(np.asarray(motor_words, dtype=np.float64), 0, OUT_MAX)
    w *= _MOTOR_SCALE
    w -= 1.0
    w *= _COMMAND_RANGE
    return w
