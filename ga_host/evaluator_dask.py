"""The Dask evaluator (``--scheduler ADDRESS``): the pool's strided chunks sent to a ``dask.distributed`` cluster.

The chunk plumbing is :class:`ga_host.evaluator_pool.ChunkedEvaluator`'s; here only the connection,
the number of chunks (one per worker thread, unless told) and the Dask futures.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from ga_host.evaluator_pool import ChunkedEvaluator, warm_worker
from ga_host.evaluators import WarmTerrains, evaluate_chunk

if TYPE_CHECKING:  # plant.evaluate imports pymunk: workers import it when they run
    from plant.evaluate import EvalResult, TrialSpec

#: seconds to wait for a Dask scheduler before giving up
CONNECT_TIMEOUT_S = 10


class DaskEvaluator(ChunkedEvaluator):
    """Sends the chunks to a ``dask.distributed`` scheduler at ``address`` (one chunk per worker thread)."""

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

    def _submit(self, genomes_q14: np.ndarray, spec: TrialSpec) -> Any:
        return self._client.submit(evaluate_chunk, genomes_q14, spec, pure=False)

    def _as_completed(self, futures: list[Any]) -> Iterable[Any]:
        from distributed import as_completed

        return as_completed(futures)

    def _results(self, futures: list[Any]) -> list[EvalResult]:
        return self._client.gather(futures)

    def close(self) -> None:
        self._client.close()
