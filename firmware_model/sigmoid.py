"""The logistic sigmoid f(x) = 1/(1+e^-x) (paper eq. 1) as a lookup table with linear interpolation.

Table: ``SIGMOID_LUT_Q15`` holds ``LUT_SIZE = 257`` uint16 Q15 entries,
f(-8 + i/16) for i = 0..256 (step 1/16, the last entry closes the final
interval), generated deterministically at import with round-half-up. 514 bytes of flash.

Input: the perceptron accumulator, int32 Q26. It is saturated to [-8, 8]
(f(+-8) is within 3.4e-4 of 1 and 0), then split into an index (top bits of
x + 8 in steps of 1/16) and a Q14 fraction. Output, uint16 Q15 in [0, 32767]:

    y = t[i] + shr_round((t[i+1] - t[i]) * frac_q14, 14)

Operations per evaluation: 2 compares (saturation), 1 add, 2 shifts, 1 mask,
2 table reads, 1 subtract, 1 multiply, 1 rounding shift, 1 add. All intermediate
values fit int32 (the difference of neighbours is <= 512, times 2**14 < 2**23).
Maximum error against the float sigmoid (tests sweep every distinct LUT input): 3.4e-4
overall (the saturation at +-8 dominates), 6.7e-5 inside [-8, 8]; both < 1/1024.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_model.fixedpoint import shr_round
from firmware_model.opcount import OpCounter
from firmware_model.spec import ACC_FRAC_BITS, OUT_FRAC_BITS, OUT_MAX

LUT_X_MIN = -8  #: table starts at x = -8
LUT_X_MAX = 8  #: and ends at x = +8 (input saturates here)
LUT_STEP_BITS = 4  #: 1/16 between entries
LUT_SIZE = (LUT_X_MAX - LUT_X_MIN) * (1 << LUT_STEP_BITS) + 1  #: 257
FRAC_BITS = 14  #: interpolation fraction is Q14

_INDEX_SHIFT = ACC_FRAC_BITS - LUT_STEP_BITS  #: 22: Q26 -> table index
_FRAC_SHIFT = _INDEX_SHIFT - FRAC_BITS  #: 8: remainder Q22 -> Q14
X_MIN_Q26 = LUT_X_MIN << ACC_FRAC_BITS
X_MAX_Q26 = LUT_X_MAX << ACC_FRAC_BITS  #: inclusive upper saturation value


def _make_table() -> tuple[int, ...]:
    one = 1 << OUT_FRAC_BITS
    out = []
    for i in range(LUT_SIZE):
        x = LUT_X_MIN + i / (1 << LUT_STEP_BITS)
        out.append(min(OUT_MAX, math.floor(one / (1.0 + math.exp(-x)) + 0.5)))
    return tuple(out)


SIGMOID_LUT_Q15: tuple[int, ...] = _make_table()
_LUT_NP = np.array(SIGMOID_LUT_Q15, dtype=np.int32)


def sigmoid_q26_to_q15(x_q26: int, ops: OpCounter | None = None) -> int:
    """Scalar LUT sigmoid: int32 Q26 in, uint16 Q15 out; counts its operations into ``ops`` if given."""
    x = X_MIN_Q26 if x_q26 < X_MIN_Q26 else X_MAX_Q26 if x_q26 > X_MAX_Q26 else x_q26
    u = x - X_MIN_Q26
    i = u >> _INDEX_SHIFT
    last = i >= LUT_SIZE - 1
    if ops is not None:
        ops.add("compare", 3 if x_q26 >= X_MIN_Q26 else 2)  # saturation (short-circuit) + end of table
        ops.add("shift")
    if last:  # exactly x = +8: last entry, nothing to interpolate
        if ops is not None:
            ops.add("lut_read")
        return SIGMOID_LUT_Q15[LUT_SIZE - 1]
    frac_q14 = (u & ((1 << _INDEX_SHIFT) - 1)) >> _FRAC_SHIFT
    lo = SIGMOID_LUT_Q15[i]
    y = lo + shr_round((SIGMOID_LUT_Q15[i + 1] - lo) * frac_q14, FRAC_BITS)
    if ops is not None:
        ops.add("shift", 2)  # fraction shift, rounding shift
        ops.add("lut_read", 2)
        ops.add("mul")
    return y
