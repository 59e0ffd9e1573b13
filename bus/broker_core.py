"""The broker's typed core: its defaults, its counters, a client, a channel, and what a mode is.

Every mode module builds on these (:mod:`bus.broker_nobus`, :mod:`bus.broker_raw`,
:mod:`bus.broker_bcm`, :mod:`bus.broker_control`, :mod:`bus.broker_isotp`, as
upstream's ``state_*.c``); the queues under the memory budget are
:mod:`bus.broker_budget`, the frame path between clients :mod:`bus.broker_channels`,
the server :mod:`bus.broker`.

* :class:`BrokerCounters` -- the broker-wide counters (``Broker.stats`` is their :meth:`~BrokerCounters.as_dict`).
* :class:`Client` -- one connection: socket, input, output queue, channel, and its :class:`Mode`.
* :class:`Mode` -- one client's state in one protocol mode: its commands, its frame path, its timer.
  A mode never touches sockets: it answers with an :class:`Action` or acts through a :class:`Wire`.
* :class:`Channel` -- one bus name: its clients, its bus emulation, its frame and byte counts.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, ClassVar, Protocol

from bus.broker_limits import BusEmulator, OutQueue
from bus.broker_protocol import DEFAULT_PORT, Frame

if TYPE_CHECKING:
    import socket

DEFAULT_HOST = "127.0.0.1"  #: loopback only
DEFAULT_CHANNEL = "can0"  #: upstream's example bus name; what a bus spec without a channel opens
DEFAULT_MAX_QUEUE_BYTES = 1 << 20  #: per client beyond its kernel buffers, ~22,000 frames (~5 s of a full 500k bus)
DEFAULT_MEMORY_BUDGET_BYTES = 32 << 20  #: all queues of all clients together
DEFAULT_MAX_CONNECTIONS = 256
DEFAULT_HANDSHAKE_TIMEOUT_S = 10.0
BEACON_PORT = 42000  #: upstream's discovery port
CLIENT_SNDBUF_BYTES = 128 << 10  #: kernel send buffer per client (fixed, so the queues are the real bound)
UNKNOWN = b"< error unknown command >"
#: why an IPv6 address cannot be the broker's (its socket is AF_INET); callers name their own flag
BROKER_IPV4_ONLY = "the socketcand broker listens on IPv4 only"


def is_ipv6_address(host: str) -> bool:
    """True for an IPv6 literal (``::1``, ``[::1]``): an address the broker cannot listen on."""
    try:
        return ipaddress.ip_address(host.strip("[]")).version == 6
    except ValueError:
        return False


def serve_hint(host: str, port: int) -> str:
    """How to start a broker a client of ``host:port`` reaches: the ``rover bus serve`` flags that give that
    address (``--host`` only off the default host), or, for IPv6, the IPv4 address to use instead."""
    if is_ipv6_address(host):
        return f"{BROKER_IPV4_ONLY}: start one with 'rover bus serve --port {port}' and connect to 127.0.0.1:{port}"
    where = "" if host == DEFAULT_HOST else f"--host {host} "
    return f"start one with 'rover bus serve {where}--port {port}'"


@dataclass(slots=True)
class BrokerCounters:
    """What the broker counts, broker-wide (the field order is the order of every report)."""

    connections: int = 0
    refused: int = 0  #: over ``max_connections``
    handshake_timeouts: int = 0
    frames_in: int = 0  #: frames clients put on a channel
    frames_out: int = 0  #: frame lines for clients, queued or dropped
    dropped: int = 0  #: lines dropped (shed backlogs, frames for stalled clients)
    protocol_errors: int = 0  #: commands too long (the client is disconnected)
    client_faults: int = 0  #: unexpected errors in one client's handling (that client is closed, no other)
    bad_commands: int = 0  #: malformed commands, every kind (the client stays)
    fd_frame: int = 0  #: of which CAN FD sends
    remote_frame: int = 0  #: of which remote frames
    garbage_bytes: int = 0  #: bytes outside ``< >``
    accept_errors: int = 0
    error_frames: int = 0
    peak_queued_bytes: int = 0
    cap_refusals: int = 0  #: commands refused at a per-client cap (BCM jobs, ISO-TP queue); the client stays
    tx_dropped: int = 0  #: frames a BCM timer made while its sender's emulated transmit queue was full (--bitrate)

    def count_bad(self, kind: str) -> None:
        """One malformed command of ``kind`` (a :class:`~bus.broker_protocol.CommandError`'s ``kind``)."""
        self.bad_commands += 1
        if kind == "fd_frame":
            self.fd_frame += 1
        elif kind == "remote_frame":
            self.remote_frame += 1
        elif kind != "bad_command":
            raise KeyError(kind)

    def as_dict(self) -> dict[str, int]:
        """The counters by name, in field order (what ``Broker.stats`` and ``rover bus serve`` report)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class Action:
    """What a command asks of the broker beyond the mode's own state."""

    reply: bytes | None = None
    close: bool = False
    frames: list[Frame] = field(default_factory=list)
    mode: Mode | None = None  #: switch the client to this mode
    open: str | None = None  #: join this channel (NO_BUS's ``open``)
    poll: bool = False  #: run the mode's :meth:`Mode.run` now (ISO-TP after ``sendpdu``)
    refused: bool = False  #: refused at a per-client cap (``reply`` says which); counted, the client stays


class Delivery:
    """One frame being delivered to a channel's clients; ``raw_line`` is formatted once, by the first raw client."""

    __slots__ = ("frame", "raw_line", "timestamp")

    def __init__(self, frame: Frame, timestamp: float) -> None:
        self.frame = frame
        self.timestamp = timestamp
        self.raw_line: bytes | None = None


class Wire(Protocol):
    """What a mode may ask of the broker: a line queued for a client, a frame onto the client's channel.

    ``room`` is how many frames the client's timers may put on its emulated transmit queue now (one short
    of full; unbounded without bus emulation); ``emit`` of a ``timed`` frame beyond it drops and counts
    the frame and is False.
    """

    def push(self, c: Client, line: bytes) -> None: ...

    def emit(self, sender: Client, frame: Frame, now: float, timed: bool = False) -> bool: ...

    def room(self, sender: Client) -> int: ...


class Mode:
    """One client's state in one protocol mode (the base: no commands, no frames, no timer).

    ``timed`` modes are asked for :meth:`deadline` every loop and :meth:`run` when it has passed.
    """

    name: ClassVar[str] = ""
    timed: ClassVar[bool] = False

    def command(self, c: Client, cmd: bytes, args: list[bytes], now: float) -> Action | None:
        """Run one command of this mode; None if it is not one (an unknown command); CommandError if malformed."""
        return None

    def on_frame(self, c: Client, d: Delivery, now: float, wire: Wire) -> None:
        """A frame of another client on the channel (``c`` is not stalled)."""

    def deadline(self) -> float | None:
        """When :meth:`run` must run next (monotonic), or None."""
        return None

    def run(self, c: Client, now: float, wire: Wire) -> None:
        """The mode's timers (and ISO-TP's stack); called when :meth:`deadline` has passed or an Action asks."""


@dataclass(eq=False)
class Client:
    """One connection; ``mode`` is its protocol state, ``channel`` the bus it opened (None before ``open``)."""

    sock: socket.socket
    peer: str
    connected_at: float
    mode: Mode
    inbuf: bytearray = field(default_factory=bytearray)
    out: OutQueue = field(default_factory=OutQueue)
    channel: Channel | None = None
    raw_at: float = 0.0  #: after rawmode, frames flow to this client from this monotonic time on
    dropped: int = 0  #: lines dropped for it (its backlog when shed, new frames while stalled)
    stalled: bool = False  #: shed, and its socket has not been writable since: frames for it are dropped
    stalls: int = 0
    bad: int = 0  #: malformed commands
    progress_at: float = 0.0  #: monotonic time of its last write, or when its queue last became non-empty
    reply_cost: int = 0  #: reply bytes queued since its queue was last empty
    events: int = 0  #: selector events registered (0 = not registered)


@dataclass(eq=False)
class Channel:
    """One bus name: the clients that opened it, its bus emulation, its frame and data-byte counts."""

    name: str
    clients: set[Client] = field(default_factory=set)
    bus: BusEmulator | None = None
    frames: int = 0
    data_bytes: int = 0
    opened: bool = False  #: a client has opened it (it is in the beacon); injected frames alone do not


__all__ = [
    "BEACON_PORT",
    "CLIENT_SNDBUF_BYTES",
    "DEFAULT_CHANNEL",
    "DEFAULT_HANDSHAKE_TIMEOUT_S",
    "DEFAULT_HOST",
    "DEFAULT_MAX_CONNECTIONS",
    "DEFAULT_MAX_QUEUE_BYTES",
    "DEFAULT_MEMORY_BUDGET_BYTES",
    "DEFAULT_PORT",
    "UNKNOWN",
    "Action",
    "BrokerCounters",
    "Channel",
    "Client",
    "Delivery",
    "Mode",
    "Wire",
]
