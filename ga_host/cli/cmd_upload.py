"""``rover upload GENOME|IMG --bus SPEC``: download a genome into a running ECU over UDS, like a flash tool.

A JSON genome file is quantized and packed first; a binary image (starts with
the genome magic) is sent exactly as it is, so the ECU's own verification
decides. Exit 0 when the ECU runs the image afterwards (CRC read back), 1 when
the ECU refused (the message names the step and the NRC) or did not answer,
2 for bad user input (unreadable file, bad bus spec).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from ga_host.cli.common import bus_arg
from ga_host.cli.registry import Registry, UserError, print_json


def _load_image(path: str) -> bytes:
    from firmware_model import genome
    from firmware_model.spec import GENOME_MAGIC

    p = Path(path)
    if not p.is_file():
        raise UserError(f"no such file: {path}")
    data = p.read_bytes()
    if data[: len(GENOME_MAGIC)] == GENOME_MAGIC:
        return data
    try:
        return genome.pack(genome.quantize(genome.load_file(p)))
    except genome.GenomeError as exc:
        raise UserError(f"not a genome file or image ({exc})") from exc  # exc names the file


def _upload(args: argparse.Namespace) -> int:
    from bus.spec import BusSpecError, open_bus
    from hil.tester import upload_image

    if args.timeout <= 0:
        raise UserError("--timeout must be positive")
    image = _load_image(args.genome)
    for name in ("UdsClient", "isotp", "Connection[rover-tester]"):  # the report says it all, once
        logging.getLogger(name).setLevel(logging.CRITICAL)
    try:
        bus = open_bus(args.bus)
    except BusSpecError as exc:
        raise UserError(str(exc)) from exc
    try:
        report = upload_image(bus, image, timeout=args.timeout)
    finally:
        bus.shutdown()
    if args.json:
        print_json(report.as_dict())
    else:
        for s in report.steps:
            print(f"  {'ok  ' if s.ok else 'FAIL'} {s.name}{': ' + s.detail if s.detail else ''}")
        if report.ok:
            print(report.summary())
    if not report.ok:
        print(f"rover: upload: {report.summary()}", file=sys.stderr)
        return 1
    return 0


def register(reg: Registry) -> None:
    p = reg.command(None, "upload", "download a genome (file or image) into a running ECU over UDS / ISO-TP", _upload)
    p.add_argument("genome", metavar="GENOME|IMG", help="JSON genome file or binary image (rover genome pack)")
    bus_arg(p)
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for each ECU response (default 2)")
    p.add_argument("--json", action="store_true", help="print one JSON object (the upload report) on stdout")
