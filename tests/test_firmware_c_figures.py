"""The whole C ECU's figures: compiled size against the budgets (``rover firmware info``), and the figures image
on QEMU (``rover firmware emulate --ecu``): stack high-water mark, instructions per cycle and per UDS download,
every frame equal to the host build's.

Needs ``arm-none-eabi-gcc`` and ``qemu-system-arm`` (Debian ``gcc-arm-none-eabi libnewlib-arm-none-eabi
qemu-system-arm``); without them those tests skip saying which is missing. One image build serves the module.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from firmware import build, figures, figures_script, qemu
from firmware.build import host_compiler

ARM_MISSING = build.arm_toolchain_missing()
QEMU_MISSING = qemu.qemu_missing()
needs_arm = pytest.mark.skipif(ARM_MISSING is not None, reason=ARM_MISSING or "")
needs_qemu = pytest.mark.skipif(QEMU_MISSING is not None, reason=QEMU_MISSING or "")
needs_cc = pytest.mark.skipif(host_compiler() is None, reason="no host C compiler (cc/gcc or $CC) on PATH")
CYCLES = 2  #: what firmware.figures.measure_stack runs too: one image for the module and the CLI


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("rover-hil-cache")
    old = os.environ.get("ROVER_HIL_CACHE")
    os.environ["ROVER_HIL_CACHE"] = str(path)
    yield path
    if old is None:
        del os.environ["ROVER_HIL_CACHE"]
    else:
        os.environ["ROVER_HIL_CACHE"] = old


def _rover(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ga_host.cli.main", *args], capture_output=True, text=True)


@needs_cc
def test_the_scripted_download_is_accepted_and_the_genome_drives_the_cycles(cache):
    script = figures_script.make_script(3)
    frames = figures_script.run_on_host(script)
    diag = [d for i, d in frames if i == 0x7E8]
    assert diag[2][:3] == bytes.fromhex("026702")  # the key for the provisioned DRBG's first seed is accepted
    assert bytes.fromhex("047101ff01") in {d[:5] for d in diag}  # RoutineControl: the downloaded genome is active
    words = figures_script.motor_words(frames)
    assert [w[0] for w in words] == [1, 2, 3] and len({w[1:] for w in words}) > 1
    # the ECU core alone (host_ecu), booted with the downloaded genome, commands the same motor words
    assert figures_script.motor_words(figures_script.run_cycles_on_host_core(script)) == words


def test_isotp_frames_of_a_tester():
    assert figures_script.isotp_frames(b"\x10\x02") == [bytes.fromhex("021002cccccccccc")]
    frames = figures_script.isotp_frames(bytes(range(20)))
    assert frames[0] == bytes.fromhex("1014000102030405") and [f[0] for f in frames[1:]] == [0x21, 0x22]
    assert frames[-1] == bytes([0x22, 13, 14, 15, 16, 17, 18, 19])


@pytest.fixture(scope="module")
def measured(cache):
    return figures.measure(CYCLES)


@needs_qemu
def test_whole_ecu_on_qemu_equals_the_host_build(measured):
    assert measured["equal_to_host"] and measured["motor_equal_to_host"] and measured["motor_equal_to_host_core"]
    assert measured["download_requests"] == 10  # session, seed, key, RequestDownload, 4 x TransferData, exit, activate
    assert len(measured["motor_words"]) == CYCLES and measured["frames_sent"] > CYCLES


@needs_qemu
def test_stack_high_water_mark_is_measured(measured):
    stack = measured["stack"]
    # the ECU's calls use some stack (the control step keeps 20 int32 inputs there), far below the 64 KiB RAM
    assert 80 < stack["ecu_stack_bytes"] < stack["stack_used_bytes"] < 16 * 1024


@needs_qemu
def test_instructions_per_cycle_and_per_download(measured):
    cyc, dl = measured["instructions_per_cycle"], measured["instructions_per_download"]
    step = qemu.instruction_counts(count=5)["rfw_control_step"]
    # one control step per cycle, as counted alone (its few data-dependent branches differ with the inputs)
    assert abs(cyc["control"]["mean"] - step["mean"]) <= 0.05 * step["mean"]
    assert cyc["e2e"]["min"] > 5 * 8  # 4 frames checked, 1 sent: at least a step per CRC bit
    for part in ("receive", "timer", "send"):
        assert cyc[part]["min"] > 0
    assert cyc["total"]["min"] > cyc["control"]["max"] + cyc["e2e"]["max"]
    assert dl["total"] == dl["receive"] + dl["timer"] + dl["send"] > cyc["total"]["max"]


@needs_arm
def test_whole_ecu_sizes_against_the_budgets(cache):
    from firmware import compiled_size

    c = compiled_size.compiled_footprint(with_stack=False)
    assert c["target"]["cpu"] == "cortex-m4" and "-mcpu=cortex-m4" in c["target"]["flags"]
    first = subprocess.run([build.ARM_GCC, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    assert c["compiler"] == first
    objs = build.build_arm_objects("-Os")
    assert {o.name for o in objs} == {s.replace(".c", ".o") for s in build.FIRMWARE_SOURCES}  # the whole ECU
    structs = c["ram_structs"]
    from firmware.host_ecu import CEcu

    # the ARM layout (4-byte pointers) is no bigger than the host's, and holds the flash copy and out-queue
    assert 2 * 98 < structs["rfw_ecu_t"] <= CEcu().lib.rfw_host_ecu_size() and structs["rfw_uds_t"] > 256
    for opt in ("-Os", "-O2"):
        size, b = c["compiled"][opt], c["budgets"][opt]
        assert b["flash"]["used"] == size["text"] + size["data"] and b["flash"]["budget"] == 16 * 1024
        assert b["ram"]["used"] == size["data"] + size["bss"] + sum(structs.values()) and b["ram"]["budget"] == 4096
        assert b["flash"]["verdict"] == ("pass" if b["flash"]["used"] <= 16 * 1024 else "over")


@needs_qemu
def test_cli_info_and_emulate_ecu(cache, measured):
    r = _rover("firmware", "info", "--json")
    assert r.returncode == 0, r.stderr
    c = json.loads(r.stdout)["c_firmware"]
    assert c["budgets"]["-O2"]["flash"]["verdict"] in ("pass", "over")
    assert c["stack"]["-O2"] == measured["stack"]  # the same image, the same high-water mark
    text = _rover("firmware", "info").stdout
    assert "flash" in text and "/ 16384 B" in text and "+ stack" in text
    r = _rover("firmware", "emulate", "--ecu", "--cycles", str(CYCLES), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["instructions_per_cycle"] == measured["instructions_per_cycle"] and out["equal_to_host"]
    r = _rover("firmware", "emulate", "--ecu", "--cycles", "0")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
