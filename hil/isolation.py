"""Bench isolation: which bus a bench uses (:func:`resolve_spec`), a channel of the bench's own, a fresh one for
a retry (:func:`fresh_channel`), and no start on a channel where another ECU already talks.

Two ECUs on one channel would both answer on 0x7E8 and both send MOTOR_CMD, and the upload would
fail with another bench's NRC. So a ``socketcand://HOST:PORT`` spec without a channel gets
``hil<pid>`` (:func:`own_channel`), and before its firmware starts a bench listens for
``BUSY_LISTEN_S`` (over three heartbeat periods) and refuses (:class:`ChannelBusyError`, exit 2)
if any frame only an ECU sends is on the channel (:func:`refuse_busy_channel`).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Mapping

import can

from bus import dbc
from bus.broker_protocol import MAX_CHANNEL_NAME
from bus.spec import parse_spec, spec_interface
from firmware_model.errors import BadInputError

BUSY_LISTEN_S = 0.35  #: > 3 heartbeat periods: an ECU on the channel shows itself within this
BUSY_DRAIN_FRAMES = 1000  #: frames already received that are still read once the listening window is over
#: the frames only an ECU sends (MOTOR_CMD, ECU_STATUS, ECU_FAULTS, DIAG_RESP)
ECU_FRAME_IDS = frozenset(dbc.frame_id(n) for n in ("MOTOR_CMD", *dbc.STATUS_FRAMES)) | {dbc.diag_ids()[1]}


class ChannelBusyError(BadInputError):
    """Another ECU already sends on the bench's channel (two ECUs would answer on one set of ids)."""


def resolve_spec(spec: str | None) -> str | None:
    """``--bus`` as given; with none, python-can's configuration (``CAN_INTERFACE``, ``~/.canrc``): None to
    let every process read it, or ``virtual[:CH]`` when it names the virtual interface or nothing at all."""
    if spec is not None:
        return spec.strip()
    config: Mapping[str, object]
    try:
        config = can.util.load_config()
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError):
        config = {}
    interface = config.get("interface") if config else None
    if interface in (None, "virtual"):
        channel = config.get("channel") if config else None
        return f"virtual:{channel}" if channel else "virtual"
    return None


def _own_channel_name() -> str:
    return f"hil{os.getpid()}"


def own_channel(spec: str | None) -> str | None:
    """A socketcand spec without a channel (any form) -> the same with this process's own channel, ``hil<pid>``."""
    if spec is None or spec_interface(spec) != "socketcand":
        return spec
    config = parse_spec(spec)
    return spec if config.channel else dataclasses.replace(config, channel=_own_channel_name()).to_spec()


def fresh_channel(spec: str | None, attempt: int) -> str | None:
    """The channel of a bench's ``attempt``-th retry (0: ``spec`` itself), where a disturbed run is run again:
    ``virtual:CH`` -> ``virtual:CH-rN``, ``socketcand://HOST:PORT/CH`` -> ``.../CH-rN`` (cut to the socketcand
    channel length: :data:`bus.broker_protocol.MAX_CHANNEL_NAME`). A spec whose channel is not ours to
    choose (a kernel interface, a real adapter, python-can's configuration) is given back as it is."""
    if attempt == 0 or spec is None:
        return spec
    suffix = f"-r{attempt}"
    config = parse_spec(spec)  # every spec form (URL, python-can's INTERFACE:CH?KEY=VALUE) through one parser
    if config.interface == "virtual":
        channel = config.channel or "virtual"
        return dataclasses.replace(config, channel=channel + suffix).to_spec()
    if config.interface == "socketcand":
        channel = config.channel or _own_channel_name()
        return dataclasses.replace(config, channel=channel[: MAX_CHANNEL_NAME - len(suffix)] + suffix).to_spec()
    return spec


def refuse_busy_channel(bus: can.BusABC, spec: str | None, listen_s: float = BUSY_LISTEN_S) -> None:
    """Listen on ``bus`` for ``listen_s``; ChannelBusyError at the first frame only an ECU sends. Past the
    deadline the frames already received are read too (up to ``BUSY_DRAIN_FRAMES``): a listener descheduled
    for the whole window on a loaded box still sees what arrived in it."""
    deadline = time.monotonic() + listen_s
    drained = 0
    while drained < BUSY_DRAIN_FRAMES:
        left = deadline - time.monotonic()
        msg = bus.recv(max(left, 0.0))
        if left <= 0:
            if msg is None:
                return
            drained += 1
        if msg is not None and msg.arbitration_id in ECU_FRAME_IDS and not msg.is_extended_id:
            raise ChannelBusyError(
                f"another ECU is sending on {spec or 'the bus'} (0x{msg.arbitration_id:X}): use a channel of "
                "your own (socketcand://HOST:PORT without a channel picks one)"
            )


__all__ = [
    "BUSY_DRAIN_FRAMES",
    "BUSY_LISTEN_S",
    "ECU_FRAME_IDS",
    "ChannelBusyError",
    "fresh_channel",
    "own_channel",
    "refuse_busy_channel",
    "resolve_spec",
]
