"""``rover firmware run``, ``rover plant run``, ``rover hil`` and ``rover trace replay``: the HIL loop's commands.

* ``rover firmware run --bus SPEC`` -- the ECU as its own process (bus.ecu_node); runs until
  Ctrl-C / SIGTERM, or exits 1 with one line when its bus fails (e.g. the broker went away).
* ``rover plant run --bus SPEC ...`` -- the plant as its own process (plant.node); exit 3 with
  one line when the ECU is lost or not ready.
* ``rover hil GENOME --bus SPEC ...`` -- the one-command bench (ga_host.hil); the JSON of
  ``rover eval`` plus ``faults``, ``ecu_state``, ``hil`` (loop figures) and ``upload``.
* ``rover trace replay FILE --genome G`` -- a fresh ECU on the recorded sensor frames, every
  recorded MOTOR_CMD checked (bus.ecu_node.replay); exit 1 on the first mismatch.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from ga_host.cli.cmd_eval import check_run_args, load_genome
from ga_host.cli.registry import Registry, UserError, print_json

EXIT_ECU_LOST = 3
EXIT_FAILED = 1


def _terminate_as_interrupt() -> None:
    """SIGTERM behaves like Ctrl-C: finally blocks run and every child is stopped."""

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)


def _quiet_uds_logs() -> None:
    for name in ("UdsClient", "isotp", "Connection[rover-tester]", "can.interfaces.socketcand.socketcand"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _open(spec: str | None):  # -> can.BusABC
    from bus.spec import BusSpecError, open_bus

    if spec is not None and spec.strip().split(":")[0] == "virtual":
        print("rover: note: a virtual bus exists inside one process only; to reach this node from another "
              "process use 'rover bus serve' and socketcand://127.0.0.1:29536/can0", file=sys.stderr)
    try:
        return open_bus(spec)
    except BusSpecError as exc:
        raise UserError(str(exc)) from exc


def _check_args(args: argparse.Namespace) -> None:
    """``rover eval``'s checks of terrain / trials / cycles / seed, plus the plant's own flags."""
    check_run_args(args)
    if args.start_cycle < 0:
        raise UserError("--start-cycle must be >= 0")
    if getattr(args, "wait_ecu", 1.0) <= 0:
        raise UserError("--wait-ecu must be positive")
    for name in ("drop_rate", "corrupt_rate"):
        v = getattr(args, name, 0.0)
        if not 0.0 <= v <= 1.0:
            raise UserError(f"--{name.replace('_', '-')} must be in [0, 1]")
    if getattr(args, "drop_rate", 0.0) + getattr(args, "corrupt_rate", 0.0) > 1.0:
        raise UserError("--drop-rate + --corrupt-rate must be at most 1")
    if getattr(args, "timeout", 1.0) <= 0:
        raise UserError("--timeout must be positive")


# --- rover firmware run -------------------------------------------------------------------------
def _firmware_run(args: argparse.Namespace) -> int:
    from bus.ecu_node import EcuNode

    _terminate_as_interrupt()
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr)
    bus = _open(args.bus)
    node = EcuNode(bus)
    try:
        node.start()
        print(f"rover firmware: ECU on {args.bus or 'default bus'}, state {node.ecu.state.name} "
              "(Ctrl-C stops)", file=sys.stderr, flush=True)
        while not node.failed.wait(0.5):
            pass
        print(f"rover: error: bus failed under the ECU: {node.bus_error}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return 0
    finally:
        node.stop()
        bus.shutdown()
        print(f"rover firmware: stopped in {node.ecu.state.name}; {node.stats}; faults {node.ecu.faults.as_dict()}",
              file=sys.stderr)


# --- rover plant run ----------------------------------------------------------------------------
def _plant_run(args: argparse.Namespace) -> int:
    from ga_host.hil import eval_json
    from plant.node import EcuLostError, EcuNotReadyError, PlantNode

    _terminate_as_interrupt()
    _check_args(args)
    bus = _open(args.bus)
    try:
        node = PlantNode(bus, args.terrain, args.seed, args.trials, args.cycles, realtime=args.realtime,
                         timeout_s=args.timeout, drop_rate=args.drop_rate, corrupt_rate=args.corrupt_rate,
                         fault_seed=args.fault_seed, start_cycle=args.start_cycle,
                         startup_timeout_s=args.wait_ecu)
        try:
            run = node.run()
        except (EcuLostError, EcuNotReadyError) as exc:
            print(f"rover: error: {exc}", file=sys.stderr, flush=True)
            return EXIT_ECU_LOST
    finally:
        bus.shutdown()
    out = eval_json(run.result, seed=args.seed, terrain=args.terrain, cycles=args.cycles, n_trials=args.trials,
                    obstacle_squares=node.terrain.n_obstacle_squares)
    summary = run.summary()
    out["faults"] = {"plant": summary.pop("faults"), "ecu": summary.get("ecu_faults") or {}}
    out["ecu_state"] = summary.get("ecu_state")
    out["hil"] = summary
    if args.json:
        print_json(out)
    else:
        _print_result(out)
    return 0


def _print_result(out: dict) -> None:
    print(f"fitness {out['fitness']:.6f}  exploration {100 * out['exploration']:.2f} %  "
          f"terminations {out['terminations']}")
    for i, (f, t) in enumerate(zip(out["trials"], out["causes"], strict=True)):
        print(f"  trial {i:>3}: fitness {f:.6f}  {t}")
    h = out.get("hil") or {}
    lat = h.get("latency_s") or {}
    if h.get("cycles_per_s"):
        p50, p99 = lat.get("p50"), lat.get("p99")
        print(f"loop: {h['cycles']} cycles, {h['cycles_per_s']:.0f} cycles/s, latency p50 "
              f"{1e3 * (p50 or 0):.3f} ms p99 {1e3 * (p99 or 0):.3f} ms")
    faults = out.get("faults", {})
    print(f"faults: plant {faults.get('plant')}; ECU {faults.get('ecu')}; ECU state {out.get('ecu_state')}")


def _eval_meta(args: argparse.Namespace, genes) -> dict:
    """The keys ``rover eval --json`` adds around the results."""
    from plant.evaluate import get_terrain

    return {"genome": args.genome, "terrain": args.terrain, "seed": args.seed, "cycles": args.cycles,
            "n_trials": args.trials, "obstacle_squares": get_terrain(args.terrain).n_obstacle_squares,
            "threshold_q14": int(genes[-1])}


# --- rover hil ----------------------------------------------------------------------------------
def _hil(args: argparse.Namespace) -> int:
    from bus.spec import BusSpecError
    from ga_host.hil import HilError, run_hil

    _terminate_as_interrupt()
    _quiet_uds_logs()
    _check_args(args)
    if args.trace is not None:
        from bus.trace import TRACE_SUFFIXES

        if not args.trace.lower().endswith(TRACE_SUFFIXES):
            raise UserError(f"--trace {args.trace}: use one of {', '.join(TRACE_SUFFIXES)}")
    genes = load_genome(args.genome)
    options = {"realtime": args.realtime, "timeout_s": args.timeout, "drop_rate": args.drop_rate,
               "corrupt_rate": args.corrupt_rate, "fault_seed": args.fault_seed}
    try:
        run = run_hil(genes, args.bus, args.terrain, args.trials, args.cycles, args.seed, trace=args.trace,
                      plant_options=options, start_cycle=args.start_cycle)
    except BusSpecError as exc:
        raise UserError(str(exc)) from exc
    except HilError as exc:
        print(f"rover: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    out = run.to_json()
    out.update(_eval_meta(args, genes))
    injected = args.drop_rate > 0 or args.corrupt_rate > 0
    if not injected and not out["hil"].get("clean", True):
        print("rover hil: warning: the loop was not clean (missed or stale commands, or the ECU's watchdog "
              "tripped: a stalled bench?); these trials may differ from 'rover eval'", file=sys.stderr)
    if args.trace:
        out["trace"] = args.trace
    if args.json:
        print_json(out)
    else:
        _print_result(out)
    return 0


# --- rover trace replay ---------------------------------------------------------------------------
def _replay(args: argparse.Namespace) -> int:
    from bus.ecu_node import replay_trace
    from ga_host.cli.cmd_trace import _check_file

    _check_file(args.file)
    genes = load_genome(args.genome)
    try:
        rep = replay_trace(args.file, genes)
    except (ValueError, OSError) as exc:
        raise UserError(f"{args.file}: cannot read trace: {exc}") from exc
    if args.json:
        print_json(rep.as_dict())
    else:
        print(rep.summary())
    if rep.mismatches:
        m = rep.mismatches[0]
        print(f"rover: error: trace replay: first mismatch at cycle {m['cycle']}: expected {m['expected']}, "
              f"got {m['got']} ({len(rep.mismatches)} mismatches)", file=sys.stderr)
        return EXIT_FAILED
    if rep.commands_checked == 0:
        print("rover: error: trace replay: no MOTOR_CMD frames to check", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _bus_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", help="bus spec: virtual[:CH], socketcan:IFACE, socketcand://HOST:PORT/CH, IFACE:CH "
                   "(default: python-can configuration, else virtual)")


def _trial_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--terrain", default="original", help="original, rough or obstacles (default original)")
    p.add_argument("--trials", type=int, default=10, help="number of trials (default 10, as rover eval)")
    p.add_argument("--cycles", type=int, default=3000, help="cycles per trial (default 3000)")
    p.add_argument("--seed", type=int, default=0, help="trial seed: trial i of seed S is the same everywhere")
    p.add_argument("--realtime", action="store_true", help="pace cycles at the cycle period (0.1 s)")
    p.add_argument("--timeout", type=float, default=0.3,
                   help="seconds without any ECU frame before the ECU counts as lost (default 0.3 = 3 cycles)")
    p.add_argument("--drop-rate", type=float, default=0.0, help="probability of dropping each sensor frame")
    p.add_argument("--corrupt-rate", type=float, default=0.0, help="probability of a bit flip in each sensor frame")
    p.add_argument("--fault-seed", type=int, default=0, help="seed of the fault injection")
    p.add_argument("--start-cycle", type=int, default=0, help="first cycle counter value (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def register(reg: Registry) -> None:
    p = reg.command("firmware", "run", "the ECU as its own process on a bus (UDS download, sensor sets -> motor "
                    "commands, heartbeat, watchdog)", _firmware_run)
    _bus_arg(p)
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    p = reg.command("plant", "run", "the plant (one rover) as its own process on a bus, closed through the ECU",
                    _plant_run, group_help="the plant (world and rover) on a bus")
    _bus_arg(p)
    _trial_args(p)
    p.add_argument("--wait-ecu", type=float, default=5.0, metavar="S",
                   help="seconds to wait for the ECU's first heartbeat (default 5)")
    p = reg.command(None, "hil", "the same trials as 'rover eval', firmware and plant talking over the bus", _hil)
    p.add_argument("genome", metavar="GENOME", help="JSON genome file or binary image")
    _bus_arg(p)
    _trial_args(p)
    p.add_argument("--trace", metavar="FILE", help="record every frame (.log candump, .asc, .blf)")
    p = reg.command("trace", "replay", "re-run a fresh ECU on the recorded sensor frames; check every MOTOR_CMD",
                    _replay)
    p.add_argument("file", metavar="FILE", help="trace file (.log, .asc, .blf)")
    p.add_argument("--genome", required=True, metavar="G", help="the genome the ECU ran (JSON file or image)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
