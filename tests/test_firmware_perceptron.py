"""The perceptron: scalar == batch bit for bit, ground threshold, float reference bound."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model import genome, perceptron, spec
from firmware_model.perceptron import SensorWords, SensorWordsBatch

gene_q14 = st.integers(-spec.WEIGHT_ONE, spec.WEIGHT_ONE)
genome_q14_st = st.tuples(*([gene_q14] * spec.N_WEIGHT_GENES + [st.integers(0, spec.WEIGHT_ONE)]))
words_st = st.builds(
    SensorWords,
    ground=st.tuples(*[st.integers(0, spec.ADC_MAX)] * spec.N_GROUND),
    lateral=st.tuples(*[st.integers(0, 1)] * spec.N_LATERAL),
    speed=st.integers(0, spec.ADC_MAX),
    wheel=st.integers(0, spec.ADC_MAX),
)


def as_batch(words: list[SensorWords]) -> SensorWordsBatch:
    return SensorWordsBatch(
        ground=np.array([w.ground for w in words], dtype=np.uint16),
        lateral=np.array([w.lateral for w in words], dtype=np.uint8),
        speed=np.array([w.speed for w in words], dtype=np.uint16),
        wheel=np.array([w.wheel for w in words], dtype=np.uint16),
    )


def float_reference(words: SensorWords, genes: np.ndarray) -> tuple[float, float]:
    """float64 network on the dequantized genome (tests only)."""
    thr_counts = math.floor(genes[spec.THRESHOLD_GENE] * spec.ADC_MAX + 0.5)  # the threshold on the ADC's grid
    ground = [1.0 if (c == 0 or c >= thr_counts) else 0.0 for c in words.ground]
    x = np.array(
        ground + [float(b) for b in words.lateral] + [words.speed / spec.INPUT_ONE, words.wheel / spec.INPUT_ONE]
    )
    out = []
    for j in range(spec.N_OUTPUTS):
        w = genes[j * spec.GENES_PER_NEURON : j * spec.GENES_PER_NEURON + spec.N_INPUTS]
        b = genes[j * spec.GENES_PER_NEURON + spec.N_INPUTS]
        out.append(1.0 / (1.0 + np.exp(-(w @ x - b))))
    return out[0], out[1]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(genome_q14_st, words_st), min_size=1, max_size=16))
def test_scalar_equals_batch_bit_for_bit(cases):
    genomes = np.array([g for g, _ in cases], dtype=np.int16)
    batch = perceptron.controller_step_batch(as_batch([w for _, w in cases]), genomes)
    scalar = [perceptron.controller_step(w, g) for g, w in cases]
    assert batch.tolist() == [list(s) for s in scalar]


@settings(max_examples=300, deadline=None)
@given(genome_q14_st, words_st)
def test_quantization_error_against_float_within_2_over_1024(genes_q14, words):
    genes = genome.dequantize(np.array(genes_q14))
    ref = float_reference(words, genes)
    got = perceptron.controller_step(words, genes_q14)
    for r, g in zip(ref, got, strict=True):
        assert abs(g / (1 << spec.OUT_FRAC_BITS) - r) <= 2 / 1024


def test_edge_cases_all_zero_all_one_extreme_weights():
    zero = SensorWords((0,) * 12, (0,) * 6, 0, 0)
    full = SensorWords((spec.ADC_MAX,) * 12, (1,) * 6, spec.ADC_MAX, spec.ADC_MAX)
    mid = SensorWords((2000,) * 12, (0,) * 6, 2048, 2048)
    extreme = [
        (0,) * spec.N_GENES,
        (spec.WEIGHT_ONE,) * spec.N_GENES,
        tuple([-spec.WEIGHT_ONE] * spec.N_WEIGHT_GENES + [0]),
        tuple([spec.WEIGHT_ONE, -spec.WEIGHT_ONE] * 21 + [spec.WEIGHT_ONE // 2]),
    ]
    cases = [(g, w) for g in extreme for w in (zero, full, mid)]
    batch = perceptron.controller_step_batch(as_batch([w for _, w in cases]), np.array([g for g, _ in cases]))
    for (g, w), b in zip(cases, batch, strict=True):
        s = perceptron.controller_step(w, g)
        assert list(s) == b.tolist()
        ref = float_reference(w, genome.dequantize(np.array(g)))
        assert all(abs(si / 32768 - r) <= 2 / 1024 for si, r in zip(s, ref, strict=True))
    # zero genome -> f(0) = 0.5 on both neurons, whatever the inputs
    assert perceptron.controller_step(full, (0,) * spec.N_GENES) == (1 << 14, 1 << 14)
    # all weights +1, bias +1 (-1 input), all inputs 1: x = 20 - 1 = 19 -> saturates at f(8)
    assert perceptron.controller_step(full, (spec.WEIGHT_ONE,) * spec.N_GENES)[0] == 32757


def test_ground_threshold_semantics():
    thr_q14 = 5000  # ~0.305 -> 1250 counts
    thr = perceptron.threshold_counts(thr_q14)
    assert thr == round(thr_q14 / 16384 * 4095)
    ground = (0, 1, thr - 1, thr, thr + 1, spec.ADC_MAX, 700, 800, 0, 0, 1300, 1200)
    w = SensorWords(ground, (1, 0, 1, 0, 0, 1), 4095, 0)
    x = perceptron.inputs_q12(w, thr)
    assert x[:12] == [4096, 0, 0, 4096, 4096, 4096, 0, 0, 4096, 4096, 4096, 0]
    assert x[12:18] == [4096, 0, 4096, 0, 0, 4096]
    assert x[18:] == [4095, 0]
    batch = perceptron.inputs_q12_batch(as_batch([w]), np.array([thr]))
    assert batch[0].tolist() == x
    # threshold 0: everything active; threshold 1: only holes and full-scale readings
    assert perceptron.threshold_counts(0) == 0
    assert perceptron.threshold_counts(spec.WEIGHT_ONE) == spec.ADC_MAX


def test_batch_rejects_wrong_genome_shape():
    import pytest

    with pytest.raises(ValueError):
        perceptron.controller_step_batch(
            as_batch([SensorWords((0,) * 12, (0,) * 6, 0, 0)]), np.zeros((1, 42), dtype=np.int16)
        )


def test_operation_counts_follow_execution():
    from firmware_model.opcount import OpCounter

    genome0 = (0,) * spec.N_GENES
    no_holes, holes = OpCounter(), OpCounter()
    perceptron.controller_step(SensorWords((2000,) * 12, (0,) * 6, 0, 0), genome0, ops=no_holes)
    perceptron.controller_step(SensorWords((0,) * 12, (0,) * 6, 0, 0), genome0, ops=holes)
    assert no_holes.counts["mac"] == holes.counts["mac"] == 42
    assert no_holes.counts["compare"] - holes.counts["compare"] == 12  # || short-circuits on a hole
    assert no_holes.counts["lut_read"] == 4 and no_holes.counts["mul"] == 2
    saturated = OpCounter()
    perceptron.controller_step(
        SensorWords((4095,) * 12, (1,) * 6, 4095, 4095), (-spec.WEIGHT_ONE,) * 42 + (0,), ops=saturated
    )
    assert saturated.counts["compare"] == no_holes.counts["compare"] - 2  # x < -8: one saturation compare each
