"""Deterministic test vectors for the C firmware, and their digest: the Python half of ``c/rfw_vectors.c``.

Vector ``n`` of the stream ``seed`` is drawn from a counter-based hash (no
sequential state, so numpy computes any slice at once and the emulated MCU
computes it in a loop): word ``k`` is ``mix32(seed ^ mix32(64 n + k))``. Genes
0..42 come first (1 in 8 at an end of their range), then the 12 ground counts
(holes, the threshold boundary t-1 / t / t+1, full scale, uniform), the 6
lateral bits and the two proprioceptive words. The digest is the CRC32 of the
motor words, two little-endian uint16 per vector -- what the MCU test image prints.
"""

from __future__ import annotations

import zlib

import numpy as np

from firmware_model.perceptron import SensorWordsBatch, threshold_counts_batch
from firmware_model.spec import ADC_MAX, N_GENES, N_GROUND, N_LATERAL, THRESHOLD_GENE

WORDS_PER_VECTOR = 64  #: hash counter stride (RFW_VEC_WORDS_PER_VECTOR)
_M1, _M2 = np.uint32(0x7FEB352D), np.uint32(0x846CA68B)


def mix32(x: np.ndarray) -> np.ndarray:
    """The 32-bit integer hash of ``rfw_vectors.c`` (uint32 arrays, wrapping multiply)."""
    x = x.astype(np.uint32)
    with np.errstate(over="ignore"):
        x ^= x >> np.uint32(16)
        x *= _M1
        x ^= x >> np.uint32(15)
        x *= _M2
        x ^= x >> np.uint32(16)
    return x


def vector_hashes(seed: int, first: int, count: int) -> np.ndarray:
    """(count, 64) uint32: hash word k of vectors first .. first+count-1."""
    ctr64 = np.arange(first * WORDS_PER_VECTOR, (first + count) * WORDS_PER_VECTOR, dtype=np.uint64)  # 64 n + k
    ctr = np.bitwise_and(ctr64, np.uint64(0xFFFFFFFF)).astype(np.uint32).reshape(count, WORDS_PER_VECTOR)
    return mix32(np.uint32(seed) ^ mix32(ctr))


def vectors(seed: int, first: int, count: int) -> tuple[SensorWordsBatch, np.ndarray]:
    """Vectors first .. first+count-1: sensor words and (count, 43) int16 Q14 genomes."""
    h = vector_hashes(seed, first, count).astype(np.int64)
    mode = h >> 29
    g = np.where(mode[:, :N_GENES] == 0, np.where(h[:, :N_GENES] & 1, 16384, -16384), h[:, :N_GENES] % 32769 - 16384)
    t = h[:, THRESHOLD_GENE]
    g[:, THRESHOLD_GENE] = np.where(mode[:, THRESHOLD_GENE] == 0, np.where(t & 1, 16384, 0), t % 16385)
    genomes = g.astype(np.int16)
    thr = threshold_counts_batch(genomes).astype(np.int64).reshape(-1, 1)
    hg, mg = h[:, N_GENES : N_GENES + N_GROUND], mode[:, N_GENES : N_GENES + N_GROUND]
    boundary = np.clip(thr - 1 + hg % 3, 0, ADC_MAX)
    ground = np.select([mg == 0, mg == 1, mg == 2], [0, boundary, ADC_MAX], hg % 4096)
    k = N_GENES + N_GROUND
    lateral = h[:, k : k + N_LATERAL] & 1
    k += N_LATERAL
    proprio = np.where(mode[:, k : k + 2] == 0, ADC_MAX, h[:, k : k + 2] % 4096)
    words = SensorWordsBatch(
        ground=ground.astype(np.uint16),
        lateral=lateral.astype(np.uint8),
        speed=proprio[:, 0].astype(np.uint16),
        wheel=proprio[:, 1].astype(np.uint16),
    )
    return words, genomes


def digest(motor_q15: np.ndarray, crc: int = 0) -> int:
    """CRC32 over (N, 2) motor words as little-endian uint16, continuing ``crc``."""
    return zlib.crc32(np.ascontiguousarray(motor_q15, dtype="<u2").tobytes(), crc)
