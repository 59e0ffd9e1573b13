"""The HIL bench: firmware and plant talking over a real bus, started, fed, measured and stopped from here.

:class:`HilBench` starts what a bus spec needs and stops everything it started on
every exit path (normal end, error, Ctrl-C, SIGTERM -- the CLI turns both into KeyboardInterrupt -- and,
for child processes, the death of this process through ``PR_SET_PDEATHSIG``; its scratch directory, after
a SIGKILL, by the next bench's start: :mod:`firmware_model.scratch`):

* ``socketcand://HOST:PORT/CH``: a broker if none listens there (it ends itself once it has had
  no client for a second, so it outlives this bench while another bench uses it and never takes
  that bench's bus away), then the firmware as its own process; the plant runs as its own
  process (:meth:`HilBench.run_plant_process`) or, for the GA's evaluator, in this process
  (:meth:`HilBench.run_plant`). Child processes start from :mod:`hil.child`'s entry point (never
  the ``rover`` CLI) and report their outcome as one JSON line and an exit code of the error family.
* ``virtual[:CH]`` (python-can keeps it inside one process): the ECU node in threads
  of this process, the plant in the calling thread.
* any other spec (``socketcan:vcan0``, a real interface): the firmware as a process.

The genome goes in by UDS (:func:`hil.tester.upload_image`); with a trace path a
separate bus client records every frame with python-can's Logger (:mod:`bus.trace`).
Isolation (:mod:`hil.isolation`): a ``socketcand`` spec without a channel gets a channel of this
bench's own; on any channel the bench refuses to start when another ECU already sends there.

Results come back as the fast path's :class:`plant.evaluate.EvalResult`, so
``rover hil`` prints the same JSON as ``rover eval`` (:func:`plant.evaluate.run_json`). The GA's
evaluator over a bench is :class:`ga_host.evaluator_hil.HilEvaluator`.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import IO, Any

import can
import numpy as np

from bus.broker_core import BROKER_IPV4_ONLY, is_ipv6_address
from bus.e2e import E2EReceiver
from bus.messages import EcuStatus, decode_status
from bus.spec import BusSpecError, open_bus, parse_socketcand_url, probe_socketcand, spec_interface
from bus.trace import TraceRecorder, record
from firmware_model import genome
from firmware_model.ecu import Ecu, EcuState, FaultCounters
from firmware_model.errors import BadInputError, CheckFailedError, LoopLostError, RoverError
from firmware_model.scratch import scratch_dir
from firmware_model.spec import DID_ECU_STATE, DID_FAULTS, DID_UDS_HISTORY
from hil.bench_outcome import BenchOutcome, EcuReadout
from hil.child import BROKER_IDLE_EXIT_S, PROGRESS_PREFIX, TrialProgress, child_command, read_outcome
from hil.ecu_node import EcuNode
from hil.firmware_impl import DEFAULT_IMPL, WHOLE_ECU_IMPLS, make_control_step
from hil.flash_file import FlashFileError, check_flash_path
from hil.isolation import own_channel, refuse_busy_channel, resolve_spec
from hil.plant_node import PlantNode
from hil.plant_outcome import LoopSummary, PlantOptions, PlantOutcome
from hil.processes import is_loopback, listening, spawn, stop_process
from hil.tester import UploadSummary, open_client, upload_image
from plant.evaluate import EvalResult, TrialSpec

BROKER_START_TIMEOUT_S = 10.0
FIRMWARE_START_TIMEOUT_S = 20.0  #: interpreter start + imports on a loaded 2-core box
#: the purpose of a bench's scratch directory (its firmware's flash file and output): ``$TMPDIR/rover-bench-flash-*``
BENCH_SCRATCH = "bench-flash"


class HilError(CheckFailedError):
    """The bench could not run (upload refused, ECU lost, a process failed); the message is one line."""


class HilBench:
    """Broker, firmware, recorder and UDS host access for one bus spec (see the module docstring)."""

    def __init__(
        self,
        bus_spec: str | None,
        *,
        trace: str | Path | None = None,
        firmware_process: bool | None = None,
        start_timeout_s: float = FIRMWARE_START_TIMEOUT_S,
        firmware_impl: str = DEFAULT_IMPL,
    ) -> None:
        self.firmware_impl = firmware_impl  #: the ECU's control step: "python" or "c" (hil.firmware_impl)
        self.spec = own_channel(resolve_spec(bus_spec))  #: None: python-can's configuration (children read it)
        self.virtual = spec_interface(self.spec) == "virtual"
        self.firmware_process = (not self.virtual) if firmware_process is None else firmware_process
        if self.virtual and self.firmware_process:
            raise HilError("a virtual bus lives inside one process: the firmware must run in threads here")
        if self.firmware_impl in WHOLE_ECU_IMPLS and not self.firmware_process:
            raise BadInputError(
                f"--firmware-impl {self.firmware_impl} runs the ECU as a process of its own, and a virtual bus lives "
                "inside one process: use the broker (e.g. --bus socketcand://127.0.0.1:29536)"
            )
        self.trace = Path(trace) if trace is not None else None
        self.start_timeout_s = start_timeout_s
        self.broker: subprocess.Popen[Any] | None = None
        self.firmware: subprocess.Popen[Any] | None = None
        self.node: EcuNode | None = None  #: the ECU when it runs in this process
        self.recorder: TraceRecorder | None = None
        self._buses: list[can.BusABC] = []
        self._firmware_out: IO[str] | None = None  #: the firmware's outcome line and logs
        #: what :meth:`start` acquired, entered as it is acquired; :meth:`close` unwinds it in reverse
        self._resources = contextlib.ExitStack()
        self.next_cycle = 0  #: the cycle counter runs on across plant runs on this bench

    # --- lifecycle ---------------------------------------------------------------------------
    def __enter__(self) -> HilBench:
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open_bus(self) -> can.BusABC:
        """A new client of the bench's bus (closed by :meth:`close` if the caller does not)."""
        bus = open_bus(self.spec)  # BusSpecError (a ValueError) for a bad spec or an unreachable bus
        self._buses.append(bus)
        return bus

    def _close_bus(self, bus: can.BusABC) -> None:
        with contextlib.suppress(Exception):
            bus.shutdown()
        if bus in self._buses:
            self._buses.remove(bus)

    @contextlib.contextmanager
    def host_bus(self) -> Iterator[can.BusABC]:
        """A short-lived host connection (UDS, heartbeat): nobody reads it during the run, so it is closed."""
        bus = self.open_bus()
        try:
            yield bus
        finally:
            self._close_bus(bus)

    def start(self) -> None:
        """Broker (if needed), recorder, firmware; returns when the ECU's heartbeat is on the bus.

        Each resource joins the bench's exit stack as it is acquired, so :meth:`close` -- also after a start
        that failed half-way -- stops exactly what was started, in reverse: the ECU (node or process, its
        output file and flash directory), the recorder, every bus client still open, then the broker."""
        resources = self._resources
        if self.spec is not None and spec_interface(self.spec) == "socketcand":
            host, port, channel = parse_socketcand_url(self.spec)
            if not is_loopback(host):  # someone else's server: a bad bus spec is exit 2, as for every command
                try:
                    probe_socketcand(host, port)
                except BusSpecError as exc:
                    raise BusSpecError(f"{exc} (rover hil starts its own broker only on a loopback address)") from exc
            elif is_ipv6_address(host):  # the bench would start its broker there: it cannot
                raise BusSpecError(
                    f"--bus {self.spec}: {BROKER_IPV4_ONLY}; use --bus socketcand://127.0.0.1:{port}/{channel}"
                )
            elif not listening(host, port):
                broker = spawn(
                    child_command("broker", {"host": host, "port": port}),
                    die_with_parent=False,  # it ends itself when idle: another bench may be using it
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                self.broker = broker
                resources.callback(self._let_broker_go)
                deadline = time.monotonic() + BROKER_START_TIMEOUT_S
                while not listening(host, port, 0.2):
                    if time.monotonic() > deadline or (broker.poll() is not None and not listening(host, port)):
                        raise HilError(f"could not start a broker on {host}:{port}")
                    time.sleep(0.05)
        resources.callback(self._close_buses)  # after everything that uses them has stopped
        self.refuse_busy_channel()  # a bad spec fails here, before any process is started
        if self.trace is not None:
            self.recorder = record(self.open_bus(), self.trace)
            resources.callback(self._stop_recorder)
        if self.firmware_process:
            # this bench's own flash
            try:
                flash_dir = resources.enter_context(scratch_dir(BENCH_SCRATCH))
            except OSError as exc:
                raise FlashFileError(f"the bench's flash directory: cannot create it: {exc.strerror or exc}") from exc
            check_flash_path(flash_dir / "flash.json")  # one line, exit 2, before the firmware starts
            job = {"bus": self.spec, "impl": self.firmware_impl, "flash": str(flash_dir / "flash.json")}
            self._firmware_out = open(flash_dir / "firmware.out", "w+")  # noqa: SIM115 - closed by the stack
            resources.callback(self._close_firmware_out)
            self.firmware = spawn(child_command("firmware", job), stdout=self._firmware_out, stderr=subprocess.STDOUT)
            resources.callback(stop_process, self.firmware)
        else:
            ecu = Ecu(control=make_control_step(self.firmware_impl))
            self.node = EcuNode(self.open_bus(), ecu=ecu).start()
            resources.callback(self._stop_node)
        self.wait_for_heartbeat(self.start_timeout_s)

    def close(self) -> None:
        """Stop everything this bench started, in reverse order of :meth:`start` (idempotent)."""
        self._resources.close()

    def _stop_node(self) -> None:
        node, self.node = self.node, None
        if node is not None:
            node.stop()

    def _close_firmware_out(self) -> None:
        out, self._firmware_out = self._firmware_out, None
        if out is not None:
            out.close()

    def _stop_recorder(self) -> None:
        recorder, self.recorder = self.recorder, None
        if recorder is not None:
            recorder.stop()

    def _close_buses(self) -> None:
        for bus in list(self._buses):
            self._close_bus(bus)

    def _let_broker_go(self) -> None:
        broker, self.broker = self.broker, None
        if broker is not None:  # it ends itself once idle; still running after that: another bench uses it
            with contextlib.suppress(subprocess.TimeoutExpired):
                broker.wait(BROKER_IDLE_EXIT_S + 2.0)

    def refuse_busy_channel(self) -> None:
        """ChannelBusyError when an ECU already sends on this bench's channel (before ours is started)."""
        with self.host_bus() as bus:
            refuse_busy_channel(bus, self.spec)

    def check_alive(self) -> None:
        """HilError if the firmware process has gone."""
        if self.firmware is not None and self.firmware.poll() is not None:
            why = ""
            if self._firmware_out is not None:
                self._firmware_out.seek(0)
                try:
                    read_outcome(self._firmware_out.read(), self.firmware.returncode)
                except RoverError as exc:
                    why = f": {exc}"
            raise HilError(f"the firmware process exited (code {self.firmware.returncode}){why}")

    def wait_for_heartbeat(self, timeout_s: float) -> int:
        """Wait for an E2E-valid ECU_STATUS; returns the ECU state."""
        rx = E2EReceiver()
        deadline = time.monotonic() + timeout_s
        with self.host_bus() as bus:
            while time.monotonic() < deadline:
                self.check_alive()
                msg = bus.recv(0.1)
                st = decode_status(msg, rx) if msg is not None else None
                if isinstance(st, EcuStatus):
                    return st.state
        raise HilError(f"no ECU heartbeat on {self.spec or 'the configured bus'} within {timeout_s:g} s")

    def node_stats(self) -> dict[str, int] | None:
        """The ECU node's counts since it started (``EcuNode.stats``: sets answered in SAFE_STOP, frames with its
        ids from another node, ...), None when they cannot be told. A firmware process tells them only in its
        outcome line: it is stopped first (a bench whose firmware process was stopped cannot run again)."""
        if self.node is not None:
            return dict(self.node.stats)
        if self.firmware is None or self._firmware_out is None:
            return None
        stop_process(self.firmware)
        self._firmware_out.seek(0)
        try:
            stats = read_outcome(self._firmware_out.read(), self.firmware.returncode).get("stats")
        except RoverError:
            return None
        return {str(k): int(v) for k, v in stats.items()} if isinstance(stats, dict) else None

    # --- UDS ---------------------------------------------------------------------------------
    def upload(self, image: bytes, *, reset_first: bool = False) -> UploadSummary:
        """ECUReset (optional: a RUNNING ECU refuses downloads), then the UDS download; HilError on refusal."""
        self.check_alive()
        with self.host_bus() as bus:
            if reset_first:
                with open_client(bus) as client:
                    client.ecu_reset(0x01)
                time.sleep(0.01)
            report = upload_image(bus, image)
        if not report.ok:
            raise HilError(f"genome upload: {report.summary()}")
        return report.summary_json()

    def read_ecu(self) -> EcuReadout:
        """ECU state (DID 0xF1A1), fault counters (DID 0xF1A2) and UDS history (DID 0xF1A4) by UDS."""
        with self.host_bus() as bus, open_client(bus) as client:
            values = client.read_data_by_identifier([DID_ECU_STATE, DID_FAULTS, DID_UDS_HISTORY]).service_data.values
        state = values[DID_ECU_STATE]
        state = int(state[0] if isinstance(state, tuple) else state)
        resets, sessions = values[DID_UDS_HISTORY]
        return {
            "state": EcuState.name_of(state),
            "faults": FaultCounters.from_bytes(bytes(values[DID_FAULTS])).as_dict(),
            "history": {"resets": int(resets), "session_changes": int(sessions)},
        }

    # --- the plant -----------------------------------------------------------------------------
    def run_plant(
        self, spec: TrialSpec, options: PlantOptions | None = None, progress: TrialProgress | None = None
    ) -> PlantOutcome:
        """The plant in this process on its own bus client; LoopLostError (``plant: ...``) when the ECU is lost.
        ``progress(done, total)`` after each trial."""
        bus = self.open_bus()
        try:
            node = PlantNode.from_spec(bus, spec, start_cycle=self.next_cycle, **(options or {}))
            node.on_trial = progress
            try:
                return node.drive()
            except LoopLostError as exc:
                raise LoopLostError(f"plant: {exc}") from exc
            finally:
                self.next_cycle = node.cycle
        finally:
            self._close_bus(bus)

    def run_plant_process(
        self, spec: TrialSpec, options: PlantOptions | None = None, progress: TrialProgress | None = None
    ) -> tuple[EvalResult, LoopSummary]:
        """The plant as a child process (:mod:`hil.child`); its log lines pass through as they come (its
        per-trial progress lines go to ``progress``), its outcome comes back as one JSON line; a failure is
        re-raised here as the same error family with the child's message."""
        job = {
            "bus": self.spec,
            "spec": asdict(spec),
            "start_cycle": self.next_cycle,
            "options": dict(options or {}),
            "progress": progress is not None,
        }
        proc = spawn(child_command("plant", job), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        relay = threading.Thread(target=_relay_stderr, args=(proc, progress), daemon=True)
        relay.start()
        try:
            assert proc.stdout is not None
            out = proc.stdout.read()
            proc.wait()
        finally:
            stop_process(proc)
            relay.join(5)
        outcome = read_outcome(out, proc.returncode)
        result = EvalResult.from_json(outcome["result"])
        loop: LoopSummary = outcome["loop"]
        self.next_cycle = int(loop["next_cycle"])
        return result, loop


def _relay_stderr(proc: subprocess.Popen[str], progress: TrialProgress | None) -> None:
    """Copy a child's stderr to ours line by line; its progress lines become ``progress(done, total)`` calls."""
    assert proc.stderr is not None
    for line in proc.stderr:
        if line.startswith(PROGRESS_PREFIX):
            if progress is not None:
                done, total = line[len(PROGRESS_PREFIX) :].split()
                progress(int(done), int(total))
            continue
        sys.stderr.write(line)
        sys.stderr.flush()


def run_bench(
    genome_q14: np.ndarray,
    bus_spec: str | None,
    spec: TrialSpec,
    *,
    trace: str | Path | None = None,
    plant_process: bool | None = None,
    plant_options: PlantOptions | None = None,
    start_cycle: int = 0,
    firmware_impl: str = DEFAULT_IMPL,
    progress: TrialProgress | None = None,
) -> BenchOutcome:
    """The one-command bench: start, upload, run the trials, read the ECU, stop everything
    (``progress(done, total)`` after each trial)."""
    with HilBench(bus_spec, trace=trace, firmware_impl=firmware_impl) as bench:
        return run_on_bench(bench, genome_q14, spec, plant_process, plant_options, start_cycle, progress)


def run_on_bench(
    bench: HilBench,
    genome_q14: np.ndarray,
    spec: TrialSpec,
    plant_process: bool | None = None,
    plant_options: PlantOptions | None = None,
    start_cycle: int = 0,
    progress: TrialProgress | None = None,
    *,
    reset_first: bool = False,
) -> BenchOutcome:
    """:func:`run_bench` on a started ``bench``; a firmware process is stopped at the end (its outcome line
    says how many sets it answered in SAFE_STOP and which frames of its ids it heard). ``reset_first``: an
    ECUReset before the upload (a bench that has run a genome: its ECU may still be RUNNING)."""
    image = genome.pack(np.asarray(genome_q14, dtype=np.int16))
    in_process = bench.virtual if plant_process is None else not plant_process
    bench.next_cycle = start_cycle
    upload = bench.upload(image, reset_first=reset_first)
    before = bench.read_ecu()["history"]  # the bench sends no reset or session change from here on
    stats_before = bench.node_stats() if bench.node is not None else {}  # a firmware process: counted from start
    if in_process:
        run = bench.run_plant(spec, plant_options, progress)
        result, loop = run.result, run.summary()
    else:
        result, loop = bench.run_plant_process(spec, plant_options, progress)
    bench.check_alive()
    ecu = bench.read_ecu()
    stats = bench.node_stats()
    foreign = {k: ecu["history"][k] - before[k] for k in before}

    def during_run(name: str) -> int | None:
        if stats is None or stats_before is None or name not in stats:
            return None
        return stats[name] - stats_before.get(name, 0)

    return BenchOutcome(
        result=result,
        loop=loop,
        upload=upload,
        ecu=ecu,
        foreign_uds=foreign,
        safe_stop_answers=during_run("safe_stop_answers"),
        ecu_foreign_frames=during_run("foreign_frames"),
    )


__all__ = [
    "BenchOutcome",
    "EcuReadout",
    "HilBench",
    "HilError",
    "resolve_spec",
    "run_bench",
    "run_on_bench",
]
