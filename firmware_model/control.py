"""The ECU's control step behind one small interface: the Python model or the host-built C firmware.

The ECU state machine (:class:`firmware_model.ecu.Ecu`) is the same for both;
only the per-cycle control step changes. :class:`ControlStep` is what it
calls: :meth:`~ControlStep.activate` when a genome becomes active (the C
firmware prepares its ``rfw_genome_t`` then) and :meth:`~ControlStep.step`
once per sensor set. :func:`make_control_step` selects one by name
(``IMPLS``: ``"python"``, the default, or ``"c"``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from firmware_model.errors import BadInputError
from firmware_model.spec import THRESHOLD_GENE

if TYPE_CHECKING:  # the CLI imports IMPLS for its choices: no numpy at its start-up
    from firmware_model.perceptron import SensorWords

IMPLS = ("python", "c")
DEFAULT_IMPL = "python"


class ControlStep(Protocol):
    """One cycle's sensor words -> the two motor words, for the genome last activated."""

    name: str

    def activate(self, genome_q14: tuple[int, ...]) -> None: ...

    def step(self, words: SensorWords) -> tuple[int, int]: ...


class PythonControlStep:
    """:func:`firmware_model.perceptron.controller_step` (the reference model)."""

    name = "python"

    def __init__(self) -> None:
        from firmware_model import perceptron

        self._model = perceptron
        self._genome: tuple[int, ...] = ()
        self._thr = 0

    def activate(self, genome_q14: tuple[int, ...]) -> None:
        self._genome = tuple(int(g) for g in genome_q14)
        self._thr = self._model.threshold_counts(self._genome[THRESHOLD_GENE])

    def step(self, words: SensorWords) -> tuple[int, int]:
        return self._model.controller_step(words, self._genome, self._thr)


def make_control_step(impl: str = DEFAULT_IMPL) -> ControlStep:
    """The control step named ``impl``; "c" builds (once, cached) and loads the C firmware library."""
    if impl == "python":
        return PythonControlStep()
    if impl == "c":
        from firmware_model.c_impl import CControlStep

        return CControlStep()
    raise BadInputError(f"unknown control-step implementation {impl!r} (choose from {', '.join(IMPLS)})")
