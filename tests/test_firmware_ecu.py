"""ECU core: states, watchdog, cycle-counter checks, genome slots, fault counters."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model import genome, spec
from firmware_model.ecu import Ecu, EcuState, Flash
from firmware_model.perceptron import SensorWords, controller_step

WORDS = SensorWords((1500,) * 12, (0, 1, 0, 0, 1, 0), 3000, 2048)


def _image(seed: int = 3) -> bytes:
    return genome.pack(genome.quantize(genome.random_genes(np.random.default_rng(seed))))


def _ready_ecu(**kw) -> Ecu:
    ecu = Ecu(**kw)
    ecu.stage(_image())
    ecu.activate_staged()
    return ecu


def test_boot_without_and_with_genome():
    ecu = Ecu()
    assert ecu.state is EcuState.WAIT_GENOME and ecu.active_crc is None
    assert ecu.step(0, WORDS) is None and ecu.faults.no_genome == 1
    img = _image()
    flashed = Ecu(flash=Flash(active_image=img))
    assert flashed.state is EcuState.READY and flashed.active_crc == genome.image_crc(img)
    corrupt = Ecu(flash=Flash(active_image=img[:-1] + b"\0"))
    assert corrupt.state is EcuState.WAIT_GENOME


def test_step_runs_the_firmware_controller():
    ecu = _ready_ecu()
    assert ecu.state is EcuState.READY
    out = ecu.step(0, WORDS)
    assert ecu.state is EcuState.RUNNING
    assert out == controller_step(WORDS, genome.unpack(_image()))


def test_stale_and_repeated_cycles_are_discarded_and_counted():
    ecu = _ready_ecu()
    assert ecu.step(10, WORDS) is not None
    assert ecu.step(10, WORDS) is None  # repeated
    assert ecu.step(9, WORDS) is None  # old
    assert ecu.faults.stale_cycles == 2
    assert ecu.step(11, WORDS) is not None
    # wrap-around: 65535 -> 0 is ahead
    ecu2 = _ready_ecu()
    assert ecu2.step(spec.CYCLE_COUNTER_MOD - 1, WORDS) is not None
    assert ecu2.step(0, WORDS) is not None and ecu2.faults.stale_cycles == 0


def test_watchdog_by_ticks_goes_to_safe_stop_with_neutral_words():
    ecu = _ready_ecu()
    ecu.step(0, WORDS)
    ecu.tick()
    ecu.tick()
    assert ecu.state is EcuState.RUNNING  # 2 < K = 3
    ecu.step(1, WORDS)  # a valid set resets the watchdog
    for _ in range(spec.WATCHDOG_CYCLES):
        ecu.tick()
    assert ecu.state is EcuState.SAFE_STOP and ecu.faults.watchdog_trips == 1
    assert ecu.step(2, WORDS) == spec.MOTOR_SAFE
    assert ecu.state is EcuState.SAFE_STOP  # latched


def test_watchdog_by_counter_gap():
    ecu = _ready_ecu()
    ecu.step(0, WORDS)
    assert ecu.step(3, WORDS) != spec.MOTOR_SAFE  # 2 missed < 3
    assert ecu.faults.missed_cycles == 2 and ecu.state is EcuState.RUNNING
    assert ecu.step(7, WORDS) == spec.MOTOR_SAFE  # 3 missed -> trip
    assert ecu.state is EcuState.SAFE_STOP and ecu.faults.missed_cycles == 5


def test_failed_verification_keeps_active_slot():
    ecu = _ready_ecu()
    crc = ecu.active_crc
    bad = bytearray(_image(seed=9))
    bad[20] ^= 0xFF
    ecu.clear_staged()
    ecu.stage(bytes(bad))
    with pytest.raises(genome.CrcMismatchError):
        ecu.activate_staged()
    assert ecu.active_crc == crc and ecu.faults.verify_failures == 1
    ecu.clear_staged()
    ecu.stage(_image(seed=9)[:50])
    with pytest.raises(genome.ImageLengthError):
        ecu.activate_staged()
    assert ecu.active_crc == crc


def test_staged_blocks_and_reset_keeps_flash():
    ecu = Ecu()
    img = _image(seed=4)
    ecu.stage(img[:40], 0)
    ecu.stage(img[40:], 40)
    with pytest.raises(ValueError):
        ecu.stage(b"x", 200)
    ecu.activate_staged()
    ecu.step(0, WORDS)
    ecu.faults.bump("stale_cycles", 300)
    assert ecu.faults.stale_cycles == 255  # saturates at 8 bits
    ecu.stage(b"partial")
    ecu.reset()
    assert ecu.state is EcuState.READY and ecu.active_crc == genome.image_crc(img)
    assert ecu.faults.stale_cycles == 0 and bytes(ecu.ram.staged) == b""
    assert len(ecu.faults.as_bytes()) == 7


def test_activation_leaves_safe_stop():
    ecu = _ready_ecu()
    ecu.step(0, WORDS)
    ecu.tick(5)
    assert ecu.state is EcuState.SAFE_STOP
    ecu.stage(_image(seed=5))
    ecu.activate_staged()
    assert ecu.state is EcuState.READY
    assert ecu.step(0, WORDS) is not None  # counter history cleared with the new genome
