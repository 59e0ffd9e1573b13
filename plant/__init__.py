"""The world: arena and terrain, rover motion (pymunk), rocker-bogie, IR sensors, fitness.

Modules: ``terrain`` (arenas), ``rover`` (geometry and parameters), ``words`` (integer words
<-> physical units), ``sensors`` (ground rays, lateral cones), ``suspension`` (analytic
rocker-bogie), ``motion`` (actuators, steering kinematics), ``noise`` (per-trial randomness),
``world`` (``BatchPlant``: N rovers in one pymunk Space), ``evaluate`` (the fast path),
``render`` (arena maps).
"""

#: termination codes (index = code): a trial that runs all its cycles is a ``timeout``
TERMINATION_NAMES = ("timeout", "crash", "hole", "tipover")
TERMINATION_CODES = {name: code for code, name in enumerate(TERMINATION_NAMES)}
