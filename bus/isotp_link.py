"""ISO-TP (ISO 15765-2) on python-can for UDS: the stack both sides use and the ECU's endpoint.

11-bit normal addressing; the request / response CAN ids are the DBC's
``DIAG_REQ`` / ``DIAG_RESP`` (0x7E0 / 0x7E8), the functional request id its
``DIAG_FUNC_REQ`` (0x7DF). Frames are padded to 8 bytes with 0xCC; the
receiver asks for no separation time and no block limit.

The stack is can-isotp's :class:`isotp.NotifierBasedCanStack`: it reads
through a listener on a :class:`can.Notifier`, so other listeners (the HIL
loop's sensor-frame receiver, a trace logger) can share the same bus and the
same notifier. python-can allows one notifier per bus: pass the one you
already have, or let :class:`UdsEcuEndpoint` create and own one.

:class:`UdsEcuEndpoint` runs :class:`firmware_model.uds_server.UdsServer`
on a bus in a thread: every received ISO-TP payload is answered, and between
requests the server's timers (S3, transfer-abandon) are polled, so a tester
that vanishes mid-download gets its staged bytes discarded on time. Functional
requests (single frames on ``DIAG_FUNC_REQ``, e.g. a flash tool's
``3E 80``) go to :meth:`UdsServer.handle_functional`; answers leave on the response id.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import can
import isotp

from bus import dbc

if TYPE_CHECKING:
    from firmware_model.uds_server import UdsServer

log = logging.getLogger(__name__)
#: can-isotp logs a warning for every malformed frame as well as calling the error handler; on the ECU side
#: the endpoint counts them (``isotp_errors``) instead. Set this logger to DEBUG/WARNING to see them again.
ECU_STACK_LOGGER = f"{__name__}.ecu_stack"
if logging.getLogger(ECU_STACK_LOGGER).level == logging.NOTSET:
    logging.getLogger(ECU_STACK_LOGGER).setLevel(logging.ERROR)

ISOTP_PADDING = 0xCC
#: can-isotp parameters of both ends (ms for timeouts, as can-isotp takes them)
ISOTP_PARAMS: dict[str, Any] = {
    "stmin": 0,
    "blocksize": 0,
    "tx_padding": ISOTP_PADDING,
    "tx_data_min_length": 8,
    "rx_flowcontrol_timeout": 1000,
    "rx_consecutive_frame_timeout": 1000,
    "max_frame_size": 4095,
    "blocking_send": False,
}


def diag_ids() -> tuple[int, int]:
    """(request id, response id) of UDS, from the DBC."""
    return dbc.diag_ids()


def make_stack(
    bus: can.BusABC,
    notifier: can.Notifier,
    *,
    txid: int,
    rxid: int,
    error_handler: Callable[[isotp.IsoTpError], None] | None = None,
    params: dict[str, Any] | None = None,
) -> isotp.NotifierBasedCanStack:
    """An ISO-TP stack sending on ``txid`` and receiving ``rxid`` through ``notifier`` (not started)."""
    address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=txid, rxid=rxid)
    return isotp.NotifierBasedCanStack(
        bus,
        notifier,
        address=address,
        error_handler=error_handler,
        params={**ISOTP_PARAMS, **(params or {})},
        read_timeout=0.02,
    )


@contextlib.contextmanager
def shared_notifier(bus: can.BusABC, notifier: can.Notifier | None = None) -> Iterator[can.Notifier]:
    """``notifier`` if given (left running), else a new one on ``bus`` stopped on exit."""
    if notifier is not None:
        yield notifier
        return
    own = can.Notifier(bus, [], timeout=0.05)
    try:
        yield own
    finally:
        own.stop(timeout=1.0)


class UdsEcuEndpoint:
    """The ECU's UDS endpoint on a bus: ISO-TP in, :class:`UdsServer` in between, ISO-TP out.

    ``lock`` (optional) is held around every server call; share it with whatever
    else drives the same :class:`~firmware_model.ecu.Ecu` from another thread.
    ``clock`` gives the server's ``now`` (seconds).
    """

    def __init__(
        self,
        bus: can.BusABC,
        server: UdsServer,
        *,
        notifier: can.Notifier | None = None,
        lock: threading.Lock | threading.RLock | None = None,
        clock: Callable[[], float] = time.monotonic,
        poll_interval: float = 0.02,
        request_id: int | None = None,
        response_id: int | None = None,
    ) -> None:
        req, resp = diag_ids()
        self.bus = bus
        self.server = server
        self.request_id = req if request_id is None else request_id
        self.response_id = resp if response_id is None else response_id
        self.lock: threading.Lock | threading.RLock = lock if lock is not None else threading.Lock()
        self.clock = clock
        self.poll_interval = poll_interval
        self.isotp_errors = 0
        self.requests = 0
        self.server_errors = 0
        self._notifier = notifier
        self._own_notifier = notifier is None
        self._stack: isotp.NotifierBasedCanStack | None = None
        self._functional: isotp.NotifierBasedCanStack | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def notifier(self) -> can.Notifier | None:
        """The notifier the endpoint listens on (None before :meth:`start` if it owns one)."""
        return self._notifier

    def start(self) -> UdsEcuEndpoint:
        """Listen on the bus and serve requests in a background thread."""
        if self._thread is not None:
            raise RuntimeError("endpoint already started")
        if self._own_notifier:
            self._notifier = can.Notifier(self.bus, [], timeout=0.05)
        assert self._notifier is not None
        self._stack = make_stack(
            self.bus,
            self._notifier,
            txid=self.response_id,
            rxid=self.request_id,
            error_handler=self._on_isotp_error,
            params={"logger_name": ECU_STACK_LOGGER},
        )
        self._stack.start()
        self._functional = make_stack(
            self.bus,
            self._notifier,
            txid=self.response_id,
            rxid=dbc.diag_functional_id(),
            error_handler=self._on_isotp_error,
            params={"logger_name": ECU_STACK_LOGGER},
        )
        self._functional.start()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="uds-ecu", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving; stops the notifier too if the endpoint created it."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for stack in (self._stack, self._functional):
            if stack is not None:
                stack.stop()
        self._stack = self._functional = None
        if self._own_notifier and self._notifier is not None:
            self._notifier.stop(timeout=1.0)
            self._notifier = None

    def __enter__(self) -> UdsEcuEndpoint:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _on_isotp_error(self, error: isotp.IsoTpError) -> None:
        self.isotp_errors += 1
        log.debug("ISO-TP: %s", error)

    def _run(self) -> None:
        stack = self._stack
        assert stack is not None
        functional = self._functional
        assert functional is not None
        while not self._stop.is_set():
            payload = stack.recv(block=True, timeout=self.poll_interval)
            handle = self.server.handle
            if payload is None and (payload := functional.recv(block=False)) is not None:
                handle = self.server.handle_functional
            now = self.clock()
            with self.lock:
                if payload is None:
                    self.server.poll(now)
                    continue
                self.requests += 1
                try:
                    response = handle(bytes(payload), now)
                except Exception:  # an ECU must not go silent; the fuzz tests keep this path unused
                    self.server_errors += 1
                    log.exception("UDS server failed on request %s", bytes(payload).hex())
                    continue
            if response:
                try:
                    stack.send(response)
                except (RuntimeError, ValueError) as exc:  # full tx queue / oversize: drop, like an ECU
                    log.warning("UDS response dropped: %s", exc)
