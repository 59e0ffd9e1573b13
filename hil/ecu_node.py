"""The ECU as a node on a CAN bus: sensor sets in, motor commands and heartbeat out, UDS on the side.

One :class:`EcuNode` wires a :class:`firmware_model.ecu.Ecu` to a python-can bus:

* one ``can.Notifier`` reads the bus; its listener feeds every sensor frame to a
  :class:`bus.messages.SensorAssembler` and answers each complete, E2E-valid set
  of cycle k that the ECU accepts with exactly one ``MOTOR_CMD`` for cycle k
  (sent from the notifier thread, no queueing). Frames that fail their E2E check
  are counted in the ECU's fault counters (``e2e_crc`` / ``e2e_sequence``) and
  never used. Unknown ids, remote and error frames are ignored; an exception in
  the listener is counted and logged, never fatal (the node survives malformed
  traffic).
* the UDS endpoint (:class:`bus.isotp_link.UdsEcuEndpoint`) gets the ``DIAG_REQ``
  frames through a thread-less relay notifier, so the ISO-TP thread is woken for
  diagnostic frames only, not for the 5 cyclic frames of every cycle.
* a timer thread on the runner's clock (``clock``, monotonic by default) ticks the
  ECU's watchdog once per ``CYCLE_PERIOD_S`` (the ECU itself takes injected time)
  and sends the heartbeat: ``ECU_STATUS`` (state, active genome CRC32, last cycle)
  every ``GenMsgCycleTime`` of the DBC (100 ms) and ``ECU_FAULTS`` every 1000 ms.
* a watchdog trip (RUNNING -> SAFE_STOP, on either thread) is announced at once by an extra ``ECU_STATUS``
  carrying the last cycle accepted *before* the trip (sent before any answer in SAFE_STOP): a trace says
  exactly where the live ECU's wall-clock watchdog decided, which :mod:`hil.replay` follows. Sets answered
  with neutral words in SAFE_STOP are counted (``stats["safe_stop_answers"]``): non-zero after a run means
  the watchdog tripped before the plant's last set (the bench reports the run disturbed).
* frames with the ECU's own ids (:data:`hil.isolation.ECU_FRAME_IDS`: MOTOR_CMD, ECU_STATUS, ECU_FAULTS,
  DIAG_RESP) are sent by no other node: one heard is counted (``stats["foreign_frames"]``: forged ECU frames
  or a second ECU) and never used; the bench reports a run during which it grew disturbed.
* one lock guards the Ecu: the notifier, the timer and the UDS threads all take it.
* the control loop's E2E state (sensor receiver, MOTOR_CMD alive counter) counts as ECU RAM:
  an ECUReset or a genome activation starts it afresh, so a new plant process after a new
  upload is in sequence from its first frame.

Watchdog rule (``firmware_model.ecu``): K = ``WATCHDOG_CYCLES`` cycle periods
without a valid sensor set while RUNNING -> SAFE_STOP (neutral motor words from
then on, until a genome is activated again or the ECU is reset). The node's cycle clock is
retriggered by every accepted set (its next period ends one period after that set), so the
trip comes K whole periods after the last set: a set late by less than K - 1 periods (a plant
paced at the period and descheduled for a while) never trips it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from bus import dbc
from bus.e2e import E2EReceiver, E2ESender, E2EStatus
from bus.isotp_link import UdsEcuEndpoint
from bus.messages import (
    EcuFaults,
    SensorAssembler,
    encode_ecu_faults,
    encode_ecu_status,
    encode_motor_command,
)
from firmware_model.ecu import Ecu, EcuState
from firmware_model.errors import LoopLostError
from firmware_model.spec import CYCLE_PERIOD_S
from firmware_model.uds_server import UdsServer
from hil.isolation import ECU_FRAME_IDS

log = logging.getLogger(__name__)

STATUS_PERIOD_S = dbc.cycle_time_s(dbc.STATUS_FRAMES[0])  #: ECU_STATUS heartbeat, 0.1 s
FAULTS_PERIOD_S = dbc.cycle_time_s(dbc.STATUS_FRAMES[1])  #: ECU_FAULTS, 1.0 s
NOTIFIER_TIMEOUT_S = 0.05


class CountingReceiver(E2EReceiver):
    """An E2E receiver that counts every refused frame in the ECU's fault counters
    (``count_failure`` is :meth:`firmware_model.ecu.Ecu.count_e2e_failure`, given the status's fault kind)."""

    def __init__(self, count_failure: Callable[[str], None]) -> None:
        super().__init__()
        self._count_failure = count_failure

    def check(self, name: str, data: bytes) -> E2EStatus:
        status = super().check(name, data)
        kind = status.fault_kind
        if kind is not None:
            self._count_failure(kind)
        return status


def _periods_due(now: float, due: float, period: float) -> int:
    """How many whole periods to advance a due time that ``now`` has reached (at least one)."""
    return max(1, int((now - due) // period) + 1)


class _Listener(can.Listener):
    """Notifier listener: forwards frames to the node and records a fatal bus error."""

    def __init__(self, node: EcuNode) -> None:
        self._node = node

    def on_message_received(self, msg: can.Message) -> None:
        self._node.on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        self._node.bus_error = exc
        self._node.failed.set()

    def stop(self) -> None:  # the notifier calls it on stop: nothing to flush
        pass


class EcuNode:
    """The ECU on ``bus``: :meth:`start` it, :meth:`stop` it (also a context manager)."""

    def __init__(
        self,
        bus: can.BusABC,
        ecu: Ecu | None = None,
        *,
        uds: bool = True,
        clock: Callable[[], float] = time.monotonic,
        cycle_period_s: float = CYCLE_PERIOD_S,
        status_period_s: float = STATUS_PERIOD_S,
        faults_period_s: float = FAULTS_PERIOD_S,
        uds_options: dict[str, Any] | None = None,
        server: UdsServer | None = None,
    ) -> None:
        self.bus = bus
        self.ecu = ecu if ecu is not None else Ecu()
        self.lock = threading.RLock()
        self.clock = clock
        self.cycle_period_s = cycle_period_s
        self.status_period_s = status_period_s
        self.faults_period_s = faults_period_s
        self.assembler = SensorAssembler(CountingReceiver(self._count_e2e_failure))
        if server is None and uds:
            server = UdsServer(self.ecu, now=clock(), **(uds_options or {}))
        self.server: UdsServer | None = server  #: e.g. hil.flash_file's, which keeps the flash in a file
        self.stats = {
            "frames": 0,
            "sets": 0,
            "commands": 0,
            "ignored": 0,
            "listener_errors": 0,
            "heartbeats": 0,
            "send_errors": 0,
            "safe_stop_answers": 0,  #: sensor sets answered with neutral motor words while in SAFE_STOP
            "trip_announcements": 0,  #: ECU_STATUS frames sent at a watchdog trip (besides the cyclic ones)
            "foreign_frames": 0,  #: frames with this ECU's own ids (MOTOR_CMD, heartbeat, DIAG_RESP) from another node
        }
        #: set when the bus failed: the notifier's receive raised or a send failed (``bus_error``); python-can's
        #: socketcand client does not raise on a closed connection, a heartbeat send finds it within ~0.2 s
        self.failed = threading.Event()
        self.bus_error: Exception | None = None
        self._motor_tx, self._status_tx = E2ESender(), E2ESender()
        self._epoch = self._control_epoch()
        self._send_lock = threading.Lock()
        self._status_lock = threading.Lock()  #: ECU_STATUS / ECU_FAULTS go out in their E2E counters' order
        self._sensor_ids = frozenset(dbc.frame_id(n) for n in dbc.SENSOR_FRAMES)
        self._diag_ids = frozenset((dbc.diag_ids()[0], dbc.diag_functional_id()))  #: physical, functional
        self._notifier: can.Notifier | None = None
        self._relay: can.Notifier | None = None
        self._endpoint: UdsEcuEndpoint | None = None
        self._timer: threading.Thread | None = None
        self._stop = threading.Event()
        self._next_tick: float | None = None  #: timer schedule (runner's clock), set by the first timer_step
        self._next_status: float | None = None
        self._next_faults: float | None = None

    # --- lifecycle ---------------------------------------------------------------------
    def start(self) -> EcuNode:
        """Start receiving, the UDS endpoint and the watchdog/heartbeat timer."""
        if self._notifier is not None:
            raise RuntimeError("ECU node already started")
        self._stop.clear()
        self._next_tick = None
        if self.server is not None:
            self._relay = can.Notifier([], [])  # no reader thread: on_frame hands it the DIAG_REQ frames
            self._endpoint = UdsEcuEndpoint(
                self.bus, self.server, notifier=self._relay, lock=self.lock, clock=self.clock
            ).start()
        self._notifier = can.Notifier(self.bus, [_Listener(self)], timeout=NOTIFIER_TIMEOUT_S)
        self._timer = threading.Thread(target=self._run_timer, name="ecu-timer", daemon=True)
        self._timer.start()
        return self

    def stop(self) -> None:
        """Stop every thread the node started (idempotent); the bus stays open (the caller owns it)."""
        self._stop.set()
        if self._timer is not None:
            self._timer.join(timeout=2.0)
            self._timer = None
        if self._notifier is not None:
            self._notifier.stop(timeout=2.0)
            self._notifier = None
        if self._endpoint is not None:
            self._endpoint.stop()
            self._endpoint = None
        if self._relay is not None:
            self._relay.stop(timeout=0.1)
            self._relay = None

    def __enter__(self) -> EcuNode:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- receive path (notifier thread) ---------------------------------------------------
    def on_frame(self, msg: can.Message) -> None:
        """One received frame: a sensor frame may complete a set and trigger its MOTOR_CMD."""
        self.stats["frames"] += 1
        try:
            aid = msg.arbitration_id
            if aid in self._sensor_ids:
                reply = None
                with self.lock:
                    if self._epoch_changed():
                        self._restart_control_comms()
                    was, last, now = self.ecu.state, self.ecu.ram.last_cycle, self.clock()
                    self._watchdog_catch_up(now)  # periods that ended before this frame, first
                    done = self.assembler.feed(msg)
                    if done is not None:
                        self.stats["sets"] += 1
                        cycle, words = done
                        motor = self.ecu.step(cycle, words)
                        if motor is not None:  # accepted: the watchdog's period restarts here (a retriggered
                            # watchdog: SAFE_STOP exactly K whole periods after the last set, not 2..3 of them)
                            if self._next_tick is not None:
                                self._next_tick = now + self.cycle_period_s
                            if self.ecu.state is EcuState.SAFE_STOP:
                                self.stats["safe_stop_answers"] += 1
                            reply = encode_motor_command(cycle, motor[0], motor[1], self._motor_tx)
                    trip = self._trip(was, last)
                if trip is not None:
                    self._announce_trip(*trip)  # before the neutral answer it may cause
                if reply is not None:
                    self._send(reply)
                    self.stats["commands"] += 1
            elif aid in self._diag_ids and self._relay is not None and not msg.is_extended_id:
                for listener in self._relay.listeners:
                    listener(msg)
            elif aid in ECU_FRAME_IDS and not msg.is_extended_id:
                self.stats["foreign_frames"] += 1  # only this ECU sends these: another node forges them
            else:
                self.stats["ignored"] += 1
        except Exception:  # a malformed frame must never stop the ECU
            self.stats["listener_errors"] += 1
            log.exception("ECU node: frame 0x%X %s dropped", msg.arbitration_id, bytes(msg.data).hex())

    def _control_epoch(self) -> tuple[object, int]:
        """(RAM object, activations): changes on an ECU reset (new RAM) and on every genome activation."""
        return self.ecu.ram, self.server.counters.activations if self.server is not None else 0

    def _epoch_changed(self) -> bool:
        ram, activations = self._epoch
        return self.ecu.ram is not ram or (self.server is not None and self.server.counters.activations != activations)

    def _restart_control_comms(self) -> None:
        """E2E state of the control loop is ECU RAM: a reset or a newly activated genome starts it afresh
        (sensor receiver and MOTOR_CMD alive counter), so a new plant's first set is not refused as a
        wrong sequence against the previous plant's counters."""
        self.assembler = SensorAssembler(CountingReceiver(self._count_e2e_failure))
        self._motor_tx = E2ESender()
        self._epoch = self._control_epoch()

    def _count_e2e_failure(self, kind: str) -> None:
        self.ecu.count_e2e_failure(kind)  # called inside feed(), i.e. with self.lock held (self.ecu may change)

    def _send(self, msg: can.Message) -> None:
        try:
            with self._send_lock:
                self.bus.send(msg)
        except (can.CanError, OSError) as exc:  # e.g. the broker went away (EPIPE / ECONNRESET)
            self.stats["send_errors"] += 1
            log.warning("ECU node: send failed: %s", exc)
            self.bus_error = exc
            self.failed.set()

    # --- watchdog and heartbeat (timer thread) ---------------------------------------------
    def _trip(self, was: EcuState, last: int) -> tuple[int, int] | None:
        """(genome CRC, last cycle accepted before it) when the watchdog just took RUNNING -> SAFE_STOP
        (``self.lock`` held; ``was`` and ``last`` are the state and last cycle before the step)."""
        if was is EcuState.RUNNING and self.ecu.state is EcuState.SAFE_STOP:
            return self.ecu.active_crc or 0, max(last, 0)
        return None

    def _announce_trip(self, crc: int, last: int) -> None:
        with self._status_lock:
            self._send(encode_ecu_status(EcuState.SAFE_STOP, crc, self._status_tx, last_cycle=last))
        self.stats["trip_announcements"] += 1

    def heartbeat_frames(self, with_faults: bool = True) -> list[can.Message]:
        """The heartbeat frames for the ECU's current state (advances their E2E counters)."""
        with self.lock:
            ecu = self.ecu
            f = ecu.faults
            state, crc, last = int(ecu.state), ecu.active_crc or 0, max(ecu.ram.last_cycle, 0)
            faults = EcuFaults(
                e2e_errors=f.e2e_crc + f.e2e_sequence, watchdog_trips=f.watchdog_trips, stale_cycles=f.stale_cycles
            )
        out = [encode_ecu_status(state, crc, self._status_tx, last_cycle=last)]
        if with_faults:
            out.append(encode_ecu_faults(faults, self._status_tx))
        return out

    def timer_step(self, now: float) -> float:
        """One pass of the watchdog / heartbeat timer at time ``now`` (the runner's clock): the watchdog
        ticks once per elapsed cycle period, the heartbeat goes out when due; returns when the timer is next
        due. The timer thread calls it; tests drive it with explicit times instead."""
        with self.lock:
            if self._next_tick is None:  # first pass: a heartbeat right away, so the bench sees the ECU is up
                self._next_tick, self._next_status, self._next_faults = now + self.cycle_period_s, now, now
            was, last = self.ecu.state, self.ecu.ram.last_cycle
            self._watchdog_catch_up(now)
            trip = self._trip(was, last)
            next_tick = self._next_tick
        if trip is not None:
            self._announce_trip(*trip)
        assert self._next_status is not None and self._next_faults is not None and next_tick is not None
        if now >= self._next_status:
            faults_due = now >= self._next_faults
            with self._status_lock:
                for frame in self.heartbeat_frames(with_faults=faults_due):
                    self._send(frame)
            self.stats["heartbeats"] += 1
            self._next_status += _periods_due(now, self._next_status, self.status_period_s) * self.status_period_s
            if faults_due:
                self._next_faults += _periods_due(now, self._next_faults, self.faults_period_s) * self.faults_period_s
        return min(next_tick, self._next_status)

    def _watchdog_catch_up(self, now: float) -> None:
        """Tick the watchdog for every cycle period that has ended by ``now`` (with ``self.lock`` held).

        The timer thread does it when it wakes, and the receive path before it uses a sensor frame: so a
        timer woken late on a loaded box never lumps the periods in which sets did arrive into one burst
        of idle ticks (that tripped SAFE_STOP during a run whose every set came in time)."""
        if self._next_tick is not None and now >= self._next_tick:
            missed = int((now - self._next_tick) // self.cycle_period_s) + 1
            self.ecu.tick(missed)
            self._next_tick += missed * self.cycle_period_s

    def _run_timer(self) -> None:
        while not self._stop.is_set():
            due = self.timer_step(self.clock())
            self._stop.wait(max(0.0, due - self.clock()))


def run_until_failed(node: EcuNode, poll_s: float = 0.5) -> None:
    """Block while the started ``node`` serves its bus; LoopLostError when the bus fails under it
    (Ctrl-C / SIGTERM arrive as KeyboardInterrupt)."""
    while not node.failed.wait(poll_s):
        pass
    raise LoopLostError(f"bus failed under the ECU: {node.bus_error}")


__all__ = ["FAULTS_PERIOD_S", "STATUS_PERIOD_S", "CountingReceiver", "EcuNode", "run_until_failed"]
