"""Opening a python-can bus from a bus spec string (the contract's ``--bus SPEC``): the one parser of every form.

===========================================  ===============================================
spec                                         bus
===========================================  ===============================================
``virtual[:CHANNEL]``                        python-can ``virtual`` (one process), channel ``rover`` by default
``socketcan:IFACE``                          Linux kernel SocketCAN (e.g. ``vcan0``)
``socketcand://HOST:PORT/CHANNEL``           python-can's ``socketcand`` client, ``tcp_tune=True``; our broker or the
                                             daemon (:class:`bus.socketcand_client.SocketcandBus`: raises when the
                                             server goes away)
``INTERFACE:CHANNEL``                        any python-can interface (``INTERFACE`` alone: no channel)
``INTERFACE[:CHANNEL]?KEY=VALUE&...``        python-can's own form: keyword arguments of ``can.Bus`` (its
                                             ``--bus-kwargs``), values cast as python-can casts them; on every form
                                             above too (``socketcand:CHANNEL?host=H&port=P`` is
                                             ``socketcand://H:P/CHANNEL``)
``None``                                     python-can's configuration (``CAN_INTERFACE``, ``CAN_CHANNEL``,
                                             ``~/.canrc``), else ``virtual``
===========================================  ===============================================

:func:`parse_spec` turns a spec into a :class:`BusConfig` (interface, channel, keyword arguments) and
:meth:`BusConfig.to_spec` back into the spec string; :func:`spec_from_parts` makes the spec of python-can's
command-line form (``-i INTERFACE -c CHANNEL --bus-kwargs KEY=VALUE ...``), so every process of a bench gets
one string. Malformed specs, unknown interfaces, an unreachable broker or a kernel without AF_CAN raise
:class:`BusSpecError` with one clear line.
"""

from __future__ import annotations

import contextlib
import logging
import re
import socket
import time
import urllib.parse
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import can

from bus.broker_core import DEFAULT_CHANNEL as DEFAULT_SOCKETCAND_CHANNEL
from bus.broker_core import DEFAULT_HOST, serve_hint
from bus.broker_protocol import DEFAULT_PORT as DEFAULT_SOCKETCAND_PORT
from firmware_model.errors import BadInputError

DEFAULT_VIRTUAL_CHANNEL = "rover"
#: what to tell a user whose bus does not cross processes
BROKER_HINT = (
    f"use 'rover bus serve' and socketcand://{DEFAULT_HOST}:{DEFAULT_SOCKETCAND_PORT}/{DEFAULT_SOCKETCAND_CHANNEL}"
)
PROBE_TIMEOUT_S = 2.0
SOCKETCAND_URL_PREFIX = "socketcand://"
#: a keyword argument's name, as python-can's ``--bus-kwargs`` takes it
_KWARG_NAME = re.compile(r"[_a-zA-Z][_a-zA-Z0-9]*\Z")
#: the keyword arguments a ``socketcand`` spec carries in its URL (HOST:PORT), not in its query
_SOCKETCAND_ADDRESS = ("host", "port")


