"""Entry point of the bench's child processes: ``python -m hil.child broker|firmware|plant JOB``.

The bench (:mod:`hil.bench`) never runs the ``rover`` CLI as a child. A child gets its job as one
JSON object (the last argument), logs on stderr, and ends with one machine-readable line on
stdout and the exit code of its error family (:mod:`firmware_model.errors`)::

    {"ok": true, ...job results...}
    {"ok": false, "family": "LoopLostError", "exit_code": 3, "message": "ECU lost: ..."}

:func:`child_command` builds the argv, :func:`read_outcome` turns the line back into the
results or re-raises the same error family with the child's one-line message. SIGINT and SIGTERM stop a
child as they stop the ``rover`` command (:func:`firmware_model.errors.stop_on_signals`: ``finally`` blocks
run); a child dies with its parent (:func:`hil.processes.spawn`). A child imports python-can without its MF4
support (asammdf): seconds of start-up it never needs.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Callable, Mapping
from typing import Any

from bus.mf4_support import defer as defer_mf4_support

defer_mf4_support()  # a bench child never reads or writes .mf4 (the bench records in the parent): bus.mf4_support
import can  # noqa: E402

from firmware_model.errors import (  # noqa: E402
    EXIT_INTERRUPTED,
    BadInputError,
    CheckFailedError,
    LoopLostError,
    RoverError,
    stop_on_signals,
)

#: the families a child may report, by name
FAMILIES: dict[str, type[RoverError]] = {
    cls.__name__: cls for cls in (RoverError, BadInputError, CheckFailedError, LoopLostError)
}

#: environment variable naming the log level of the bench's children (``rover hil -v`` sets WARNING; default ERROR)
CHILD_LOG_ENV = "ROVER_CHILD_LOG_LEVEL"
JobResult = dict[str, Any]  #: a job's JSON results (merged into the outcome line)
TrialProgress = Callable[[int, int], None]  #: told (trials done, trials in all)
#: a plant child's progress line on stderr: ``PREFIX DONE TOTAL`` (the bench turns it into a progress call)
PROGRESS_PREFIX = "@rover-progress "


def child_command(job: str, args: Mapping[str, object]) -> list[str]:
    """argv running job ``job`` with ``args`` in a child of this interpreter (no reliance on PATH)."""
    if job not in JOBS:
        raise ValueError(f"unknown child job {job!r}")
    return [sys.executable, "-m", "hil.child", job, json.dumps(dict(args), sort_keys=True)]


def outcome_line(result: JobResult | None = None, error: RoverError | None = None) -> str:
    """The one line a child prints last."""
    if error is None:
        return json.dumps({"ok": True, **(result or {})}, sort_keys=True)
    family = next(cls.__name__ for cls in type(error).__mro__ if cls.__name__ in FAMILIES)
    return json.dumps({"ok": False, "family": family, "exit_code": error.exit_code, "message": str(error)})


def read_outcome(stdout: str, returncode: int | None) -> JobResult:
    """The results of a finished child, or its error re-raised as the same family (LoopLostError when the
    child died without a line, e.g. killed)."""
    lines = [line for line in stdout.splitlines() if line.startswith("{")]
    try:
        obj = json.loads(lines[-1]) if lines else None
    except json.JSONDecodeError:
        obj = None
    if not isinstance(obj, dict):
        raise LoopLostError(f"child process ended with code {returncode} and no outcome line")
    if obj.get("ok") is True and returncode == 0:
        return obj
    family = FAMILIES.get(str(obj.get("family")), LoopLostError)
    raise family(str(obj.get("message") or f"child process ended with code {returncode}"))


# --- the jobs ----------------------------------------------------------------------------------
#: a bench's broker ends itself this long after its last client left (or if none came after start)
BROKER_IDLE_EXIT_S = 1.0
BROKER_FIRST_CLIENT_S = 30.0


def _broker(args: Mapping[str, Any]) -> JobResult:
    """A broker that stays while it has clients and ends itself when idle (``idle_exit_s``): it outlives the
    bench that started it while another bench uses it, and never outlives its last client for long."""
    import time

    from bus.broker import Broker

    broker = Broker(str(args["host"]), int(args["port"]))
    idle_exit_s = float(args.get("idle_exit_s", BROKER_IDLE_EXIT_S))
    try:
        broker.start()
    except OSError as exc:
        raise BadInputError(f"cannot listen on {args['host']}:{args['port']}: {exc.strerror or exc}") from exc
    started = idle_since = time.monotonic()
    try:
        while True:
            time.sleep(0.1)  # a housekeeping period, not a synchronisation
            now = time.monotonic()
            if broker.client_count:
                idle_since = now
            elif broker.stats["connections"] == 0:
                if now - started > BROKER_FIRST_CLIENT_S:
                    break
            elif now - idle_since > idle_exit_s:
                break
    except KeyboardInterrupt:
        pass
    finally:
        broker.stop()
    return {"stats": dict(broker.stats)}


def _firmware(args: Mapping[str, Any]) -> JobResult:
    import time
    from pathlib import Path

    from bus.spec import open_bus
    from firmware_model.ecu import Ecu
    from firmware_model.uds_security import parse_seed_source
    from hil.ecu_node import EcuNode, run_until_failed
    from hil.firmware_impl import DEFAULT_IMPL, WHOLE_ECU_IMPLS, make_control_step
    from hil.flash_file import ecu_with_flash

    impl = str(args.get("impl", DEFAULT_IMPL))
    if impl in WHOLE_ECU_IMPLS:  # the whole ECU on the emulated board, bridged to the bus
        return _firmware_on_board(args)
    control = make_control_step(impl)  # CBuildError: a BadInputError
    seeds = parse_seed_source(str(args.get("seed_source", "secrets")))
    if args.get("flash"):
        ecu, server = ecu_with_flash(Path(args["flash"]), time.monotonic(), seeds, control=control)
    else:
        ecu, server = Ecu(control=control), None
    bus = open_bus(args.get("bus"))
    node = EcuNode(bus, ecu, server=server, uds_options={"seed_source": seeds})
    try:
        node.start()
        run_until_failed(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.stop()
        bus.shutdown()
    return {"state": node.ecu.state.name, "faults": node.ecu.faults.as_dict(), "stats": dict(node.stats)}


def _firmware_on_board(args: Mapping[str, Any]) -> JobResult:
    """The firmware job with the whole C ECU on QEMU mps2-an386 (firmware.pil.serve_bus): stopped by SIGTERM,
    it reports the board's state, faults and node counters; BoardLostError (exit 3) when QEMU dies."""
    from pathlib import Path

    from bus.spec import open_bus
    from firmware.pil import serve_bus
    from hil.flash_file import BoardFlashFile

    flash = BoardFlashFile(Path(args["flash"])) if args.get("flash") else None
    bus = open_bus(args.get("bus"))
    try:
        return serve_bus(bus, flash=flash)
    finally:
        bus.shutdown()


