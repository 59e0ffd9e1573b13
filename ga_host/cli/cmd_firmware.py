"""``rover firmware info|export-c|export-frames|export-uds|export|emulate|run``: the ECU firmware, footprint to bus.

* ``info`` -- flash, RAM and per-cycle operation counts, the Q formats, the whole compiled C ECU's sizes against
  its budgets (flash <= 16 KiB, RAM <= 4 KiB plus the measured stack);
* ``export-c`` / ``export-frames`` / ``export-uds`` -- the C firmware's generated headers (``rfw_spec.h`` from the
  model, ``rfw_frames.h`` from the DBC, ``rfw_uds_spec.h`` from the UDS server's tables); ``export`` -- a
  drop-in export for an MCU project;
* ``emulate`` -- the C firmware on QEMU (Cortex-M4) against the model; ``emulate --ecu`` the whole ECU there
  (stack high-water mark, instructions per cycle and per UDS download);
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
from ga_host.cli.flags import cycles_arg, firmware_impl_arg, genome_arg, json_arg, out_arg, seed_arg, verbose_arg
from ga_host.cli.loop_common import open_node_bus
from ga_host.cli.registry import Registry, UserError, print_json
from hil.firmware_impl import WHOLE_ECU_IMPLS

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
        f"C firmware for Cortex-M4, the whole ECU (arm-none-eabi-size; counted above: flash {counted['flash']} B, "
        f"RAM {counted['ram']} B):"
    )
    if c["compiled"] is None:
        print(f"  not built: {c['missing']}")
        return
    t = c["target"]
    print(f"  target {t['cpu']} {t['isa']} {' '.join(t['flags'])} {' '.join(t['defines'])}; {c['compiler']}")
    structs = ", ".join(f"{name} {size} B" for name, size in c["ram_structs"].items())
    for opt, size in c["compiled"].items():
        b = c["budgets"][opt]
        stack = c.get("stack", {}).get(opt)
        stack_text = f"{stack['stack_used_bytes']} B" if isinstance(stack, dict) else f"not measured ({stack})"
        print(
            f"  {opt:<4} text {size['text']:>5}  data {size['data']:>3}  bss {size['bss']:>3}  "
            f"flash {b['flash']['used']} / {b['flash']['budget']} B {b['flash']['verdict']}  "
            f"RAM {b['ram']['used']} / {b['ram']['budget']} B {b['ram']['verdict']} + stack {stack_text}"
        )
    print(f"  RAM = data + bss + {structs} (the board's static state, sized by the ARM compiler)")
    board = c.get("board_image")
    for opt, size in (board if isinstance(board, dict) else {}).items():
        print(f"  whole ECU board image {opt:<4} text {size['text']:>5}  data {size['data']:>3}  bss {size['bss']:>5}")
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


#: the generated C headers: command, what it writes, its handler, the committed file
GENERATED_HEADERS = (
    ("export-c", "rfw_spec.h (constants + sigmoid LUT)", _export_c, "rfw_spec.h"),
    (
        "export-frames",
        "rfw_frames.h (CAN ids, lengths, E2E Data IDs, pack/unpack from bus/rover.dbc)",
        _export_frames,
        "rfw_frames.h",
    ),
    (
        "export-uds",
        "rfw_uds_spec.h (the UDS server's service and DID tables, NRCs, timers, ISO-TP)",
        _export_uds,
        "rfw_uds_spec.h",
    ),
)


def _export(args: argparse.Namespace) -> int:
    from firmware import export
    from ga_host.cli.common import check_new_dir, load_genome

    out = check_new_dir(args.out)  # nothing is created before the genome and --out are both good
    genes_q14 = load_genome(args.genome, "rover firmware export")
    try:
        written = export.export_project(genes_q14, out)
    except OSError as exc:
        raise UserError(f"cannot write into {out}: {exc.strerror}") from exc
    print(f"wrote {len(written)} files into {out} (see {out / 'README.md'})", file=sys.stderr)
    return 0


def _emulate(args: argparse.Namespace) -> int:
    if args.ecu:
        return _emulate_ecu(args)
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


def _emulate_ecu(args: argparse.Namespace) -> int:
    """``emulate --ecu``: the whole ECU on QEMU (firmware.figures): stack, instructions, frames equal to the host's."""
    from firmware import figures, qemu

    if not 1 <= args.cycles <= 1000:
        raise UserError("--cycles must be in 1 .. 1000")
    missing = qemu.qemu_missing()
    if missing:
        raise UserError(f"cannot emulate: {missing}")
    out = figures.measure(args.cycles, opt=args.opt)  # EmulationError: exit 1
    out.pop("motor_words")
    if args.json:
        print_json(out)
    else:
        print(
            f"{out['machine']} ({out['opt']}): the whole ECU, one UDS download ({out['download_requests']} requests) "
            f"and {out['cycles']} control cycles; frames equal to the host build: "
            f"{'yes' if out['equal_to_host'] else 'NO'}; motor words equal to the host ECU core's: "
            f"{'yes' if out['motor_equal_to_host_core'] else 'NO'}"
        )
        stack = out["stack"]
        print(
            f"stack high-water mark: {stack['stack_used_bytes']} B below the stack top "
            f"({stack['ecu_stack_bytes']} B below main's frame: the script loop and the ECU's calls)"
        )
        print("instructions per control cycle (QEMU counts instructions, not cycles):")
        for part, c in out["instructions_per_cycle"].items():
            print(f"  {part:<8} min {c['min']:>6}  mean {c['mean']:>8.1f}  max {c['max']:>6}")
        dl = out["instructions_per_download"]
        print("instructions per UDS download: " + ", ".join(f"{k} {v}" for k, v in dl.items()))
    return 0 if out["equal_to_host"] and out["motor_equal_to_host"] and out["motor_equal_to_host_core"] else 1


