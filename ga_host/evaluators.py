"""Evaluators: where a batch of genomes is run -- in this process, a local process pool, or a Dask cluster.

Every evaluator has the fast path's signature,
``evaluate(genomes_q14 (G, 43) int16, terrain, trials, cycles, seed, *, arena_seed=ARENA_SEED) -> EvalResult``,
and returns the same bytes whichever it is: the plant guarantees that trial ``i`` of seed ``S`` in
arena ``arena_seed`` is the same trial for every genome, batch size and process, so splitting a generation's
genomes into chunks and running the chunks anywhere cannot change a result.

Chunks are strided (genome ``k`` goes to chunk ``k % n``), which spreads the offspring
of each parent -- similar survival times, hence similar costs -- over the chunks.

Pool workers die with the process that made the pool, also when it is SIGKILLed: their parent
is the forkserver, not that process, so ``PR_SET_PDEATHSIG`` cannot see it die; each worker
waits on a pidfd of it instead (:func:`die_with`). With the workers gone the forkserver and the
resource tracker (whose pipes the workers hold) end too, and the caller's stdout/stderr close.

A new kind of evaluator (e.g. the HIL loop over a bus) plugs in with
:func:`register_evaluator`; the CLI offers every registered name under ``--evaluator``.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import select
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np

from plant.terrain import ARENA_SEED  # numpy only: the plant's heavy modules load where trials run

if TYPE_CHECKING:  # plant.evaluate imports pymunk: workers import it when they run
    from plant.evaluate import EvalResult


class Evaluator(Protocol):
    """Runs genomes on the plant: the interface every evaluator implements."""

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
        """(G, 43) int16 genomes -> the plant's ``EvalResult`` with per-genome rows in input order
        (``arena_seed``: which arena of the named terrain; default its fixed arena)."""
        ...

    def close(self) -> None:
        """Release workers / connections."""
        ...


def evaluate_chunk(
    genomes_q14: np.ndarray, terrain: str, trials: int, cycles: int, seed: int, arena_seed: int = ARENA_SEED
) -> EvalResult:
    """The unit of work sent to a worker (a module-level function so it pickles by name)."""
    from plant.evaluate import evaluate

    g = np.ascontiguousarray(genomes_q14, dtype=np.int16)
    return evaluate(g, terrain, trials, cycles, seed, arena_seed=arena_seed)


def die_with(pid: int) -> None:
    """Kill this process as soon as process ``pid`` has ended (a daemon thread waits on a pidfd of it; without
    ``os.pidfd_open`` it polls every 0.2 s)."""

    def watch() -> None:
        try:
            fd = os.pidfd_open(pid)
        except (AttributeError, OSError):  # gone already (ProcessLookupError), or no pidfd on this kernel
            fd = None
        if fd is not None:
            select.select([fd], [], [])
        else:
            with_pid = True
            while with_pid:
                try:
                    os.kill(pid, 0)
                    time.sleep(0.2)
                except ProcessLookupError:
                    with_pid = False
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name=f"die-with-{pid}", daemon=True).start()


#: the arenas a worker builds before its first chunk: terrain names (their fixed arena) or (name, arena seed)
WarmTerrains = tuple[str | tuple[str, int], ...]


def terrain_arenas(terrains: tuple[str, ...], arena_seeds: tuple[int, ...] = (ARENA_SEED,)) -> WarmTerrains:
    """Every (terrain, arena seed) pair of ``terrains`` x ``arena_seeds`` (the ``terrains`` option of an evaluator)."""
    return tuple((t, a) for a in arena_seeds for t in terrains)


def warm_worker(terrains: WarmTerrains, ignore_sigint: bool = False, owner_pid: int | None = None) -> None:
    """Worker initializer: die with ``owner_pid`` (:func:`die_with`), import the plant and build the arenas
    (a name: its fixed arena; a (name, arena seed) pair: that arena) once per process, not per chunk.

    Pool workers ignore SIGINT: Ctrl-C reaches the whole process group, and the parent
    alone handles it (shuts the pool down, exits 130) -- no traceback per worker.
    """
    if owner_pid is not None:
        die_with(owner_pid)
    if ignore_sigint:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
    from plant.arena import load_terrain  # cached per process
    from plant.evaluate import compile_kernels

    for t in terrains:
        name, arena = (t, ARENA_SEED) if isinstance(t, str) else t
        load_terrain(name, arena)
    compile_kernels()  # loaded from numba's disk cache (a pool's parent compiled them first)


def split_strided(n_items: int, n_chunks: int) -> list[np.ndarray]:
    """Indices of ``n_items`` in ``min(n_chunks, n_items)`` strided chunks: chunk k = k, k+n, k+2n, ..."""
    n = max(1, min(n_chunks, n_items))
    return [np.arange(k, n_items, n) for k in range(n)]


def merge_results(parts: list[EvalResult], index_sets: list[np.ndarray], n_items: int) -> EvalResult:
    """Reassemble chunk results (dataclasses of per-genome arrays) into one, rows in genome order."""
    first = parts[0]
    merged = {}
    for f in dataclasses.fields(first):
        arrays = [np.asarray(getattr(p, f.name)) for p in parts]
        out = np.empty((n_items, *arrays[0].shape[1:]), dtype=arrays[0].dtype)
        for idx, arr in zip(index_sets, arrays, strict=True):
            out[idx] = arr
        merged[f.name] = out
    return type(first)(**merged)


class Job(NamedTuple):
    """One evaluation (a plain 5-tuple without the arena seed means the terrain's fixed arena)."""

    genomes_q14: np.ndarray
    terrain: str
    trials: int
    cycles: int
    seed: int
    arena_seed: int = ARENA_SEED

    def run(self, evaluator: Evaluator) -> EvalResult:
        """This job on ``evaluator`` (its ``evaluate``)."""
        g, t, n, c, s, a = self
        return evaluator.evaluate(g, t, n, c, s, arena_seed=a)


#: what callers may pass as a job: a :class:`Job` or the plain tuple (5 or 6 items)
JobLike = Job | tuple[Any, ...]


def _run_jobs(
    jobs: list[JobLike], n_chunks: int, submit: Callable[..., Any], gather: Callable[[list[Any]], list[Any]]
) -> list[EvalResult]:
    """Split every job in strided chunks, submit them all, gather, and reassemble each job's result."""
    plan: list[tuple[int, list[np.ndarray], int]] = []
    futures: list[Any] = []  #: whatever the executor returns (concurrent or Dask futures)
    for genomes, terrain, trials, cycles, seed, arena_seed in (Job(*j) for j in jobs):
        g = np.asarray(genomes, dtype=np.int16)
        index_sets = split_strided(len(g), n_chunks)
        plan.append((len(g), index_sets, len(futures)))
        futures += [submit(g[idx], terrain, trials, cycles, seed, arena_seed) for idx in index_sets]
    parts = gather(futures)
    return [merge_results(parts[start : start + len(idx)], idx, n) for n, idx, start in plan]


#: told (parts done, parts in all) as the parts of an evaluation finish -- progress reporting only
PartsProgress = Callable[[int, int], None]


def evaluate_many(evaluator: Evaluator, jobs: list[JobLike], progress: PartsProgress | None = None) -> list[EvalResult]:
    """Run several evaluations, concurrently when the evaluator can (pool, Dask), else one after another.

    ``progress(done, total)``: after each chunk (pool, Dask) or each job (other evaluators)."""
    many = getattr(evaluator, "evaluate_many", None)
    if many is not None:
        return many(jobs, progress) if progress is not None else many(jobs)
    out = []
    for i, job in enumerate(jobs):
        out.append(Job(*job).run(evaluator))
        if progress is not None:
            progress(i + 1, len(jobs))
    return out


def _gather_in_order(futures: list[Any], completed: Callable[[list[Any]], Any], progress: PartsProgress | None) -> None:
    """Wait for every future, telling ``progress`` as each one completes (in completion order)."""
    if progress is None:
        return
    for i, _ in enumerate(completed(futures)):
        progress(i + 1, len(futures))


class InProcessEvaluator:
    """The whole batch in this process: one plant batch of G x trials rovers."""

    name = "in-process"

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
        return evaluate_chunk(genomes_q14, terrain, trials, cycles, seed, arena_seed)

    def close(self) -> None:
        pass


def _pool_context(start_method: str | None = None) -> multiprocessing.context.BaseContext:
    """``start_method``, or forkserver where available (no inherited threads/locks from the parent), else spawn."""
    if start_method is None:
        start_method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    return multiprocessing.get_context(start_method)


#: one BLAS/OpenMP thread per worker process (as Dask's nanny does): W workers on W cores, no oversubscription
SINGLE_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class _ManyJobs:
    """An evaluator whose ``evaluate`` is one job of its ``evaluate_many`` (pool, Dask)."""

    def evaluate_many(self, jobs: list[JobLike], progress: PartsProgress | None = None) -> list[EvalResult]:
        raise NotImplementedError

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
        return self.evaluate_many([Job(genomes_q14, terrain, trials, cycles, seed, arena_seed)])[0]


class PoolEvaluator(_ManyJobs):
    """A persistent pool of ``workers`` local processes; each generation is split in ``workers`` chunks.

    Workers start with one BLAS thread each (``SINGLE_THREAD_ENV`` set in this process's
    environment unless the user set them).
    """

    name = "process-pool"

    def __init__(self, workers: int, terrains: WarmTerrains = (), start_method: str | None = None) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        for k in SINGLE_THREAD_ENV:
            os.environ.setdefault(k, "1")
        from plant.evaluate import compile_kernels

        compile_kernels()  # here once (or loaded from the disk cache), not in every worker at the same time
        self._pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=_pool_context(start_method),
            initializer=warm_worker,
            initargs=(tuple(terrains), True, os.getpid()),
        )

    def evaluate_many(self, jobs: list[JobLike], progress: PartsProgress | None = None) -> list[EvalResult]:
        """Several evaluations at once: all their chunks queue on the pool together (no idle tail between)."""
        from concurrent.futures import as_completed

        def gather(futures: list[Any]) -> list[Any]:
            _gather_in_order(futures, as_completed, progress)
            return [f.result() for f in futures]

        return _run_jobs(jobs, self.workers, lambda *a: self._pool.submit(evaluate_chunk, *a), gather)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


