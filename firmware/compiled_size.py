"""The whole C ECU's compiled footprint for a Cortex-M4 against its budgets, beside the model's counted one.

:mod:`firmware_model.footprint` counts what the firmware must store (the sigmoid table, two genome slots, two
constants in flash; the ECU's variables and the control step's working set in RAM). The compiled flight
firmware -- every source of :data:`firmware.build.FIRMWARE_SOURCES` (the ECU core, the UDS server, ISO-TP,
SecurityAccess, the control step, the genome image) with :data:`firmware.build.FIRMWARE_DEFINES`, for
``-mcpu=cortex-m4 -mthumb`` at ``-Os`` and ``-O2`` -- shows where each item really lands; :data:`DIFFERENCES`
says why the two differ. The budgets: flash (text + data) <= :data:`FLASH_BUDGET_BYTES`, RAM (data + bss +
the state structs rfw_ecu_t and rfw_uds_t, sized by the ARM compiler from ``c/mps2_an386/ram_objects.c``)
<= :data:`RAM_BUDGET_BYTES` plus the stack, whose high-water mark the figures image measures on QEMU
(:func:`firmware.figures.measure_stack`).
"""

from __future__ import annotations

import ctypes

from firmware.build import (
    ARM_CPU_FLAGS,
    ARM_GCC,
    FIRMWARE_DEFINES,
    CBuildError,
    arm_object_sizes,
    arm_size,
    arm_toolchain_missing,
    build_arm_objects,
    build_board_image,
    build_ram_objects,
    compiler_version,
)
from firmware.qemu import MACHINE
from firmware_model import footprint

FLASH_BUDGET_BYTES = 16 * 1024  #: flash for the whole ECU: code, constants, initialised data
RAM_BUDGET_BYTES = 4 * 1024  #: RAM for the whole ECU's state, the stack not included
OPTS = ("-Os", "-O2")
#: the ARM compiler's symbols of c/mps2_an386/ram_objects.c -> the struct they size
RAM_OBJECTS = {"rfw_ram_ecu": "rfw_ecu_t", "rfw_ram_uds": "rfw_uds_t"}

DIFFERENCES = (
    "text = machine code + the 514-byte sigmoid table and the UDS tables (.rodata); the counted flash has no code",
    "data = bss = 0: the C firmware has no globals; the caller owns the state (rfw_ecu_t with its RAM copy of "
    "the flash, both genome slots and the out-queue; rfw_uds_t with the ISO-TP buffers) and places it",
    "the counted 4 bytes of constants (Q12 one, neutral word) are instruction immediates in text",
    "the control step's working set (20 int32 inputs, accumulators, motor words) is on the stack, not in bss",
)


def slots_bytes() -> int:
    """sizeof(rfw_slots_t) as the C layout gives it (the two slots plus the prepared RAM genome)."""
    from firmware.host import SlotsC  # ctypes layout only: no library is loaded

    return ctypes.sizeof(SlotsC)


def target() -> dict[str, object]:
    """What the sizes are for: the core, the instruction set, the compiler's flags."""
    return {
        "cpu": "cortex-m4",
        "isa": "thumb",
        "flags": list(ARM_CPU_FLAGS),
        "float_abi": "soft (arm-none-eabi-gcc's default: no -mfloat-abi given, the firmware has no float)",
        "defines": list(FIRMWARE_DEFINES),
        "board": f"QEMU {MACHINE} (the processor-in-the-loop image: + SLCAN, UART/SysTick main loop, startup)",
    }


def _verdict(used: int, budget: int) -> str:
    return "pass" if used <= budget else "over"


def budgets(sizes: dict[str, dict[str, int]], ram_structs: dict[str, int]) -> dict[str, dict[str, object]]:
    """Flash and RAM used against their budgets, per optimisation level."""
    state = sum(ram_structs.values())
    out: dict[str, dict[str, object]] = {}
    for opt, size in sizes.items():
        flash = size["text"] + size["data"]
        ram = size["data"] + size["bss"] + state
        out[opt] = {
            "flash": {"used": flash, "budget": FLASH_BUDGET_BYTES, "verdict": _verdict(flash, FLASH_BUDGET_BYTES)},
            "ram": {"used": ram, "budget": RAM_BUDGET_BYTES, "verdict": _verdict(ram, RAM_BUDGET_BYTES)},
        }
    return out


def _stack(opt: str) -> dict[str, int] | str:
    from firmware import figures
    from firmware.qemu import EmulationError

    try:
        return figures.measure_stack(opt=opt)
    except (CBuildError, EmulationError) as exc:
        return str(exc).splitlines()[0]


def compiled_footprint(with_stack: bool = True) -> dict[str, object]:
    """Counted flash/RAM totals; the compiled text/data/bss at -Os and -O2, the state structs' sizes, the
    budgets, the measured stack (or why any of it is missing)."""
    out: dict[str, object] = {
        "counted": {"flash": footprint.flash_bytes()["total"], "ram": footprint.ram_bytes()["total"]},
        "slots_struct_bytes": slots_bytes(),
        "target": target(),
    }
    missing = arm_toolchain_missing()
    if missing:
        out["compiled"] = None
        out["missing"] = missing
        return out
    try:
        sizes = {opt: arm_size(build_arm_objects(opt)) for opt in OPTS}
        symbols = arm_object_sizes(build_ram_objects())
        ram_structs = {struct: symbols[sym] for sym, struct in RAM_OBJECTS.items()}
    except (CBuildError, KeyError) as exc:
        out["compiled"] = None
        out["missing"] = str(exc).splitlines()[0]
        return out
    out["compiler"] = compiler_version(ARM_GCC)
    out["compiled"] = sizes
    try:  # the whole ECU as the emulated board runs it; its bss holds the state structs, the flash copy, the RX ring
        out["board_image"] = {opt: arm_size([build_board_image("ecu", opt)]) for opt in OPTS}
    except CBuildError as exc:
        out["board_image"] = str(exc).splitlines()[0]
    out["ram_structs"] = ram_structs
    out["budgets"] = budgets(sizes, ram_structs)
    if with_stack:
        out["stack"] = {opt: _stack(opt) for opt in OPTS}
    out["differences"] = list(DIFFERENCES)
    return out
