"""The HIL bench: firmware and plant talking over a real bus, started, fed, measured and stopped from here.

:class:`HilBench` starts what a bus spec needs and stops everything it started on
every exit path (normal end, error, Ctrl-C, SIGTERM -- the CLI turns SIGTERM into
KeyboardInterrupt -- and, for child processes, the death of this process through
``PR_SET_PDEATHSIG``):

* ``socketcand://HOST:PORT/CH``: a broker (``rover bus serve``) if none listens there,
  then the firmware (``rover firmware run``) as its own process; the plant runs as its
  own process (``rover plant run --json``, :meth:`HilBench.run_plant_process`) or, for
  the GA's evaluator, in this process (:meth:`HilBench.run_plant`).
* ``virtual[:CH]`` (python-can keeps it inside one process): the ECU node in threads
  of this process, the plant in the calling thread.
* any other spec (``socketcan:vcan0``, a real interface): the firmware as a process.

The genome goes in by UDS (:func:`ga_host.uds_client.upload_image`); with a trace path a
separate bus client records every frame with python-can's Logger (:mod:`bus.trace`).
Results come back as the fast path's :class:`plant.evaluate.EvalResult`, so
``rover hil`` prints the same JSON as ``rover eval`` (:func:`eval_json`).
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from ga_host.processes import is_loopback, listening, rover_command, spawn, stop_process

BROKER_START_TIMEOUT_S = 10.0
FIRMWARE_START_TIMEOUT_S = 20.0  #: interpreter start + imports on a loaded 2-core box


class HilError(RuntimeError):
    """The bench could not run (upload refused, ECU lost, a process failed); the message is one line."""


def resolve_spec(spec: str | None) -> str | None:
    """``--bus`` as given; with none, python-can's configuration (``CAN_INTERFACE``, ``~/.canrc``): None to
    let every process read it, or ``virtual[:CH]`` when it names the virtual interface or nothing at all."""
    if spec is not None:
        return spec.strip()
    try:
        config = can.util.load_config()
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError):
        config = {}
    interface = config.get("interface") if config else None
    if interface in (None, "virtual"):
        channel = config.get("channel") if config else None
        return f"virtual:{channel}" if channel else "virtual"
    return None


def eval_json(result: Any, g: int = 0, **meta: Any) -> dict[str, Any]:
    """The ``rover eval --json`` object of genome ``g`` of an EvalResult; ``meta`` adds/overrides keys
    (``rover eval`` adds genome, terrain, seed, cycles, n_trials, obstacle_squares, threshold_q14)."""
    from plant import TERMINATION_NAMES

    trials = [float(x) for x in np.asarray(result.fitness[g], dtype=np.float64)]
    out = {
        "fitness": float(np.asarray(result.fitness[g], dtype=np.float64).mean()),
        "trials": trials,
        "exploration": float(np.asarray(result.exploration[g]).mean()),
        "exploration_trials": [float(x) for x in result.exploration[g]],
        "terminations": result.termination_counts(g),
        "causes": [TERMINATION_NAMES[int(c)] for c in result.termination[g]],
        "cycles_run": [int(c) for c in result.cycles_run[g]],
        "final_poses": [[float(v) for v in p] for p in result.final_pose[g]],
    }
    out.update(meta)
    return out


def result_from_json(obj: dict[str, Any]) -> Any:
    """An EvalResult of one genome from :func:`eval_json` output (floats round-trip exactly through JSON)."""
    from plant import TERMINATION_CODES
    from plant.evaluate import EvalResult

    return EvalResult(
        fitness=np.array([obj["trials"]], dtype=np.float64),
        termination=np.array([[TERMINATION_CODES[t] for t in obj["causes"]]], dtype=np.int8),
        exploration=np.array([obj["exploration_trials"]], dtype=np.float64),
        final_pose=np.array([obj["final_poses"]], dtype=np.float64).reshape(1, -1, 3),
        cycles_run=np.array([obj["cycles_run"]], dtype=np.int32),
    )


@dataclass
class HilRun:
    """One genome's bench run: the trials, the loop figures, the upload and what the ECU reports after."""

    result: Any  #: plant.evaluate.EvalResult with one genome row
    loop: dict[str, Any]  #: PlantRun.summary() (cycles/s, latency, plant-side faults)
    upload: dict[str, Any] = field(default_factory=dict)
    ecu: dict[str, Any] = field(default_factory=dict)  #: state and fault counters read by UDS after the run

    def to_json(self) -> dict[str, Any]:
        out = eval_json(self.result)
        out["faults"] = {"plant": self.loop.get("faults", {}), "ecu": self.ecu.get("faults", {})}
        out["ecu_state"] = self.ecu.get("state")
        out["hil"] = {k: v for k, v in self.loop.items() if k != "faults"}
        out["upload"] = {k: self.upload.get(k) for k in ("ok", "image_crc", "elapsed_s")}
        return out