class _PartialReadFilter(logging.Filter):
    """python-can's socketcand client warns on every TCP read that ends mid-frame (normal under load)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Got incomplete message")


_SOCKETCAND_LOG = logging.getLogger("can.interfaces.socketcand.socketcand")
if not any(isinstance(f, _PartialReadFilter) for f in _SOCKETCAND_LOG.filters):
    _SOCKETCAND_LOG.addFilter(_PartialReadFilter())


class BusSpecError(BadInputError, ValueError):
    """A bus spec that cannot be parsed or a bus that cannot be opened."""


@dataclass(frozen=True)
class BusConfig:
    """A parsed bus spec: python-can's interface, channel (None: the spec's default) and keyword arguments.

    ``kwargs`` keep the strings as written; :meth:`bus_kwargs` casts them the way python-can's ``--bus-kwargs``
    does (``can.util.cast_from_string``: int, float, bool, else str). A ``socketcand`` config always carries
    ``host`` and ``port``.
    """

    interface: str
    channel: str | None = None
    kwargs: tuple[tuple[str, str], ...] = ()

    def get(self, key: str) -> str | None:
        """The keyword argument ``key`` as written, None when absent."""
        return dict(self.kwargs).get(key)

    def bus_kwargs(self) -> dict[str, Any]:
        """The keyword arguments for ``can.Bus``, cast as python-can casts ``--bus-kwargs`` values."""
        return {k: can.util.cast_from_string(v) for k, v in self.kwargs}

    def to_spec(self) -> str:
        """The spec string (``parse_spec(c.to_spec()) == c``); ``socketcand`` in its URL form."""
        if self.interface == "socketcand":
            host, port = self.get("host") or DEFAULT_HOST, self.get("port") or str(DEFAULT_SOCKETCAND_PORT)
            netloc = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
            rest = [(k, v) for k, v in self.kwargs if k not in _SOCKETCAND_ADDRESS]
            path = f"/{self.channel}" if self.channel else ""
            return f"{SOCKETCAND_URL_PREFIX}{netloc}{path}{_query(rest)}"
        channel = f":{self.channel}" if self.channel is not None else ""
        return f"{self.interface}{channel}{_query(self.kwargs)}"


def _query(kwargs: Iterable[tuple[str, str]]) -> str:
    pairs = list(kwargs)
    return "?" + urllib.parse.urlencode(pairs) if pairs else ""


def parse_kwargs(items: Iterable[str], where: str) -> tuple[tuple[str, str], ...]:
    """``KEY=VALUE`` strings (python-can's ``--bus-kwargs``) -> pairs; a malformed or repeated one is a
    BusSpecError naming ``where`` it was written."""
    pairs: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not _KWARG_NAME.match(key):
            raise BusSpecError(f"malformed bus keyword argument {item!r} in {where}: expected KEY=VALUE")
        if key in pairs:
            raise BusSpecError(f"bus keyword argument {key!r} given twice in {where}")
        pairs[key] = value
    return tuple(pairs.items())


def _query_kwargs(query: str, spec: str) -> tuple[tuple[str, str], ...]:
    if not query:
        return ()
    items = [urllib.parse.unquote_plus(part) for part in query.split("&")]
    return parse_kwargs(items, f"bus spec {spec!r}")


def _check_socketcand_channel(channel: str) -> None:
    if "/" in channel or len(channel) > 16 or any(c in channel for c in " <>"):
        raise BusSpecError(f"bad socketcand channel {channel!r} (at most 16 characters, no spaces)")


def _socketcand_config(body: str, kwargs: tuple[tuple[str, str], ...], spec: str) -> BusConfig:
    """Both socketcand forms -> a config with host and port (the URL's, else the keyword arguments', else
    the defaults)."""
    given = dict(kwargs)
    if body.startswith(SOCKETCAND_URL_PREFIX):
        url = urllib.parse.urlsplit(body)
        if not url.hostname:
            raise BusSpecError(f"malformed socketcand spec {spec!r}: expected socketcand://HOST:PORT/CHANNEL")
        try:
            port = url.port or DEFAULT_SOCKETCAND_PORT
        except ValueError as exc:
            raise BusSpecError(f"malformed port in bus spec {spec!r}") from exc
        if any(k in given for k in _SOCKETCAND_ADDRESS):
            raise BusSpecError(f"bus spec {spec!r}: host and port belong in the URL, not in its keyword arguments")
        host, channel = url.hostname, url.path.lstrip("/")
    else:  # python-can's form: socketcand[:CHANNEL]?host=H&port=P
        _, sep, channel = body.partition(":")
        if sep and not channel:
            raise BusSpecError(f"empty channel in bus spec {spec!r}")
        host = given.get("host") or DEFAULT_HOST
        try:
            port = int(given.get("port") or DEFAULT_SOCKETCAND_PORT)
        except ValueError as exc:
            raise BusSpecError(f"malformed port in bus spec {spec!r}") from exc
    if not 0 < port < 65536:
        raise BusSpecError(f"malformed port in bus spec {spec!r}: {port} is not in 1..65535")
    if channel:
        _check_socketcand_channel(channel)
    rest = tuple((k, v) for k, v in kwargs if k not in _SOCKETCAND_ADDRESS)
    return BusConfig("socketcand", channel or None, (("host", host), ("port", str(port)), *rest))


def parse_spec(spec: str) -> BusConfig:
    """Any bus spec of the module table (but None) -> its :class:`BusConfig`; BusSpecError when malformed."""
    spec = spec.strip()
    if not spec:
        raise BusSpecError("empty bus spec")
    body, _, query = spec.partition("?")
    kwargs = _query_kwargs(query, spec)
    interface, sep, channel = body.partition(":")
    if interface == "socketcand":
        return _socketcand_config(body, kwargs, spec)
    if interface not in can.interfaces.VALID_INTERFACES:
        raise BusSpecError(
            f"unknown bus interface {interface!r} in spec {spec!r}; expected virtual[:CH], "
            "socketcan:IFACE, socketcand://HOST:PORT/CH or a python-can INTERFACE:CHANNEL"
        )
    if sep and not channel:
        raise BusSpecError(f"empty channel in bus spec {spec!r}")
    return BusConfig(interface, channel if sep else None, kwargs)


def spec_interface(spec: str | None) -> str | None:
    """The python-can interface ``spec`` names (``virtual`` for ``virtual:x?receive_own_messages=True``); None
    for no spec or one that does not parse (opening it says why)."""
    if spec is None:
        return None
    try:
        return parse_spec(spec).interface
    except BusSpecError:
        return None


def parse_socketcand_url(spec: str) -> tuple[str, int, str]:
    """A socketcand spec (either form) -> (host, port, channel); port and channel have defaults."""
    try:
        config = parse_spec(spec)
    except BusSpecError:
        config = None
    if config is None or config.interface != "socketcand":
        raise BusSpecError(f"malformed socketcand spec {spec!r}: expected socketcand://HOST:PORT/CHANNEL")
    return (
        config.get("host") or DEFAULT_HOST,
        int(config.get("port") or 0),
        config.channel or DEFAULT_SOCKETCAND_CHANNEL,
    )


def configured_interface() -> str:
    """python-can's configured interface (``CAN_INTERFACE``, ``~/.canrc``), else ``virtual``."""
    try:
        interface = can.util.load_config().get("interface")
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError):
        interface = None
    return str(interface or "virtual")


