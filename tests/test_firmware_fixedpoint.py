"""Q formats, accumulator overflow proof and the LUT sigmoid error bound."""

from __future__ import annotations

import itertools
import math

import numpy as np
from support import sigmoid_q26_to_q15_batch

from firmware_model import fixedpoint, sigmoid, spec
from firmware_model.perceptron import forward_q12


def test_wrap_and_saturate_are_c_like():
    assert fixedpoint.wrap_i16(32768) == -32768
    assert fixedpoint.wrap_i16(-32769) == 32767
    assert fixedpoint.wrap_i32(2**31) == -(2**31)
    assert fixedpoint.sat_i16(40000) == 32767
    assert fixedpoint.sat_i16(-40000) == -32768
    assert fixedpoint.sat_i32(-(2**40)) == -(2**31)
    assert fixedpoint.shr_round(5, 1) == 3  # 2.5 -> 3 (half up)
    assert fixedpoint.shr_round(-5, 1) == -2  # -2.5 -> -2 (half up, towards +inf)
    assert fixedpoint.shr_round(7, 0) == 7
    arr = np.array([5, -5, 6, -6], dtype=np.int64)
    assert fixedpoint.shr_round_array(arr, 1).tolist() == [3, -2, 3, -3]


def test_accumulator_cannot_overflow_worst_case_both_signs():
    """Worst-case genome and inputs: every weight at +-1 (Q14 16384), every input at 1.0 (Q12 4096)."""
    for sign in (1, -1):
        genome = [sign * spec.WEIGHT_ONE] * spec.N_WEIGHT_GENES + [spec.WEIGHT_ONE]
        # bias term is -bias, so the bias that pushes the same way has the opposite sign
        for j in range(spec.N_OUTPUTS):
            genome[j * spec.GENES_PER_NEURON + spec.N_INPUTS] = -sign * spec.WEIGHT_ONE
        inputs = [spec.INPUT_ONE] * spec.N_INPUTS
        acc = sum(genome[i] * inputs[i] for i in range(spec.N_INPUTS)) - genome[spec.N_INPUTS] * spec.INPUT_ONE
        assert abs(acc) == (spec.N_INPUTS + 1) * spec.WEIGHT_ONE * spec.INPUT_ONE
        assert spec.INT32_MIN <= acc <= spec.INT32_MAX
        assert fixedpoint.wrap_i32(acc) == acc  # an int32 accumulator holds it exactly
        forward_q12(inputs, genome)  # and the firmware computes it without complaint
    bound = (spec.N_INPUTS + 1) * spec.WEIGHT_ONE * spec.INPUT_ONE
    assert bound < 2**31


def test_sigmoid_table_is_deterministic_and_monotone():
    t = sigmoid.SIGMOID_LUT_Q15
    assert len(t) == sigmoid.LUT_SIZE == 257
    assert all(b >= a for a, b in itertools.pairwise(t))
    assert t[128] == 1 << 14  # f(0) = 0.5
    assert t[0] >= 0 and t[-1] <= spec.OUT_MAX


def test_sigmoid_max_error_dense_sweep_and_edges():
    """Every distinct LUT input: Q26 values in steps of 2**8 (the interpolation drops the low 8 bits), plus edges."""
    step = 1 << 8
    x = np.arange(sigmoid.X_MIN_Q26 - (1 << 26), sigmoid.X_MAX_Q26 + (1 << 26) + 1, step, dtype=np.int64)
    edges = np.array(
        [
            spec.INT32_MIN,
            spec.INT32_MAX,
            sigmoid.X_MIN_Q26 - 1,
            sigmoid.X_MIN_Q26,
            sigmoid.X_MAX_Q26,
            sigmoid.X_MAX_Q26 + 1,
            -1,
            0,
            1,
        ],
        dtype=np.int64,
    )
    x = np.concatenate([x, edges])
    y = sigmoid_q26_to_q15_batch(x) / (1 << spec.OUT_FRAC_BITS)
    ref = 1.0 / (1.0 + np.exp(-x / (1 << spec.ACC_FRAC_BITS)))
    err = np.max(np.abs(y - ref))
    assert err <= 1 / 1024, err
    assert err < 4e-4  # what we measured (saturation at +-8 dominates: 3.35e-4)


def test_sigmoid_scalar_equals_batch_on_random_and_edge_inputs():
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            rng.integers(spec.INT32_MIN, spec.INT32_MAX, 2000, dtype=np.int64),
            rng.integers(sigmoid.X_MIN_Q26, sigmoid.X_MAX_Q26, 2000, dtype=np.int64),
            [sigmoid.X_MIN_Q26, sigmoid.X_MAX_Q26, sigmoid.X_MAX_Q26 - 1, 0],
        ]
    )
    batch = sigmoid_q26_to_q15_batch(x)
    assert [sigmoid.sigmoid_q26_to_q15(int(v)) for v in x] == batch.tolist()


def test_sigmoid_every_value_of_one_interval_exactly():
    """All 2**22 Q26 values of one interpolation interval near 0 (the steepest part)."""
    lo = -(1 << 22)
    x = np.arange(lo, lo + (1 << 22) + 1, dtype=np.int64)
    y = sigmoid_q26_to_q15_batch(x) / 32768
    ref = 1 / (1 + np.exp(-x / 2**26))
    assert np.max(np.abs(y - ref)) < 1.0 / 32768 + 1e-5
    assert math.isclose(y[-1], 0.5, abs_tol=1 / 32768)