#: seconds to wait for a Dask scheduler before giving up
CONNECT_TIMEOUT_S = 10


class DaskEvaluator(_ManyJobs):
    """Sends the same chunks to a ``dask.distributed`` scheduler at ``address`` (one chunk per worker thread)."""

    name = "dask"

    def __init__(self, address: str, chunks: int | None = None, terrains: WarmTerrains = ()) -> None:
        from distributed import Client

        self._client = Client(address, timeout=CONNECT_TIMEOUT_S)
        self._chunks = chunks
        if terrains:
            self._client.run(warm_worker, tuple(terrains))

    def _n_chunks(self) -> int:
        if self._chunks:
            return self._chunks
        threads = sum(self._client.nthreads().values())
        return max(1, threads)

    def evaluate_many(self, jobs: list[JobLike], progress: PartsProgress | None = None) -> list[EvalResult]:
        """Several evaluations at once: all their chunks go to the cluster together."""
        from distributed import as_completed

        def gather(futures: list[Any]) -> list[Any]:
            _gather_in_order(futures, as_completed, progress)
            return self._client.gather(futures)

        return _run_jobs(jobs, self._n_chunks(), lambda *a: self._client.submit(evaluate_chunk, *a, pure=False), gather)

    def close(self) -> None:
        self._client.close()


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - non-Linux
        return os.cpu_count() or 1