def _firmware_run(args: argparse.Namespace) -> int:
    import time

    from bus.spec import default_bus_text
    from firmware_model.ecu import counters_text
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
    if args.firmware_impl in WHOLE_ECU_IMPLS:
        return _firmware_run_on_board(args)
    control = make_control_step(args.firmware_impl)  # CBuildError (2) when the C firmware cannot be built: one line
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
            f"rover firmware: ECU on {args.bus or default_bus_text()}, state {node.ecu.state.name}, "
            f"{args.firmware_impl} control step (Ctrl-C stops)",
            file=sys.stderr,
            flush=True,
        )
        run_until_failed(node)  # LoopLostError when the bus fails under it: one line, exit 3
    finally:  # also on SIGINT / SIGTERM (the CLI's KeyboardInterrupt: exit 130)
        node.stop()
        bus.shutdown()
        flash_lock.release()
        print(
            f"rover firmware: stopped in {node.ecu.state.name}; counters {counters_text(node.stats)}; "
            f"faults {counters_text(node.ecu.faults.as_dict())}",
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
    check_impl(args.firmware_impl)  # CBuildError (2): QEMU / arm gcc / pyserial missing, one line naming the packages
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
        "firmware",
        "info",
        "flash bytes, RAM bytes, operations per cycle, Q formats; the whole C ECU's sizes against its budgets",
        _info,
        group_help=GROUP_HELP,
    )
    json_arg(p)
    for command, what, run, committed in GENERATED_HEADERS:
        p = reg.command("firmware", command, f"write the generated C header {what}", run)
        out_arg(p, "FILE|DIR", f"file or directory (default: the committed firmware/c/{committed})")
        p.add_argument("--check", action="store_true", help="only check it is current (exit 1 when stale)")
    p = reg.command(
        "firmware", "export", "the C firmware + a genome's image as const uint8_t[] for an MCU project", _export
    )
    genome_arg(p)
    out_arg(p, "DIR", "directory to write (created after the genome is read; must not be a file)", required=True)
    p = reg.command(
        "firmware",
        "emulate",
        "run the C firmware on QEMU mps2-an386 (Cortex-M4): digest vs the model, instructions per step; with "
        "--ecu the whole ECU: stack high-water mark, instructions per cycle and per UDS download",
        _emulate,
    )
    p.add_argument(
        "--ecu",
        action="store_true",
        help="the whole ECU (core + UDS server) on a scripted UDS download and --cycles control cycles: stack "
        "high-water mark, instructions per cycle and per download, frames compared with the host build",
    )
    cycles_arg(p, 10, "with --ecu: control cycles (default 10)")
    p.add_argument(
        "--opt", choices=("-O2", "-Os"), default="-O2", help="with --ecu: optimisation, written --opt=-Os (default -O2)"
    )
    seed_arg(p, 1, "test-vector stream seed (default 1)")
    p.add_argument("--count", type=int, default=100_000, help="test vectors (default 100000)")
    json_arg(p)
    p = reg.command(
        "firmware",
        "run",
        "the ECU as its own process on a bus (UDS download, sensor sets -> motor commands, heartbeat, watchdog)",
        _firmware_run,
    )
    bus_arg(p)
    firmware_impl_arg(p, "--impl")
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
    verbose_arg(p, "log at INFO level")
