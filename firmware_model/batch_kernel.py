"""The compiled (numba) batch controller: N rovers' inputs, perceptron and LUT sigmoid in one loop.

Integer arithmetic only (int64 accumulators, arithmetic shifts), the same operations as the
scalar firmware (:func:`firmware_model.perceptron.controller_step`), so the two agree bit for
bit (hypothesis test in ``tests/test_firmware_perceptron.py``). numba is a third-party import;
the scalar firmware stays pure Python integers.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.sigmoid import _FRAC_SHIFT, _INDEX_SHIFT, _LUT_NP, FRAC_BITS, LUT_SIZE, X_MAX_Q26, X_MIN_Q26
from firmware_model.spec import INPUT_ONE, N_GROUND, N_INPUTS, N_LATERAL, N_OUTPUTS

_ROUND = 1 << (FRAC_BITS - 1)
_LUT_I64 = _LUT_NP.astype(np.int64)


@njit(cache=True)
def controller_kernel(
    ground: np.ndarray,
    lateral: np.ndarray,
    speed: np.ndarray,
    wheel: np.ndarray,
    weights_q14: np.ndarray,
    thr_counts: np.ndarray,
    out: np.ndarray,
) -> None:
    """(N, 2) motor words into ``out`` from the sensor words, (N, 2, 21) bias-negated weights and thresholds.

    Ground input active (1.0 in Q12) when the count is 0 (no return) or reaches the threshold;
    lateral bits pass through; speed and wheel words are the Q12 inputs themselves; the
    bias input is the constant 1.0 (its weight negated). ``acc`` (Q26) -> LUT sigmoid (Q15).
    """
    n = ground.shape[0]
    x = np.empty(N_INPUTS + 1, dtype=np.int64)
    for r in range(n):
        thr = thr_counts[r]
        for k in range(N_GROUND):
            g = ground[r, k]
            x[k] = INPUT_ONE if (g == 0 or g >= thr) else 0
        for k in range(N_LATERAL):
            x[N_GROUND + k] = INPUT_ONE if lateral[r, k] != 0 else 0
        x[N_GROUND + N_LATERAL] = speed[r]
        x[N_GROUND + N_LATERAL + 1] = wheel[r]
        x[N_INPUTS] = INPUT_ONE
        for j in range(N_OUTPUTS):
            acc = 0
            for k in range(N_INPUTS + 1):
                acc += int(weights_q14[r, j, k]) * int(x[k])
            acc = min(max(acc, X_MIN_Q26), X_MAX_Q26)
            u = acc - X_MIN_Q26
            i = min(u >> _INDEX_SHIFT, LUT_SIZE - 2)
            frac_q14 = (u - (i << _INDEX_SHIFT)) >> _FRAC_SHIFT  # == 1 << 14 only at x = +8 exactly
            lo = _LUT_I64[i]
            out[r, j] = lo + (((_LUT_I64[i + 1] - lo) * frac_q14 + _ROUND) >> FRAC_BITS)