EvaluatorFactory = Callable[..., Evaluator]
_FACTORIES: dict[str, EvaluatorFactory] = {}
_discovered = False


def register_evaluator(name: str, factory: EvaluatorFactory) -> None:
    """Make ``--evaluator NAME`` available; ``factory(**options)`` builds the evaluator.

    Options passed by the CLI: ``workers``, ``scheduler``, ``terrains`` (the arenas to warm: names or
    (name, arena seed) pairs, see :func:`terrain_arenas`) and ``bus`` (a bus
    spec, for evaluators that run over CAN); a factory takes what it needs and ignores the rest.
    """
    _FACTORIES[name] = factory


def unregister_evaluator(name: str) -> None:
    """Undo :func:`register_evaluator` (for tests and plug-ins that go away); unknown names are ignored."""
    if name != "fast":
        _FACTORIES.pop(name, None)


def _discover() -> None:
    """Import every ``ga_host/evaluator_*.py`` module once: each registers itself (e.g. the HIL loop)."""
    global _discovered
    if _discovered:
        return
    _discovered = True
    import importlib
    import pkgutil

    import ga_host

    for m in pkgutil.iter_modules(ga_host.__path__):
        if m.name.startswith("evaluator_"):
            importlib.import_module(f"ga_host.{m.name}")


def evaluator_names() -> tuple[str, ...]:
    """Every registered evaluator kind (``fast`` and any plug-in)."""
    _discover()
    return tuple(_FACTORIES)


def _fast_factory(
    workers: int = 1, scheduler: str | None = None, terrains: WarmTerrains = (), bus: str | None = None, **_: object
) -> Evaluator:
    if bus is not None:
        raise ValueError("--bus is for an evaluator that runs over CAN (e.g. --evaluator hil), not the fast path")
    if scheduler:
        return DaskEvaluator(scheduler, terrains=terrains)
    if workers <= 1:
        return InProcessEvaluator()
    return PoolEvaluator(workers, terrains=terrains)


register_evaluator("fast", _fast_factory)


def make_evaluator(kind: str = "fast", **options: object) -> Evaluator:
    """Build a registered evaluator: ``fast`` takes ``workers``, ``scheduler`` (Dask address), ``terrains``."""
    if kind not in evaluator_names():
        raise ValueError(f"unknown evaluator {kind!r} (available: {', '.join(_FACTORIES)})")
    return _FACTORIES[kind](**options)
