"""Sensor set, motor command and status frames: every value survives, and sets are re-assembled under reordering."""

from __future__ import annotations

import random

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bus.e2e import E2EReceiver, E2ESender
from bus.messages import (
    EcuFaults,
    EcuStatus,
    MotorCommand,
    MotorCommandReceiver,
    SensorAssembler,
    decode_status,
    encode_ecu_faults,
    encode_ecu_status,
    encode_motor_command,
    encode_sensor_frames,
    encode_status,
)
from firmware_model.ecu import EcuState
from firmware_model.perceptron import SensorWords
from firmware_model.spec import ADC_MAX, CYCLE_COUNTER_MOD, N_GROUND, N_LATERAL, OUT_MAX

words_st = st.builds(
    SensorWords,
    ground=st.tuples(*[st.integers(0, ADC_MAX)] * N_GROUND),
    lateral=st.tuples(*[st.integers(0, 1)] * N_LATERAL),
    speed=st.integers(0, ADC_MAX),
    wheel=st.integers(0, ADC_MAX),
)
cycle_st = st.integers(0, CYCLE_COUNTER_MOD - 1)


def _words(seed: int) -> SensorWords:
    r = random.Random(seed)
    return SensorWords(
        tuple(r.randrange(ADC_MAX + 1) for _ in range(N_GROUND)),
        tuple(r.randrange(2) for _ in range(N_LATERAL)),
        r.randrange(ADC_MAX + 1),
        r.randrange(ADC_MAX + 1),
    )


@settings(max_examples=300, deadline=None)
@given(cycle_st, words_st)
def test_sensor_set_round_trip(cycle: int, words: SensorWords) -> None:
    frames = encode_sensor_frames(cycle, words, E2ESender())
    assert [f.arbitration_id for f in frames] == [0x100, 0x101, 0x102, 0x103]
    assert all(len(f.data) == 8 and not f.is_extended_id for f in frames)
    asm = SensorAssembler()
    out = [asm.feed(f) for f in frames]
    assert out[:3] == [None, None, None]
    assert out[3] == (cycle, words)


@settings(max_examples=300, deadline=None)
@given(cycle_st, st.integers(0, OUT_MAX), st.integers(0, OUT_MAX))
def test_motor_command_round_trip(cycle: int, speed: int, steer: int) -> None:
    msg = encode_motor_command(cycle, speed, steer, E2ESender())
    assert MotorCommandReceiver().feed(msg) == MotorCommand(cycle, speed, steer)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(list(EcuState)), st.integers(0, 2**32 - 1), cycle_st, st.tuples(*[st.integers(0, 255)] * 3))
def test_status_round_trip(state: EcuState, crc: int, last: int, faults: tuple[int, int, int]) -> None:
    rx = E2EReceiver()
    status, fault_frame = encode_status(state, crc, EcuFaults(*faults), E2ESender(), last_cycle=last)
    assert decode_status(status, rx) == EcuStatus(int(state), crc, last)
    assert decode_status(fault_frame, rx) == EcuFaults(*faults)


def test_status_and_faults_frames_have_their_own_counters() -> None:
    tx, rx = E2ESender(), E2EReceiver()
    for i in range(20):  # status ten times as often as faults, as the ECU sends them
        assert decode_status(encode_ecu_status(EcuState.READY, 7, tx, last_cycle=i), rx) == EcuStatus(2, 7, i)
        if i % 10 == 0:
            assert decode_status(encode_ecu_faults(EcuFaults(i, 0, 1), tx), rx) == EcuFaults(i, 0, 1)
    assert rx.counters["ECU_STATUS"]["ok"] == 20 and rx.counters["ECU_FAULTS"]["lost"] == 0


def test_fault_counters_saturate_at_8_bits() -> None:
    _, f = encode_status(EcuState.RUNNING, 0, EcuFaults(300, -2, 255), E2ESender())
    assert decode_status(f, E2EReceiver()) == EcuFaults(255, 0, 255)


def test_out_of_range_words_are_refused() -> None:
    with pytest.raises(ValueError, match="Speed"):
        encode_motor_command(1, OUT_MAX + 1, 0, E2ESender())
    w = _words(1)
    with pytest.raises(ValueError, match="Ground0"):
        encode_sensor_frames(1, w._replace(ground=(ADC_MAX + 1, *w.ground[1:])), E2ESender())
    with pytest.raises(ValueError, match="12 ground"):
        encode_sensor_frames(1, w._replace(ground=w.ground[:4]), E2ESender())


def _stream(cycles: range) -> tuple[list[list[can.Message]], dict[int, SensorWords]]:
    tx = E2ESender()
    per_cycle, truth = [], {}
    for c in cycles:
        w = _words(c)
        truth[c % CYCLE_COUNTER_MOD] = w
        per_cycle.append(encode_sensor_frames(c, w, tx))
    return per_cycle, truth


