"""Opening a python-can bus from a bus spec string (the contract's ``--bus SPEC``).

==================================  ===============================================
spec                                bus
==================================  ===============================================
``virtual[:CHANNEL]``               python-can ``virtual`` (one process), channel ``rover`` by default
``socketcan:IFACE``                 Linux kernel SocketCAN (e.g. ``vcan0``)
``socketcand://HOST:PORT/CHANNEL``  python-can's ``socketcand`` client, ``tcp_tune=True``; our broker or the daemon
                                    (:class:`bus.socketcand_client.SocketcandBus`: raises when the server goes away)
``INTERFACE:CHANNEL``               any python-can interface (``INTERFACE`` alone: no channel)
``None``                            python-can's configuration (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``~/.canrc``),
                                    else ``virtual``
==================================  ===============================================

Malformed specs, unknown interfaces, an unreachable broker or a kernel without
AF_CAN raise :class:`BusSpecError` with one clear line.
"""

from __future__ import annotations

import logging
import socket
import urllib.parse
from typing import Any

import can

from bus.broker_core import DEFAULT_CHANNEL as DEFAULT_SOCKETCAND_CHANNEL
from bus.broker_core import DEFAULT_HOST
from bus.broker_protocol import DEFAULT_PORT as DEFAULT_SOCKETCAND_PORT
from firmware_model.errors import BadInputError

DEFAULT_VIRTUAL_CHANNEL = "rover"
#: what to tell a user whose bus does not cross processes
BROKER_HINT = (
    f"use 'rover bus serve' and socketcand://{DEFAULT_HOST}:{DEFAULT_SOCKETCAND_PORT}/{DEFAULT_SOCKETCAND_CHANNEL}"
)
PROBE_TIMEOUT_S = 2.0


class _PartialReadFilter(logging.Filter):
    """python-can's socketcand client warns on every TCP read that ends mid-frame (normal under load)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Got incomplete message")


_SOCKETCAND_LOG = logging.getLogger("can.interfaces.socketcand.socketcand")
if not any(isinstance(f, _PartialReadFilter) for f in _SOCKETCAND_LOG.filters):
    _SOCKETCAND_LOG.addFilter(_PartialReadFilter())


class BusSpecError(BadInputError, ValueError):
    """A bus spec that cannot be parsed or a bus that cannot be opened."""


def parse_socketcand_url(spec: str) -> tuple[str, int, str]:
    """``socketcand://HOST:PORT/CHANNEL`` -> (host, port, channel); port and channel have defaults."""
    url = urllib.parse.urlsplit(spec)
    if url.scheme != "socketcand" or not url.hostname:
        raise BusSpecError(f"malformed socketcand spec {spec!r}: expected socketcand://HOST:PORT/CHANNEL")
    try:
        port = url.port or DEFAULT_SOCKETCAND_PORT
    except ValueError as exc:
        raise BusSpecError(f"malformed port in bus spec {spec!r}") from exc
    channel = url.path.lstrip("/") or DEFAULT_SOCKETCAND_CHANNEL
    if "/" in channel or len(channel) > 16 or any(c in channel for c in " <>"):
        raise BusSpecError(f"bad socketcand channel {channel!r} (at most 16 characters, no spaces)")
    return url.hostname, port, channel


def probe_socketcand(host: str, port: int, timeout: float = PROBE_TIMEOUT_S) -> None:
    """Connect once and expect ``< hi >``: python-can's client would otherwise retry for 10 s or hang.

    Every failure is a :class:`BusSpecError` (exit 2): an unresolvable host, a refused or timed-out
    connection, and a server that answers but is not socketcand (no ``< hi >`` greeting in time).
    """
    try:
        s = socket.create_connection((host, port), timeout=timeout)
    except socket.gaierror as exc:
        raise BusSpecError(f"socketcand broker {host}:{port} unreachable (cannot resolve host {host!r})") from exc
    except OSError as exc:
        raise BusSpecError(
            f"socketcand broker {host}:{port} unreachable ({exc.strerror or exc}); "
            f"start one with 'rover bus serve --port {port}'"
        ) from exc
    with s:
        try:
            s.settimeout(timeout)
            hello = s.recv(64)
        except OSError as exc:  # connected, but no greeting: something else listens there
            raise BusSpecError(
                f"{host}:{port} is not a socketcand server (no '< hi >' greeting within {timeout:g} s)"
            ) from exc
    if hello != b"< hi >":
        raise BusSpecError(f"{host}:{port} is not a socketcand server (greeting {hello[:32]!r})")