def default_bus_text() -> str:
    """What :func:`open_bus` opens without a spec, named as a spec (for messages: never just "default bus"):
    python-can's configuration (``CAN_INTERFACE``/``CAN_CHANNEL``, ``~/.canrc``), else the virtual channel."""
    try:
        config = can.util.load_config()
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError):
        config = None
    if not config or not config.get("interface"):
        return f"virtual:{DEFAULT_VIRTUAL_CHANNEL} (no --bus and no python-can configuration)"
    interface, channel = str(config["interface"]), config.get("channel")
    if interface == "socketcand":
        host, port = config.get("host") or DEFAULT_HOST, config.get("port") or DEFAULT_SOCKETCAND_PORT
        named = f"socketcand://{host}:{port}/{channel or DEFAULT_SOCKETCAND_CHANNEL}"
    else:
        named = f"{interface}:{channel}" if channel else interface
    return f"{named} (python-can's configuration: CAN_INTERFACE / ~/.canrc)"


def spec_from_parts(interface: str | None, channel: str | None, bus_kwargs: Iterable[str] = ()) -> str:
    """python-can's command-line form (``-i INTERFACE -c CHANNEL --bus-kwargs KEY=VALUE ...``) as one spec
    string; no interface: python-can's configured one, else ``virtual``. BusSpecError when malformed."""
    pairs = parse_kwargs(bus_kwargs, "--bus-kwargs")
    interface = interface or configured_interface()
    if interface not in can.interfaces.VALID_INTERFACES:
        known = ", ".join(sorted(can.interfaces.VALID_INTERFACES))
        raise BusSpecError(f"unknown bus interface {interface!r} (python-can's interfaces: {known})")
    if channel is not None and not channel:
        raise BusSpecError("empty bus channel")
    config = BusConfig(interface, channel, pairs)
    if interface == "socketcand":
        config = _socketcand_config(f"socketcand:{channel}" if channel else "socketcand", pairs, config.to_spec())
    return config.to_spec()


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
            f"socketcand broker {host}:{port} unreachable ({exc.strerror or exc}); {serve_hint(host, port)}"
        ) from exc
    with s:
        try:
            s.settimeout(timeout)
            hello = s.recv(64)
        except OSError as exc:  # connected, but no greeting: something else listens there
            raise BusSpecError(
                f"{host}:{port} is not a socketcand server (no '< hi >' greeting within {timeout:g} s)"
            ) from exc
        if hello == b"< hi >":
            _hang_up(s, timeout)
    if hello != b"< hi >":
        raise BusSpecError(f"{host}:{port} is not a socketcand server (greeting {hello[:32]!r})")


