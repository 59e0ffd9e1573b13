"""``rover genome random|pack``: make genome files and the binary image UDS downloads."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ga_host.cli.registry import Registry, UserError

GROUP_HELP = "genome files (JSON) and firmware images (binary)"


def _random(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from firmware_model import genome

    genes = genome.dequantize(genome.quantize(genome.random_genes(np.random.default_rng(args.seed))))
    if args.out:
        genome.save_file(args.out, genes)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        print(json.dumps(genome.to_json_obj(genes), indent=2))
    return 0


def _pack(args: argparse.Namespace) -> int:
    from firmware_model import genome

    try:
        genes_q14 = genome.load_any_q14(args.genome)
        image = genome.pack(genes_q14)
    except genome.GenomeError as exc:
        raise UserError(str(exc)) from exc
    Path(args.out).write_bytes(image)
    print(f"wrote {args.out}: {len(image)} bytes, CRC32 {genome.image_crc(image):08X}", file=sys.stderr)
    return 0


def register(reg: Registry) -> None:
    p = reg.command(
        "genome", "random", "a random genome (paper ranges) as a JSON genome file", _random, group_help=GROUP_HELP
    )
    p.add_argument("--seed", type=int, required=True, help="RNG seed")
    p.add_argument("--out", help="genome file to write (default: print to stdout)")
    p = reg.command("genome", "pack", "the exact binary image UDS downloads (header, 43 x int16 Q14, CRC32)", _pack)
    p.add_argument("genome", help="JSON genome file (or an image, re-packed)")
    p.add_argument("--out", required=True, help="image file to write")
