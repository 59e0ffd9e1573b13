"""Which firmware the ECU runs: the implementations by name and the one factory of their control steps.

``IMPLS``: ``"python"`` (the reference model, :mod:`firmware_model.perceptron`, the default),
``"c"`` (the C firmware built for this host, :mod:`firmware.host`) and ``"qemu"`` (the C control step
on the emulated Cortex-M4, QEMU ``mps2-an386``, over SLCAN: :mod:`firmware.pil`; the process that makes
it owns the QEMU, which dies with it). Light to import: the CLI reads ``IMPLS`` for its choices at
start-up; numpy, the compilers and QEMU only when one is made.
"""

from __future__ import annotations

from firmware_model.control import ControlStep, PythonControlStep
from firmware_model.errors import BadInputError

IMPLS = ("python", "c", "qemu")
DEFAULT_IMPL = "python"


def make_control_step(impl: str = DEFAULT_IMPL) -> ControlStep:
    """The control step named ``impl``; "c" builds (once, cached) and loads the C firmware library;
    "qemu" builds the board image and boots it."""
    if impl == "python":
        return PythonControlStep()
    if impl == "c":
        from firmware.host import CControlStep

        return CControlStep()
    if impl == "qemu":
        from firmware.pil import QemuControlStep

        return QemuControlStep()  # CBuildError (exit 2, one line) when QEMU / arm gcc / pyserial are missing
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
        build_board_image()
    elif impl not in IMPLS:
        raise BadInputError(f"unknown control-step implementation {impl!r} (choose from {', '.join(IMPLS)})")
