"""Evaluators: the one interface where a batch of genomes is run (:class:`Evaluator`), the in-process
evaluator, and the registry of evaluator kinds (``rover evolve --evaluator KIND``).

:class:`Evaluator` is a base class, as python-can's ``BusABC`` is the buses': the concrete
``evaluate(genomes_q14, spec)``, ``evaluate_many(jobs)``, ``close()`` and the context-manager protocol
stand here once, and an evaluator implements one hook, ``_evaluate_jobs(jobs, progress)``. Which trials:
a :class:`plant.evaluate.TrialSpec` (terrain, trials, cycles, seed, arena seed), the one carrier of them.

Every evaluator returns the same bytes: the plant guarantees that trial ``i`` of seed ``S`` in arena
``arena_seed`` is the same trial for every genome, batch size and process, so splitting a generation's
genomes into chunks and running the chunks anywhere cannot change a result. The other evaluators:
``evaluator_pool`` (a local process pool, and the chunk plumbing it shares with Dask), ``evaluator_dask``
(a Dask cluster), ``evaluator_hil`` (the HIL loop over a bus, a plug-in).

Kinds: ``fast`` is built in (in process, a pool of ``workers`` processes, or a Dask cluster at
``scheduler``). Plug-ins are entry points of the group :data:`ENTRY_POINT_GROUP` (found with
``importlib.metadata``; this project declares ``hil`` in its ``pyproject.toml``), each naming a factory;
:func:`register_evaluator` adds a kind from code. The CLI offers every kind under ``--evaluator``.
"""

from __future__ import annotations

import abc
import os
from collections.abc import Callable, Iterable
from importlib import metadata
from types import TracebackType
from typing import TYPE_CHECKING, ClassVar, NamedTuple, Self

import numpy as np

from plant.terrain import ARENA_SEED  # numpy only: the plant's heavy modules load where trials run

if TYPE_CHECKING:  # plant.evaluate imports pymunk: workers import it when they run
    from plant.evaluate import EvalResult, TrialSpec


class Job(NamedTuple):
    """One evaluation: (G, 43) int16 genomes on the trials of ``spec``."""

    genomes_q14: np.ndarray
    spec: TrialSpec


#: told (parts done, parts in all) as the parts of an evaluation finish -- progress reporting only
PartsProgress = Callable[[int, int], None]


