"""Which firmware the ECU runs: the implementations by name and the one factory of their control steps.

``IMPLS``: ``"python"`` (the reference model, :mod:`firmware_model.perceptron`, the default),
``"c"`` (the C control step built for this host, :mod:`firmware.host`) and ``"qemu"`` (the whole C ECU --
state machine, E2E, UDS -- on the emulated Cortex-M4, QEMU ``mps2-an386``, bridged to the bus over
SLCAN: :func:`firmware.pil.serve_bus`; not a control step, so :func:`make_control_step` refuses it).
Light to import: the CLI reads ``IMPLS`` for its choices at
start-up; numpy, the compilers and QEMU only when one is made.
"""

from __future__ import annotations

from firmware_model.control import ControlStep, PythonControlStep
from firmware_model.errors import BadInputError

IMPLS = ("python", "c", "qemu")
#: implementations that are the whole ECU elsewhere (no Python ECU around a control step): the bench runs
#: them as a process bridged to the bus (firmware.pil.serve_bus)
WHOLE_ECU_IMPLS = ("qemu",)
DEFAULT_IMPL = "python"


def make_control_step(impl: str = DEFAULT_IMPL) -> ControlStep:
    """The control step named ``impl``; "c" builds (once, cached) and loads the C firmware library."""
    if impl == "python":
        return PythonControlStep()
    if impl == "c":
        from firmware.host import CControlStep

        return CControlStep()
    if impl in WHOLE_ECU_IMPLS:
        raise BadInputError(f"{impl!r} runs the whole ECU on the emulated board, not a control step")
    raise BadInputError(f"unknown control-step implementation {impl!r} (choose from {', '.join(IMPLS)})")


def check_impl(impl: str) -> None:
    """Build what ``impl`` needs without running it (a command's start check): CBuildError (exit 2, one line)
    when the C firmware cannot be built, or QEMU / the Cortex-M4 compiler / pyserial are missing."""
    if impl == "c":
        from firmware.build import build_host_library

        build_host_library()
    elif impl == "qemu":
        from firmware.board import board_missing
        from firmware.build import CBuildError, build_board_image

        missing = board_missing()
        if missing:
            raise CBuildError(missing)
        build_board_image("ecu")
    elif impl not in IMPLS:
        raise BadInputError(f"unknown control-step implementation {impl!r} (choose from {', '.join(IMPLS)})")
