"""``rover uds --bus SPEC read-did DID... | reset [hard|soft] | session N | scan``: a tester's everyday requests.

udsoncan's client over the project's ISO-TP link (0x7E0 / 0x7E8, :mod:`hil.uds_requests`), one line per
answer on stdout (``--json``: one JSON object, every answer in its ``answers`` list). Exit 0 when the ECU
answered every request positively (``scan``: answered at all; refusals are what a scan looks for), 1 when
it refused one (the line names the NRC), 2 for bad input, 3 when no ECU answers (one line naming the bus).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

from firmware_model.errors import EXIT_CHECK_FAILED, EXIT_OK, LoopLostError
from ga_host.cli.common import bus_arg
from ga_host.cli.flags import flag, timeout_arg
from ga_host.cli.loop_common import quiet_uds_logs
from ga_host.cli.registry import Registry, UserError, print_json

if TYPE_CHECKING:
    from hil.uds_requests import UdsAnswer

#: the sessions by name (ISO 14229-1's sub-functions of 0x10); any other number 0x01..0x7F goes as it is
SESSION_NAMES = {"default": 0x01, "programming": 0x02, "extended": 0x03}
MAX_SUBFUNCTION = 0x7F  #: bit 0x80 of a sub-function is suppressPosRspMsgIndicationBit, not part of the number
#: the service ids a scan probes besides the server's own: ISO 14229-1's services 0x10..0x3E
DEFAULT_PROBE_SIDS = "0x10-0x3E"
JSON_HELP = "print one JSON object: the bus, the request and every answer in 'answers' (not one object per answer)"


class NoEcuAnswerError(LoopLostError):
    """No ECU answered on the bus (exit 3, as for an ECU lost)."""


def _number(text: str, what: str, hi: int) -> int:
    """``0x..`` hex or decimal, 0..hi, else one UserError line."""
    try:
        value = int(text, 0)
    except ValueError:
        raise UserError(f"{what} {text!r}: not a number (hex 0x.. or decimal)") from None
    if not 0 <= value <= hi:
        raise UserError(f"{what} {text!r} is out of range 0..0x{hi:X}")
    return value


def _did_key(name: str) -> str:
    return " ".join(name.lower().replace("-", " ").replace("_", " ").split())


def parse_did(text: str) -> int:
    """A DID argument: its number (0xF195 or 61845) or its name in the DID table (``software-version``)."""
    from firmware_model.uds_dids import DIDS

    by_name = {_did_key(d.name): d.did for d in DIDS}
    if _did_key(text) in by_name:
        return by_name[_did_key(text)]
    if not text[:1].isdigit():
        names = ", ".join(f"0x{d.did:04X} {d.name.replace(' ', '-')}" for d in DIDS)
        raise UserError(f"DID {text!r}: not a number and not a DID of the table ({names})")
    return _number(text, "DID", 0xFFFF)


def parse_session(text: str) -> int:
    """A session argument: 1 / 0x03 / default / programming / extended."""
    if text.lower() in SESSION_NAMES:
        return SESSION_NAMES[text.lower()]
    if not text[:1].isdigit():
        raise UserError(f"session {text!r}: a number 0x01..0x7F or one of {', '.join(SESSION_NAMES)}")
    value = _number(text, "session", MAX_SUBFUNCTION)
    if value == 0:
        raise UserError("session 0 is not a session (0x01 default, 0x02 programming, 0x03 extended)")
    return value


def parse_sid_range(text: str) -> range:
    """``LO-HI`` (hex or decimal, 0x00..0xFF) -> the service ids to probe."""
    lo, sep, hi = text.partition("-")
    if not sep:
        raise UserError(f"--sids {text!r}: expected LO-HI, e.g. 0x10-0x3E")
    first, last = _number(lo, "--sids", 0xFF), _number(hi, "--sids", 0xFF)
    if first > last:
        raise UserError(f"--sids {text!r}: LO is above HI")
    return range(first, last + 1)


def _bus_name(spec: str | None, bus: Any) -> str:
    return spec or f"python-can's configured bus ({bus.channel_info})"


def _run(args: argparse.Namespace) -> list[UdsAnswer]:
    """Open the bus and the client, send the action's requests; the answers in order."""
    from bus.spec import open_bus
    from hil import uds_requests
    from hil.tester import open_client

    if args.timeout <= 0:
        raise UserError("--timeout must be positive")
    action = args.uds_action
    dids = [parse_did(d) for d in args.did] if action == "read-did" else []
    session = parse_session(args.session) if action == "session" else 0
    sids = parse_sid_range(args.sids) if action == "scan" else range(0)
    quiet_uds_logs()
    bus = open_bus(args.bus)  # BusSpecError: one line, exit 2
    where = _bus_name(args.bus, bus)
    answers: list[UdsAnswer] = []
    try:
        with open_client(bus, timeout=args.timeout) as client:
            if action == "read-did":
                for did in dids:
                    answers.append(uds_requests.read_did(client, did))
                    if answers[-1].outcome == uds_requests.NO_ANSWER:
                        break
            elif action == "reset":
                answers.append(uds_requests.ecu_reset(client, args.kind))
            elif action == "session":
                answers.append(uds_requests.change_session(client, session))
            else:
                answers = uds_requests.scan(client, sids, args.timeout)
    finally:
        bus.shutdown()
    if all(a.outcome == uds_requests.NO_ANSWER for a in answers) or (
        action != "scan" and answers[-1].outcome == uds_requests.NO_ANSWER
    ):
        if answered := [a for a in answers if a.outcome != uds_requests.NO_ANSWER]:
            _print(args, where, answered)
        raise NoEcuAnswerError(
            f"no answer from an ECU on {where} within {args.timeout:g} s ({answers[-1].request}); "
            "is 'rover firmware run' on that bus?"
        )
    _print(args, where, answers)
    return answers


