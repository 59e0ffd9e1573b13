"""The world: arena and terrain, rover motion (pymunk), rocker-bogie, IR sensors, fitness.

Modules, one home per stage of the cycle (sense -> [controller] -> actuate -> move -> account):

* ``terrain`` -- the terrain type (heightmap + obstacle lists), sampling, hand-built scenes
* ``arena`` -- the named arenas: the terrain recipe, the generator, cached loading
* ``rover`` -- the rover's geometry and physical parameters (MSL-like), in the chassis frame
* ``sensors`` -- sensing: ground rays, lateral cones, proprio words (models, constants, kernels)
* ``actuators`` -- actuation: motor words -> speed and steering commands -> first-order lags
* ``motion`` -- steering kinematics and one cycle of planar motion
* ``suspension`` -- analytic rocker-bogie: the body and joints from the terrain under the wheels
* ``accounting`` -- the end of a cycle: who ended it, the fitness term, the exploration squares
* ``noise`` -- per-trial randomness: trial keys, start poses, counter-based noise
* ``world`` -- ``BatchPlant``: N rovers in one pymunk Space, the cycle through the stages
* ``evaluate`` -- the fast path: G genomes x T trials as one batch, ``EvalResult``, the run JSON
* ``render`` -- arena maps: shading, obstacles, one trial's trajectory and visited squares

The per-cycle arithmetic is compiled (numba) loops in the stage modules, compiled on first use and
cached on disk (beside the module or, if that is read-only, under ``NUMBA_CACHE_DIR`` / the user's
cache directory). Each does *exactly* the floating-point operations of the numpy passes it replaced,
in the same order and precision, so results are the same bit for bit (``tests/test_plant_golden.py``;
the numpy forms are in ``tests/plant_reference.py`` and ``tests/test_plant_kernels.py``). Two rules
keep it so: transcendentals (``sin``, ``cos``, ``tan``, ``arctan2``, ``exp``) stay in vectorised
numpy passes outside the kernels (numpy's SIMD versions and libm differ in the last bit for a few
percent of values), and thresholds are compared in the precision numpy compared them (a float32 array
against a Python float compares in float32, NEP 50: those thresholds are float32 constants). No
``fastmath`` (it would reorder and contract into fused multiply-adds).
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
