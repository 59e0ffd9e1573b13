"""The ECU core: state machine, watchdog, cycle-counter checks, genome slots and fault counters.

No bus here (``bus/`` and the UDS server wire it); time is injected in cycles,
never read from a clock. States and transitions::

    BOOT --boot()--> READY        (flash holds a valid genome)
    BOOT --boot()--> WAIT_GENOME  (flash empty or invalid)
    WAIT_GENOME --activate()--> READY
    READY --first valid sensor set--> RUNNING
    RUNNING --K cycles without a valid sensor set (watchdog)--> SAFE_STOP
    SAFE_STOP --activate() or reset()--> READY / BOOT
    any --reset()--> BOOT -> boot()  (RAM state cleared, flash kept)

Watchdog: ``WATCHDOG_CYCLES`` = K (default 3). It counts cycles without a
valid sensor set two ways: ``tick()`` (one cycle period of the runner's clock
passed) and gaps in the cycle counter of arriving sets (k jumps by more than
K). Either reaching K while RUNNING trips it: SAFE_STOP, the safe motor words
(``MOTOR_SAFE``: no drive, straight wheels) for every later set.

Cycle counters are 16 bit and wrap; a set whose counter is not ahead of the
last accepted one (modular, half range) is repeated or stale: discarded and
counted, never answered. The plant's counter runs on across trials.

Genome slots: ``active`` (the "flash": survives :meth:`Ecu.reset`) and
``staged`` (the download buffer). :meth:`Ecu.activate_staged` verifies the
staged image (length, magic, version, CRC32, gene ranges) and only then makes
it active; a failed verification leaves the active slot exactly as it was.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, fields
from enum import IntEnum

from firmware_model import genome as genome_image
from firmware_model.control import ControlStep, PythonControlStep
from firmware_model.perceptron import SensorWords, threshold_counts
from firmware_model.spec import (
    CYCLE_COUNTER_MOD,
    MOTOR_SAFE,
    THRESHOLD_GENE,
    WATCHDOG_CYCLES,
)


class EcuState(IntEnum):
    """ECU states; the numeric values are what the status heartbeat and DID 0xF1A1 carry."""

    BOOT = 0
    WAIT_GENOME = 1
    READY = 2
    RUNNING = 3
    SAFE_STOP = 4

    @classmethod
    def name_of(cls, value: int) -> str:
        """The state's name, or ``"state N"`` for a value no state has (e.g. from a foreign ECU)."""
        try:
            return cls(value).name
        except ValueError:
            return f"state {value}"


def counters_text(counts: Mapping[str, int], skip: Collection[str] = ()) -> str:
    """The one text form of a set of counters in user output: ``name=N`` of those that are not zero (in the
    given order, ``skip`` left out), or ``none`` -- never a Python dict."""
    return " ".join(f"{k}={v}" for k, v in counts.items() if v and k not in skip) or "none"


FAULT_COUNTER_MAX = 0xFF  #: fault counters saturate at 8 bits (as they go out on the bus and DID 0xF1A2)


@dataclass
class FaultCounters:
    """Saturating 8-bit fault counters, in DID 0xF1A2 byte order."""

    e2e_crc: int = 0  #: frames with a wrong CRC (counted by the bus receiver)
    e2e_sequence: int = 0  #: frames with a repeated / wrong / jumped alive counter
    stale_cycles: int = 0  #: sensor sets with a repeated or old cycle counter
    missed_cycles: int = 0  #: cycles for which no valid sensor set arrived
    watchdog_trips: int = 0  #: RUNNING -> SAFE_STOP transitions
    verify_failures: int = 0  #: staged images refused by verification
    no_genome: int = 0  #: sensor sets received without an active genome

    def bump(self, name: str, n: int = 1) -> None:
        """Saturating add (C: ``c = (c + n > 255) ? 255 : c + n``)."""
        setattr(self, name, min(FAULT_COUNTER_MAX, getattr(self, name) + n))

    def as_bytes(self) -> bytes:
        """DID 0xF1A2 payload: one byte per counter, field order."""
        return bytes(getattr(self, f.name) for f in fields(self))

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_bytes(cls, payload: bytes) -> FaultCounters:
        """The counters of a DID 0xF1A2 payload (:meth:`as_bytes`); ValueError for a wrong length."""
        names = [f.name for f in fields(cls)]
        if len(payload) != len(names):
            raise ValueError(f"fault counters: {len(payload)} bytes, expected {len(names)}")
        return cls(**dict(zip(names, payload, strict=True)))


@dataclass
class Flash:
    """Non-volatile memory: the active genome image. Survives ECU resets."""

    active_image: bytes | None = None


@dataclass
class EcuRam:
    """The ECU's RAM variables; ``C_TYPES`` gives their C layout for the footprint."""

    state: EcuState = EcuState.BOOT
    last_cycle: int = -1  #: last accepted cycle counter, -1 = none yet
    idle_cycles: int = 0  #: watchdog: cycles since the last valid sensor set
    genome_q14: tuple[int, ...] = ()  #: active genome copied to RAM at activation
    thr_counts: int = 0  #: threshold gene as an ADC count, computed at activation
    staged: bytearray = field(default_factory=bytearray)  #: download buffer
    faults: FaultCounters = field(default_factory=FaultCounters)


#: C layout of :class:`EcuRam` (name -> (C type, element count, bytes per element)).
RAM_C_LAYOUT: dict[str, tuple[str, int, int]] = {
    "state": ("uint8_t", 1, 1),
    "last_cycle": ("int32_t", 1, 4),
    "idle_cycles": ("uint8_t", 1, 1),
    "genome_q14": ("int16_t", genome_image.N_GENES, 2),
    "thr_counts": ("uint16_t", 1, 2),
    "staged": ("uint8_t", genome_image.IMAGE_SIZE, 1),
    "faults": ("uint8_t", len(fields(FaultCounters)), 1),
}