def _progress_line(done: int, total: int) -> None:
    print(f"{PROGRESS_PREFIX}{done} {total}", file=sys.stderr, flush=True)


def _plant(args: Mapping[str, Any]) -> JobResult:
    from bus.spec import open_bus
    from hil.plant_node import PlantNode
    from plant.evaluate import TrialSpec

    spec = TrialSpec(**args["spec"])
    bus = open_bus(args.get("bus"))
    try:
        node = PlantNode.from_spec(bus, spec, start_cycle=int(args.get("start_cycle", 0)), **args.get("options", {}))
        if args.get("progress"):
            node.on_trial = _progress_line
        run = node.drive()
    finally:
        bus.shutdown()
    return {"result": run.result.to_json(0), "loop": dict(run.summary())}


JOBS: dict[str, Callable[[Mapping[str, Any]], JobResult]] = {"broker": _broker, "firmware": _firmware, "plant": _plant}


def main(argv: list[str] | None = None) -> int:
    """Run one job; prints the outcome line, returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    with stop_on_signals():  # the rover command's signal policy: SIGINT / SIGTERM run every finally
        return _main(argv)


def _main(argv: list[str]) -> int:
    # a child's own log lines (a broker's "client ... disconnecting") are detail: errors only unless asked
    level = os.environ.get(CHILD_LOG_ENV, "ERROR").upper()
    logging.basicConfig(level=getattr(logging, level, logging.ERROR), stream=sys.stderr, format="%(name)s: %(message)s")
    try:
        if len(argv) != 2 or argv[0] not in JOBS:
            raise BadInputError(f"usage: python -m hil.child {{{'|'.join(JOBS)}}} JOB_JSON (got {argv!r})")
        try:
            args = json.loads(argv[1])
        except json.JSONDecodeError as exc:
            raise BadInputError(f"job is not JSON: {exc}") from exc
        result = JOBS[argv[0]](args)
    except (can.CanError, OSError) as exc:  # the bus failed under the job (e.g. the broker was killed)
        lost = LoopLostError(f"{argv[0]}: the bus failed: {exc}")
        print(outcome_line(error=lost), flush=True)
        return lost.exit_code
    except RoverError as exc:  # the outcome line carries it: the parent prints it once
        print(outcome_line(error=exc), flush=True)
        return exc.exit_code
    except KeyboardInterrupt:
        print(outcome_line(error=LoopLostError("interrupted")), flush=True)
        return EXIT_INTERRUPTED
    print(outcome_line(result), flush=True)
    return 0


def exit_now(code: int) -> None:
    """End the plant child without the interpreter's teardown, once its outcome line is out and its bus closed.

    With the plant's compiled kernels loaded the teardown takes 0.1-0.3 s, and the bench reads
    the ECU by UDS only after the child has ended: the ECU's watchdog (3 cycles, 0.3 s) must not
    run out in between. Logging is flushed first; every job closes its bus in a ``finally``.
    """
    import logging
    import os

    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    code = main()
    if sys.argv[1:2] == ["plant"]:
        exit_now(code)  # the bench reads the ECU as soon as the plant has ended
    sys.exit(code)
