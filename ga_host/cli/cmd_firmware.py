"""``rover firmware info|export-c|export-frames|export-uds|export|emulate|run``: the ECU firmware, footprint to bus.

* ``info`` -- flash, RAM and per-cycle operation counts, the Q formats, the compiled C firmware's sizes;
* ``export-c`` / ``export-frames`` / ``export-uds`` -- the C firmware's generated headers (``rfw_spec.h`` from the
  model, ``rfw_frames.h`` from the DBC, ``rfw_uds_spec.h`` from the UDS server's tables); ``export`` -- a
  drop-in export for an MCU project;
* ``emulate`` -- the C firmware on QEMU (Cortex-M4) against the model;
* ``run --bus SPEC`` -- the ECU as its own process (:mod:`hil.ecu_node`); runs until Ctrl-C / SIGTERM
  (exit 130, the ECU and its bus closed), or exits 3 with one line when its bus fails (e.g. the broker went
  away). It refuses to start (one line, exit 2) on a channel where another ECU already sends
  (:func:`hil.isolation.refuse_busy_channel`, as ``rover hil`` does) and on a flash file another ECU holds
  (:mod:`hil.flash_lock`); the default flash is per bus spec.
  With ``--impl qemu`` the whole C ECU runs on QEMU ``mps2-an386``, bridged to the bus over SLCAN
  (:func:`firmware.pil.serve_bus`; QEMU's death: one line, exit 3); its flash (genome, SecurityAccess
  attempts and delay, the DRBG) is the same ``--flash`` file (:class:`hil.flash_file.BoardFlashFile`).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from ga_host.cli.common import bus_arg
from ga_host.cli.loop_common import open_node_bus
from ga_host.cli.registry import Registry, UserError, print_json
from hil.firmware_impl import DEFAULT_IMPL, IMPLS, WHOLE_ECU_IMPLS

GROUP_HELP = "the ECU firmware model: footprint, and running it on a bus"


def _info(args: argparse.Namespace) -> int:
    from firmware import compiled_size
    from firmware_model import footprint, sigmoid, spec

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
        "c_firmware": compiled_size.compiled_footprint(),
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
    for opt, size in c.get("board_image", {}).items():
        print(
            f"  whole ECU board image {opt:<4} text {size['text']:>5}  data {size['data']:>3}  bss {size['bss']:>5}"
            f"  ({c['compiler']})"
        )
    print(f"  rfw_slots_t (2 genome slots + RAM genome, placed by the caller): {c['slots_struct_bytes']} B")
    for line in c["differences"]:
        print(f"  - {line}")


def _write_generated(args: argparse.Namespace, command: str, default: Path, text: str) -> int:
    """Write (or ``--check``) one generated header: ``default`` unless ``--out`` names a file or directory."""
    path = Path(args.out) if args.out else default
    if args.check:
        current = path.read_text() if path.is_file() else None
        if current != text:
            print(f"rover: {path} is stale: run `rover firmware {command}`", file=sys.stderr)
            return 1
        print(f"{path} is current", file=sys.stderr)
        return 0
    if path.is_dir():
        path = path / default.name
    try:
        path.write_text(text)
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror}") from exc
    print(f"wrote {path}", file=sys.stderr)
    return 0


def _export_c(args: argparse.Namespace) -> int:
    from firmware import header

    return _write_generated(args, "export-c", header.HEADER_PATH, header.render_header())


def _export_frames(args: argparse.Namespace) -> int:
    from firmware import dbc_header

    return _write_generated(args, "export-frames", dbc_header.FRAMES_HEADER_PATH, dbc_header.render_frames_header())


def _export_uds(args: argparse.Namespace) -> int:
    from firmware import uds_header

    return _write_generated(args, "export-uds", uds_header.HEADER_PATH, uds_header.render_header())


def _export(args: argparse.Namespace) -> int:
    from firmware import export
    from firmware_model import genome

    try:
        genes_q14 = genome.load_any_q14(args.genome)
    except genome.GenomeError as exc:
        raise UserError(str(exc)) from exc
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} exists and is not a directory")
    try:
        written = export.export_project(genes_q14, out)
    except OSError as exc:
        raise UserError(f"cannot write into {out}: {exc.strerror}") from exc
    print(f"wrote {len(written)} files into {out} (see {out / 'README.md'})", file=sys.stderr)
    return 0


def _emulate(args: argparse.Namespace) -> int:
    from firmware import qemu, vectors
    from firmware_model import perceptron

    if args.count < 1 or args.count >= 1 << 26:
        raise UserError("--count must be in 1 .. 2**26 - 1")
    missing = qemu.qemu_missing()
    if missing:
        raise UserError(f"cannot emulate: {missing}")
    seed = args.seed & 0xFFFFFFFF
    # EmulationError (a CheckFailedError, exit 1): QEMU failed, timed out or printed no digest
    mcu = qemu.run_digest(seed, args.count)
    insns = qemu.instruction_counts(min(args.count, 200), seed)
    words, genomes = vectors.vectors(seed, 0, args.count)
    model = vectors.digest(perceptron.controller_step_batch(words, genomes))
    out = {
        "seed": seed,
        "count": args.count,
        "mcu_crc": f"{mcu['crc']:08X}",
        "model_crc": f"{model:08X}",
        "equal": mcu["crc"] == model,
        "image_verify": mcu["verify"],
        "instructions": insns,
        "machine": qemu.MACHINE,
    }
    if args.json:
        print_json(out)
    else:
        print(
            f"{qemu.MACHINE}: {args.count} vectors of seed {seed}: MCU digest {out['mcu_crc']}, "
            f"model digest {out['model_crc']}: {'equal' if out['equal'] else 'DIFFERENT'}"
        )
        verdict = "activated" if mcu["verify"] == 0 else "refused"
        print(f"image of vector 0's genome: verify {mcu['verify']} ({verdict})")
        for entry, c in insns.items():
            print(
                f"instructions per {entry} ({c['calls']} calls): min {c['min']}, mean {c['mean']:.1f}, max {c['max']}"
            )
    return 0 if out["equal"] and mcu["verify"] == 0 else 1


def _firmware_run(args: argparse.Namespace) -> int:
    import time

    from firmware_model.uds_security import parse_seed_source
    from hil.ecu_node import EcuNode, run_until_failed
    from hil.firmware_impl import make_control_step
    from hil.flash_file import default_flash_path, ecu_with_flash
    from hil.flash_lock import lock_flash
    from hil.isolation import refuse_busy_channel

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr)
    try:
        seeds = parse_seed_source(args.seed_source)
    except ValueError as exc:
        raise UserError(f"--seed-source: {exc}") from exc
    if args.impl in WHOLE_ECU_IMPLS:
        return _firmware_run_on_board(args)
    control = make_control_step(args.impl)  # CBuildError (2) when the C firmware cannot be built: one line
    flash = Path(args.flash) if args.flash else default_flash_path(args.bus)
    flash_lock = lock_flash(flash)  # FlashInUseError (2): another ECU runs on this flash; held until exit
    ecu, server = ecu_with_flash(flash, time.monotonic(), seeds, control=control)
    bus = open_node_bus(args.bus)
    try:
        refuse_busy_channel(bus, args.bus)  # ChannelBusyError (2): two ECUs would both answer on 0x7E8
    except BaseException:
        bus.shutdown()
        raise
    node = EcuNode(bus, ecu, server=server)
    try:
        node.start()
        print(
            f"rover firmware: ECU on {args.bus or 'default bus'}, state {node.ecu.state.name}, "
            f"{args.impl} control step (Ctrl-C stops)",
            file=sys.stderr,
            flush=True,
        )
        run_until_failed(node)  # LoopLostError when the bus fails under it: one line, exit 3
    finally:  # also on SIGINT / SIGTERM (the CLI's KeyboardInterrupt: exit 130)
        node.stop()
        bus.shutdown()
        flash_lock.release()
        print(
            f"rover firmware: stopped in {node.ecu.state.name}; {node.stats}; faults {node.ecu.faults.as_dict()}",
            file=sys.stderr,
        )
    return 0


def _firmware_run_on_board(args: argparse.Namespace) -> int:
    """``firmware run --impl qemu``: the whole C ECU on QEMU mps2-an386, bridged to the bus over SLCAN;
    exit 3 with one line when QEMU dies, 130 on Ctrl-C / SIGTERM (QEMU stopped either way)."""
    from firmware.pil import serve_bus
    from hil.firmware_impl import check_impl
    from hil.flash_file import BoardFlashFile, check_flash_path, default_flash_path, read_flash
    from hil.flash_lock import lock_flash
    from hil.isolation import refuse_busy_channel

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr)
    check_impl(args.impl)  # CBuildError (2): QEMU / arm gcc / pyserial missing, one line naming the packages
    flash = Path(args.flash) if args.flash else default_flash_path(args.bus)
    read_flash(flash)  # FlashFileError (2): a corrupt flash file, one line
    check_flash_path(flash)
    flash_lock = lock_flash(flash)  # FlashInUseError (2): another ECU runs on this flash; held until exit
    bus = open_node_bus(args.bus)
    try:
        refuse_busy_channel(bus, args.bus)  # ChannelBusyError (2): two ECUs would both answer on 0x7E8
        report = serve_bus(
            bus,
            on_up=lambda board: print(
                f"rover firmware: ECU on {args.bus or 'default bus'}, the whole C ECU on the emulated "
                f"board (QEMU mps2-an386, port {board.port}; Ctrl-C stops)",
                file=sys.stderr,
                flush=True,
            ),
            flash=BoardFlashFile(flash),
        )  # BoardLostError (3) when QEMU dies
    finally:
        bus.shutdown()
        flash_lock.release()
    print(
        f"rover firmware: stopped in {report['state']}; {report['stats']}; faults {report['faults']}; "
        f"bridge {report['bridge']}",
        file=sys.stderr,
    )
    raise KeyboardInterrupt  # stopped by Ctrl-C / SIGTERM: exit 130 as every command


def register(reg: Registry) -> None:
    p = reg.command(
        "firmware", "info", "flash bytes, RAM bytes, operations per cycle, Q formats", _info, group_help=GROUP_HELP
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p = reg.command(
        "firmware", "export-c", "write the generated C header rfw_spec.h (constants + sigmoid LUT)", _export_c
    )
    p.add_argument("--out", help="file or directory (default: the committed firmware/c/rfw_spec.h)")
    p.add_argument("--check", action="store_true", help="only check it is current (exit 1 when stale)")
    p = reg.command(
        "firmware",
        "export-frames",
        "write the generated C header rfw_frames.h (CAN ids, lengths, E2E Data IDs, pack/unpack from bus/rover.dbc)",
        _export_frames,
    )
    p.add_argument("--out", help="file or directory (default: the committed firmware/c/rfw_frames.h)")
    p.add_argument("--check", action="store_true", help="only check it is current (exit 1 when stale)")
    p = reg.command(
        "firmware",
        "export-uds",
        "write the generated C header rfw_uds_spec.h (the UDS server's service and DID tables, NRCs, timers, ISO-TP)",
        _export_uds,
    )
    p.add_argument("--out", help="file or directory (default: the committed firmware/c/rfw_uds_spec.h)")
    p.add_argument("--check", action="store_true", help="only check it is current (exit 1 when stale)")
    p = reg.command(
        "firmware", "export", "the C firmware + a genome's image as const uint8_t[] for an MCU project", _export
    )
    p.add_argument("genome", help="JSON genome file or binary image")
    p.add_argument("--out", required=True, help="directory to write (created)")
    p = reg.command(
        "firmware",
        "emulate",
        "run the C firmware on QEMU mps2-an386 (Cortex-M4): digest vs the model, instructions per step",
        _emulate,
    )
    p.add_argument("--seed", type=int, default=1, help="test-vector stream seed (default 1)")
    p.add_argument("--count", type=int, default=100_000, help="test vectors (default 100000)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p = reg.command(
        "firmware",
        "run",
        "the ECU as its own process on a bus (UDS download, sensor sets -> motor commands, heartbeat, watchdog)",
        _firmware_run,
    )
    bus_arg(p)
    p.add_argument(
        "--impl",
        choices=IMPLS,
        default=DEFAULT_IMPL,
        help="control step: python (the model, default), c (the C firmware, host-built) or qemu (the C control "
        "step on the emulated Cortex-M4, QEMU mps2-an386, over SLCAN; QEMU dies with this process)",
    )
    p.add_argument(
        "--flash",
        metavar="FILE",
        help="the ECU's flash (active genome, SecurityAccess attempts and delay), kept across restarts, one ECU "
        "at a time (default per bus spec: $XDG_STATE_HOME/rover-hil/flash-SPEC-HASH.json, without --bus "
        "flash.json; $XDG_STATE_HOME is ~/.local/state without it)",
    )
    p.add_argument(
        "--seed-source",
        default="secrets",
        metavar="SRC",
        help="SecurityAccess seeds: secrets (default, unpredictable), xorshift[:STATE] (reproducible, tests) or "
        "drbg:KEY[:COUNTER] (the compiled ECU's SipHash DRBG, KEY 32 hex digits; the counter is not persisted here)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
