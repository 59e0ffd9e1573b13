"""``rover hil``: the one-command bench (:func:`hil.bench.run_bench`).

``rover hil GENOME --bus SPEC ...`` prints the JSON of ``rover eval`` plus ``faults``, ``ecu_state``,
``hil`` (loop figures), ``upload``, ``clean`` and ``disturbances``. A run that was not clean (watchdog
trip / SAFE_STOP, E2E errors, forged or repeated frames on either side, missed or stale commands, a cycle
jump, an ECUReset or session change the bench did not make) prints its JSON and then exits 1 with one line
saying why, unless ``--allow-faults``.
"""

from __future__ import annotations

import argparse
import os

from bus.trace_formats import TRACE_FORMATS_HELP
from ga_host.cli.common import bus_arg, check_out_file, load_genome, trial_spec
from ga_host.cli.flags import firmware_impl_arg, genome_arg
from ga_host.cli.loop_common import add_plant_args, plant_options, print_result, quiet_uds_logs
from ga_host.cli.registry import Registry, UserError, print_json


def _hil(args: argparse.Namespace) -> int:
    from firmware_model.errors import CheckFailedError
    from hil.bench import run_bench

    quiet_uds_logs()
    spec = trial_spec(args)
    options = plant_options(args)
    if args.paced:
        if args.realtime:
            raise UserError("--paced and --realtime are two pacings: give one")
        options["paced"] = True
    if args.trace is not None:
        from bus.trace_formats import trace_format

        trace_format(args.trace, "--trace")  # TraceError: one line, exit 2
        check_out_file(args.trace, "--trace")
    genes = load_genome(args.genome, "rover hil")
    if args.firmware_impl != "python":
        from hil.firmware_impl import check_impl

        check_impl(args.firmware_impl)  # build (or find) the C firmware / board image here: CBuildError (2), one line
    # BusSpecError (2), HilError (1: upload refused, a process failed), LoopLostError (3): one line each
    from ga_host.progress import WorkProgress
    from hil.child import CHILD_LOG_ENV

    if args.verbose:  # the children's log lines too (broker connects and disconnects, ...)
        os.environ[CHILD_LOG_ENV] = "INFO"
    bar = WorkProgress("rover hil", spec.trials, "trials", quiet=args.quiet)
    try:
        outcome = run_bench(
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
    out = outcome.to_json(
        spec, genome=args.genome, threshold_q14=int(genes[-1]), firmware_impl=args.firmware_impl, **extra
    )
    if args.json:
        print_json(out)
    else:
        print_result(out, args.verbose)
    reasons = outcome.disturbances()
    if reasons and not args.allow_faults:
        raise CheckFailedError(
            f"the HIL run was not clean ({'; '.join(reasons)}): its trials may differ from 'rover eval' "
            "(--allow-faults accepts a disturbed run)"
        )
    return 0


def register(reg: Registry) -> None:
    p = reg.command(None, "hil", "the same trials as 'rover eval', firmware and plant talking over the bus", _hil)
    genome_arg(p)
    bus_arg(p)
    add_plant_args(p)
    p.add_argument(
        "--paced",
        action="store_true",
        help="start cycles at the cycle period as --realtime does, but wait for each command (a late one "
        "stretches its cycle, it is not missed)",
    )
    p.add_argument("--trace", metavar="FILE", help=f"record every frame ({TRACE_FORMATS_HELP})")
    firmware_impl_arg(p)
    p.add_argument(
        "--allow-faults",
        action="store_true",
        help="exit 0 from a disturbed run (fault injection): by default a run that was not clean exits 1",
    )
