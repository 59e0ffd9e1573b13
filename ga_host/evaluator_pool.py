"""The local process pool (``--workers N``), and the chunk plumbing it shares with the Dask evaluator.

:class:`ChunkedEvaluator` splits every job of an ``evaluate_many`` in strided chunks, submits them all
at once (no idle tail between jobs), waits, and reassembles each job's result; a subclass says how many
chunks and where a chunk goes (:class:`PoolEvaluator` here, ``evaluator_dask.DaskEvaluator``).
Chunks are strided (genome ``k`` goes to chunk ``k % n``), which spreads the offspring
of each parent -- similar survival times, hence similar costs -- over the chunks.

The worker side is here too: :func:`warm_worker` (the worker initializer: arenas built, kernels loaded)
and :func:`die_with`. Pool workers die with the process that made the pool, also when it is SIGKILLed:
their parent is the forkserver, not that process, so ``PR_SET_PDEATHSIG`` cannot see it die; each worker
waits on a pidfd of it instead. With the workers gone the forkserver and the resource tracker (whose
pipes the workers hold) end too, and the caller's stdout/stderr close.
"""

from __future__ import annotations

import abc
import dataclasses
import multiprocessing
import os
import select
import signal
import tempfile
import threading
import time
from collections.abc import Iterable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import TYPE_CHECKING, Any

import numpy as np

from ga_host.evaluators import Evaluator, Job, PartsProgress, WarmTerrains, evaluate_chunk
from plant.terrain import ARENA_SEED

if TYPE_CHECKING:  # plant.evaluate imports pymunk: workers import it when they run
    from plant.evaluate import EvalResult, TrialSpec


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


def warm_worker(terrains: WarmTerrains, ignore_sigint: bool = False, owner_pid: int | None = None) -> None:
    """Worker initializer: die with ``owner_pid`` (:func:`die_with`), import the plant and build the arenas
    (a name: its fixed arena; a (name, arena seed) pair: that arena) once per process, not per chunk.

    Pool workers ignore SIGINT: Ctrl-C reaches the whole process group, and the parent
    alone handles it (shuts the pool down, exits 130) -- no traceback per worker.
    """
    if owner_pid is not None:
        die_with(owner_pid)
    if ignore_sigint:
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


class ChunkedEvaluator(Evaluator):
    """An evaluator that sends strided chunks of every job to workers (pool, Dask) and merges them back.

    A subclass says how many chunks (:meth:`_n_chunks`), how one is submitted (:meth:`_submit`: a future),
    and how futures are waited for (:meth:`_as_completed`) and collected (:meth:`_results`)."""

    @abc.abstractmethod
    def _n_chunks(self) -> int:
        """How many chunks a job is split into (asked once per ``evaluate_many``)."""

    @abc.abstractmethod
    def _submit(self, genomes_q14: np.ndarray, spec: TrialSpec) -> Any:
        """Start :func:`evaluate_chunk` on one chunk; a future of its result (concurrent or Dask)."""

    @abc.abstractmethod
    def _as_completed(self, futures: list[Any]) -> Iterable[Any]:
        """The futures as they complete."""

    @abc.abstractmethod
    def _results(self, futures: list[Any]) -> list[EvalResult]:
        """Every future's result, in the order given."""

    def _evaluate_jobs(self, jobs: list[Job], progress: PartsProgress | None) -> list[EvalResult]:
        """Every job in strided chunks, all submitted before any is waited for; each job's result reassembled."""
        n_chunks = self._n_chunks()
        plan: list[tuple[int, list[np.ndarray], int]] = []
        futures: list[Any] = []
        for genomes, spec in jobs:
            index_sets = split_strided(len(genomes), n_chunks)
            plan.append((len(genomes), index_sets, len(futures)))
            futures += [self._submit(genomes[idx], spec) for idx in index_sets]
        if progress is not None:
            for i, _ in enumerate(self._as_completed(futures)):
                progress(i + 1, len(futures))
        parts = self._results(futures)
        return [merge_results(parts[start : start + len(idx)], idx, n) for n, idx, start in plan]


#: the longest AF_UNIX socket path (sun_path is 108 bytes with its NUL), and what multiprocessing's forkserver
#: adds to the temporary directory for its socket (``pymp-XXXXXXXX/listener-XXXXXXXX``)
UNIX_PATH_MAX = 107
FORKSERVER_SOCKET_SUFFIX = len("/pymp-12345678/listener-12345678")


def _pool_context(start_method: str | None = None) -> multiprocessing.context.BaseContext:
    """``start_method``, or forkserver where available (no inherited threads/locks from the parent), else spawn.

    Spawn also where the forkserver's socket would not fit an AF_UNIX path (a long ``$TMPDIR``).
    """
    if start_method is None:
        fits = len(tempfile.gettempdir()) + FORKSERVER_SOCKET_SUFFIX <= UNIX_PATH_MAX
        start_method = "forkserver" if fits and "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    return multiprocessing.get_context(start_method)


#: one BLAS/OpenMP thread per worker process (as Dask's nanny does): W workers on W cores, no oversubscription
SINGLE_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class PoolEvaluator(ChunkedEvaluator):
    """A persistent pool of ``workers`` local processes; each job is split in ``workers`` chunks.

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

    def _n_chunks(self) -> int:
        return self.workers

    def _submit(self, genomes_q14: np.ndarray, spec: TrialSpec) -> Future[EvalResult]:
        return self._pool.submit(evaluate_chunk, genomes_q14, spec)

    def _as_completed(self, futures: list[Any]) -> Iterable[Any]:
        from concurrent.futures import as_completed

        return as_completed(futures)

    def _results(self, futures: list[Any]) -> list[EvalResult]:
        return [f.result() for f in futures]

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