class Ecu:
    """The controller ECU; :meth:`step` is the per-cycle entry point."""

    def __init__(
        self, flash: Flash | None = None, watchdog_cycles: int = WATCHDOG_CYCLES, control: ControlStep | None = None
    ) -> None:
        if watchdog_cycles < 1:
            raise ValueError("watchdog_cycles must be >= 1")
        #: the per-cycle control step (Python model by default, or the C firmware: firmware_model.control)
        self.control: ControlStep = control if control is not None else PythonControlStep()
        self.flash = flash if flash is not None else Flash()
        self.watchdog_cycles = watchdog_cycles
        self.ram = EcuRam()
        self.boot()

    # --- lifecycle --------------------------------------------------------------
    @property
    def state(self) -> EcuState:
        return self.ram.state

    @property
    def faults(self) -> FaultCounters:
        return self.ram.faults

    def boot(self) -> None:
        """BOOT -> READY if flash holds a valid genome, else WAIT_GENOME."""
        self.ram.state = EcuState.BOOT
        image = self.flash.active_image
        if image is not None:
            try:
                self._load_active(image)
            except genome_image.GenomeError:
                self.flash.active_image = None
        self.ram.state = EcuState.READY if self.flash.active_image is not None else EcuState.WAIT_GENOME

    def reset(self) -> None:
        """Hard reset: RAM state (counters, staging, session) cleared, flash kept, boot again."""
        self.ram = EcuRam()
        self.boot()

    # --- genome slots ------------------------------------------------------------
    @property
    def active_crc(self) -> int | None:
        """CRC32 of the active image (DID 0xF1A0), None when there is none."""
        img = self.flash.active_image
        return genome_image.image_crc(img) if img is not None else None

    def stage(self, data: bytes, offset: int = 0) -> None:
        """Write ``data`` into the staging buffer at ``offset`` (a TransferData block)."""
        buf = self.ram.staged
        if offset > len(buf):
            raise ValueError("staging write past the end of the written data")
        buf[offset : offset + len(data)] = data

    def clear_staged(self) -> None:
        """Discard the staging buffer (abandoned or refused download)."""
        self.ram.staged = bytearray()

    def activate_staged(self) -> None:
        """Verify the staged image and make it active; on any error the active slot is untouched.

        Raises a :class:`firmware_model.genome.GenomeError` subclass on a bad image.
        """
        image = bytes(self.ram.staged)
        try:
            genome_image.unpack(image)
        except genome_image.GenomeError:
            self.ram.faults.bump("verify_failures")
            raise
        self._load_active(image)
        self.flash.active_image = image
        self.ram.staged = bytearray()
        self.ram.state = EcuState.READY
        self.ram.last_cycle = -1
        self.ram.idle_cycles = 0

    def _load_active(self, image: bytes) -> None:
        genes = genome_image.unpack(image)
        self.ram.genome_q14 = tuple(int(g) for g in genes)
        self.ram.thr_counts = threshold_counts(self.ram.genome_q14[THRESHOLD_GENE])
        self.control.activate(self.ram.genome_q14)

    # --- the cycle ---------------------------------------------------------------
    def tick(self, cycles: int = 1) -> None:
        """``cycles`` cycle periods passed on the runner's clock (the watchdog's time base)."""
        self.ram.idle_cycles = min(0xFF, self.ram.idle_cycles + cycles)
        self._check_watchdog()

    def _check_watchdog(self) -> None:
        if self.ram.state is EcuState.RUNNING and self.ram.idle_cycles >= self.watchdog_cycles:
            self.ram.state = EcuState.SAFE_STOP
            self.ram.faults.bump("watchdog_trips")

    def step(self, cycle: int, words: SensorWords) -> tuple[int, int] | None:
        """One complete, E2E-valid sensor set for ``cycle`` -> motor words, or None if discarded.

        Discarded (no answer): repeated/stale cycle counters, and sets arriving while
        no genome is active. SAFE_STOP answers neutral motor words.
        """
        ram = self.ram
        cycle %= CYCLE_COUNTER_MOD
        if ram.last_cycle >= 0:
            ahead = (cycle - ram.last_cycle) % CYCLE_COUNTER_MOD
            if ahead == 0 or ahead >= CYCLE_COUNTER_MOD // 2:
                ram.faults.bump("stale_cycles")
                return None
            missed = ahead - 1
            if missed:
                ram.faults.bump("missed_cycles", missed)
                # ticks and the counter gap measure the same idle time: the larger one, never their sum
                # (a sum tripped the watchdog on a single lost set under real-time pacing)
                ram.idle_cycles = min(0xFF, max(ram.idle_cycles, missed))
                self._check_watchdog()
        if ram.state in (EcuState.WAIT_GENOME, EcuState.BOOT):
            ram.faults.bump("no_genome")
            return None
        ram.last_cycle = cycle
        ram.idle_cycles = 0
        if ram.state is EcuState.SAFE_STOP:
            return MOTOR_SAFE
        ram.state = EcuState.RUNNING
        return self.control.step(words)

    def count_e2e_failure(self, kind: str) -> None:
        """Count a frame the bus receiver refused: ``kind`` is ``"crc"`` or ``"sequence"``."""
        self.ram.faults.bump("e2e_crc" if kind == "crc" else "e2e_sequence")
