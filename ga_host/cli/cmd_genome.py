"""``rover genome random|pack``: make genome files and the binary image UDS downloads."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ga_host.cli.flags import genome_arg, out_arg, seed_arg
from ga_host.cli.registry import Registry, UserError

GROUP_HELP = "genome files (JSON) and firmware images (binary)"


def _random(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from firmware_model import genome
    from ga_host.cli.common import MAX_SEED, check_count, check_out_file

    check_count("--seed", args.seed, 0, MAX_SEED)
    if args.out:
        check_out_file(args.out)
    genes = genome.dequantize(genome.quantize(genome.random_genes(np.random.default_rng(args.seed))))
    if args.out:
        try:
            genome.save_file(args.out, genes)
        except OSError as exc:
            raise UserError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        print(json.dumps(genome.to_json_obj(genes), indent=2))
    return 0


def _pack(args: argparse.Namespace) -> int:
    from firmware_model import genome
    from ga_host.cli.common import check_out_file, load_genome

    check_out_file(args.out)
    try:
        genes_q14 = load_genome(args.genome, "rover genome pack")
        image = genome.pack(genes_q14)
    except genome.GenomeError as exc:
        raise UserError(str(exc)) from exc
    try:
        Path(args.out).write_bytes(image)
    except OSError as exc:
        raise UserError(f"cannot write {args.out}: {exc.strerror or exc}") from exc
    print(f"wrote {args.out}: {len(image)} bytes, CRC32 {genome.image_crc(image):08X}", file=sys.stderr)
    return 0


def register(reg: Registry) -> None:
    p = reg.command(
        "genome", "random", "a random genome (paper ranges) as a JSON genome file", _random, group_help=GROUP_HELP
    )
    seed_arg(p, None, "RNG seed", required=True)
    out_arg(p, "FILE", "genome file to write (default: print to stdout)")
    p = reg.command("genome", "pack", "the exact binary image UDS downloads (header, 43 x int16 Q14, CRC32)", _pack)
    genome_arg(p)
    out_arg(p, "IMG", "image file to write", required=True)
