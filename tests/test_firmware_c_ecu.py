"""The C ECU core (firmware/c/rfw_ecu.c) against the Python ECU: the same events at the same times -> the same frames.

The reference is :class:`firmware_model.ecu.Ecu` inside a :class:`hil.ecu_node.EcuNode` on a python-can
``virtual`` bus, driven directly through ``EcuNode.on_frame`` / ``timer_step`` with an injected integer
microsecond clock (the node's periods in microseconds too, so both sides compute with integers); a second
virtual bus on the same channel hears what the node sends. The C ECU runs each sequence in one C loop
(:meth:`firmware.host_ecu.CEcu.run`). Per event: the same result (timer: next due time; stage; activation
verify code), state, last cycle and fault counters; per sequence: the same frames, in order, caused by the
same events, and the same node counters. Sequences: sensor sets from a real plant-side ``E2ESender`` with
repeats, drops, reordering, gaps, stale and jumping cycle counters, bad CRCs, alive-counter jumps, wrong
lengths, extended / remote / error frames, forged ECU frames, watchdog trips, resets, downloads of good and
bad images, timer passes, clocks that wrap (uint32 us) and other watchdog / heartbeat periods.
"""

from __future__ import annotations

import os
import random

import can
import pytest
from ecu_reference import (
    FAULT_FIELDS,
    FRAME,
    IMAGE_POOL,
    Sequence,
    check_chunk,
    check_sequences,
    corrupt,
    run_python,
    words,
)

from bus.messages import ASSEMBLY_WINDOW_FRAMES, encode_sensor_frames
from firmware.build import CBuildError, host_compiler
from firmware_model import genome

pytestmark = pytest.mark.skipif(host_compiler() is None, reason="no host C compiler")
#: 4 x 25,000 = 10^5 sequences in total
N_PER_CHUNK = 25_000


@pytest.fixture(scope="module")
def cecu_cls(tmp_path_factory):
    from firmware.build import build_host_library
    from firmware.host import CFirmware
    from firmware.host_ecu import CEcu

    try:
        fw = CFirmware(build_host_library(tmp_path_factory.mktemp("cbuild")))
    except CBuildError as exc:  # pragma: no cover - a broken compiler
        pytest.skip(str(exc))
    return lambda *a, **k: CEcu(*a, firmware=fw, **k)


@pytest.fixture(scope="module")
def buses():
    channel = f"ecu-diff-{os.getpid()}"
    node_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    tap = can.Bus(interface="virtual", channel=channel)
    yield node_bus, tap
    node_bus.shutdown()
    tap.shutdown()


@pytest.mark.parametrize("chunk", range(4))
def test_c_ecu_equals_python_ecu_over_random_sequences(chunk, buses, cecu_cls):
    totals = check_chunk(range(chunk * N_PER_CHUNK, (chunk + 1) * N_PER_CHUNK), buses, cecu_cls)
    # the sequences reach what they are meant to: motor commands, heartbeats and watchdog trips
    assert totals["commands"] > N_PER_CHUNK // 4 and totals["trips"] > N_PER_CHUNK // 100, totals


