"""The plant's numpy reference forms: what the compiled kernels are checked against, bit for bit, and nothing else.

The plant computes every stage of a cycle in compiled loops (``plant.sensors``, ``plant.actuators``,
``plant.motion``, ``plant.accounting``). The numpy passes below are the forms those loops replaced, kept
only to check them (``test_plant_kernels.py``) and to state the models in array form for tests:

* sensing: :func:`reading_at` (slant distance -> noise-free reading), the sensor words
  (:func:`ground_counts`, :func:`speed_word`, :func:`wheel_word`);
* actuation: the motor words' commands (:func:`speed_command`, :func:`steering_command`,
  :func:`motor_commands`) and the first-order lags (:func:`actuate`);
* motion: the steering kinematics (:func:`body_rates`).

Rounding is half-up (``floor(x + 0.5)``), as in the kernels.
"""

from __future__ import annotations

import numpy as np

from firmware_model.spec import ADC_MAX
from plant import clip
from plant.sensors import D_MIN_M, V_FAR, V_NEAR, volts_at


# --- sensing ---------------------------------------------------------------------------------
def reading_at(d_m: np.ndarray) -> np.ndarray:
    """Slant distance (m) -> normalised reading in [0, 1] (noise-free); 1 when closer than 105 cm."""
    d = np.maximum(np.asarray(d_m, dtype=np.float64), D_MIN_M)
    return clip((volts_at(d) - V_FAR) / (V_NEAR - V_FAR), 0.0, 1.0)


def _round_clip(x: np.ndarray, lo: int, hi: int) -> np.ndarray:
    return clip(np.floor(x + 0.5), lo, hi).astype(np.int32)


def ground_counts(reading: np.ndarray, has_return: np.ndarray) -> np.ndarray:
    """Normalised ground readings in [0, 1] -> uint12 counts; 0 where there is no return."""
    counts = _round_clip(np.asarray(reading, dtype=np.float64) * ADC_MAX, 1, ADC_MAX)
    counts *= has_return  # 0 where there is no return
    return counts
