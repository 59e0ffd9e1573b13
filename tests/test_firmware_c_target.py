"""The C firmware cross-built for a Cortex-M4 and run on QEMU's mps2-an386: digest, size, instruction counts.

Needs ``arm-none-eabi-gcc`` (Debian ``gcc-arm-none-eabi libnewlib-arm-none-eabi``) and
``qemu-system-arm``; ``.ci/run`` installs them. Without them these tests skip saying which is missing.
"""

from __future__ import annotations

import re
import subprocess

import pytest

from firmware import build, qemu, vectors
from firmware.header import C_DIR
from firmware_model import perceptron
from firmware_model.sigmoid import LUT_SIZE

ARM_MISSING = build.arm_toolchain_missing()
QEMU_MISSING = qemu.qemu_missing()
needs_arm = pytest.mark.skipif(ARM_MISSING is not None, reason=ARM_MISSING or "")
needs_qemu = pytest.mark.skipif(QEMU_MISSING is not None, reason=QEMU_MISSING or "")


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("ROVER_HIL_CACHE", str(tmp_path_factory.getbasetemp() / "rover-hil-cache"))


def test_firmware_sources_use_no_libc_beyond_stdint_and_string():
    allowed = {"<stdint.h>", "<string.h>", "<stddef.h>", '"rfw.h"', '"rfw_spec.h"', '"rfw_ecu.h"', '"rfw_frames.h"'}
    allowed |= {'"rfw_uds.h"', '"rfw_isotp.h"', '"rfw_security.h"', '"rfw_uds_spec.h"'}
    for src in (*build.FIRMWARE_SOURCES, *build.FIRMWARE_HEADERS):
        includes = set(re.findall(r"#include\s+(\S+)", (C_DIR / src).read_text()))
        assert includes <= allowed, f"{src} includes {includes - allowed}"


@needs_arm
def test_cortex_m4_objects_have_no_globals_no_float_no_heap():
    objs = build.build_arm_objects()
    size = build.arm_size(objs)
    assert size["data"] == 0 and size["bss"] == 0  # every object is the caller's: reentrant
    assert size["text"] > LUT_SIZE * 2  # code + the sigmoid table in flash
    run = subprocess.run([build.ARM_NM, "-u", *map(str, objs)], capture_output=True, text=True, check=True)
    undefined = {ln.split()[-1] for ln in run.stdout.splitlines() if ln.strip() and not ln.endswith(":")}
    run = subprocess.run([build.ARM_NM, "--defined-only", *map(str, objs)], capture_output=True, text=True, check=True)
    undefined -= {ln.split()[-1] for ln in run.stdout.splitlines() if len(ln.split()) == 3}  # each other's
    assert undefined <= {"memcpy", "memset"}, undefined  # no soft-float (__aeabi_f*/d*), no malloc, no printf
    os_ = build.arm_size(build.build_arm_objects("-Os"))
    assert os_["text"] <= size["text"]


@needs_arm
@pytest.mark.parametrize("opt", ["-Os", "-O2"])
def test_cortex_m4_ecu_core_builds_with_no_globals_and_only_memcpy_memset(opt):
    objs = build.build_arm_objects(opt)
    ecu = next(o for o in objs if o.name == "rfw_ecu.o")  # built with -Werror: warning-free
    size = build.arm_size([ecu])
    assert size["data"] == 0 and size["bss"] == 0, size  # the whole ECU state is the caller's rfw_ecu_t
    run = subprocess.run([build.ARM_NM, "-u", str(ecu)], capture_output=True, text=True, check=True)
    undefined = {ln.split()[-1] for ln in run.stdout.splitlines() if ln.strip()}
    # the control step and image check of the other objects, the UDS server's hooks, memcpy/memset: no soft-float,
    # no 64-bit helpers
    others = {"rfw_control_step", "rfw_genome_prepare", "rfw_image_check", "rfw_uds_on_frame", "rfw_uds_poll"}
    assert undefined <= {"memcpy", "memset", *others}, undefined
    defined = build.arm_symbols(ecu)
    for api in ("rfw_ecu_init", "rfw_ecu_on_frame", "rfw_ecu_on_timer", "rfw_ecu_activate_staged", "rfw_e2e_crc"):
        assert api in defined


@needs_qemu
@pytest.mark.parametrize(("opt", "count"), [("-O2", 100_000), ("-Os", 20_000), ("-O0", 5_000)])
def test_emulated_mcu_digest_equals_the_python_model(opt, count):
    seed = 0xC0FFEE
    got = qemu.run_digest(seed, count, opt=opt)
    words, genomes = vectors.vectors(seed, 0, count)
    assert got == {
        "seed": seed,
        "count": count,
        "verify": 0,
        "crc": vectors.digest(perceptron.controller_step_batch(words, genomes)),
    }


@needs_qemu
def test_instructions_per_control_step_are_counted():
    counted = qemu.instruction_counts(count=50)
    step, activate = counted["rfw_control_step"], counted["rfw_slots_activate"]
    assert step["calls"] == 50 and activate["calls"] == 1
    # at least one instruction per multiply-accumulate (2 x 21), and the step has no loop of unknown length
    assert 2 * 21 <= step["min"] <= step["mean"] <= step["max"] < 2000
    assert activate["min"] > 94 * 8  # the bitwise CRC32 alone: at least one instruction per bit of 94 bytes


def test_emulation_reports_what_is_missing(monkeypatch):
    monkeypatch.setattr(qemu.shutil, "which", lambda name: None)
    assert "qemu-system-arm not on PATH" in (qemu.qemu_missing() or "")
    with pytest.raises(build.CBuildError, match="not on PATH"):
        qemu.run_digest(1, 1)


def test_footprint_says_why_when_the_toolchain_is_missing(monkeypatch):
    from firmware import compiled_size

    monkeypatch.setattr(compiled_size, "arm_toolchain_missing", lambda: "arm-none-eabi-gcc not on PATH (Debian: ...)")
    out = compiled_size.compiled_footprint()
    assert out["compiled"] is None and "not on PATH" in str(out["missing"])
    assert out["counted"] == {"flash": 714, "ram": 291}
