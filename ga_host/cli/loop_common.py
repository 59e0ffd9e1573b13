"""What the commands of the HIL loop share (``rover hil``, ``rover plant run``, ``rover firmware run``).

A node's bus (with the note that a ``virtual`` bus stays inside one process), the plant's own flags and
their checks, the UDS loggers kept quiet, and the text form of a run (fitness, trials, plant, ECU, loop).
The trials' part of it, :func:`print_trials`, is ``rover eval``'s too: the same trials print the same
lines, fields and decimals on the fast path and over the bus.
"""

from __future__ import annotations

import argparse
import logging
import sys
from typing import TYPE_CHECKING, Any

from ga_host.cli.common import add_trial_args
from ga_host.cli.flags import json_arg, quiet_arg, timeout_arg, verbose_arg
from ga_host.cli.registry import UserError

if TYPE_CHECKING:
    import can

    from hil.plant_outcome import PlantOptions


def quiet_uds_logs() -> None:
    """The UDS client's, ISO-TP's and the socketcand client's loggers only say what breaks."""
    for name in ("UdsClient", "isotp", "Connection[rover-tester]", "can.interfaces.socketcand.socketcand"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def open_node_bus(spec: str | None) -> can.BusABC:
    """The bus of a node of its own (``--bus``); a ``virtual`` spec gets a note on stderr (one process only)."""
    from bus.spec import BROKER_HINT, open_bus, spec_interface

    if spec_interface(spec) == "virtual":
        print(
            "rover: note: a virtual bus exists inside one process only; to reach this node from another "
            f"process {BROKER_HINT}",
            file=sys.stderr,
        )
    return open_bus(spec)  # BusSpecError is a BadInputError: one line, exit 2


def plant_options(args: argparse.Namespace) -> PlantOptions:
    """The plant's own flags, checked (one clear line on error)."""
    if args.start_cycle < 0:
        raise UserError("--start-cycle must be >= 0")
    if getattr(args, "wait_ecu", 1.0) <= 0:
        raise UserError("--wait-ecu must be positive")
    for name in ("drop_rate", "corrupt_rate"):
        v = getattr(args, name, 0.0)
        if not 0.0 <= v <= 1.0:
            raise UserError(f"--{name.replace('_', '-')} must be in [0, 1]")
    if args.drop_rate + args.corrupt_rate > 1.0:
        raise UserError("--drop-rate + --corrupt-rate must be at most 1")
    if args.timeout <= 0:
        raise UserError("--timeout must be positive")
    return {
        "realtime": args.realtime,
        "timeout_s": args.timeout,
        "drop_rate": args.drop_rate,
        "corrupt_rate": args.corrupt_rate,
        "fault_seed": args.fault_seed,
    }


def add_plant_args(p: argparse.ArgumentParser) -> None:
    """The trials and the plant's own flags (pacing, ECU timeout, fault injection, first cycle), ``--json``,
    ``-v`` and ``-q``."""
    add_trial_args(p)
    p.add_argument("--realtime", action="store_true", help="pace cycles at the cycle period (0.1 s)")
    timeout_arg(p, 0.3, "seconds without any ECU frame before the ECU counts as lost (default 0.3 = 3 cycles)")
    p.add_argument("--drop-rate", type=float, default=0.0, help="probability of dropping each sensor frame")
    p.add_argument("--corrupt-rate", type=float, default=0.0, help="probability of a bit flip in each sensor frame")
    p.add_argument("--fault-seed", type=int, default=0, help="seed of the fault injection")
    p.add_argument("--start-cycle", type=int, default=0, help="first cycle counter value (default 0)")
    json_arg(p)
    verbose_arg(p, "every counter of plant and ECU, and their logs")
    quiet_arg(p)


def _nonzero(counters: dict[str, int] | None) -> str:
    """``name=N`` of the counters that are not zero (but frames_sent), or ``none``."""
    from firmware_model.ecu import counters_text

    return counters_text(dict(sorted((counters or {}).items())), skip=("frames_sent",))


def print_trials(run: dict[str, Any]) -> None:
    """The trials of a run's JSON (``plant.evaluate.run_json``: ``rover eval``'s and ``rover hil``'s) on stdout:
    fitness, exploration, how the trials ended, then one line per trial -- the one text form of them."""
    import numpy as np

    from firmware_model.spec import N_GRID_SQUARES
    from plant.arena import load_terrain

    free = N_GRID_SQUARES - load_terrain(run["terrain"], run["arena_seed"]).n_obstacle_squares
    print(f"fitness     {run['fitness']:.4f}  (paper eq. 2, mean of {len(run['trials'])} trials)")
    print(
        f"exploration {100 * run['exploration']:.1f} % (footprint; centre {100 * run['exploration_centre']:.1f} %)"
        f"  (eq. 3; {free} free squares)"
    )
    print("terminated  " + ", ".join(f"{k} {v}" for k, v in run["terminations"].items()))
    for i, (f, cause) in enumerate(zip(run["trials"], run["causes"], strict=True)):
        x, y, h = run["final_poses"][i]
        print(
            f"  trial {i:3d}: fitness {f:.4f}  {cause:8s} after {run['cycles_run'][i]:5d} cycles"
            f"  at ({x:5.1f}, {y:5.1f}) m, heading {np.degrees(h) % 360:5.1f} deg"
        )


def print_result(out: dict[str, Any], verbose: bool = False) -> None:
    """The run on stdout: its trials (:func:`print_trials`), then one line per process (plant, ECU) and the
    loop; ``verbose`` adds every counter of both."""
    print_trials(out)
    h = out.get("hil") or {}
    lat = h.get("latency_s") or {}
    faults = out.get("faults", {})
    plant, ecu = faults.get("plant") or {}, faults.get("ecu") or {}
    print(f"plant: {plant.get('frames_sent', 0)} frames sent; faults {_nonzero(plant)}")
    print(f"ECU:   state {out.get('ecu_state')}; faults {_nonzero(ecu)}")
    if h.get("cycles_per_s"):
        p50, p99 = lat.get("p50"), lat.get("p99")
        print(
            f"loop:  {h['cycles']} cycles, {h['cycles_per_s']:.0f} cycles/s, latency p50 "
            f"{1e3 * (p50 or 0):.3f} ms p99 {1e3 * (p99 or 0):.3f} ms"
        )
    if verbose:
        print("plant counters: " + " ".join(f"{k}={v}" for k, v in sorted(plant.items())))
        print("ECU counters:   " + " ".join(f"{k}={v}" for k, v in sorted(ecu.items())))
