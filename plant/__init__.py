"""The world: arena and terrain, rover motion (pymunk), rocker-bogie, IR sensors, fitness.

Modules: ``terrain`` (arenas), ``rover`` (geometry and parameters), ``words`` (integer words
<-> physical units), ``sensors`` (ground rays, lateral cones), ``suspension`` (analytic
rocker-bogie), ``motion`` (actuators, steering kinematics), ``noise`` (per-trial randomness),
``world`` (``BatchPlant``: N rovers in one pymunk Space), ``evaluate`` (the fast path),
``render`` (arena maps).
"""

try:  # numpy >= 2
    from numpy._core.umath import clip as clip_ufunc
except ImportError:  # pragma: no cover - numpy 1.x
    from numpy.core.umath import clip as clip_ufunc

#: ``np.clip(a, lo, hi)`` on a float or int array with finite in-range scalar bounds *is* this ufunc
#: (``numpy/_core/_methods.py::_clip`` dispatches to it); calling it directly gives the same
#: values without ~1.5 us of Python dispatch per call (the N = 1 plant makes ~20 calls a cycle).
clip = clip_ufunc

#: termination codes (index = code): a trial that runs all its cycles is a ``timeout``
TERMINATION_NAMES = ("timeout", "crash", "hole", "tipover")
TERMINATION_CODES = {name: code for code, name in enumerate(TERMINATION_NAMES)}
