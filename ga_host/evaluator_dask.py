"""The Dask evaluator (``--scheduler ADDRESS``): the pool's strided chunks sent to a ``dask.distributed`` cluster.

The chunk plumbing is :class:`ga_host.evaluator_pool.ChunkedEvaluator`'s; here only the connection,
the number of chunks (one per worker thread, unless told) and the Dask futures. The address is checked
first (:func:`parse_scheduler_address`: ``[PROTOCOL://]HOST:PORT``, one line naming what is wrong) and a
TCP scheduler is reached with one plain connection before Dask is asked (a refused port is one line at once,
not Dask's retries until its timeout): both :class:`SchedulerError`, bad input (exit 2).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.errors import BadInputError
from ga_host.evaluator_pool import ChunkedEvaluator, warm_worker
from ga_host.evaluators import WarmTerrains, evaluate_chunk

if TYPE_CHECKING:  # plant.evaluate imports pymunk: workers import it when they run
    from plant.evaluate import EvalResult, TrialSpec

#: seconds to wait for a Dask scheduler before giving up
CONNECT_TIMEOUT_S = 10
#: the protocols of a scheduler address (distributed's comm backends); a bare HOST:PORT is tcp
SCHEDULER_PROTOCOLS = ("tcp", "tls", "ws", "wss", "ucx")
#: the protocols reached over TCP (probed with a plain connection first)
TCP_PROTOCOLS = ("tcp", "tls", "ws", "wss")


class SchedulerError(BadInputError, ValueError):
    """A ``--scheduler`` address that is malformed or where no scheduler can be reached (one line, exit 2)."""


class SchedulerAddressError(SchedulerError):
    """A malformed ``--scheduler`` address."""


def split_scheduler_address(text: str) -> tuple[str, str, int]:
    """``[PROTOCOL://]HOST:PORT`` -> (protocol, host, port); IPv6 hosts in brackets (``tcp://[::1]:8786``)."""
    if not text.strip():
        raise SchedulerAddressError("empty address (expected [PROTOCOL://]HOST:PORT, e.g. tcp://127.0.0.1:8786)")
    proto, sep, rest = text.partition("://")
    if not sep:
        proto, rest = "tcp", text
    if proto not in SCHEDULER_PROTOCOLS:
        raise SchedulerAddressError(
            f"{text!r}: unknown protocol {proto!r} (expected [{'|'.join(SCHEDULER_PROTOCOLS)}://]HOST:PORT)"
        )
    if rest.startswith("["):
        host, close, tail = rest[1:].partition("]")
        if not close or not tail.startswith(":"):
            raise SchedulerAddressError(f"{text!r}: expected [IPV6]:PORT, e.g. tcp://[::1]:8786")
        port_text = tail[1:]
    else:
        host, colon, port_text = rest.rpartition(":")
        if not colon:
            raise SchedulerAddressError(
                f"{text!r}: no port (expected [PROTOCOL://]HOST:PORT, e.g. tcp://127.0.0.1:8786)"
            )
        if ":" in host:
            raise SchedulerAddressError(f"{text!r}: an IPv6 host goes in brackets, e.g. tcp://[::1]:8786")
    if not host or "/" in host:
        raise SchedulerAddressError(f"{text!r}: no host (expected [PROTOCOL://]HOST:PORT, e.g. tcp://127.0.0.1:8786)")
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise SchedulerAddressError(f"{text!r}: port {port_text!r} is not a number 1..65535")
    return proto, host, int(port_text)


def parse_scheduler_address(text: str) -> str:
    """A checked ``--scheduler`` address in Dask's form (``tcp://127.0.0.1:8786``); SchedulerAddressError."""
    proto, host, port = split_scheduler_address(text)
    return f"{proto}://{f'[{host}]' if ':' in host else host}:{port}"


def probe_scheduler(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """One plain TCP connection to a TCP scheduler's host and port, closed at once; SchedulerError (one line) when
    the host does not resolve or nothing listens. Other protocols are left to Dask."""
    import socket

    proto, host, port = split_scheduler_address(address)
    if proto not in TCP_PROTOCOLS:
        return
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except socket.gaierror as exc:
        raise SchedulerError(f"--scheduler {address}: cannot reach a Dask scheduler: unknown host {host!r}") from exc
    except OSError as exc:
        why = "nothing listens there (connection refused)" if isinstance(exc, ConnectionRefusedError) else exc
        raise SchedulerError(f"--scheduler {address}: cannot reach a Dask scheduler: {why}") from exc


class DaskEvaluator(ChunkedEvaluator):
    """Sends the chunks to a ``dask.distributed`` scheduler at ``address`` (one chunk per worker thread)."""

    name = "dask"

    def __init__(self, address: str, chunks: int | None = None, terrains: WarmTerrains = ()) -> None:
        from distributed import Client

        if not address.startswith("inproc://"):  # a scheduler in this process (tests, notebooks) has no host:port
            address = parse_scheduler_address(address)
            probe_scheduler(address)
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