@pytest.mark.parametrize("late_by", [29, 30, 31, 32])
def test_assembly_window_boundary(late_by, buses, cecu_cls):
    """A ground frame delivered after ``late_by`` later sensor frames: its set completes only inside the window
    (frames of one set within ASSEMBLY_WINDOW_FRAMES = 32 accepted frames of each other)."""
    rng = random.Random(late_by)
    seq = Sequence(rng)
    seq.flash, seq.periods, seq.watchdog, seq.t = IMAGE_POOL[0], (10**9, 10**9, 10**9), 1, 0
    first = encode_sensor_frames(seq.cycle, words(rng), seq.sender)
    held = first[0]
    for msg in first[1:]:
        seq.add(FRAME, msg.arbitration_id, bytes(msg.data))
    n_later = -(-(late_by - 2) // 4)  # cycles encoded = cycles sent (an encoded frame uses an alive counter)
    later = [encode_sensor_frames(seq.cycle + k, words(rng), seq.sender) for k in range(1, n_later + 1)]
    for msg in [m for frames in later for m in frames][: late_by - 2]:
        seq.add(FRAME, msg.arbitration_id, bytes(msg.data))
    seq.add(FRAME, held.arbitration_id, seq.reprotect(held.arbitration_id, bytes(held.data)))
    py_events, _, _ = run_python(seq, buses)
    # B of the first set is frame 1, its A frame late_by + 2: the set completes while late_by + 1 < 32, and as
    # the later sets were answered first, the ECU counts it stale
    stale = py_events[-1][3][FAULT_FIELDS.index("stale_cycles")]
    assert stale == (1 if late_by + 1 < ASSEMBLY_WINDOW_FRAMES else 0), late_by
    check_sequences(range(1), [seq], buses, cecu_cls)


_UBSAN_RUN = """
import sys
from pathlib import Path
import can
sys.path.insert(0, sys.argv[2])
import ecu_reference as t
from firmware.host import CFirmware
from firmware.host_ecu import CEcu
fw = CFirmware(Path(sys.argv[1]))
buses = [can.Bus(interface="virtual", channel="ubsan", receive_own_messages=False),
         can.Bus(interface="virtual", channel="ubsan")]
print(t.check_chunk(range(10**6, 10**6 + 2000), buses, lambda *a, **k: CEcu(*a, firmware=fw, **k)))
for b in buses:
    b.shutdown()
print("clean")
"""


def test_c_ecu_has_no_undefined_behaviour_under_ubsan(tmp_path):
    """2,000 more sequences against the C ECU built with -fsanitize=undefined (overflow, shifts, bounds abort)."""
    import subprocess
    import sys
    from pathlib import Path

    from firmware.build import UBSAN_FLAGS, build_host_library

    try:
        lib = build_host_library(tmp_path, UBSAN_FLAGS)
    except CBuildError as exc:
        pytest.skip(f"no UBSan runtime for the host compiler: {exc}")
    here = str(Path(__file__).resolve().parent)
    run = subprocess.run(
        [sys.executable, "-c", _UBSAN_RUN, str(lib), here], capture_output=True, text=True, timeout=600, check=False
    )
    assert run.returncode == 0 and run.stdout.strip().endswith("clean"), run.stderr[-2000:]
    assert "runtime error" not in run.stderr


def test_flash_image_boot_and_dirty_flag(cecu_cls):
    """What the board persists: a valid image boots READY untouched; an invalid one is erased (flash_dirty, so the
    board writes the erased flash back); an activation writes the new image (flash_dirty, its CRC reported)."""
    good, other = IMAGE_POOL[1], IMAGE_POOL[2]
    ecu = cecu_cls(good)
    snap = ecu.snapshot()
    assert (snap["state"], snap["has_image"], snap["flash_dirty"], snap["crc"]) == (2, 1, 0, genome.image_crc(good))
    bad = cecu_cls(corrupt(random.Random(3), good)[:98].ljust(98, b"\0"))
    snap = bad.snapshot()
    assert (snap["state"], snap["has_image"], snap["flash_dirty"], snap["crc"]) == (1, 0, 1, 0)
    assert ecu.stage(other[:50]) == 0 and ecu.stage(other[60:], 60) == -1  # past the written data
    assert ecu.stage(other[50:], 50) == 0 and ecu.activate_staged() == 0
    snap = ecu.snapshot()
    assert (snap["state"], snap["flash_dirty"], snap["crc"], snap["staged_len"]) == (2, 1, genome.image_crc(other), 0)
    assert ecu.stage(other[:90]) == 0 and ecu.activate_staged() == 1  # length: refused, the active slot kept
    assert ecu.snapshot()["crc"] == genome.image_crc(other)
    assert ecu.snapshot()["faults"][FAULT_FIELDS.index("verify_failures")] == 1


def test_e2e_crc_is_the_autosar_profile1_crc(cecu_cls):
    """rfw_e2e_crc against the autosar-e2e package (Profile 1, Data ID mode BOTH) on random payloads and ids."""
    from e2e import p01

    ecu = cecu_cls(None)
    rng = random.Random(7)
    for _ in range(3000):
        data, data_id = bytearray(rng.getrandbits(8) for _ in range(8)), rng.getrandbits(16)
        p01.e2e_p01_protect(data, data_id, data_id_mode=p01.E2E_P01_DATAID_BOTH, increment_counter=False)
        assert ecu.e2e_crc(bytes(data), data_id) == data[0]
