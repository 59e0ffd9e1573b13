"""Per-trial randomness that does not depend on batch composition: trial keys and counter-based noise.

A trial is identified by (terrain name, trial seed, trial index). Its 64-bit key is a
hash of those three; everything random about the trial derives from the key alone:

* the start pose: a ``numpy.random.Generator(Philox(key))`` per trial (drawn once, at set-up);
* per-cycle sensor noise: ``splitmix64(key, cycle, channel)`` -- a pure function of the
  counters, evaluated as array code over all rovers, so rover r's noise in cycle c is the
  same whether it runs alone or among thousands, in any process. Being a pure function, it
  can be computed for a block of cycles at once (:func:`cycle_normals_block`; the plant
  draws its ground noise that way), with the same bits as cycle by cycle.

Gaussian-like noise is the sum of four 16-bit uniforms of one 64-bit hash, centred and
scaled to unit variance (Irwin-Hall, bounded at +-3.46 sigma).
"""

from __future__ import annotations

import functools
import sys
import zlib

import numpy as np

_M64 = np.uint64(0xFFFFFFFFFFFFFFFF)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
assert sys.byteorder == "little", "cycle_normals reads the 16-bit fields of a hash through a little-endian view"


def splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser of ``x + golden`` (uint64 in, uint64 out, wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = np.asarray(x, dtype=np.uint64) + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _C1
        z = (z ^ (z >> np.uint64(27))) * _C2
        return z ^ (z >> np.uint64(31))


def trial_key(terrain_name: str, seed: int, trial: int) -> int:
    """The 64-bit key of trial ``trial`` of seed ``seed`` on ``terrain_name``."""
    k = np.array(zlib.crc32(terrain_name.encode()), dtype=np.uint64)
    for part in (seed & 0xFFFFFFFFFFFFFFFF, trial & 0xFFFFFFFFFFFFFFFF):
        k = splitmix64(k ^ np.uint64(part))
    return int(k)


def trial_rng(key: int) -> np.random.Generator:
    """The trial's own generator (start pose and other set-up draws)."""
    return np.random.Generator(np.random.Philox(key=int(key)))


def _splitmix64_inplace(z: np.ndarray) -> np.ndarray:
    """:func:`splitmix64` of a uint64 array, in place (array arithmetic wraps without warnings)."""
    z += _GOLDEN
    t = z >> _S30
    z ^= t
    z *= _C1
    np.right_shift(z, _S27, out=t)
    z ^= t
    z *= _C2
    np.right_shift(z, _S31, out=t)
    z ^= t
    return z


def cycle_normals(keys: np.ndarray, cycle: int, channels: int, stream: int) -> np.ndarray:
    """(N, channels) unit-variance noise for ``cycle``: a pure function of (key, cycle, stream, channel)."""
    return cycle_normals_block(keys, cycle, 1, channels, stream)[0]


def cycle_normals_block(keys: np.ndarray, cycle: int, cycles: int, channels: int, stream: int) -> np.ndarray:
    """(cycles, N, channels): :func:`cycle_normals` of ``cycle``, ``cycle + 1``, ... in one pass.

    Every value is the same pure function of (key, cycle, stream, channel), so a block
    equals the cycles one by one, bit for bit (integer hashing, then elementwise float ops).
    """
    salt = np.array(
        [
            (c * int(_C1) + int(stream) * int(_C2)) & 0xFFFFFFFFFFFFFFFF
            for c in range(int(cycle), int(cycle) + int(cycles))
        ],
        dtype=np.uint64,
    )  # wrapping, as uint64
    base = _splitmix64_inplace(np.bitwise_xor(np.asarray(keys, dtype=np.uint64)[None, :], salt[:, None]))
    h = _splitmix64_inplace(base[:, :, None] + _channel_offsets(channels))
    # the four 16-bit fields of each hash (little-endian uint16 view: low field first), summed in
    # float64 -- exact: every partial sum is an integer < 2**18
    f = h.view(np.uint16).reshape((*h.shape, 4))
    s = np.add(f[..., 0], f[..., 1], dtype=np.float64)
    s += f[..., 2]
    s += f[..., 3]
    # four U[0, 65535] -> mean 131070, variance 4 * (65536**2 - 1) / 12
    s -= 131070.0
    s *= 1.0 / 37837.22
    return s


@functools.lru_cache(maxsize=8)
def _channel_offsets(channels: int) -> np.ndarray:
    offsets = np.arange(1, channels + 1, dtype=np.uint64)
    offsets.setflags(write=False)
    return offsets
