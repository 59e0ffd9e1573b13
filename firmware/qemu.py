"""The C firmware on an emulated Cortex-M4: QEMU's ``mps2-an386`` running the test-vector image.

:func:`run_digest` boots the image of :func:`build.build_qemu_image` with
``qemu-system-arm -M mps2-an386 -nographic -semihosting`` and reads the
``rfw-digest`` line it prints over semihosting. :func:`instruction_counts`
counts the Thumb instructions the control step executes: QEMU translates one
instruction per block (``-singlestep``, or ``one-insn-per-tb`` from QEMU 8.1)
and logs every executed block with its symbol (``-d exec,nochain``); the
instructions inside ``rfw_control_step`` and its callees from one entry to
the return are one step (likewise one genome activation, ``rfw_slots_activate``).
QEMU models no pipeline, so these are instructions, not cycles.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from firmware.build import CBuildError, arm_toolchain_missing, build_qemu_image
from firmware_model.errors import CheckFailedError

QEMU = "qemu-system-arm"
MACHINE = "mps2-an386"
#: entry function -> the functions a call of it runs in (callees included, should the compiler keep them out of line)
COUNTED_CALLS: dict[str, frozenset[str]] = {
    "rfw_control_step": frozenset(
        {"rfw_control_step", "rfw_inputs_q12", "rfw_neuron_acc_q26", "rfw_sigmoid_q26_to_q15"}
    ),
    "rfw_slots_activate": frozenset(
        {
            "rfw_slots_activate",
            "rfw_image_check",
            "rfw_crc32_update",
            "read_u16le",
            "read_u32le",
            "rfw_genome_prepare",
            "rfw_threshold_counts",
            "memcpy",
        }
    ),
}
_DIGEST = re.compile(r"rfw-digest seed=([0-9a-f]{8}) count=([0-9a-f]{8}) crc=([0-9a-f]{8}) verify=([0-9a-f]{8})")


class EmulationError(CheckFailedError):
    """QEMU failed, timed out, or the image printed no digest (missing tools: :class:`CBuildError`, exit 2)."""


def qemu_missing() -> str | None:
    """None when QEMU and the Cortex-M4 toolchain are usable, else why not."""
    if shutil.which(QEMU) is None:
        return f"{QEMU} not on PATH (Debian: apt-get install qemu-system-arm)"
    return arm_toolchain_missing()


def _qemu_version() -> tuple[int, int]:
    out = subprocess.run([QEMU, "--version"], capture_output=True, text=True, check=False).stdout
    m = re.search(r"version (\d+)\.(\d+)", out)
    return (int(m.group(1)), int(m.group(2))) if m else (0, 0)


def qemu_command(elf: Path, serial: str = "none") -> list[str]:
    """The command line that boots ``elf`` on the emulated board: semihosting on, UART0 as QEMU's ``-serial``
    ``serial`` (default none: output over semihosting only)."""
    return [
        QEMU,
        "-M",
        MACHINE,
        "-nographic",
        "-semihosting",
        "-monitor",
        "none",
        "-serial",
        serial,
        "-kernel",
        str(elf),
    ]


def one_insn_flags() -> list[str]:
    """QEMU's switch for one instruction per translated block (so the exec log has one line per instruction)."""
    return ["-accel", "tcg,one-insn-per-tb=on"] if _qemu_version() >= (8, 1) else ["-singlestep"]


def run_qemu(cmd: list[str], timeout_s: float) -> str:
    """Run QEMU to its exit -> what it printed (EmulationError when it fails or times out)."""
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired as exc:
        raise EmulationError(f"{QEMU} did not finish within {timeout_s:.0f} s") from exc
    if run.returncode != 0:
        raise EmulationError(f"{QEMU} exited {run.returncode}: {(run.stderr or run.stdout).strip()[:400]}")
    return run.stdout + run.stderr


def run_digest(seed: int, count: int, timeout_s: float = 120.0, opt: str = "-O2") -> dict[str, int]:
    """Boot the test image for ``count`` vectors of ``seed`` -> {"seed", "count", "crc", "verify"} as the MCU
    printed them (verify: the slots' result for vector 0's genome as an image, 0 = activated)."""
    missing = qemu_missing()
    if missing:
        raise CBuildError(missing)
    out = run_qemu(qemu_command(build_qemu_image(seed, count, opt)), timeout_s)
    m = _DIGEST.search(out)
    if m is None:
        raise EmulationError(f"no digest line in the emulator output: {out.strip()[:400]!r}")
    return {
        "seed": int(m.group(1), 16),
        "count": int(m.group(2), 16),
        "crc": int(m.group(3), 16),
        "verify": int(m.group(4), 16),
    }


def _count_calls(log: Path, entry: str, group: frozenset[str]) -> list[int]:
    """Instructions of each call of ``entry``: runs of executed blocks inside ``group`` that begin at ``entry``."""
    calls: list[int] = []
    current: int | None = None  #: instructions of the call in progress, None outside one
    with log.open() as fh:
        for line in fh:
            if not line.startswith("Trace"):
                continue
            name = line.rsplit(maxsplit=1)[-1]
            if current is not None and name in group:
                current += 1
                continue
            if current is not None:
                calls.append(current)
                current = None
            if name == entry:
                current = 1
    if current is not None:
        calls.append(current)
    return calls


def instruction_counts(
    count: int = 200, seed: int = 1, timeout_s: float = 120.0, opt: str = "-O2"
) -> dict[str, dict[str, float]]:
    """Instructions per call on the emulated Cortex-M4, for each of :data:`COUNTED_CALLS`: calls, min, mean, max.

    ``count`` test vectors give ``count`` control steps; the image runs one genome activation.
    """
    missing = qemu_missing()
    if missing:
        raise CBuildError(missing)
    one_insn = one_insn_flags()
    out: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="rfw-qemu-") as tmp:
        log = Path(tmp) / "exec.log"
        run_qemu(
            [*qemu_command(build_qemu_image(seed, count, opt)), *one_insn, "-d", "exec,nochain", "-D", str(log)],
            timeout_s,
        )
        for entry, group in COUNTED_CALLS.items():
            calls = _count_calls(log, entry, group)
            if not calls:
                raise EmulationError(f"no call of {entry} in the execution log")
            out[entry] = {"calls": len(calls), "min": min(calls), "mean": sum(calls) / len(calls), "max": max(calls)}
    if out["rfw_control_step"]["calls"] != count:
        raise EmulationError(f"found {out['rfw_control_step']['calls']} control steps in the log, expected {count}")
    return out