class HilBench:
    """Broker, firmware, recorder and UDS host access for one bus spec (see the module docstring)."""

    def __init__(self, bus_spec: str | None, *, trace: str | Path | None = None, firmware_process: bool | None = None,
                 start_timeout_s: float = FIRMWARE_START_TIMEOUT_S) -> None:
        self.spec = resolve_spec(bus_spec)  #: None: python-can's configuration, which the children read too
        self.virtual = self.spec is not None and (self.spec == "virtual" or self.spec.startswith("virtual:"))
        self.firmware_process = (not self.virtual) if firmware_process is None else firmware_process
        if self.virtual and self.firmware_process:
            raise HilError("a virtual bus lives inside one process: the firmware must run in threads here")
        self.trace = Path(trace) if trace is not None else None
        self.start_timeout_s = start_timeout_s
        self.broker: subprocess.Popen | None = None
        self.firmware: subprocess.Popen | None = None
        self.node: Any = None  #: bus.ecu_node.EcuNode when the ECU runs in this process
        self.recorder: Any = None
        self._buses: list[can.BusABC] = []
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
        from bus.spec import open_bus

        bus = open_bus(self.spec)  # BusSpecError (a ValueError) for a bad spec or an unreachable bus
        self._buses.append(bus)
        return bus

    def _bus_args(self) -> list[str]:
        return [] if self.spec is None else ["--bus", self.spec]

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
        """Broker (if needed), recorder, firmware; returns when the ECU's heartbeat is on the bus."""
        from bus.spec import parse_socketcand_url

        if self.spec is not None and self.spec.startswith("socketcand:"):
            host, port, _ = parse_socketcand_url(self.spec)
            if not listening(host, port):
                if not is_loopback(host):
                    raise HilError(f"no socketcand server at {host}:{port} (rover hil starts its own broker "
                                   "only on a loopback address)")
                self.broker = spawn(rover_command("bus", "serve", "--host", host, "--port", str(port)))
                deadline = time.monotonic() + BROKER_START_TIMEOUT_S
                while not listening(host, port, 0.2):
                    if self.broker.poll() is not None or time.monotonic() > deadline:
                        raise HilError(f"could not start a broker on {host}:{port}")
                    time.sleep(0.05)
        self._close_bus(self.open_bus())  # a bad spec fails here, before any process is started
        if self.trace is not None:
            from bus.trace import record

            self.recorder = record(self.open_bus(), self.trace)
        if self.firmware_process:
            self.firmware = spawn(rover_command("firmware", "run", *self._bus_args()))
        else:
            from bus.ecu_node import EcuNode

            self.node = EcuNode(self.open_bus()).start()
        self.wait_for_heartbeat(self.start_timeout_s)

    def close(self) -> None:
        """Stop everything this bench started (idempotent)."""
        if self.node is not None:
            self.node.stop()
            self.node = None
        stop_process(self.firmware)
        if self.recorder is not None:
            self.recorder.stop()
            self.recorder = None
        for bus in list(self._buses):
            self._close_bus(bus)
        stop_process(self.broker)

    def check_alive(self) -> None:
        """HilError if the firmware process has gone."""
        if self.firmware is not None and self.firmware.poll() is not None:
            raise HilError(f"the firmware process exited (code {self.firmware.returncode})")

    def wait_for_heartbeat(self, timeout_s: float) -> int:
        """Wait for an E2E-valid ECU_STATUS; returns the ECU state."""
        from bus.e2e import E2EReceiver
        from bus.messages import EcuStatus, decode_status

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

    # --- UDS ---------------------------------------------------------------------------------
    def upload(self, image: bytes, *, reset_first: bool = False) -> dict[str, Any]:
        """ECUReset (optional: a RUNNING ECU refuses downloads), then the UDS download; HilError on refusal."""
        from ga_host.uds_client import open_client, upload_image

        self.check_alive()
        with self.host_bus() as bus:
            if reset_first:
                with open_client(bus) as client:
                    client.ecu_reset(0x01)
                time.sleep(0.01)
            report = upload_image(bus, image)
        if not report.ok:
            raise HilError(f"genome upload: {report.summary()}")
        return report.as_dict()

    def read_ecu(self) -> dict[str, Any]:
        """ECU state (DID 0xF1A1) and fault counters (DID 0xF1A2) by UDS."""
        from firmware_model.ecu import EcuState, FaultCounters
        from firmware_model.spec import DID_ECU_STATE, DID_FAULTS
        from ga_host.uds_client import open_client

        with self.host_bus() as bus, open_client(bus) as client:
            values = client.read_data_by_identifier([DID_ECU_STATE, DID_FAULTS]).service_data.values
        state = values[DID_ECU_STATE]
        state = int(state[0] if isinstance(state, tuple) else state)
        names = list(FaultCounters().as_dict())
        return {"state": EcuState(state).name, "faults": dict(zip(names, bytes(values[DID_FAULTS]), strict=True))}

    # --- the plant -----------------------------------------------------------------------------
    def run_plant(self, terrain: str, trials: int, cycles: int, seed: int, **options: Any) -> Any:
        """The plant in this process on its own bus client; returns plant.node.PlantRun."""
        from plant.node import EcuLostError, EcuNotReadyError, PlantNode

        bus = self.open_bus()
        try:
            node = PlantNode(bus, terrain, seed, trials, cycles, start_cycle=self.next_cycle, **options)
            try:
                run = node.run()
            except (EcuLostError, EcuNotReadyError) as exc:
                raise HilError(f"plant: {exc}") from exc
            finally:
                self.next_cycle = node.cycle
        finally:
            self._close_bus(bus)
        return run

    def run_plant_process(self, terrain: str, trials: int, cycles: int, seed: int,
                          extra: list[str] | None = None) -> dict[str, Any]:
        """``rover plant run --json`` as a child process; returns its JSON object."""
        args = rover_command("plant", "run", *self._bus_args(), "--terrain", terrain, "--trials", str(trials),
                             "--cycles", str(cycles), "--seed", str(seed), "--start-cycle", str(self.next_cycle),
                             "--json", *(extra or []))
        proc = spawn(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            out, err = proc.communicate()
        finally:
            stop_process(proc)
        lines = err.splitlines()
        errors = [line for line in lines if line.startswith("rover: error: ")]
        for line in lines:  # the plant's log; its error line comes back once, as this bench's error
            if line not in errors:
                sys.stderr.write(line + "\n")
        if proc.returncode != 0:
            why = errors[-1] if errors else (lines[-1] if lines else f"exit code {proc.returncode}")
            raise HilError(why.removeprefix("rover: error: "))
        obj = json.loads(out)
        self.next_cycle = int(obj["hil"]["next_cycle"])
        return obj


def run_hil(genome_q14: np.ndarray, bus_spec: str | None, terrain: str, trials: int, cycles: int, seed: int, *,
            trace: str | Path | None = None, plant_process: bool | None = None,
            plant_options: dict[str, Any] | None = None, start_cycle: int = 0) -> HilRun:
    """The one-command bench: start, upload, run the trials, read the ECU, stop everything."""
    from firmware_model import genome
    from plant.node import PlantRun

    image = genome.pack(np.asarray(genome_q14, dtype=np.int16))
    opts = dict(plant_options or {})
    with HilBench(bus_spec, trace=trace) as bench:
        in_process = bench.virtual if plant_process is None else not plant_process
        bench.next_cycle = start_cycle
        upload = bench.upload(image)
        if in_process:
            run: PlantRun = bench.run_plant(terrain, trials, cycles, seed, **opts)
            result, loop = run.result, run.summary()
        else:
            obj = bench.run_plant_process(terrain, trials, cycles, seed, plant_cli_args(opts))
            result, loop = result_from_json(obj), obj["hil"]
            loop["faults"] = obj["faults"]["plant"]
        ecu = bench.read_ecu()
    return HilRun(result=result, loop=loop, upload=upload, ecu=ecu)


def plant_cli_args(options: dict[str, Any]) -> list[str]:
    """PlantNode keyword options as ``rover plant run`` flags."""
    flags = {"realtime": "--realtime", "timeout_s": "--timeout", "drop_rate": "--drop-rate",
             "corrupt_rate": "--corrupt-rate", "fault_seed": "--fault-seed"}
    out: list[str] = []
    for key, value in options.items():
        if key not in flags:
            raise ValueError(f"no plant flag for option {key!r}")
        if key == "realtime":
            out += [flags[key]] if value else []
        else:
            out += [flags[key], repr(value)]
    return out


class HilEvaluator:
    """The GA's ``--evaluator hil --bus SPEC``: every genome uploaded by UDS and run on the bench, one by one.

    The bench (broker, firmware) stays up across calls; the plant runs in this process.
    Same signature and result type as the fast path's evaluators.
    """

    name = "hil"

    def __init__(self, bus: str = "virtual:hil", trace: str | Path | None = None, **_: Any) -> None:
        self._bench = HilBench(bus, trace=trace)
        self._started = False

    def evaluate(self, genomes_q14: np.ndarray, terrain: str, trials: int, cycles: int, seed: int) -> Any:
        from firmware_model import genome
        from plant.evaluate import EvalResult

        if not self._started:
            self._bench.__enter__()
            self._started = True
        rows = []
        for g in np.asarray(genomes_q14, dtype=np.int16):
            self._bench.upload(genome.pack(g), reset_first=True)
            rows.append(self._bench.run_plant(terrain, trials, cycles, seed).result)
        return EvalResult(**{f: np.concatenate([getattr(r, f) for r in rows]) for f in
                             ("fitness", "termination", "exploration", "final_pose", "cycles_run")})

    def close(self) -> None:
        if self._started:
            self._bench.close()
            self._started = False


__all__ = ["HilBench", "HilError", "HilEvaluator", "HilRun", "eval_json", "result_from_json", "run_hil",
           "spawn", "stop_process"]
