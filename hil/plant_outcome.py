"""What a plant run on the bus reports: its fault counters, loop figures and options (typed, JSON-ready).

:class:`PlantOutcome` is what :meth:`hil.plant_node.PlantNode.drive` returns; :class:`LoopSummary` is its
JSON form (``rover hil``'s ``hil`` key); :class:`PlantOptions` are the node's options a bench passes on,
also to a plant child process.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypedDict

from bus.trace_stats import percentile
from plant.evaluate import EvalResult


@dataclass
class PlantFaults:
    """What the plant injected and what it saw of the ECU's answers."""

    frames_sent: int = 0
    frames_dropped: int = 0  #: injected drops
    frames_corrupted: int = 0  #: injected bit flips
    faulted_cycles: int = 0  #: cycles with at least one injected fault
    missed_commands: int = 0  #: cycles stepped without their command (the last command held)
    stale_commands: int = 0  #: valid commands for another cycle than the one awaited
    commands_for_faulted_cycles: int = 0  #: answers to sets the ECU must have refused (must be 0)
    command_e2e_errors: int = 0  #: MOTOR_CMD frames refused by the plant's E2E check
    cycle_jumps: int = 0  #: heartbeats whose last cycle is ahead of every cycle the plant sent (a forged set)
    #: ECU_STATUS / ECU_FAULTS frames refused by the plant's E2E check: repeated (a forged heartbeat took the
    #: genuine one's alive counter), out of sequence, corrupt or malformed
    heartbeat_e2e_errors: int = 0
    foreign_frames: int = 0  #: frames with the plant's own ids (sensor frames) that another node sent

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


#: the :class:`PlantFaults` counters that make a run not clean (a clean run leaves them at 0): injected faults,
#: answers the plant could not use, and frames it did not expect -- the one list :attr:`PlantOutcome.clean` and
#: :meth:`hil.bench_outcome.BenchOutcome.disturbances` judge by
DISTURBING_PLANT_FAULTS = (
    "frames_dropped",
    "frames_corrupted",
    "missed_commands",
    "stale_commands",
    "command_e2e_errors",
    "cycle_jumps",
    "heartbeat_e2e_errors",
    "foreign_frames",
)


class LatencySummary(TypedDict):
    p50: float | None
    p99: float | None
    max: float | None


class LoopSummary(TypedDict):
    """The loop figures of a plant run (``rover hil``'s ``hil`` key, with ``faults`` moved out)."""

    cycles: int
    elapsed_s: float
    cycles_per_s: float | None
    latency_s: LatencySummary
    faults: dict[str, int]  #: :class:`PlantFaults` by name
    ecu_state: str | None
    ecu_faults: dict[str, int] | None
    safe_stop_seen: bool
    next_cycle: int
    time_split_s: dict[str, float]
    clean: bool


class PlantOptions(TypedDict, total=False):
    """:class:`PlantNode`'s keyword options that a bench passes on (also to a plant child process)."""

    realtime: bool
    paced: bool
    timeout_s: float
    drop_rate: float
    corrupt_rate: float
    fault_seed: int


@dataclass
class PlantOutcome:
    """Outcome of :meth:`PlantNode.drive`: the trials as an ``EvalResult`` of one genome, and the loop's figures."""

    result: EvalResult
    faults: PlantFaults
    cycles: int  #: cycles run (all trials)
    next_cycle: int  #: the cycle counter after the last cycle (mod 2**16)
    elapsed_s: float
    latencies_s: list[float] = field(default_factory=list)  #: first sensor frame sent -> command received
    ecu_state: str | None = None  #: from the last heartbeat
    ecu_faults: dict[str, int] | None = None  #: the last ECU_FAULTS heartbeat
    safe_stop_seen: bool = False  #: a heartbeat reported SAFE_STOP during the run
    time_split: dict[str, float] = field(default_factory=dict)  #: plant_s (sense + step), bus_s (send + wait)

    def summary(self) -> LoopSummary:
        """JSON-ready loop figures (cycles/s, latency percentiles -- :func:`bus.trace_stats.percentile` --, faults,
        ECU state)."""
        lat = sorted(self.latencies_s)
        return {
            "cycles": self.cycles,
            "elapsed_s": self.elapsed_s,
            "cycles_per_s": self.cycles / self.elapsed_s if self.elapsed_s > 0 else None,
            "latency_s": {"p50": percentile(lat, 0.50), "p99": percentile(lat, 0.99), "max": lat[-1] if lat else None},
            "faults": self.faults.as_dict(),
            "ecu_state": self.ecu_state,
            "ecu_faults": self.ecu_faults,
            "safe_stop_seen": self.safe_stop_seen,
            "next_cycle": self.next_cycle,
            "time_split_s": self.time_split,
            "clean": self.clean,
        }

    @property
    def clean(self) -> bool:
        """Every cycle got its own command from a running ECU, nothing injected, nothing unexpected heard: the
        trials are the fast path's."""
        f = self.faults.as_dict()
        return not (self.safe_stop_seen or any(f[name] for name in DISTURBING_PLANT_FAULTS))


__all__ = ["DISTURBING_PLANT_FAULTS", "LatencySummary", "LoopSummary", "PlantFaults", "PlantOptions", "PlantOutcome"]
