"""Per-trial randomness that does not depend on batch composition: trial keys, start poses, counter-based noise.

A trial is identified by (terrain name, trial seed, trial index). Its 64-bit key is a
hash of those three; everything random about the trial derives from the key alone:

* the start pose (:func:`start_pose`): a ``numpy.random.Generator(Philox(key))`` per trial (drawn
  once, at set-up), uniform over the arena and ``START_CLEARANCE_M`` away from every hazard;
* per-cycle sensor noise: ``splitmix64(key, cycle, channel)`` -- a pure function of the
  counters, evaluated as array code over all rovers, so rover r's noise in cycle c is the
  same whether it runs alone or among thousands, in any process. Being a pure function, it
  can be computed for a block of cycles at once (:func:`cycle_normals_block`; the plant
  draws its ground noise that way), with the same bits as cycle by cycle.

Gaussian-like noise is the sum of four 16-bit uniforms of one 64-bit hash, centred and
scaled to unit variance (Irwin-Hall, bounded at +-3.46 sigma).
"""

from __future__ import annotations

import sys
import zlib

import numpy as np
from numba import njit

from firmware_model.spec import ARENA_SIZE_M
from plant.rover import BODY_HALF_DIAGONAL_M
from plant.terrain import Terrain

START_CLEARANCE_M = BODY_HALF_DIAGONAL_M + 1.0  #: start poses keep this far from rocks, walls, holes, cliffs
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)  #: splitmix64's shifts
_M16 = np.uint64(0xFFFF)
_S16, _S32, _S48 = np.uint64(16), np.uint64(32), np.uint64(48)
_NOISE_MEAN = 131070.0  #: four U[0, 65535]: mean 131070 ...
_NOISE_SCALE = 1.0 / 37837.22  #: ... and standard deviation sqrt(4 * (65536**2 - 1) / 12)
assert sys.byteorder == "little", "cycle_normals reads the 16-bit fields of a hash through a little-endian view"


def splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser of ``x + golden`` (uint64 in, uint64 out, wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = np.asarray(x, dtype=np.uint64) + _GOLDEN
        z = (z ^ (z >> _S30)) * _C1
        z = (z ^ (z >> _S27)) * _C2
        return z ^ (z >> _S31)


def trial_key(terrain_name: str, seed: int, trial: int) -> int:
    """The 64-bit key of trial ``trial`` of seed ``seed`` on ``terrain_name``."""
    k = np.array(zlib.crc32(terrain_name.encode()), dtype=np.uint64)
    for part in (seed & 0xFFFFFFFFFFFFFFFF, trial & 0xFFFFFFFFFFFFFFFF):
        k = splitmix64(k ^ np.uint64(part))
    return int(k)


def trial_rng(key: int) -> np.random.Generator:
    """The trial's own generator (start pose and other set-up draws)."""
    return np.random.Generator(np.random.Philox(key=int(key)))


def start_pose(terrain: Terrain, key: int) -> tuple[float, float, float]:
    """The start pose (x, y, heading rad) of the trial with ``key``: uniform, away from every hazard."""
    rng = trial_rng(key)
    while True:
        x, y = rng.uniform(START_CLEARANCE_M, ARENA_SIZE_M - START_CLEARANCE_M, size=2)
        heading = rng.uniform(-np.pi, np.pi)
        if terrain.hazard_distance(x, y) >= START_CLEARANCE_M:
            return float(x), float(y), float(heading)


def cycle_normals(keys: np.ndarray, cycle: int, channels: int, stream: int) -> np.ndarray:
    """(N, channels) unit-variance noise for ``cycle``: a pure function of (key, cycle, stream, channel)."""
    return cycle_normals_block(keys, cycle, 1, channels, stream)[0]


def cycle_normals_block(keys: np.ndarray, cycle: int, cycles: int, channels: int, stream: int) -> np.ndarray:
    """(cycles, N, channels): :func:`cycle_normals` of ``cycle``, ``cycle + 1``, ... in one pass.

    Every value is the same pure function of (key, cycle, stream, channel), so a block
    equals the cycles one by one, bit for bit (integer hashing, then elementwise float ops:
    the compiled loop :func:`_normals_kernel`).
    """
    salt = np.array(
        [
            (c * int(_C1) + int(stream) * int(_C2)) & 0xFFFFFFFFFFFFFFFF
            for c in range(int(cycle), int(cycle) + int(cycles))
        ],
        dtype=np.uint64,
    )  # wrapping, as uint64
    k = np.ascontiguousarray(keys, dtype=np.uint64).reshape(-1)
    out = np.empty((int(cycles), k.size, int(channels)))
    _normals_kernel(k, salt, int(channels), out)
    return out


@njit(cache=True)
def _splitmix64_u64(z: np.uint64) -> np.uint64:
    """:func:`splitmix64` of one uint64, compiled (uint64 arithmetic wraps, as numpy's does)."""
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _C1
    z = (z ^ (z >> _S27)) * _C2
    return z ^ (z >> _S31)


@njit(cache=True)
def _normals_kernel(keys: np.ndarray, salts: np.ndarray, channels: int, out: np.ndarray) -> None:
    """(cycles, N, channels) noise into ``out``: hash ``splitmix64(splitmix64(key ^ salt_c) + channel + 1)``,
    sum of its four 16-bit fields (exact in float64), centred and scaled to unit variance."""
    for c in range(salts.shape[0]):
        for i in range(keys.shape[0]):
            base = _splitmix64_u64(keys[i] ^ salts[c])
            for ch in range(channels):
                h = _splitmix64_u64(base + np.uint64(ch + 1))
                s = np.float64(h & _M16) + np.float64((h >> _S16) & _M16)
                s += np.float64((h >> _S32) & _M16)
                s += np.float64(h >> _S48)
                out[c, i, ch] = (s - _NOISE_MEAN) * _NOISE_SCALE
