"""The world: arena and terrain, rover motion (pymunk), rocker-bogie, IR sensors, fitness.

Modules: ``terrain`` (the terrain type, sampling, hand-built scenes), ``arena`` (the named
arenas: recipe and generator), ``rover`` (geometry and parameters), ``words`` (integer words
<-> physical units), ``sensors`` (ground rays, lateral cones), ``suspension`` (analytic
rocker-bogie), ``motion`` (actuators, steering kinematics), ``noise`` (per-trial randomness),
``world`` (``BatchPlant``: N rovers in one pymunk Space), ``evaluate`` (the fast path),
``render`` (arena maps).
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Callable

import numpy as np

from firmware_model.errors import BadInputError


def numpy_clip_ufunc() -> np.ufunc:
    """The adapter to numpy's private clip ufunc (numpy has no public name for it).

    ``np.clip(a, lo, hi)`` on a float or int array with finite in-range scalar bounds *is* this ufunc
    (``numpy/_core/_methods.py::_clip`` dispatches to it); calling it directly gives the same values
    without ~1.5 us of Python dispatch per call (the N = 1 plant makes ~20 calls a cycle).
    ``tests/test_plant_world.py`` fails with a clear message when a numpy release moves it; until then a
    numpy without it falls back to the ufunc pair ``np.clip`` computes (``minimum(maximum(a, lo), hi)``).
    """
    for module in ("numpy._core.umath", "numpy.core.umath"):
        with contextlib.suppress(ImportError):
            found = getattr(importlib.import_module(module), "clip", None)
            if isinstance(found, np.ufunc):
                return found
    raise ImportError("numpy's clip ufunc not found (numpy._core.umath.clip)")


try:
    clip: Callable[..., np.ndarray] = numpy_clip_ufunc()
except ImportError:  # pragma: no cover - a numpy that moved it: same values, two ufunc calls

    def clip(a: np.ndarray, lo: float, hi: float, out: np.ndarray | None = None) -> np.ndarray:
        return np.minimum(np.maximum(a, lo, out=out), hi, out=out)


#: the paper's three terrains (``plant.arena`` builds them)
TERRAIN_NAMES = ("original", "rough", "obstacles")


class UnknownTerrainError(BadInputError, ValueError):
    """A terrain name that is not one of :data:`TERRAIN_NAMES`."""


def check_terrain(name: str) -> str:
    """``name`` if it is a terrain; otherwise :class:`UnknownTerrainError` naming the choices."""
    if name not in TERRAIN_NAMES:
        raise UnknownTerrainError(f"unknown terrain {name!r}; choose from {', '.join(TERRAIN_NAMES)}")
    return name


#: termination codes (index = code): a trial that runs all its cycles is a ``timeout``
TERMINATION_NAMES = ("timeout", "crash", "hole", "tipover")
TERMINATION_CODES = {name: code for code, name in enumerate(TERMINATION_NAMES)}
