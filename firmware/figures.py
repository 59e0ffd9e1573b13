"""The whole ECU on the emulated Cortex-M4: stack high-water mark and instructions per cycle and per download.

:func:`measure` builds the figures image (:func:`firmware.build.build_figures_image`: ``rfw_ecu.c`` with its
UDS server, ISO-TP and SecurityAccess, the control step and genome slots, at ``-O2`` or ``-Os``) for the
script of :mod:`firmware.figures_script` (one UDS genome download through ISO-TP frames, then control
cycles), boots it on QEMU ``mps2-an386`` with one instruction per translated block and the execution log
(``-d exec,nochain``, as :mod:`firmware.qemu` counts the control step), and reads what it printed over
semihosting: every frame the ECU sent and the stack high-water mark (the stack is painted before the run).

Instructions are counted from the log: every executed instruction whose symbol is not the image's own driver
(``main``, ``fig_*``, semihosting) is the ECU's, attributed to the part the driver's marker last named --
receive (``rfw_ecu_on_frame``: ISO-TP or the sensor set, its E2E checks and, on the set's last frame, the
control step), timer (``rfw_ecu_on_timer``: watchdog, heartbeats, UDS timers) and send
(``rfw_ecu_take_frame``). Of these, the instructions executed in the E2E CRC (received and sent frames) and in
the control step (their symbols, when the compiler keeps them out of line) are shown apart. QEMU has no cycle
model: these are instructions, not clock cycles.
"""

from __future__ import annotations

import re
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

from firmware.build import CBuildError, build_figures_image
from firmware.figures_script import (
    Event,
    make_script,
    motor_words,
    render_script_header,
    request_count,
    run_cycles_on_host_core,
    run_on_host,
)
from firmware.qemu import COUNTED_CALLS, EmulationError, one_insn_flags, qemu_command, qemu_missing, run_qemu

#: the image's driver: instructions in these are not the ECU's
DRIVER_SYMBOLS = frozenset({"main", "fig_run", "fig_drain", "fig_boot", "print_frames", "put_u32le"})
PARTS = ("receive", "timer", "send")
_MARK_PART = {"fig_mark_receive": "receive", "fig_mark_timer": "timer", "fig_mark_send": "send"}
CONTROL_SYMBOLS = COUNTED_CALLS["rfw_control_step"]
_FRAME = re.compile(r"rfw-fig-frame ([0-9A-Fa-f]{8}) ([0-9A-Fa-f]{2}) ([0-9A-Fa-f]{16})")
_STACK = re.compile(r"rfw-fig-stack used=([0-9A-Fa-f]{8}) ecu=([0-9A-Fa-f]{8})( overflow)?")


def _is_driver(name: str) -> bool:
    return name in DRIVER_SYMBOLS or name.startswith(("fig_", "rfw_semihost"))


class _Segment:
    """Instructions of one counted stretch (a cycle, the download) by part; of them, E2E and control step."""

    def __init__(self) -> None:
        self.parts: Counter[str] = Counter()
        self.e2e = 0
        self.control = 0

    @property
    def total(self) -> int:
        return sum(self.parts.values())


def count_segments(log: Path) -> tuple[list[_Segment], list[_Segment]]:
    """(cycles, downloads): the instructions of each marked stretch of an execution log."""
    cycles: list[_Segment] = []
    downloads: list[_Segment] = []
    current: _Segment | None = None
    part = "receive"
    with log.open() as fh:
        for line in fh:
            if not line.startswith("Trace"):
                continue
            name = line.rsplit(maxsplit=1)[-1]
            if name in _MARK_PART:
                part = _MARK_PART[name]
            elif name == "fig_mark_cycle":
                current = _Segment()
                cycles.append(current)
            elif name == "fig_mark_download":
                current = _Segment()
                downloads.append(current)
            elif name == "fig_mark_done":
                current = None
            elif current is not None and not _is_driver(name):
                current.parts[part] += 1
                if name in CONTROL_SYMBOLS:
                    current.control += 1
                elif "e2e" in name:
                    current.e2e += 1
    return cycles, downloads


