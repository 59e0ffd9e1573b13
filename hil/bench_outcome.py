"""One bench run's outcome: trials, loop figures, upload, the ECU's readout, and whether it was clean.

:meth:`BenchOutcome.disturbances` is the one place that says why a completed HIL run is not the fast
path's (``rover hil`` exits 1 on a non-empty list unless ``--allow-faults``; the GA's HIL evaluator
retries such a run): what the plant saw (drops, corruption, missed or stale commands, a cycle jump,
SAFE_STOP, refused heartbeats, sensor frames another node sent), what the ECU counted (E2E errors, stale
cycles, sets answered in SAFE_STOP, frames with its own ids another node sent) and ECUResets / session
changes the bench did not make.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypedDict

from hil.plant_outcome import DISTURBING_PLANT_FAULTS, LoopSummary
from hil.tester import UploadSummary
from plant.evaluate import EvalResult, JsonValue, TrialSpec, run_json


class EcuReadout(TypedDict):
    """What the bench reads from the ECU by UDS after a run."""

    state: str  #: DID 0xF1A1 as a state name
    faults: dict[str, int]  #: DID 0xF1A2, by counter name
    history: dict[str, int]  #: DID 0xF1A4: ECUResets and session changes since power-on


#: ECU fault counters that make a run not clean (a clean run leaves them at 0). Not the watchdog's: once the
#: plant has sent its last set the ECU's watchdog trips by design while the bench reads it; a trip *during*
#: the run is the SAFE_STOP heartbeat the plant saw (``safe_stop_seen``)
DISTURBING_ECU_FAULTS = ("e2e_crc", "e2e_sequence", "stale_cycles")
#: how a disturbing plant counter reads in a disturbance (the others: their name with spaces)
_PLANT_FAULT_LABELS = {
    "command_e2e_errors": "MOTOR_CMD E2E errors",
    "heartbeat_e2e_errors": "ECU heartbeat E2E errors (ECU_STATUS / ECU_FAULTS repeated, out of sequence or corrupt)",
    "foreign_frames": "sensor frames sent by another node",
}


@dataclass
class BenchOutcome:
    """One genome's bench run: the trials, the loop figures, the upload and what the ECU reports after."""

    result: EvalResult  #: one genome row
    loop: LoopSummary  #: the plant's loop figures (cycles/s, latency, plant-side faults)
    upload: UploadSummary
    ecu: EcuReadout
    foreign_uds: dict[str, int]  #: ECUResets / session changes during the plant run, none of them the bench's
    #: sensor sets the ECU answered with neutral words in SAFE_STOP during the run (None: not known). Non-zero:
    #: its watchdog tripped before the plant's last set -- in the last cycles the plant ends before the
    #: SAFE_STOP heartbeat comes, and the trip looks like the expected one after the run
    safe_stop_answers: int | None = 0
    #: frames with the ECU's own ids (MOTOR_CMD, ECU_STATUS, ECU_FAULTS, DIAG_RESP) the ECU heard from another
    #: node during the run (None: not known) -- forged ECU frames, or a second ECU
    ecu_foreign_frames: int | None = 0

    def disturbances(self) -> list[str]:
        """Why this run is not the fast path's (empty: clean): what the plant saw, what the ECU counted, and UDS
        traffic the bench did not send."""
        out = []
        f = self.loop["faults"]
        for name in DISTURBING_PLANT_FAULTS:
            if f.get(name):
                out.append(f"{_PLANT_FAULT_LABELS.get(name, name.replace('_', ' '))} {f[name]}")
        if self.loop.get("safe_stop_seen"):
            out.append("the ECU went to SAFE_STOP")
        if self.safe_stop_answers is None:
            out.append("the ECU's answers in SAFE_STOP could not be read")
        elif self.safe_stop_answers:
            out.append(f"the ECU answered {self.safe_stop_answers} sensor sets in SAFE_STOP (neutral motor words)")
        if self.ecu_foreign_frames is None:
            out.append("the ECU's count of frames with its ids from another node could not be read")
        elif self.ecu_foreign_frames:
            out.append(f"the ECU heard {self.ecu_foreign_frames} frames with its own ids from another node")
        for name in DISTURBING_ECU_FAULTS:
            if self.ecu["faults"].get(name):
                out.append(f"ECU {name.replace('_', ' ')} {self.ecu['faults'][name]}")
        for name, n in self.foreign_uds.items():
            if n:
                out.append(f"{n} {name.replace('_', ' ')} not made by the bench")
        return out

    def to_json(self, spec: TrialSpec, **extra: JsonValue) -> dict[str, JsonValue]:
        """``rover eval``'s JSON of these trials plus ``faults``, ``ecu_state``, ``hil`` and ``upload``."""
        loop = dict(self.loop)
        plant_faults = loop.pop("faults")
        reasons = self.disturbances()
        return run_json(
            self.result,
            spec,
            faults={
                "plant": plant_faults,
                "ecu": self.ecu["faults"],
                "foreign_uds": self.foreign_uds,
                "safe_stop_answers": self.safe_stop_answers,
                "ecu_foreign_frames": self.ecu_foreign_frames,
            },
            ecu_state=self.ecu["state"],
            hil=loop,
            upload=dict(self.upload),
            clean=not reasons,
            disturbances=reasons,
            **extra,
        )


__all__ = ["DISTURBING_ECU_FAULTS", "BenchOutcome", "EcuReadout"]
