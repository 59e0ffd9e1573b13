"""``rover bus serve`` (the socketcand-protocol broker that lets processes share a bus) and ``rover bus dbc``."""

from __future__ import annotations

import argparse
import sys

from bus.broker_core import (
    BEACON_PORT,
    DEFAULT_HANDSHAKE_TIMEOUT_S,
    DEFAULT_HOST,
    DEFAULT_MAX_CONNECTIONS,
    DEFAULT_MAX_QUEUE_BYTES,
    DEFAULT_MEMORY_BUDGET_BYTES,
    DEFAULT_PORT,
)
from bus.broker_limits import BITRATES
from ga_host.cli.flags import json_arg, verbose_arg
from ga_host.cli.registry import Registry, UserError, print_json

GROUP_HELP = "the CAN bus: the socketcand broker, the DBC"
DEFAULT_MAX_QUEUE_KIB = DEFAULT_MAX_QUEUE_BYTES >> 10
DEFAULT_MEMORY_BUDGET_MIB = DEFAULT_MEMORY_BUDGET_BYTES >> 20


def _serve(args: argparse.Namespace) -> int:
    import logging

    from bus.broker import Broker
    from bus.broker_core import BROKER_IPV4_ONLY, is_ipv6_address
    from firmware_model.ecu import counters_text

    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        stream=sys.stderr,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    if not 0 <= args.port <= 65535:
        raise UserError(f"--port {args.port}: must be 0..65535")
    if args.max_queue_kib < 1:
        raise UserError("--max-queue-kib must be at least 1")
    if args.memory_budget_mib < 1 or args.max_connections < 1 or args.handshake_timeout <= 0:
        raise UserError("--memory-budget-mib and --max-connections must be at least 1, --handshake-timeout > 0")
    if args.bitrate is not None and args.bitrate not in BITRATES:
        raise UserError(f"--bitrate {args.bitrate}: one of {', '.join(map(str, BITRATES))}")
    if is_ipv6_address(args.host):
        raise UserError(f"--host {args.host}: {BROKER_IPV4_ONLY}; use --host 127.0.0.1 (loopback)")
    broker = Broker(
        args.host,
        args.port,
        max_queue_bytes=args.max_queue_kib * 1024,
        memory_budget_bytes=args.memory_budget_mib << 20,
        max_connections=args.max_connections,
        handshake_timeout_s=args.handshake_timeout,
        bitrate=args.bitrate,
        beacon_port=(args.beacon_port or BEACON_PORT) if args.beacon else None,
    )
    try:
        broker.bind()
    except OSError as exc:
        raise UserError(f"cannot listen on {args.host}:{args.port}: {exc.strerror or exc}") from exc
    if args.host not in ("127.0.0.1", "localhost"):
        print(f"rover bus: warning: listening on {args.host}, not loopback only", file=sys.stderr)
    try:  # a signal right after the "serving" line still gets the "stopped" line
        url = broker.url("CHANNEL")
        print(f"rover bus: serving {url} (any channel name; Ctrl-C stops)", file=sys.stderr, flush=True)
        broker.serve_forever()  # until SIGINT / SIGTERM: the CLI's KeyboardInterrupt (exit 130); its loop closes up
    finally:
        print(f"rover bus: stopped; counters {counters_text(broker.stats)}", file=sys.stderr)
    return 0


def _dbc(args: argparse.Namespace) -> int:
    from bus.dbc import dbc_path, load_db

    if args.json:
        print_json(
            {
                "path": dbc_path(),
                "messages": {
                    m.name: {"id": m.frame_id, "length": m.length, "cycle_time_ms": m.cycle_time}
                    for m in load_db().messages
                },
            }
        )
    else:
        print(dbc_path())
    return 0


def register(reg: Registry) -> None:
    p = reg.command(
        "bus", "dbc", "path of the packaged DBC (for cantools, can.viewer, ...)", _dbc, group_help=GROUP_HELP
    )
    json_arg(p, "print one JSON object: path and messages")
    p = reg.command(
        "bus",
        "serve",
        "socketcand-protocol broker: python-can 'socketcand' clients share a bus",
        _serve,
        group_help=GROUP_HELP,
    )
    p.add_argument("--host", default=DEFAULT_HOST, help=f"address to listen on (default {DEFAULT_HOST}, loopback)")
    p.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT}; 0 = any free port)"
    )
    p.add_argument(
        "--max-queue-kib",
        type=int,
        default=DEFAULT_MAX_QUEUE_KIB,
        help="per-client output queue bound; frames beyond it are dropped and counted "
        f"(default {DEFAULT_MAX_QUEUE_KIB})",
    )
    p.add_argument(
        "--memory-budget-mib",
        type=int,
        default=DEFAULT_MEMORY_BUDGET_MIB,
        help="all clients' queues together; beyond it the slowest client's oldest lines go "
        f"(default {DEFAULT_MEMORY_BUDGET_MIB})",
    )
    p.add_argument(
        "--max-connections",
        type=int,
        default=DEFAULT_MAX_CONNECTIONS,
        help=f"more are refused with an error (default {DEFAULT_MAX_CONNECTIONS})",
    )
    p.add_argument(
        "--handshake-timeout",
        type=float,
        default=DEFAULT_HANDSHAKE_TIMEOUT_S,
        help=f"seconds a client has to '< open >' a bus (default {DEFAULT_HANDSHAKE_TIMEOUT_S:g})",
    )
    p.add_argument(
        "--bitrate",
        type=int,
        default=None,
        help=f"emulate a CAN bus of this bit rate ({'|'.join(map(str, BITRATES))}): frames leave no faster, "
        "lowest id first (default: no emulation)",
    )
    p.add_argument(
        "--beacon", action="store_true", help="send socketcand's discovery beacon, to 127.0.0.1 only (never broadcast)"
    )
    p.add_argument("--beacon-port", type=int, default=None, help=f"UDP port of the beacon (default {BEACON_PORT})")
    verbose_arg(p, "log every connect and disconnect")