def _stats(values: list[int]) -> dict[str, float]:
    return {"min": min(values), "mean": sum(values) / len(values), "max": max(values)}


def parse_output(out: str) -> tuple[list[tuple[int, bytes]], dict[str, int]]:
    """The frames the image sent and its stack figures, from what it printed."""
    frames = [(int(i, 16), bytes.fromhex(d)[: int(n, 16)]) for i, n, d in _FRAME.findall(out)]
    m = _STACK.search(out)
    if m is None:
        raise EmulationError(f"no stack line in the emulator output: {out.strip()[-400:]!r}")
    if m.group(3):
        raise EmulationError("the figures image sent more frames than it can keep")
    return frames, {"stack_used_bytes": int(m.group(1), 16), "ecu_stack_bytes": int(m.group(2), 16)}


def measure_stack(cycles: int = 2, opt: str = "-O2", timeout_s: float = 120.0) -> dict[str, int]:
    """Only the stack high-water mark (no execution log: a second or two): ``stack_used_bytes`` below the stack
    top, ``ecu_stack_bytes`` below the driver's frame."""
    missing = qemu_missing()
    if missing:
        raise CBuildError(missing)
    elf = build_figures_image(render_script_header(make_script(cycles)), opt)
    return parse_output(run_qemu(qemu_command(elf), timeout_s))[1]


def measure(cycles: int = 10, opt: str = "-O2", timeout_s: float = 300.0) -> dict[str, Any]:
    """Run the whole ECU on the emulated board for one download and ``cycles`` control cycles: stack high-water
    mark, instructions per cycle (by part) and per download, and whether every frame equals the host build's
    (the ECU core with its UDS server, :func:`run_on_host`) and the motor words those of the ECU core alone
    (:func:`run_cycles_on_host_core`, booted with the downloaded genome)."""
    missing = qemu_missing()
    if missing:
        raise CBuildError(missing)
    if cycles < 1:
        raise ValueError("at least one control cycle")
    script: list[Event] = make_script(cycles)
    elf = build_figures_image(render_script_header(script), opt)
    with tempfile.TemporaryDirectory(prefix="rfw-figures-") as tmp:
        log = Path(tmp) / "exec.log"
        out = run_qemu([*qemu_command(elf), *one_insn_flags(), "-d", "exec,nochain", "-D", str(log)], timeout_s)
        frames, stack = parse_output(out)
        counted_cycles, downloads = count_segments(log)
    if len(counted_cycles) != cycles or len(downloads) != 1:
        raise EmulationError(f"found {len(counted_cycles)} cycles and {len(downloads)} downloads in the log")
    host = run_on_host(script)
    mcu_motor, host_motor = motor_words(frames), motor_words(host)
    per_cycle: dict[str, dict[str, float]] = {"total": _stats([c.total for c in counted_cycles])}
    for part in PARTS:
        per_cycle[part] = _stats([c.parts[part] for c in counted_cycles])
    per_cycle["e2e"] = _stats([c.e2e for c in counted_cycles])
    per_cycle["control"] = _stats([c.control for c in counted_cycles])
    dl = downloads[0]
    return {
        "machine": "mps2-an386",
        "opt": opt,
        "cycles": cycles,
        "stack": stack,
        "instructions_per_cycle": per_cycle,
        "instructions_per_download": {"total": dl.total, **{p: dl.parts[p] for p in PARTS}},
        "download_requests": request_count(script),
        "frames_sent": len(frames),
        "motor_words": [list(w) for w in mcu_motor],
        "equal_to_host": frames == host,
        "motor_equal_to_host": mcu_motor == host_motor and len(mcu_motor) == cycles,
        "motor_equal_to_host_core": mcu_motor == motor_words(run_cycles_on_host_core(script)),
    }
