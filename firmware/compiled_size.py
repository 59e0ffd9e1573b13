"""The C firmware's compiled footprint (``arm-none-eabi-size``) beside the model's counted one.

:mod:`firmware_model.footprint` counts what the firmware must store (the
sigmoid table, two genome slots, two constants in flash; the ECU's variables and
the control step's working set in RAM). The compiled flight firmware
(``rfw_control.c`` + ``rfw_image.c`` + the ECU core ``rfw_ecu.c`` for ``-mcpu=cortex-m4 -mthumb``) shows
where each item really lands; :data:`DIFFERENCES` says why the two differ.
"""

from __future__ import annotations

import ctypes

from firmware.build import (
    ARM_CPU_FLAGS,
    CBuildError,
    arm_compiler,
    arm_size,
    arm_toolchain_missing,
    build_arm_objects,
    build_board_image,
)
from firmware.qemu import MACHINE
from firmware_model import footprint

DIFFERENCES = (
    "text = machine code + the 514-byte sigmoid table (.rodata); the counted flash has no code",
    "data = bss = 0: the C firmware has no globals; the caller owns an rfw_slots_t (both 98-byte genome "
    "slots + the RAM genome) and places it (flash sector / RAM) in its own project",
    "the counted 4 bytes of constants (Q12 one, neutral word) are instruction immediates in text",
    "the control step's working set (20 int32 inputs, accumulators, motor words) is on the stack, not in bss",
    "the ECU core (rfw_ecu.c: state machine, watchdog, fault counters, E2E, the DBC frames) is code in text; "
    "its variables are the caller's rfw_ecu_t (1468 B on Cortex-M4, with the sensor-set assembly and out-queue)",
)


def slots_bytes() -> int:
    """sizeof(rfw_slots_t) as the C layout gives it (the two slots plus the prepared RAM genome)."""
    from firmware.host import SlotsC  # ctypes layout only: no library is loaded

    return ctypes.sizeof(SlotsC)


def compiled_footprint() -> dict[str, object]:
    """Counted flash/RAM totals, and the compiled text/data/bss at -O2 and -Os (or why they are missing)."""
    out: dict[str, object] = {
        "counted": {"flash": footprint.flash_bytes()["total"], "ram": footprint.ram_bytes()["total"]},
        "slots_struct_bytes": slots_bytes(),
    }
    missing = arm_toolchain_missing()
    if missing:
        out["compiled"] = None
        out["missing"] = missing
        return out
    try:
        out["compiled"] = {opt: arm_size(build_arm_objects(opt)) for opt in ("-O2", "-Os")}
        #: the whole ECU as the emulated board runs it: + SLCAN, UART/SysTick main loop, startup; bss holds the
        #: state structs (rfw_ecu_t, rfw_uds_t), the flash buffer and the RX ring
        out["board_image"] = {opt: arm_size([build_board_image("ecu", opt)]) for opt in ("-O2", "-Os")}
        out["target"] = f"Cortex-M4 ({' '.join(ARM_CPU_FLAGS)}), board image for QEMU {MACHINE}"
        out["compiler"] = arm_compiler()
    except CBuildError as exc:
        out["compiled"] = None
        out["missing"] = str(exc).splitlines()[0]
        return out
    out["differences"] = list(DIFFERENCES)
    return out
