"""Per-trial randomness that does not depend on batch composition: trial keys and counter-based noise.

A trial is identified by (terrain name, trial seed, trial index). Its 64-bit key is a
hash of those three; everything random about the trial derives from the key alone:

* the start pose: a ``numpy.random.Generator(Philox(key))`` per trial (drawn once, at set-up);
* per-cycle sensor noise: ``splitmix64(key, cycle, channel)`` -- a pure function of the
  counters, evaluated as array code over all rovers, so rover r's noise in cycle c is the
  same whether it runs alone or among thousands, in any process.

Gaussian-like noise is the sum of four 16-bit uniforms of one 64-bit hash, centred and
scaled to unit variance (Irwin-Hall, bounded at +-3.46 sigma).
"""

from __future__ import annotations

import zlib

import numpy as np

_M64 = np.uint64(0xFFFFFFFFFFFFFFFF)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)


def splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser of ``x + golden`` (uint64 in, uint64 out, wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = np.asarray(x, dtype=np.uint64) + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _C1
        z = (z ^ (z >> np.uint64(27))) * _C2
        return z ^ (z >> np.uint64(31))


def trial_key(terrain_name: str, seed: int, trial: int) -> int:
    """The 64-bit key of trial ``trial`` of seed ``seed`` on ``terrain_name``."""
    k = np.uint64(zlib.crc32(terrain_name.encode()))
    for part in (seed & 0xFFFFFFFFFFFFFFFF, trial & 0xFFFFFFFFFFFFFFFF):
        k = splitmix64(np.uint64(k) ^ np.uint64(part))
    return int(k)


def trial_keys(terrain_name: str, seed: int, trials: np.ndarray) -> np.ndarray:
    """Keys of many trials (uint64 array)."""
    return np.array([trial_key(terrain_name, seed, int(t)) for t in np.asarray(trials).ravel()], dtype=np.uint64)


def trial_rng(key: int) -> np.random.Generator:
    """The trial's own generator (start pose and other set-up draws)."""
    return np.random.Generator(np.random.Philox(key=int(key)))


def cycle_normals(keys: np.ndarray, cycle: int, channels: int, stream: int) -> np.ndarray:
    """(N, channels) unit-variance noise for ``cycle``: a pure function of (key, cycle, stream, channel)."""
    with np.errstate(over="ignore"):
        base = splitmix64(keys ^ (np.uint64(cycle) * _C1 + np.uint64(stream) * _C2))
        h = splitmix64(base[:, None] + np.arange(1, channels + 1, dtype=np.uint64)[None, :])
    mask = np.uint64(0xFFFF)
    s = ((h & mask) + ((h >> np.uint64(16)) & mask) + ((h >> np.uint64(32)) & mask)
         + (h >> np.uint64(48))).astype(np.float64)
    # four U[0, 65535] -> mean 131070, variance 4 * (65536**2 - 1) / 12
    return (s - 131070.0) * (1.0 / 37837.22)