def _hang_up(s: socket.socket, timeout: float) -> None:
    """End the probe and wait (at most ``timeout``) until the server has closed its side too.

    The probe holds one of the server's connection slots until the server has read its EOF; a
    broker one slot short of full would otherwise refuse the real connection that follows.
    """
    with contextlib.suppress(OSError):
        s.shutdown(socket.SHUT_WR)
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            s.settimeout(left)
            if not s.recv(4096):
                return


def _bus(interface: str, channel: str | None, **kwargs: Any) -> can.BusABC:
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (OSError, can.CanError, ImportError, AttributeError, NotImplementedError, TypeError, ValueError) as exc:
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


def _open_socketcand(config: BusConfig, spec: str, **kwargs: Any) -> can.BusABC:
    host, port = config.get("host") or DEFAULT_HOST, int(config.get("port") or DEFAULT_SOCKETCAND_PORT)
    probe_socketcand(host, port)
    options = {k: v for k, v in config.bus_kwargs().items() if k not in _SOCKETCAND_ADDRESS}
    options = {"tcp_tune": True, **options, **kwargs}
    from bus.socketcand_client import SocketcandBus

    try:
        return SocketcandBus(channel=config.channel or DEFAULT_SOCKETCAND_CHANNEL, host=host, port=port, **options)
    except (OSError, can.CanError, TypeError) as exc:
        raise BusSpecError(f"cannot open bus {spec}: {exc}") from exc


def open_bus(spec: str | None = None, **kwargs: Any) -> can.BusABC:
    """Open the python-can bus that ``spec`` names (see the module table); ``kwargs`` go to ``can.Bus`` (over
    the spec's own keyword arguments)."""
    if spec is None:
        try:
            config = can.util.load_config()
        except (can.CanInterfaceNotImplementedError, ValueError, TypeError):
            config = None
        if not config or not config.get("interface"):
            return _bus("virtual", DEFAULT_VIRTUAL_CHANNEL, **kwargs)
        if config["interface"] == "socketcand":  # same client as a socketcand:// spec (probe, tcp_tune, EOF fix)
            host, port = config.get("host") or DEFAULT_HOST, int(config.get("port") or DEFAULT_SOCKETCAND_PORT)
            channel = config.get("channel") or DEFAULT_SOCKETCAND_CHANNEL
            return open_bus(f"socketcand://{host}:{port}/{channel}", **kwargs)
        settings = {k: v for k, v in config.items() if v is not None and k not in ("interface", "channel")}
        return _bus(config["interface"], config.get("channel"), **{**settings, **kwargs})
    parsed = parse_spec(spec)
    if parsed.interface == "socketcand":
        return _open_socketcand(parsed, spec.strip(), **kwargs)
    options = {**parsed.bus_kwargs(), **kwargs}
    if parsed.interface == "virtual":
        return _bus("virtual", parsed.channel or DEFAULT_VIRTUAL_CHANNEL, **options)
    if parsed.interface == "socketcan":
        if not parsed.channel:
            raise BusSpecError("socketcan needs an interface: socketcan:IFACE (e.g. socketcan:vcan0)")
        if not socketcan_supported():
            raise BusSpecError(
                f"socketcan unavailable: this kernel has no AF_CAN support (no vcan/can module); {BROKER_HINT}"
            )
    return _bus(parsed.interface, parsed.channel, **options)


__all__ = [
    "BROKER_HINT",
    "DEFAULT_SOCKETCAND_CHANNEL",
    "DEFAULT_SOCKETCAND_PORT",
    "DEFAULT_VIRTUAL_CHANNEL",
    "BusConfig",
    "BusSpecError",
    "configured_interface",
    "default_bus_text",
    "open_bus",
    "parse_kwargs",
    "parse_socketcand_url",
    "parse_spec",
    "probe_socketcand",
    "socketcan_supported",
    "spec_from_parts",
    "spec_interface",
]
