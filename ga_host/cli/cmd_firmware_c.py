"""``rover firmware export-c|export|emulate``: the C firmware's generated header, a drop-in export, QEMU run."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ga_host.cli.registry import Registry, UserError, print_json


def _export_c(args: argparse.Namespace) -> int:
    from firmware_model import c_header

    path = Path(args.out) if args.out else c_header.HEADER_PATH
    text = c_header.render_header()
    if args.check:
        current = path.read_text() if path.is_file() else None
        if current != text:
            print(f"rover: {path} is stale: run `rover firmware export-c`", file=sys.stderr)
            return 1
        print(f"{path} is current", file=sys.stderr)
        return 0
    if path.is_dir():
        path = path / c_header.HEADER_NAME
    try:
        path.write_text(text)
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror}") from exc
    print(f"wrote {path}", file=sys.stderr)
    return 0


def _export(args: argparse.Namespace) -> int:
    from firmware_model import c_export, genome

    try:
        genes_q14 = genome.load_any_q14(args.genome)
    except genome.GenomeError as exc:
        raise UserError(str(exc)) from exc
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} exists and is not a directory")
    try:
        written = c_export.export_project(genes_q14, out)
    except OSError as exc:
        raise UserError(f"cannot write into {out}: {exc.strerror}") from exc
    print(f"wrote {len(written)} files into {out} (see {out / 'README.md'})", file=sys.stderr)
    return 0


def _emulate(args: argparse.Namespace) -> int:
    from firmware_model import c_emulate, c_vectors, perceptron

    if args.count < 1 or args.count >= 1 << 26:
        raise UserError("--count must be in 1 .. 2**26 - 1")
    missing = c_emulate.qemu_missing()
    if missing:
        raise UserError(f"cannot emulate: {missing}")
    seed = args.seed & 0xFFFFFFFF
    # EmulationError (a CheckFailedError, exit 1): QEMU failed, timed out or printed no digest
    mcu = c_emulate.run_digest(seed, args.count)
    insns = c_emulate.instruction_counts(min(args.count, 200), seed)
    words, genomes = c_vectors.vectors(seed, 0, args.count)
    model = c_vectors.digest(perceptron.controller_step_batch(words, genomes))
    out = {
        "seed": seed,
        "count": args.count,
        "mcu_crc": f"{mcu['crc']:08X}",
        "model_crc": f"{model:08X}",
        "equal": mcu["crc"] == model,
        "image_verify": mcu["verify"],
        "instructions": insns,
        "machine": c_emulate.MACHINE,
    }
    if args.json:
        print_json(out)
    else:
        print(
            f"{c_emulate.MACHINE}: {args.count} vectors of seed {seed}: MCU digest {out['mcu_crc']}, "
            f"model digest {out['model_crc']}: {'equal' if out['equal'] else 'DIFFERENT'}"
        )
        verdict = "activated" if mcu["verify"] == 0 else "refused"
        print(f"image of vector 0's genome: verify {mcu['verify']} ({verdict})")
        for entry, c in insns.items():
            print(
                f"instructions per {entry} ({c['calls']} calls): min {c['min']}, mean {c['mean']:.1f}, max {c['max']}"
            )
    return 0 if out["equal"] and mcu["verify"] == 0 else 1


def register(reg: Registry) -> None:
    p = reg.command(
        "firmware", "export-c", "write the generated C header rfw_spec.h (constants + sigmoid LUT)", _export_c
    )
    p.add_argument("--out", help="file or directory (default: the committed firmware_model/c/rfw_spec.h)")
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