def _print(args: argparse.Namespace, where: str, answers: list[UdsAnswer]) -> None:
    if args.json:
        print_json({"bus": where, "request": args.uds_action, "answers": [a.as_dict() for a in answers]})
        return
    if args.uds_action != "scan":
        for a in answers:
            print(a.line())
        return
    not_supported = [a for a in answers if a.verdict == "not supported"]
    for a in answers:
        if a not in not_supported:
            print(a.line())
    if not_supported:
        sids = ", ".join(f"0x{a.sid:02X}" for a in not_supported)
        print(f"not supported ({not_supported[0].refusal()}): {len(not_supported)} service ids: {sids}")


def _uds(args: argparse.Namespace) -> int:
    if getattr(args, "uds_action", None) is None:
        raise UserError("uds: name a request: read-did DID, reset [hard|soft], session N or scan")
    answers = _run(args)
    if args.uds_action == "scan" or all(a.ok for a in answers):
        return EXIT_OK
    refused = next(a for a in answers if not a.ok)
    print(f"rover: uds: {refused.request} refused: {refused.refusal()}", file=sys.stderr)
    return EXIT_CHECK_FAILED


def _output_args(p: argparse.ArgumentParser, suppress: bool) -> None:
    """--timeout and --json, before the request (defaults) and after it (``suppress``: only when given)."""
    default: Any = argparse.SUPPRESS
    timeout_arg(p, default if suppress else 2.0, "seconds to wait for each ECU answer (default 2)")
    flag(p, "json", action="store_true", default=default if suppress else False, help=JSON_HELP)


def register(reg: Registry) -> None:
    p = reg.command(
        None,
        "uds",
        "a tester's everyday UDS requests to a running ECU (read a DID, reset, session, scan), one line per answer",
        _uds,
    )
    bus_arg(p)
    _output_args(p, suppress=False)
    sub = p.add_subparsers(dest="uds_action", metavar="REQUEST")

    def request(name: str, help: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help, description=help)

    r = request("read-did", "ReadDataByIdentifier 0x22, one request per DID")
    r.add_argument(
        "did", nargs="+", metavar="DID", help="a DID number (0xF195 or 61845) or its name (software-version)"
    )
    _output_args(r, suppress=True)
    r = request("reset", "ECUReset 0x11: hard (0x01, the default) or soft (0x03)")
    r.add_argument("kind", nargs="?", choices=("hard", "soft"), default="hard", help="reset type (default hard)")
    _output_args(r, suppress=True)
    r = request(
        "session",
        "DiagnosticSessionControl 0x10: 1 default, 2 programming, 3 extended (by number or name); the ECU "
        "falls back to default 5 s (S3) after the last request",
    )
    r.add_argument("session", metavar="N", help="session number (1, 0x03) or name (default, programming, extended)")
    _output_args(r, suppress=True)
    r = request(
        "scan",
        "read every DID of the table and probe the service ids the ECU knows and --sids with the bare id",
    )
    r.add_argument(
        "--sids",
        default=DEFAULT_PROBE_SIDS,
        metavar="LO-HI",
        help=f"service ids to probe besides the server's own (default {DEFAULT_PROBE_SIDS})",
    )
    _output_args(r, suppress=True)
