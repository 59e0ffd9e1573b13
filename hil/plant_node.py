"""The plant as a node on a CAN bus: N = 1 rover of the fast path's plant, closed through the ECU.

Trials run one after the other, trial ``i`` of seed ``S`` in arena ``arena_seed`` exactly as
``rover eval`` runs it (a :class:`plant.world.BatchPlant` holding that one trial, on the same arena). Per cycle:

1. ``sense()`` -> the four E2E-protected sensor frames of cycle k (``bus.messages``), sent;
2. wait for the ``MOTOR_CMD`` answering cycle k (E2E-checked; commands for other cycles
   are counted and ignored);
3. ``step()`` with its motor words; k += 1. The cycle counter runs on across trials (the
   ECU discards old counters), starting at ``start_cycle``.

Pacing: lock-step by default (the next cycle starts as soon as the command is applied);
``realtime`` starts cycle k at ``t0 + k * CYCLE_PERIOD_S`` (a plant that is itself behind schedule starts
the cycle late and the schedule slides: every cycle gives the ECU its whole period to answer);
``paced`` starts cycles on the same schedule (the ECU sees one set per period) but waits for each command
as lock-step does: a late answer stretches its cycle instead of being missed.

A wait that ends (missed command, lost ECU) first reads what has already arrived: a plant descheduled
past its own deadline on a loaded box does not blame the ECU for a frame waiting in its receive queue.

Timeouts (documented defaults):

* the ECU is **lost** when no valid frame of it (``MOTOR_CMD`` or heartbeat) arrived for
  ``timeout_s`` (default ``WATCHDOG_CYCLES * CYCLE_PERIOD_S`` = 0.3 s, i.e. 3 cycle
  periods): the rover gets neutral motor words (zero speed, straight wheels) for the
  cycle in flight, the run stops and :class:`EcuLostError` says where, in one line.
* a command that has not come when the cycle's wait ends (lock-step: ``timeout_s``
  after the frames went out, or earlier if the ECU is lost; realtime: the end of the
  cycle period) is **missed**: the actuators hold the last command (neutral at the start
  of a trial) and the cycle is stepped with it.
* before the first cycle the node waits ``startup_timeout_s`` (5 s) for an ECU heartbeat
  and starts only on an ECU in READY (a genome active, no other run going on): after a run
  the ECU's watchdog takes it to SAFE_STOP, and a new upload (or ECUReset) makes it READY.

Fault injection (seeded by ``fault_seed``, one draw per frame in send order): with
probability ``drop_rate`` a sensor frame is not sent, with ``corrupt_rate`` one random bit
of it is flipped (CRC-8 catches every single-bit error: the ECU must refuse the frame).
A mirror of the ECU's receiver (same assembler, same E2E rules) tells which sets cannot be
assembled (an injected fault in this cycle, or an alive-counter error it causes later); the
node does not wait for those, and a command that still comes for one is counted as
``commands_for_faulted_cycles`` (the ECU used a frame it must have refused: always 0 for a
correct ECU). So a faulted run is as deterministic as a clean one: the ECU never waits out
its watchdog on the bench's wall clock because of a set the plant knows is lost.

Frames the plant does not expect are counted, never used: heartbeats its E2E check refuses
(``heartbeat_e2e_errors``: a forged ECU_STATUS that took the next alive counter makes the genuine one
"repeated") and sensor frames, which only this node sends (``foreign_frames``: another node forging sets).
Either makes the run not clean (:data:`hil.plant_outcome.DISTURBING_PLANT_FAULTS`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np

from bus.dbc import SENSOR_FRAMES, STATUS_FRAMES, codec
from bus.e2e import E2EReceiver, E2ESender
from bus.messages import EcuStatus, MotorCommandReceiver, SensorAssembler, decode_status, encode_sensor_frames
from bus.socketcand_client import frame_sender
from firmware_model.ecu import EcuState
from firmware_model.errors import LoopLostError
from firmware_model.perceptron import SensorWords
from firmware_model.spec import CYCLE_COUNTER_MOD, CYCLE_PERIOD_S, MOTOR_SAFE, WATCHDOG_CYCLES
from hil.plant_outcome import PlantFaults, PlantOutcome
from plant.arena import load_terrain
from plant.evaluate import ARENA_SEED, EvalResult, TrialSpec, compile_kernels
from plant.world import BatchPlant

DEFAULT_TIMEOUT_S = WATCHDOG_CYCLES * CYCLE_PERIOD_S  #: ECU lost after this long without a frame of it
DEFAULT_STARTUP_TIMEOUT_S = 5.0
_NO_GENOME_STATES = (EcuState.BOOT, EcuState.WAIT_GENOME)


def _state_name(state: int) -> str:
    return EcuState.name_of(state)


class EcuLostError(LoopLostError):
    """The ECU stopped answering (no command, no heartbeat for the timeout); the message is one line."""


class EcuNotReadyError(LoopLostError):
    """No ECU heartbeat at start, or the ECU has no active genome."""


class PlantNode:
    """The plant on ``bus``; :meth:`drive` runs every trial and returns a :class:`PlantOutcome`."""

    def __init__(
        self,
        bus: can.BusABC,
        terrain: str,
        seed: int,
        trials: int,
        cycles: int,
        *,
        realtime: bool = False,
        paced: bool = False,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        startup_timeout_s: float = DEFAULT_STARTUP_TIMEOUT_S,
        drop_rate: float = 0.0,
        corrupt_rate: float = 0.0,
        fault_seed: int = 0,
        start_cycle: int = 0,
        trial_indices: list[int] | None = None,
        stop: threading.Event | None = None,
        arena_seed: int = ARENA_SEED,
    ) -> None:
        if trials < 1 or cycles < 1:
            raise ValueError("trials and cycles must be >= 1")
        if realtime and paced:
            raise ValueError("realtime and paced are two pacings: choose one")
        if timeout_s <= 0:
            raise ValueError("timeout must be > 0")
        if not (0.0 <= drop_rate <= 1.0 and 0.0 <= corrupt_rate <= 1.0 and drop_rate + corrupt_rate <= 1.0):
            raise ValueError("drop and corrupt rates must be in [0, 1] and sum to at most 1")
        self.bus = bus
        self.terrain = load_terrain(terrain, arena_seed)
        self.seed, self.cycles, self.realtime, self.paced = seed, cycles, realtime, paced
        self.trial_indices = list(range(trials)) if trial_indices is None else list(trial_indices)
        self.timeout_s, self.startup_timeout_s = timeout_s, startup_timeout_s
        self.drop_rate, self.corrupt_rate = drop_rate, corrupt_rate
        self._inject = drop_rate > 0 or corrupt_rate > 0
        self._rng = np.random.default_rng([fault_seed, 0x504C4E54])  # "PLNT"
        self.cycle = start_cycle % CYCLE_COUNTER_MOD
        self.stop_event = stop or threading.Event()
        self.faults = PlantFaults()
        self._tx = E2ESender()
        self._commands = MotorCommandReceiver()
        self._status_rx = E2EReceiver()
        self._motor_id = codec("MOTOR_CMD").frame_id
        self._status_ids = frozenset(codec(n).frame_id for n in STATUS_FRAMES)
        self._sensor_ids = frozenset(codec(n).frame_id for n in SENSOR_FRAMES)  #: this node's own frames
        self._faulted: set[int] = set()  #: recent cycles whose set the ECU cannot assemble
        self._mirror = SensorAssembler()
        self._send_frames = frame_sender(bus)
        self._last_alive = time.monotonic()
        self.ecu_state: int | None = None
        self.ecu_faults: dict[str, int] | None = None
        self.safe_stop_seen = False
        self._answered = False  #: a command of this run arrived (heartbeat cycles are comparable from then on)
        self.lost_plant: BatchPlant | None = None  #: the trial in flight when the ECU was lost
        self._next_start = 0.0
        #: where the loop's time goes: sense + step (plant_s) vs encode + send + wait for the command (bus_s)
        self.time_split = {"plant_s": 0.0, "bus_s": 0.0}
        #: told (trials done, trials in all) after each trial -- progress reporting only
        self.on_trial: Callable[[int, int], None] | None = None

    @classmethod
    def from_spec(cls, bus: can.BusABC, spec: TrialSpec, *, start_cycle: int = 0, **options: Any) -> PlantNode:
        """The node running the trials of ``spec`` (options: :class:`hil.plant_outcome.PlantOptions` and
        ``startup_timeout_s``)."""
        return cls(
            bus,
            spec.terrain,
            spec.seed,
            spec.trials,
            spec.cycles,
            start_cycle=start_cycle,
            arena_seed=spec.arena_seed,
            **options,
        )

    # --- receiving --------------------------------------------------------------------------
    def _handle(self, msg: can.Message, now: float) -> tuple[int, int, int] | None:
        """Process one received frame; returns (cycle, speed, steer) of a valid command."""
        aid = msg.arbitration_id
        if aid == self._motor_id:
            cmd = self._commands.feed(msg)
            if cmd is None:
                self.faults.command_e2e_errors += 1
                return None
            self._last_alive = now
            self._answered = True
            return cmd
        if aid in self._status_ids:
            st = decode_status(msg, self._status_rx)
            if st is None:  # a repeated counter: a forged heartbeat went first and the genuine one is dropped
                self.faults.heartbeat_e2e_errors += 1
                return None
            self._last_alive = now
            if isinstance(st, EcuStatus):
                ahead = (st.last_cycle - self.cycle) % CYCLE_COUNTER_MOD
                if self._answered and 0 < ahead < CYCLE_COUNTER_MOD // 2:
                    self.faults.cycle_jumps += 1  # the ECU took a cycle this plant has not sent yet
                self.ecu_state = st.state
                if st.state == EcuState.SAFE_STOP:
                    self.safe_stop_seen = True
            else:
                self.ecu_faults = st._asdict()
        elif aid in self._sensor_ids and not msg.is_extended_id:
            self.faults.foreign_frames += 1  # only this plant sends sensor frames: another node forges them
        return None

    def wait_for_ecu(self) -> int:
        """Wait for a heartbeat; returns the ECU state, raises :class:`EcuNotReadyError`."""
        deadline = time.monotonic() + self.startup_timeout_s
        while self.ecu_state is None:
            left = deadline - time.monotonic()
            if left <= 0 or self.stop_event.is_set():
                raise EcuNotReadyError(
                    f"no ECU heartbeat within {self.startup_timeout_s:g} s (is 'rover firmware run' up on this bus?)"
                )
            msg = self.bus.recv(min(left, 0.05))
            if msg is not None:
                self._handle(msg, time.monotonic())
        if self.ecu_state in _NO_GENOME_STATES:
            raise EcuNotReadyError(
                f"ECU is in {_state_name(self.ecu_state)}: no active genome "
                "(upload one with 'rover upload GENOME --bus SPEC')"
            )
        if self.ecu_state == EcuState.RUNNING:
            raise EcuNotReadyError(
                "ECU is RUNNING: another plant drives it, or the last run ended less than "
                f"{WATCHDOG_CYCLES} cycles ago (wait for its watchdog, or upload the genome again)"
            )
        if self.ecu_state == EcuState.SAFE_STOP:
            raise EcuNotReadyError(
                "ECU is in SAFE_STOP (its watchdog stopped the last run): upload the genome "
                "again ('rover upload') or reset the ECU (UDS ECUReset) to start a new run"
            )
        self._last_alive = time.monotonic()
        return self.ecu_state

    def _await_command(self, k: int, wait_until: float) -> tuple[int, int] | None:
        """The motor words answering cycle ``k``, or None when the wait ends first; EcuLostError if lost."""
        recv, handle = self.bus.recv, self._handle
        while True:
            now = time.monotonic()
            lost_at = self._last_alive + self.timeout_s
            left = min(wait_until, lost_at) - now
            # time up: still read what has already arrived (recv(0)) -- a plant that was itself descheduled
            # past the wait must not call a command or a heartbeat sitting in its receive queue missed or lost
            msg = recv(max(left, 0.0))
            if msg is None:
                if left > 0:
                    continue
                if now >= lost_at:
                    raise EcuLostError(f"ECU lost: no MOTOR_CMD or heartbeat for {self.timeout_s:g} s")
                return None
            cmd = handle(msg, time.monotonic())
            if cmd is None:
                continue
            if cmd[0] == k:
                return cmd[1], cmd[2]
            if cmd[0] in self._faulted:
                self.faults.commands_for_faulted_cycles += 1
            else:
                self.faults.stale_commands += 1

    # --- sending ----------------------------------------------------------------------------
    def _send_set(self, k: int, words: SensorWords) -> bool:
        """Send cycle k's frames (with injected faults); True when the ECU's receiver can assemble the set.

        With fault injection on, every frame that goes out is also fed to a mirror of the
        ECU's receiver (:class:`bus.messages.SensorAssembler`, same E2E rules), so a set
        spoiled by a fault in an earlier cycle (e.g. two drops in a row of one message: the
        next one fails the alive-counter check) is known to be unanswerable too.
        """
        if not self._inject:
            self._send_frames(encode_sensor_frames(k, words, self._tx))
            self.faults.frames_sent += 4
            return True
        injected = False
        complete = False
        out = []
        for frame in encode_sensor_frames(k, words, self._tx):
            u = self._rng.random()
            if u < self.drop_rate:
                self.faults.frames_dropped += 1
                injected = True
                continue
            if u < self.drop_rate + self.corrupt_rate:
                bit = int(self._rng.integers(0, 8 * len(frame.data)))
                frame.data[bit // 8] ^= 1 << (bit % 8)
                self.faults.frames_corrupted += 1
                injected = True
            out.append(frame)
            self.faults.frames_sent += 1
            done = self._mirror.feed(frame)
            complete = complete or (done is not None and done[0] == k)
        if out:
            self._send_frames(out)
        if injected:
            self.faults.faulted_cycles += 1
        if not complete:
            self._faulted.add(k)
        self._faulted.discard((k - 64) % CYCLE_COUNTER_MOD)  # a bounded window of recent cycles
        return complete

    # --- the loop ---------------------------------------------------------------------------
    def _idle_until(self, t: float) -> None:
        """Realtime pacing: read (and account) frames until ``t``; EcuLostError if the ECU goes quiet."""
        while True:
            now = time.monotonic()
            lost_at = self._last_alive + self.timeout_s
            if now >= t and now < lost_at:
                return
            msg = self.bus.recv(max(min(t, lost_at) - now, 0.0))  # past lost_at: what has arrived first
            if msg is not None:
                cmd = self._handle(msg, time.monotonic())
                if cmd is not None:
                    self.faults.stale_commands += 1
            elif now >= lost_at:
                raise EcuLostError(f"ECU lost: no MOTOR_CMD or heartbeat for {self.timeout_s:g} s")

    def _run_trial(self, trial: int, latencies: list[float]) -> tuple[BatchPlant, int]:
        plant = BatchPlant(self.terrain, self.seed, np.array([trial]), self.cycles)
        held = MOTOR_SAFE
        motor = np.empty((1, 2), dtype=np.int64)
        period = CYCLE_PERIOD_S
        n = 0
        for c in range(self.cycles):
            if plant.done[0] or self.stop_event.is_set():
                break
            k = self.cycle
            try:
                if self.realtime or self.paced:
                    self._idle_until(self._next_start)
                    # behind schedule (the plant itself was late): the cycle starts now and still gives the ECU
                    # its whole period to answer; the schedule slides, no catch-up burst
                    deadline = max(self._next_start, time.monotonic()) + period
                    self._next_start = deadline
                t0 = time.monotonic()
                s = plant.sense()
                words = SensorWords(
                    tuple(s.ground[0].tolist()), tuple(s.lateral[0].tolist()), int(s.speed[0]), int(s.wheel[0])
                )
                t_sent = time.monotonic()
                intact = self._send_set(k, words)
                if not intact:
                    wait_end = t_sent  # cannot be answered: no wait (an answer that still comes is counted)
                else:
                    wait_end = deadline if self.realtime else t_sent + self.timeout_s
                cmd = self._await_command(k, wait_end)
            except EcuLostError as exc:
                motor[0] = MOTOR_SAFE  # safe state: no drive, straight wheels
                plant.step(motor)
                self.lost_plant = plant
                raise EcuLostError(
                    f"{exc} at cycle counter {k} (trial {trial}, cycle {c}); rover stopped with neutral motor words"
                ) from None
            t_cmd = time.monotonic()
            if cmd is None:
                self.faults.missed_commands += 1
                cmd = held
            else:
                latencies.append(t_cmd - t_sent)
            held = cmd
            motor[0] = cmd
            plant.step(motor)
            self.cycle = (k + 1) % CYCLE_COUNTER_MOD
            n += 1
            self.time_split["plant_s"] += time.monotonic() - t_cmd + t_sent - t0
            self.time_split["bus_s"] += t_cmd - t_sent
        return plant, n

    def drive(self) -> PlantOutcome:
        """Run every trial (see the module docstring); raises EcuLostError / EcuNotReadyError."""
        compile_kernels()  # before the ECU's clock starts: a first run compiles (later ones load) the kernels
        self.wait_for_ecu()
        n = len(self.trial_indices)
        result = EvalResult.zeros(1, n)  # trials a stop left unrun stay zeros
        latencies: list[float] = []
        total = 0
        t_start = self._next_start = time.monotonic()
        for j, trial in enumerate(self.trial_indices):
            plant, cycles_run = self._run_trial(trial, latencies)
            total += cycles_run
            result.set_rovers(slice(j, j + 1), plant.results())
            if self.on_trial is not None:
                self.on_trial(j + 1, n)
            if self.stop_event.is_set():
                break
        return PlantOutcome(
            result=result,
            faults=self.faults,
            cycles=total,
            next_cycle=self.cycle,
            elapsed_s=time.monotonic() - t_start,
            latencies_s=latencies,
            ecu_state=None if self.ecu_state is None else _state_name(self.ecu_state),
            ecu_faults=self.ecu_faults,
            safe_stop_seen=self.safe_stop_seen,
            time_split=dict(self.time_split),
        )


__all__ = ["DEFAULT_STARTUP_TIMEOUT_S", "DEFAULT_TIMEOUT_S", "EcuLostError", "EcuNotReadyError", "PlantNode"]
