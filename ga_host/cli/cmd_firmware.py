"""``rover firmware info``: the firmware's flash, RAM and per-cycle operation counts, and its Q formats."""

from __future__ import annotations

import argparse
from typing import Any

from ga_host.cli.registry import Registry, print_json

GROUP_HELP = "the ECU firmware model: footprint, and running it on a bus"


def _info(args: argparse.Namespace) -> int:
    from firmware_model import c_footprint, footprint, sigmoid, spec

    info: dict[str, Any] = {  # a JSON document
        "flash_bytes": footprint.flash_bytes(),
        "ram_bytes": footprint.ram_bytes(),
        "ops_per_cycle": footprint.ops_per_cycle(),
        "sigmoid_lut_entries": sigmoid.LUT_SIZE,
        "q_formats": {
            "input": f"Q{spec.INPUT_FRAC_BITS} int32",
            "weight": f"Q{spec.WEIGHT_FRAC_BITS} int16",
            "accumulator": f"Q{spec.ACC_FRAC_BITS} int32",
            "motor_word": f"Q{spec.OUT_FRAC_BITS} uint16",
            "ground_count": f"uint{spec.ADC_BITS}",
        },
        "software_version": spec.SOFTWARE_VERSION,
        "c_firmware": c_footprint.compiled_footprint(),
    }
    if args.json:
        print_json(info)
        return 0
    print(f"{spec.SOFTWARE_VERSION}")
    for key in ("flash_bytes", "ram_bytes", "ops_per_cycle"):
        print(f"{key.replace('_', ' ')}:")
        for name, value in info[key].items():
            print(f"  {name:<18} {value:>6}")
    print("Q formats: " + ", ".join(f"{k} {v}" for k, v in info["q_formats"].items()))
    _print_c_footprint(info["c_firmware"])
    return 0


def _print_c_footprint(c: dict[str, Any]) -> None:
    counted = c["counted"]
    print(
        f"C firmware for Cortex-M4 (arm-none-eabi-size; counted above: flash {counted['flash']} B, "
        f"RAM {counted['ram']} B):"
    )
    if c["compiled"] is None:
        print(f"  not built: {c['missing']}")
        return
    for opt, size in c["compiled"].items():
        print(f"  {opt:<4} text {size['text']:>5}  data {size['data']:>3}  bss {size['bss']:>3}")
    print(f"  rfw_slots_t (2 genome slots + RAM genome, placed by the caller): {c['slots_struct_bytes']} B")
    for line in c["differences"]:
        print(f"  - {line}")


def register(reg: Registry) -> None:
    p = reg.command(
        "firmware", "info", "flash bytes, RAM bytes, operations per cycle, Q formats", _info, group_help=GROUP_HELP
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
