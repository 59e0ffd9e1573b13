"""``rover firmware run``, ``rover plant run``, ``rover hil`` and ``rover trace replay``: the HIL loop's commands.

* ``rover firmware run --bus SPEC`` -- the ECU as its own process (hil.ecu_node); runs until
  Ctrl-C / SIGTERM, or exits 3 with one line when its bus fails (e.g. the broker went away).
* ``rover plant run --bus SPEC ...`` -- the plant as its own process (hil.plant_node); exit 3 with
  one line when the ECU is lost or not ready.
* ``rover hil GENOME --bus SPEC ...`` -- the one-command bench (hil.bench); the JSON of
  ``rover eval`` plus ``faults``, ``ecu_state``, ``hil`` (loop figures), ``upload``, ``clean`` and
  ``disturbances``. A run that was not clean (watchdog trip / SAFE_STOP, E2E errors, missed or
  stale commands, a cycle jump, an ECUReset or session change the bench did not make) prints
  its JSON and then exits 1 with one line saying why, unless ``--allow-faults``.
* ``rover trace replay FILE [--genome G]`` -- a fresh ECU on the recorded sensor frames, every
  recorded MOTOR_CMD checked (hil.replay); the genome is the trace's own UDS download
  (hil.trace_genome) unless ``--genome`` overrides it; exit 1 on the first mismatch.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.control import DEFAULT_IMPL, IMPLS
from ga_host.cli.common import (
    add_trial_args,
    bus_arg,
    check_out_file,
    load_genome,
    quiet_arg,
    trace_input,
    trial_spec,
)
from ga_host.cli.registry import Registry, UserError, print_json

if TYPE_CHECKING:
    import can

    from hil.plant_run import PlantOptions


def _quiet_uds_logs() -> None:
    for name in ("UdsClient", "isotp", "Connection[rover-tester]", "can.interfaces.socketcand.socketcand"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _open(spec: str | None) -> can.BusABC:
    from bus.spec import BROKER_HINT, open_bus

    if spec is not None and spec.strip().split(":")[0] == "virtual":
        print(
            "rover: note: a virtual bus exists inside one process only; to reach this node from another "
            f"process {BROKER_HINT}",
            file=sys.stderr,
        )
    return open_bus(spec)  # BusSpecError is a BadInputError: one line, exit 2


def _plant_options(args: argparse.Namespace) -> PlantOptions:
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


# --- rover firmware run -------------------------------------------------------------------------
def _firmware_run(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from firmware_model.control import make_control_step
    from firmware_model.uds_security import parse_seed_source
    from hil.ecu_node import EcuNode, run_until_failed
    from hil.flash_file import default_flash_path, ecu_with_flash
    from hil.processes import terminate_as_interrupt

    terminate_as_interrupt()
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr)
    try:
        seeds = parse_seed_source(args.seed_source)
    except ValueError as exc:
        raise UserError(f"--seed-source: {exc}") from exc
    control = make_control_step(args.impl)  # CBuildError (2) when the C firmware cannot be built: one line
    flash = Path(args.flash) if args.flash else default_flash_path()
    ecu, server = ecu_with_flash(flash, time.monotonic(), seeds, control=control)
    bus = _open(args.bus)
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
    except KeyboardInterrupt:
        pass
    finally:
        node.stop()
        bus.shutdown()
        print(
            f"rover firmware: stopped in {node.ecu.state.name}; {node.stats}; faults {node.ecu.faults.as_dict()}",
            file=sys.stderr,
        )
    return 0


# --- rover plant run ----------------------------------------------------------------------------
def _plant_run(args: argparse.Namespace) -> int:
    from hil.plant_node import PlantNode
    from hil.processes import terminate_as_interrupt
    from plant.evaluate import run_json

    terminate_as_interrupt()
    spec = trial_spec(args)
    options = _plant_options(args)
    bus = _open(args.bus)
    try:
        node = PlantNode.from_spec(bus, spec, start_cycle=args.start_cycle, startup_timeout_s=args.wait_ecu, **options)
        run = node.run()  # EcuLostError / EcuNotReadyError are LoopLostErrors: one line, exit 3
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
        _print_result(out)
    return 0


def _nonzero(counters: dict[str, Any] | None) -> str:
    """``name=N`` of the counters that are not zero, or ``none``."""
    items = [f"{k}={v}" for k, v in sorted((counters or {}).items()) if v and k != "frames_sent"]
    return " ".join(items) or "none"


def _print_result(out: dict[str, Any], verbose: bool = False) -> None:
    """The run on stdout: fitness, one line per trial, then one line per process (plant, ECU) and the loop;
    ``verbose`` adds every counter of both."""
    print(
        f"fitness {out['fitness']:.6f}  exploration {100 * out['exploration']:.2f} % "
        f"(footprint; centre {100 * out['exploration_centre']:.2f} %)  "
        "terminations " + ", ".join(f"{k} {v}" for k, v in out["terminations"].items())
    )
    for i, (f, t) in enumerate(zip(out["trials"], out["causes"], strict=True)):
        print(f"  trial {i:>3}: fitness {f:.6f}  {t}")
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
        print(f"plant counters: {plant}")
        print(f"ECU counters:   {ecu}")


# --- rover hil ----------------------------------------------------------------------------------
def _hil(args: argparse.Namespace) -> int:
    from firmware_model.errors import CheckFailedError
    from hil.bench import run_hil
    from hil.processes import terminate_as_interrupt

    terminate_as_interrupt()
    _quiet_uds_logs()
    spec = trial_spec(args)
    options = _plant_options(args)
    if args.trace is not None:
        from bus.trace import TRACE_SUFFIXES

        if not args.trace.lower().endswith(TRACE_SUFFIXES):
            raise UserError(f"--trace {args.trace}: use one of {', '.join(TRACE_SUFFIXES)}")
        check_out_file(args.trace, "--trace")
    genes = load_genome(args.genome, "rover hil")
    if args.firmware_impl != "python":
        from firmware_model.control import make_control_step

        make_control_step(args.firmware_impl)  # build (or find) the C firmware here: CBuildError (2), one line
    # BusSpecError (2), HilError (1: upload refused, a process failed), LoopLostError (3): one line each
    from ga_host.progress import WorkProgress
    from hil.child import CHILD_LOG_ENV

    if args.verbose:  # the children's log lines too (broker connects and disconnects, ...)
        os.environ[CHILD_LOG_ENV] = "INFO"
    bar = WorkProgress("rover hil", spec.trials, "trials", quiet=args.quiet)
    try:
        run = run_hil(
            genes,
            args.bus,
            spec,
            trace=args.trace,
            plant_options=options,
            start_cycle=args.start_cycle,
            firmware_impl=args.firmware_impl,
            progress=lambda done, total: bar.add(done - bar.done),
        )
    finally:
        bar.close()
    extra = {"trace": args.trace} if args.trace else {}
    out = run.to_json(spec, genome=args.genome, threshold_q14=int(genes[-1]), firmware_impl=args.firmware_impl, **extra)
    if args.json:
        print_json(out)
    else:
        _print_result(out, args.verbose)
    reasons = run.disturbances()
    if reasons and not args.allow_faults:
        raise CheckFailedError(
            f"the HIL run was not clean ({'; '.join(reasons)}): its trials may differ from 'rover eval' "
            "(--allow-faults accepts a disturbed run)"
        )
    return 0


# --- rover trace replay ---------------------------------------------------------------------------
def _replay(args: argparse.Namespace) -> int:
    from bus.trace import read_trace
    from firmware_model.errors import CheckFailedError
    from hil.replay import replay
    from hil.trace_genome import TraceGenomeError, trace_genome

    path = trace_input(args.file)
    try:
        frames = list(read_trace(path))
    except (ValueError, OSError) as exc:
        raise UserError(f"{args.file}: cannot read trace: {exc}") from exc
    if not frames:
        raise UserError(f"{args.file}: empty trace (no frames)")
    found = None
    try:
        found = trace_genome(frames, args.file)
    except TraceGenomeError:
        if args.genome is None:
            raise
    if args.genome is not None:
        genes = load_genome(args.genome, "rover trace replay")
        if found is not None and not np.array_equal(genes, found.genes_q14):
            print(
                f"rover trace replay: warning: --genome {args.genome} (CRC32 {_crc(genes):08X}) differs from the "
                f"genome the trace downloaded (CRC32 {found.image_crc:08X}); replaying --genome",
                file=sys.stderr,
            )
        source = args.genome
    else:
        assert found is not None
        genes = found.genes_q14
        source = f"the trace's download (CRC32 {found.image_crc:08X})"
        if not found.consistent:
            announced = "no ECU_STATUS" if found.announced_crc is None else f"ECU_STATUS {found.announced_crc:08X}"
            print(
                f"rover trace replay: warning: the ECU did not announce the downloaded genome ({announced})",
                file=sys.stderr,
            )
    rep = replay(frames, genes)
    if args.json:
        print_json({**rep.as_dict(), "genome": source})
    else:
        print(f"genome: {source}")
        print(rep.summary())
    if rep.mismatches:
        m = rep.mismatches[0]
        raise CheckFailedError(
            f"trace replay: first mismatch at cycle {m['cycle']}: expected {m['expected']}, "
            f"got {m['got']} ({len(rep.mismatches)} mismatches)"
        )
    if rep.commands_checked == 0:
        raise CheckFailedError("trace replay: no MOTOR_CMD frames to check")
    return 0


def _crc(genes_q14: np.ndarray) -> int:
    from firmware_model import genome

    return genome.image_crc(genome.pack(genes_q14))


def _trial_args(p: argparse.ArgumentParser) -> None:
    add_trial_args(p)
    p.add_argument("--realtime", action="store_true", help="pace cycles at the cycle period (0.1 s)")
    p.add_argument(
        "--timeout",
        type=float,
        default=0.3,
        help="seconds without any ECU frame before the ECU counts as lost (default 0.3 = 3 cycles)",
    )
    p.add_argument("--drop-rate", type=float, default=0.0, help="probability of dropping each sensor frame")
    p.add_argument("--corrupt-rate", type=float, default=0.0, help="probability of a bit flip in each sensor frame")
    p.add_argument("--fault-seed", type=int, default=0, help="seed of the fault injection")
    p.add_argument("--start-cycle", type=int, default=0, help="first cycle counter value (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("-v", "--verbose", action="store_true", help="every counter of plant and ECU, and their logs")
    quiet_arg(p)


def register(reg: Registry) -> None:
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
        help="control step: python (the model, default) or c (the C firmware, host-built)",
    )
    p.add_argument(
        "--flash",
        metavar="FILE",
        help="the ECU's flash (active genome, SecurityAccess attempts and delay), kept across restarts "
        "(default $XDG_STATE_HOME/rover-hil/flash.json, i.e. ~/.local/state/rover-hil/flash.json)",
    )
    p.add_argument(
        "--seed-source",
        default="secrets",
        metavar="SRC",
        help="SecurityAccess seeds: secrets (default, unpredictable) or xorshift[:STATE] (reproducible, tests)",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    p = reg.command(
        "plant",
        "run",
        "the plant (one rover) as its own process on a bus, closed through the ECU",
        _plant_run,
        group_help="the plant (world and rover) on a bus",
    )
    bus_arg(p)
    _trial_args(p)
    p.add_argument(
        "--wait-ecu",
        type=float,
        default=5.0,
        metavar="S",
        help="seconds to wait for the ECU's first heartbeat (default 5)",
    )
    p = reg.command(None, "hil", "the same trials as 'rover eval', firmware and plant talking over the bus", _hil)
    p.add_argument("genome", metavar="GENOME", help="JSON genome file, binary image or run directory")
    bus_arg(p)
    _trial_args(p)
    p.add_argument("--trace", metavar="FILE", help="record every frame (.log candump, .asc, .blf)")
    p.add_argument(
        "--firmware-impl",
        choices=IMPLS,
        default=DEFAULT_IMPL,
        help="the ECU's control step: python (default) or c (the C firmware, host-built)",
    )
    p.add_argument(
        "--allow-faults",
        action="store_true",
        help="exit 0 from a disturbed run (fault injection): by default a run that was not clean exits 1",
    )
    p = reg.command(
        "trace", "replay", "re-run a fresh ECU on the recorded sensor frames; check every MOTOR_CMD", _replay
    )
    p.add_argument("file", metavar="FILE", help="trace file (.log, .asc, .blf; - reads a candump log on stdin)")
    p.add_argument(
        "--genome",
        metavar="G",
        help="replay this genome instead of the one the trace downloaded (JSON file, image or run directory)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