def _feed_all(frames: list[can.Message], asm: SensorAssembler | None = None) -> list[tuple[int, SensorWords]]:
    asm = asm or SensorAssembler()
    return [r for f in frames if (r := asm.feed(f)) is not None]


@pytest.mark.parametrize("seed", range(5))
def test_reordering_within_a_cycle(seed: int) -> None:
    per_cycle, truth = _stream(range(100))
    rng = random.Random(seed)
    frames = []
    for fs in per_cycle:
        fs = list(fs)
        rng.shuffle(fs)
        frames += fs
    got = _feed_all(frames)
    assert [c for c, _ in got] == list(range(100))
    assert all(truth[c] == w for c, w in got)


def test_interleaved_cycles_across_messages() -> None:
    """Each message's own stream stays in order (E2E would reject it otherwise), the messages are skewed."""
    per_cycle, truth = _stream(range(200))
    skew = {0x100: 0, 0x101: 3, 0x102: 5, 0x103: 7}  # message k is delayed by skew[k] cycles
    events = [(c + skew[f.arbitration_id], i, f) for c, fs in enumerate(per_cycle) for i, f in enumerate(fs)]
    frames = [f for _, _, f in sorted(events, key=lambda e: (e[0], e[1]))]
    asm = SensorAssembler()
    got = _feed_all(frames, asm)
    assert sorted(c for c, _ in got) == list(range(200))
    assert all(truth[c] == w for c, w in got)
    assert asm.counters["ok"] == 800 and asm.counters["incomplete_sets"] == 0


def test_drops_lose_only_their_cycle() -> None:
    per_cycle, truth = _stream(range(60))
    dropped = {(5, 0), (17, 3), (30, 1), (31, 2), (44, 3)}  # (cycle, frame index)
    frames = [f for c, fs in enumerate(per_cycle) for i, f in enumerate(fs) if (c, i) not in dropped]
    asm = SensorAssembler()
    got = _feed_all(frames, asm)
    assert [c for c, _ in got] == [c for c in range(60) if c not in {5, 17, 30, 31, 44}]
    assert all(truth[c] == w for c, w in got)
    assert asm.counters["lost"] == 5  # each drop shows as one lost frame on the next frame of that message


def test_corrupted_and_repeated_frames_are_never_used() -> None:
    per_cycle, truth = _stream(range(20))
    frames = []
    for c, fs in enumerate(per_cycle):
        for i, f in enumerate(fs):
            if c == 7 and i == 1:
                bad = can.Message(arbitration_id=f.arbitration_id, is_extended_id=False, data=bytearray(f.data))
                bad.data[4] ^= 0x10
                frames.append(bad)  # corrupted copy first: rejected ...
            frames.append(f)  # ... the genuine frame is then accepted
            if c == 9 and i == 3:
                frames.append(f)  # duplicate body frame
    asm = SensorAssembler()
    got = _feed_all(frames, asm)
    assert [c for c, _ in got] == list(range(20))
    assert all(truth[c] == w for c, w in got)
    assert asm.counters["wrong_crc"] == 1 and asm.counters["repeated"] == 1


def test_corrupted_frame_without_genuine_copy_loses_the_cycle() -> None:
    per_cycle, _ = _stream(range(10))
    frames = [f for fs in per_cycle for f in fs]
    frames[4 * 3 + 2].data[5] ^= 0x01  # cycle 3, ground C
    got = _feed_all(frames)
    assert [c for c, _ in got] == [0, 1, 2, 4, 5, 6, 7, 8, 9]


def test_cycle_counter_wraps() -> None:
    per_cycle, truth = _stream(range(CYCLE_COUNTER_MOD - 20, CYCLE_COUNTER_MOD + 20))
    got = _feed_all([f for fs in per_cycle for f in fs])
    assert [c for c, _ in got] == [c % CYCLE_COUNTER_MOD for c in range(CYCLE_COUNTER_MOD - 20, CYCLE_COUNTER_MOD + 20)]
    assert all(truth[c] == w for c, w in got)


def test_other_ids_are_ignored() -> None:
    asm = SensorAssembler()
    tx = E2ESender()
    assert asm.feed(encode_motor_command(1, 2, 3, tx)) is None
    assert asm.feed(can.Message(arbitration_id=0x100, is_extended_id=True, data=bytes(8))) is None
    assert asm.counters["ok"] == 0 and asm.counters["wrong_crc"] == 0
    assert MotorCommandReceiver().feed(encode_sensor_frames(1, _words(0), tx)[0]) is None


def test_determinism_same_cycles_same_payloads() -> None:
    a, _ = _stream(range(30))
    b, _ = _stream(range(30))
    assert [bytes(f.data) for fs in a for f in fs] == [bytes(f.data) for fs in b for f in fs]