class Evaluator(abc.ABC):
    """Runs genomes on the plant: the interface every evaluator has, and all of it but one hook.

    A subclass implements :meth:`_evaluate_jobs` (and :meth:`close` if it holds workers or connections);
    use it as a context manager (``with make_evaluator(...) as ev:``) or call :meth:`close`.
    """

    name: ClassVar[str] = "evaluator"  #: the kind's name in messages

    def evaluate(self, genomes_q14: np.ndarray, spec: TrialSpec, progress: PartsProgress | None = None) -> EvalResult:
        """(G, 43) int16 genomes on the trials of ``spec`` -> the plant's ``EvalResult``, rows in input order."""
        (result,) = self.evaluate_many([Job(genomes_q14, spec)], progress)
        return result

    def evaluate_many(
        self, jobs: Iterable[tuple[np.ndarray, TrialSpec]], progress: PartsProgress | None = None
    ) -> list[EvalResult]:
        """Several evaluations (``(genomes, spec)`` pairs or :class:`Job`), concurrently where the evaluator
        can (pool, Dask), else one after another; results in the order of ``jobs``.

        ``progress(done, total)``: after each chunk (pool, Dask) or each job (the others)."""
        todo = [Job(np.asarray(genomes, dtype=np.int16), spec) for genomes, spec in jobs]
        return self._evaluate_jobs(todo, progress) if todo else []

    @abc.abstractmethod
    def _evaluate_jobs(self, jobs: list[Job], progress: PartsProgress | None) -> list[EvalResult]:
        """The hook: every job (int16 genomes, at least one job) -> its result, in order."""

    def close(self) -> None:  # noqa: B027 - an evaluator without workers or connections has nothing to release
        """Release workers / connections (a second call does nothing)."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def one_after_another(
    jobs: list[Job], progress: PartsProgress | None, evaluate_job: Callable[[Job], EvalResult]
) -> list[EvalResult]:
    """``evaluate_job`` on each job in turn, ``progress(done, len(jobs))`` after each (in-process, HIL)."""
    out = []
    for i, job in enumerate(jobs):
        out.append(evaluate_job(job))
        if progress is not None:
            progress(i + 1, len(jobs))
    return out


def evaluate_chunk(genomes_q14: np.ndarray, spec: TrialSpec) -> EvalResult:
    """The plant's fast path on genomes and a trial spec: the unit of work sent to a worker (a module-level
    function so it pickles by name)."""
    from plant.evaluate import evaluate

    g = np.ascontiguousarray(genomes_q14, dtype=np.int16)
    return evaluate(g, spec.terrain, spec.trials, spec.cycles, spec.seed, arena_seed=spec.arena_seed)


class InProcessEvaluator(Evaluator):
    """The whole batch in this process: one plant batch of G x trials rovers per job."""

    name = "in-process"

    def _evaluate_jobs(self, jobs: list[Job], progress: PartsProgress | None) -> list[EvalResult]:
        return one_after_another(jobs, progress, lambda job: evaluate_chunk(*job))


#: the arenas a worker builds before its first chunk: terrain names (their fixed arena) or (name, arena seed)
WarmTerrains = tuple[str | tuple[str, int], ...]


def terrain_arenas(terrains: tuple[str, ...], arena_seeds: tuple[int, ...] = (ARENA_SEED,)) -> WarmTerrains:
    """Every (terrain, arena seed) pair of ``terrains`` x ``arena_seeds`` (the ``terrains`` option of an evaluator)."""
    return tuple((t, a) for a in arena_seeds for t in terrains)


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - non-Linux
        return os.cpu_count() or 1


#: the entry-point group of evaluator plug-ins: ``NAME = "module:factory"``
ENTRY_POINT_GROUP = "rover_hil.evaluators"

EvaluatorFactory = Callable[..., Evaluator]
_FACTORIES: dict[str, EvaluatorFactory] = {}


def register_evaluator(name: str, factory: EvaluatorFactory) -> None:
    """Make ``--evaluator NAME`` available from code (plug-ins use the entry points of :data:`ENTRY_POINT_GROUP`);
    ``factory(**options)`` builds the evaluator; a registered name hides a plug-in of the same name.

    Options passed by the CLI: ``workers``, ``scheduler``, ``terrains`` (the arenas to warm: names or
    (name, arena seed) pairs, see :func:`terrain_arenas`) and ``bus`` (a bus
    spec, for evaluators that run over CAN); a factory takes what it needs and ignores the rest.
    """
    _FACTORIES[name] = factory


def unregister_evaluator(name: str) -> None:
    """Undo :func:`register_evaluator` (for tests and kinds that go away); unknown names are ignored."""
    if name != "fast":
        _FACTORIES.pop(name, None)


def _plugins() -> dict[str, metadata.EntryPoint]:
    """The installed plug-ins by name (the first of a name wins), read from the metadata now (nothing imported)."""
    found: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return found


def evaluator_names() -> tuple[str, ...]:
    """Every evaluator kind: the registered ones (``fast`` first), then the plug-ins."""
    return (*_FACTORIES, *(n for n in _plugins() if n not in _FACTORIES))


def _factory(kind: str) -> EvaluatorFactory:
    """The factory of ``kind``: registered, else a plug-in's (its module imported now)."""
    if kind in _FACTORIES:
        return _FACTORIES[kind]
    ep = _plugins().get(kind)
    if ep is None:
        raise ValueError(f"unknown evaluator {kind!r} (available: {', '.join(evaluator_names())})")
    try:
        factory = ep.load()
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"evaluator plug-in {kind!r} ({ep.value}) cannot be loaded: {exc}") from exc
    if not callable(factory):
        raise ValueError(f"evaluator plug-in {kind!r} ({ep.value}) is not a factory")
    return factory


def _fast_factory(
    workers: int = 1, scheduler: str | None = None, terrains: WarmTerrains = (), bus: str | None = None, **_: object
) -> Evaluator:
    if bus is not None:
        raise ValueError("--bus is for an evaluator that runs over CAN (e.g. --evaluator hil), not the fast path")
    if scheduler:
        from ga_host.evaluator_dask import DaskEvaluator

        return DaskEvaluator(scheduler, terrains=terrains)
    if workers <= 1:
        return InProcessEvaluator()
    from ga_host.evaluator_pool import PoolEvaluator

    return PoolEvaluator(workers, terrains=terrains)


register_evaluator("fast", _fast_factory)


def make_evaluator(kind: str = "fast", **options: object) -> Evaluator:
    """Build an evaluator of ``kind``: ``fast`` takes ``workers``, ``scheduler`` (Dask address), ``terrains``."""
    return _factory(kind)(**options)