def _interfaces() -> frozenset[str]:
    return frozenset(can.interfaces.VALID_INTERFACES)


def _bus(interface: str, channel: str | None, **kwargs: Any) -> can.BusABC:
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (OSError, can.CanError, ImportError, AttributeError, NotImplementedError) as exc:
        where = f"{interface}:{channel}" if channel else interface
        raise BusSpecError(f"cannot open bus {where}: {exc}") from exc


def socketcan_supported() -> bool:
    """True when this kernel and Python offer AF_CAN raw sockets."""
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError:
        return False
    return True


def open_bus(spec: str | None = None, **kwargs: Any) -> can.BusABC:
    """Open the python-can bus that ``spec`` names (see the module table); ``kwargs`` go to ``can.Bus``."""
    if spec is None:
        try:
            config = can.util.load_config()
        except (can.CanInterfaceNotImplementedError, ValueError, TypeError):
            config = None
        if not config or not config.get("interface"):
            return _bus("virtual", DEFAULT_VIRTUAL_CHANNEL, **kwargs)
        if config["interface"] == "socketcand":  # same client as a socketcand:// spec (probe, tcp_tune, EOF fix)
            host, port = config.get("host") or DEFAULT_HOST, int(config.get("port") or DEFAULT_SOCKETCAND_PORT)
            return open_bus(
                f"socketcand://{host}:{port}/{config.get('channel') or DEFAULT_SOCKETCAND_CHANNEL}", **kwargs
            )
        settings = {k: v for k, v in config.items() if v is not None and k not in ("interface", "channel")}
        return _bus(config["interface"], config.get("channel"), **{**settings, **kwargs})
    spec = spec.strip()
    if not spec:
        raise BusSpecError("empty bus spec")
    if spec.startswith("socketcand:"):
        host, port, channel = parse_socketcand_url(spec)
        probe_socketcand(host, port)
        kwargs.setdefault("tcp_tune", True)
        from bus.socketcand_client import SocketcandBus

        try:
            return SocketcandBus(channel=channel, host=host, port=port, **kwargs)
        except (OSError, can.CanError) as exc:
            raise BusSpecError(f"cannot open bus {spec}: {exc}") from exc
    interface, sep, channel = spec.partition(":")
    if interface not in _interfaces():
        raise BusSpecError(
            f"unknown bus interface {interface!r} in spec {spec!r}; expected virtual[:CH], "
            "socketcan:IFACE, socketcand://HOST:PORT/CH or a python-can INTERFACE:CHANNEL"
        )
    if sep and not channel:
        raise BusSpecError(f"empty channel in bus spec {spec!r}")
    if interface == "virtual":
        return _bus("virtual", channel or DEFAULT_VIRTUAL_CHANNEL, **kwargs)
    if interface == "socketcan":
        if not channel:
            raise BusSpecError("socketcan needs an interface: socketcan:IFACE (e.g. socketcan:vcan0)")
        if not socketcan_supported():
            raise BusSpecError(
                f"socketcan unavailable: this kernel has no AF_CAN support (no vcan/can module); {BROKER_HINT}"
            )
    return _bus(interface, channel or None, **kwargs)


__all__ = [
    "BROKER_HINT",
    "DEFAULT_SOCKETCAND_CHANNEL",
    "DEFAULT_SOCKETCAND_PORT",
    "DEFAULT_VIRTUAL_CHANNEL",
    "BusSpecError",
    "open_bus",
    "parse_socketcand_url",
    "probe_socketcand",
    "socketcan_supported",
]
