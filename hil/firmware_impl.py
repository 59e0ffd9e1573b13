"""Which firmware the ECU runs: the implementations by name and the one factory of their control steps.

``IMPLS``: ``"python"`` (the reference model, :mod:`firmware_model.perceptron`, the default)
and ``"c"`` (the C firmware built for this host, :mod:`firmware.host`). Light to import: the
CLI reads ``IMPLS`` for its choices at start-up; numpy and the compiler only when one is made.
"""

from __future__ import annotations

from firmware_model.control import ControlStep, PythonControlStep
from firmware_model.errors import BadInputError

IMPLS = ("python", "c")
DEFAULT_IMPL = "python"


def make_control_step(impl: str = DEFAULT_IMPL) -> ControlStep:
    """The control step named ``impl``; "c" builds (once, cached) and loads the C firmware library."""
    if impl == "python":
        return PythonControlStep()
    if impl == "c":
        from firmware.host import CControlStep

        return CControlStep()
    raise BadInputError(f"unknown control-step implementation {impl!r} (choose from {', '.join(IMPLS)})")
