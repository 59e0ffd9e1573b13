"""The ECU's control step behind one small interface, and the reference implementation of it.

The ECU state machine (:class:`firmware_model.ecu.Ecu`) is the same whatever
computes the per-cycle control step. :class:`ControlStep` is what it calls:
:meth:`~ControlStep.activate` when a genome becomes active (the C firmware
prepares its ``rfw_genome_t`` then) and :meth:`~ControlStep.step` once per
sensor set. :class:`PythonControlStep` is this package's model; the C one is
``firmware.host.CControlStep``, and ``hil.firmware_impl`` chooses between them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from firmware_model.spec import THRESHOLD_GENE

if TYPE_CHECKING:  # no numpy at the import of this module (the CLI imports it at start-up)
    from firmware_model.perceptron import SensorWords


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
