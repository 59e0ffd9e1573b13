"""The controller: ground threshold, input scaling and the fixed-point perceptron.

One sensory-motor cycle (paper II.B): the 12 ground counts are thresholded by
the co-evolved threshold gene (active = 1 when the count is 0 -- a hole, no
return -- or reaches the threshold -- a rock or dangerous roughness), the 6
lateral bits pass through, the 2 proprioceptive words are scaled to [0, 1];
20 Q12 inputs and the constant -1 bias input feed 2 sigmoid neurons.

    acc_j = sum_i w_ji * in_i + b_j * (-1)         int32 Q26 (exact, cannot overflow)
    motor_j = sigmoid_lut(acc_j)                    uint16 Q15

Two forms, equal bit for bit: :func:`controller_step` (one rover, Python ints,
counting its operations when asked) and :func:`controller_step_batch` (N rovers
with N genomes: int arrays through the compiled loop of
:mod:`firmware_model.batch_kernel`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from firmware_model.fixedpoint import shr_round, shr_round_array
from firmware_model.opcount import OpCounter
from firmware_model.sigmoid import sigmoid_q26_to_q15
from firmware_model.spec import (
    ADC_MAX,
    GENES_PER_NEURON,
    INPUT_FRAC_BITS,
    INPUT_ONE,
    N_GENES,
    N_GROUND,
    N_INPUTS,
    N_LATERAL,
    N_OUTPUTS,
    THRESHOLD_GENE,
    WEIGHT_FRAC_BITS,
)


class SensorWords(NamedTuple):
    """One cycle's sensor words for one rover (as the ADC/encoders deliver them)."""

    ground: tuple[int, ...]  #: 12 x uint12 counts
    lateral: tuple[int, ...]  #: 6 x bit
    speed: int  #: uint12 speed word
    wheel: int  #: uint12 wheel-position word


class SensorWordsBatch(NamedTuple):
    """Sensor words for N rovers: ground (N,12), lateral (N,6), speed (N,), wheel (N,) int arrays."""

    ground: np.ndarray
    lateral: np.ndarray
    speed: np.ndarray
    wheel: np.ndarray


def threshold_counts(threshold_q14: int) -> int:
    """The threshold gene (Q14, [0, 1]) as an ADC count: round(t * 4095). Computed once per activation."""
    return shr_round(threshold_q14 * ADC_MAX, WEIGHT_FRAC_BITS)


def proprio_to_q12(word: int) -> int:
    """A uint12 proprioceptive word as a Q12 input in [0, 1): the word itself (value = word / 4096)."""
    return word


def inputs_q12(words: SensorWords, thr_counts: int, ops: OpCounter | None = None) -> list[int]:
    """The 20 Q12 network inputs of one cycle (ground thresholded, lateral bits, proprio)."""
    out = []
    for c in words.ground:
        hole = c == 0
        active = hole or c >= thr_counts  # C: short-circuit ||, the second compare only without a hole
        if ops is not None:
            ops.add("compare", 1 if hole else 2)
        out.append(INPUT_ONE if active else 0)
    for b in words.lateral:
        if ops is not None:
            ops.add("compare")
        out.append(INPUT_ONE if b else 0)
    out.append(proprio_to_q12(words.speed))
    out.append(proprio_to_q12(words.wheel))
    return out


def forward_q12(
    inputs: list[int], genome_q14: tuple[int, ...] | list[int], ops: OpCounter | None = None
) -> tuple[int, int]:
    """Perceptron forward pass: 20 Q12 inputs, 42 Q14 weights -> 2 uint16 Q15 motor words."""
    motors = []
    for j in range(N_OUTPUTS):
        base = j * GENES_PER_NEURON
        acc = 0  # int32 Q26
        for i in range(N_INPUTS):
            acc += genome_q14[base + i] * inputs[i]
        acc -= genome_q14[base + N_INPUTS] * INPUT_ONE  # bias: weight on the constant -1 input
        if ops is not None:
            ops.add("mac", N_INPUTS + 1)  # one multiply-accumulate per loop iteration above
        motors.append(sigmoid_q26_to_q15(acc, ops))
    return motors[0], motors[1]


