"""``rover upload GENOME|IMG --bus SPEC``: download a genome into a running ECU over UDS, like a flash tool.

A JSON genome file or a run directory (its hall-of-fame best, else its last
generation's best: :mod:`ga_host.genome_source`, said on stderr) is quantized and
packed first; a binary image (starts with the genome magic) is sent exactly as it
is, so the ECU's own verification decides. Exit 0 when the ECU runs the image afterwards (CRC read back), 1 when
the ECU refused (the message names the step and the NRC) or did not answer,
2 for bad user input (unreadable file, bad bus spec).
"""

from __future__ import annotations

import argparse
import logging
import sys

from ga_host.cli.common import bus_arg, load_genome_image
from ga_host.cli.flags import genome_arg, json_arg, timeout_arg
from ga_host.cli.registry import Registry, UserError, print_json


def _upload(args: argparse.Namespace) -> int:
    from bus.spec import BusSpecError, open_bus
    from hil.tester import upload_image

    if args.timeout <= 0:
        raise UserError("--timeout must be positive")
    image = load_genome_image(args.genome, "rover upload")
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
    genome_arg(
        p,
        "genome image (rover genome pack; sent exactly as it is), genome file (JSON) or run directory (its "
        "hall-of-fame best, else its last generation's best; stderr says which), packed",
    )
    bus_arg(p)
    timeout_arg(p, 2.0, "seconds to wait for each ECU response (default 2)")
    json_arg(p, "print one JSON object (the upload report) on stdout")
