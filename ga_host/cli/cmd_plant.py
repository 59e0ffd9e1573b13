"""``rover plant run``: the plant (one rover) as its own process on a bus, closed through the ECU.

``rover plant run --bus SPEC ...`` runs the trials through :class:`hil.plant_node.PlantNode` and prints
``rover eval``'s JSON plus the loop figures; exit 3 with one line when the ECU is lost or not ready.
"""

from __future__ import annotations

import argparse

from ga_host.cli.common import bus_arg, trial_spec
from ga_host.cli.loop_common import add_plant_args, open_node_bus, plant_options, print_result
from ga_host.cli.registry import Registry, print_json


def _plant_run(args: argparse.Namespace) -> int:
    from hil.plant_node import PlantNode
    from plant.evaluate import run_json

    spec = trial_spec(args)
    options = plant_options(args)
    bus = open_node_bus(args.bus)
    try:
        node = PlantNode.from_spec(bus, spec, start_cycle=args.start_cycle, startup_timeout_s=args.wait_ecu, **options)
        run = node.drive()  # EcuLostError / EcuNotReadyError are LoopLostErrors: one line, exit 3
    finally:
        bus.shutdown()
    summary = dict(run.summary())
    out = run_json(
        run.result,
        spec,
        faults={"plant": summary.pop("faults"), "ecu": summary.get("ecu_faults") or {}},
        ecu_state=summary.get("ecu_state"),
        hil=summary,
    )
    if args.json:
        print_json(out)
    else:
        print_result(out)
    return 0


def register(reg: Registry) -> None:
    p = reg.command(
        "plant",
        "run",
        "the plant (one rover) as its own process on a bus, closed through the ECU",
        _plant_run,
    )
    bus_arg(p)
    add_plant_args(p)
    p.add_argument(
        "--wait-ecu",
        type=float,
        default=5.0,
        metavar="S",
        help="seconds to wait for the ECU's first heartbeat (default 5)",
    )
