"""Plug-in: ``rover evolve --evaluator hil --bus SPEC`` -- the GA evaluating through the HIL bench.

Registers the ``hil`` evaluator kind (:class:`HilEvaluator`: each genome uploaded by UDS and run
on firmware + plant over the bus, one genome after another). Slow; for verifying a few
individuals, since it must give the fast path's results bit for bit.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ga_host.evaluators import Evaluator, register_evaluator
from plant.terrain import ARENA_SEED

if TYPE_CHECKING:  # the bench imports the plant (pymunk): only when a HIL evaluator runs
    from hil.bench import HilBench
    from plant.evaluate import EvalResult

DEFAULT_BUS = "virtual:hil"


class HilEvaluator:
    """The GA's ``--evaluator hil --bus SPEC``: every genome uploaded by UDS and run on the bench, one by one.

    The bench (broker, firmware) stays up across calls; the plant runs in this process.
    Same signature and result type as the fast path's evaluators.
    """

    name = "hil"

    def __init__(self, bus: str = DEFAULT_BUS, trace: str | Path | None = None) -> None:
        from hil.bench import HilBench

        self._bench: HilBench = HilBench(bus, trace=trace)
        self._started = False

    def evaluate(
        self,
        genomes_q14: np.ndarray,
        terrain: str,
        trials: int,
        cycles: int,
        seed: int,
        *,
        arena_seed: int = ARENA_SEED,
    ) -> EvalResult:
        """As the fast path: the same trials in the same arena, over the bus."""
        from firmware_model import genome
        from plant.evaluate import EvalResult, TrialSpec

        if not self._started:
            self._bench.__enter__()
            self._started = True
        spec = TrialSpec(terrain, trials, cycles, seed, arena_seed)
        rows = []
        for g in np.asarray(genomes_q14, dtype=np.int16):
            self._bench.upload(genome.pack(g), reset_first=True)
            rows.append(self._bench.run_plant(spec).result)
        return EvalResult.concat(rows)

    def close(self) -> None:
        if self._started:
            self._bench.close()
            self._started = False


def _hil_factory(bus: str | None = None, scheduler: str | None = None, **_: object) -> Evaluator:
    if scheduler:
        raise ValueError("--scheduler is for the fast path; the HIL evaluator runs on one bench")
    return HilEvaluator(bus=bus or DEFAULT_BUS)


register_evaluator("hil", _hil_factory)
