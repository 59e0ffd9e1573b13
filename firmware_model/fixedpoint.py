"""C-like integer helpers for the firmware: explicit wrap, saturation and rounding.

Every helper says what a C compiler on the MCU would do:

* ``wrap_i16`` / ``wrap_i32`` -- two's-complement wrap (C cast of a wider value).
* ``sat_i16`` / ``sat_i32`` / ``sat_range`` -- saturating clamp (as ARM ``SSAT``).
* ``shr_round`` -- arithmetic shift right with round-half-up (``(x + (1 << (n-1))) >> n``);
  Python's ``>>`` on negative ints is arithmetic (floor), like ARM ``ASR``.

The batch forms operate on numpy integer arrays with identical semantics.
"""

from __future__ import annotations

import numpy as np

from firmware_model.spec import INT16_MAX, INT16_MIN, INT32_MAX, INT32_MIN


def wrap_i16(x: int) -> int:
    """Two's-complement wrap to int16."""
    return ((x + 0x8000) & 0xFFFF) - 0x8000


def wrap_i32(x: int) -> int:
    """Two's-complement wrap to int32."""
    return ((x + 0x80000000) & 0xFFFFFFFF) - 0x80000000


def sat_range(x: int, lo: int, hi: int) -> int:
    """Saturate ``x`` into ``[lo, hi]``."""
    return lo if x < lo else hi if x > hi else x


def sat_i16(x: int) -> int:
    """Saturate to int16."""
    return sat_range(x, INT16_MIN, INT16_MAX)


def sat_i32(x: int) -> int:
    """Saturate to int32."""
    return sat_range(x, INT32_MIN, INT32_MAX)


def shr_round(x: int, n: int) -> int:
    """Arithmetic shift right by ``n`` with round-half-up (towards +inf on ties)."""
    return (x + (1 << (n - 1))) >> n if n > 0 else x


def shr_round_array(x: np.ndarray, n: int) -> np.ndarray:
    """Batch :func:`shr_round` on an integer array (same dtype out)."""
    return (x + (1 << (n - 1))) >> n if n > 0 else x
