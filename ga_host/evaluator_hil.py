"""Plug-in: ``rover evolve --evaluator hil --bus SPEC`` -- the GA evaluating through the HIL bench.

The ``hil`` evaluator kind, declared as an entry point of the group ``rover_hil.evaluators`` in
``pyproject.toml`` (``hil = "ga_host.evaluator_hil:hil_evaluator"``): :class:`HilEvaluator`, each genome
uploaded by UDS and run on firmware + plant over the bus, one genome after another. Slow; for verifying
a few individuals, since it must give the fast path's results bit for bit.
"""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

from ga_host.evaluators import Evaluator, Job, PartsProgress, one_after_another

if TYPE_CHECKING:  # the bench imports the plant (pymunk): only when a HIL evaluator runs
    from hil.bench import HilBench
    from plant.evaluate import EvalResult

DEFAULT_BUS = "virtual:hil"


class HilEvaluator(Evaluator):
    """The GA's ``--evaluator hil --bus SPEC``: every genome uploaded by UDS and run on the bench, one by one.

    The bench (broker, firmware) starts at the first evaluation and stays up until :meth:`close`;
    the plant runs in this process. Same results as the fast path's evaluators.
    """

    name = "hil"

    def __init__(self, bus: str = DEFAULT_BUS, trace: str | Path | None = None) -> None:
        from hil.bench import HilBench

        self._bench: HilBench = HilBench(bus, trace=trace)
        self._running = ExitStack()  #: holds the started bench (empty until the first evaluation)
        self._started = False

    def _started_bench(self) -> HilBench:
        """The bench, started (entered as a context manager) on the first call."""
        if not self._started:
            self._running.enter_context(self._bench)
            self._started = True
        return self._bench

    def _evaluate_job(self, job: Job) -> EvalResult:
        """As the fast path: the same trials in the same arena, over the bus."""
        from firmware_model import genome
        from plant.evaluate import EvalResult

        bench = self._started_bench()
        rows = []
        for g in job.genomes_q14:
            bench.upload(genome.pack(g), reset_first=True)
            rows.append(bench.run_plant(job.spec).result)
        return EvalResult.concat(rows)

    def _evaluate_jobs(self, jobs: list[Job], progress: PartsProgress | None) -> list[EvalResult]:
        return one_after_another(jobs, progress, self._evaluate_job)

    def close(self) -> None:
        """Stop the bench if it was started (it can start again on the next evaluation)."""
        self._started = False
        self._running.close()


def hil_evaluator(bus: str | None = None, scheduler: str | None = None, **_: object) -> HilEvaluator:
    """The ``hil`` kind's factory (the entry point): the CLI's ``bus`` option; ``scheduler`` is refused."""
    if scheduler:
        raise ValueError("--scheduler is for the fast path; the HIL evaluator runs on one bench")
    return HilEvaluator(bus=bus or DEFAULT_BUS)


__all__ = ["DEFAULT_BUS", "HilEvaluator", "hil_evaluator"]
