"""Plug-in: ``rover evolve --evaluator hil --bus SPEC`` -- the GA evaluating through the HIL bench.

The ``hil`` evaluator kind, declared as an entry point of the group ``rover_hil.evaluators`` in
``pyproject.toml`` (``hil = "ga_host.evaluator_hil:hil_evaluator"``): :class:`HilEvaluator`, each genome
uploaded by UDS and run on firmware + plant over the bus, one genome after another. Slow; for verifying
a few individuals, since it must give the fast path's results bit for bit.

It trusts no disturbed run: every evaluation is judged by the bench's own checks
(:meth:`hil.bench_outcome.BenchOutcome.disturbances`, what ``rover hil`` exits 1 on). A disturbed one is
thrown away and run again on a fresh bench on a fresh channel (:func:`hil.isolation.fresh_channel`), at most
:data:`MAX_HIL_ATTEMPTS` times in all; when every attempt was disturbed, :class:`HilEvaluationDisturbedError`
(exit 1, one line naming the disturbances) stops the evolution before its generation is recorded, so the
run directory keeps its last checkpoint and ``rover evolve --resume`` continues it.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.errors import CheckFailedError
from ga_host.evaluators import Evaluator, Job, PartsProgress, one_after_another

if TYPE_CHECKING:  # the bench imports the plant (pymunk): only when a HIL evaluator runs
    from hil.bench import HilBench
    from hil.plant_outcome import PlantOptions
    from plant.evaluate import EvalResult, TrialSpec

DEFAULT_BUS = "virtual:hil"
#: runs of one genome at most (the first and its retries, each on a fresh channel) before evolve stops
MAX_HIL_ATTEMPTS = 3


class HilEvaluationDisturbedError(CheckFailedError):
    """Every attempt at one HIL evaluation was disturbed; the message (one line) names the disturbances."""


class HilEvaluator(Evaluator):
    """The GA's ``--evaluator hil --bus SPEC``: every genome uploaded by UDS and run on the bench, one by one.

    The bench (broker, firmware) starts at the first evaluation and stays up until :meth:`close` (a
    firmware process is stopped after each genome to read its counts, so its bench starts afresh for the
    next); the plant runs in this process. Same results as the fast path's evaluators, or an error.
    ``disturbed`` lists the disturbances of every run that was thrown away (for the caller to inspect).
    """

    name = "hil"

    def __init__(
        self,
        bus: str | None = DEFAULT_BUS,
        trace: str | Path | None = None,
        *,
        plant_options: PlantOptions | None = None,
        max_attempts: int = MAX_HIL_ATTEMPTS,
    ) -> None:
        from hil.isolation import own_channel, resolve_spec

        if max_attempts < 1:
            raise ValueError("max_attempts must be >= 1")
        self._base_spec = own_channel(resolve_spec(bus))  #: attempt 0's channel; retries derive theirs from it
        self._trace = trace  #: the trace of the bench that is up (a new bench records into it afresh)
        self._plant_options = plant_options
        self.max_attempts = max_attempts
        self._bench: HilBench | None = None
        self._fresh = 0  #: fresh channels taken so far (the bench's channel is the one of this number)
        self.disturbed: list[list[str]] = []

    @property
    def spec(self) -> str | None:
        """The bus spec the next bench runs on."""
        from hil.isolation import fresh_channel

        return fresh_channel(self._base_spec, self._fresh)

    def _started_bench(self) -> HilBench:
        """The bench, started on the first call (and after :meth:`_drop_bench`)."""
        if self._bench is None:
            from hil.bench import HilBench

            bench = HilBench(self.spec, trace=self._trace)
            bench.__enter__()  # a failed start closes what it started and raises
            self._bench = bench
        return self._bench

    def _drop_bench(self) -> None:
        bench, self._bench = self._bench, None
        if bench is not None:
            bench.close()

    def _evaluate_genome(self, genome_q14: np.ndarray, spec: TrialSpec) -> EvalResult:
        """One genome's row: the first clean run of at most :attr:`max_attempts`, each a fresh channel's after
        a disturbed one; HilEvaluationDisturbedError when none was clean."""
        from hil.bench import run_on_bench

        tried: list[str] = []
        for attempt in range(self.max_attempts):
            bench = self._started_bench()
            outcome = run_on_bench(
                bench,
                genome_q14,
                spec,
                plant_process=False,
                plant_options=self._plant_options,
                start_cycle=bench.next_cycle,
                reset_first=True,
            )
            if bench.firmware is not None:  # stopped to read its counts: the next run needs a new bench
                self._drop_bench()
            reasons = outcome.disturbances()
            if not reasons:
                if attempt:
                    print(
                        f"rover: warning: a HIL evaluation was disturbed ({tried[-1]}); run again on "
                        f"{self.spec}, clean (attempt {attempt + 1} of {self.max_attempts})",
                        file=sys.stderr,
                    )
                return outcome.result
            self.disturbed.append(reasons)
            tried.append(f"on {bench.spec}: {'; '.join(reasons)}")
            self._drop_bench()
            self._fresh += 1
        raise HilEvaluationDisturbedError(
            f"a HIL evaluation was disturbed in all {self.max_attempts} attempts, each on a fresh channel "
            f"({' | '.join(tried)}): its result is not trusted, the run stops at its last checkpoint "
            "('rover evolve --resume' continues it)"
        )

    def _evaluate_job(self, job: Job) -> EvalResult:
        """As the fast path: the same trials in the same arena, over the bus."""
        from plant.evaluate import EvalResult

        return EvalResult.concat([self._evaluate_genome(g, job.spec) for g in job.genomes_q14])

    def _evaluate_jobs(self, jobs: list[Job], progress: PartsProgress | None) -> list[EvalResult]:
        return one_after_another(jobs, progress, self._evaluate_job)

    def close(self) -> None:
        """Stop the bench if it was started (it can start again on the next evaluation)."""
        self._drop_bench()


def hil_evaluator(bus: str | None = None, scheduler: str | None = None, **_: object) -> HilEvaluator:
    """The ``hil`` kind's factory (the entry point): the CLI's ``bus`` option; ``scheduler`` is refused."""
    if scheduler:
        raise ValueError("--scheduler is for the fast path; the HIL evaluator runs on one bench")
    return HilEvaluator(bus=bus or DEFAULT_BUS)


__all__ = ["DEFAULT_BUS", "MAX_HIL_ATTEMPTS", "HilEvaluationDisturbedError", "HilEvaluator", "hil_evaluator"]