def controller_step(
    words: SensorWords,
    genome_q14: tuple[int, ...] | list[int],
    thr_counts: int | None = None,
    ops: OpCounter | None = None,
) -> tuple[int, int]:
    """One cycle for one rover: sensor words + genome (43 x Q14) -> (speed word, steering word)."""
    if not isinstance(genome_q14, tuple):
        genome_q14 = tuple(int(x) for x in genome_q14)  # C: int16 array in RAM; Python: plain ints
    if thr_counts is None:
        thr_counts = threshold_counts(genome_q14[THRESHOLD_GENE])
    return forward_q12(inputs_q12(words, thr_counts, ops), genome_q14, ops)


def inputs_q12_batch(words: SensorWordsBatch, thr_counts: np.ndarray) -> np.ndarray:
    """Batch :func:`inputs_q12`: (N, 20) int32 Q12 inputs."""
    n = words.ground.shape[0]
    g = words.ground.astype(np.int32)
    out = np.empty((n, N_INPUTS), dtype=np.int32)
    active = (g == 0) | (g >= thr_counts.reshape(n, 1))
    out[:, :N_GROUND] = active * INPUT_ONE
    out[:, N_GROUND : N_GROUND + N_LATERAL] = (words.lateral != 0) * INPUT_ONE
    out[:, N_GROUND + N_LATERAL] = words.speed
    out[:, N_GROUND + N_LATERAL + 1] = words.wheel
    return out


def weights_with_bias_q14(genomes_q14: np.ndarray) -> np.ndarray:
    """(N, 43) genomes -> (N, 2, 21) weights with the bias negated (bias input is -1)."""
    w = genomes_q14[:, : N_OUTPUTS * GENES_PER_NEURON].astype(np.int64).reshape(-1, N_OUTPUTS, GENES_PER_NEURON)
    w[:, :, N_INPUTS] *= -1
    return w


def threshold_counts_batch(genomes_q14: np.ndarray) -> np.ndarray:
    """Batch :func:`threshold_counts` over (N, 43) genomes."""
    return shr_round_array(genomes_q14[:, THRESHOLD_GENE].astype(np.int32) * ADC_MAX, WEIGHT_FRAC_BITS)


def controller_step_batch(
    words: SensorWordsBatch, genomes_q14: np.ndarray, prepared: tuple[np.ndarray, np.ndarray] | None = None
) -> np.ndarray:
    """One cycle for N rovers: -> (N, 2) int32 motor words, bit-identical to :func:`controller_step`.

    ``prepared`` = (:func:`weights_with_bias_q14`, :func:`threshold_counts_batch`) of the
    genomes, computed once per batch by callers that step many cycles.
    """
    if genomes_q14.shape[1:] != (N_GENES,):
        raise ValueError(f"genomes must be (N, {N_GENES}), got {genomes_q14.shape}")
    w, thr = (
        prepared if prepared is not None else (weights_with_bias_q14(genomes_q14), threshold_counts_batch(genomes_q14))
    )
    from firmware_model.batch_kernel import controller_kernel  # numba: imported by batch users only, not the ECU

    out = np.empty((genomes_q14.shape[0], N_OUTPUTS), dtype=np.int32)
    controller_kernel(words.ground, words.lateral, words.speed, words.wheel, w, thr, out)  # exact int64 sums
    return out


__all__ = [
    "INPUT_FRAC_BITS",
    "OpCounter",
    "SensorWords",
    "SensorWordsBatch",
    "controller_step",
    "controller_step_batch",
    "forward_q12",
    "inputs_q12",
    "inputs_q12_batch",
    "threshold_counts",
    "threshold_counts_batch",
    "weights_with_bias_q14",
]
