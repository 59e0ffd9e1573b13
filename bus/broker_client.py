"""One broker client's state, and the per-mode command dispatch of the socketcand protocol.

Modes as upstream's state machine: NO_BUS (``< hi >``; ``< open CH >`` -> BCM; the
bus-setting commands ``< CH B .. >`` / ``< CH C .. >`` are answered as upstream
answers them for a virtual bus: ``< error configuring interface CH >`` and the
connection closes), then BCM (default), RAW, CONTROL and ISOTP, switched with
``< rawmode >``, ``< bcmmode >``, ``< controlmode >``, ``< isotpmode >`` (``< ok >``;
switching to the mode one is in is an unknown command, as upstream). ``< echo >``
works in every mode (upstream: not before ``open``). Leaving BCM ends its jobs,
leaving ISOTP closes its channel. ``< senderror CLASS >`` (raw and BCM mode) puts
an error frame on the bus: an extension, not upstream (there only the controller
makes error frames). :func:`dispatch` returns what the broker must do; it never
touches sockets.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from bus.broker_bcm import BcmJobs
from bus.broker_isotp import IsotpChannel
from bus.broker_limits import OutQueue
from bus.broker_protocol import (
    EFF_MASK,
    MAX_CHANNEL_NAME,
    CommandError,
    Frame,
    dec_int,
    hex_int,
    parse_frame_args,
    parse_pdu,
)

if TYPE_CHECKING:
    import socket

NO_BUS, BCM, RAW, CONTROL, ISOTP = "nobus", "bcm", "raw", "control", "isotp"
MODE_COMMANDS = {b"rawmode": RAW, b"bcmmode": BCM, b"controlmode": CONTROL, b"isotpmode": ISOTP}
UNKNOWN = b"< error unknown command >"


@dataclass(eq=False)
class Client:
    sock: socket.socket
    peer: str
    connected_at: float
    inbuf: bytearray = field(default_factory=bytearray)
    out: OutQueue = field(default_factory=OutQueue)
    channel: str | None = None
    mode: str = NO_BUS
    raw_at: float = 0.0  #: after rawmode, frames flow to this client from this monotonic time on
    dropped: int = 0  #: lines dropped for it (its backlog when shed, new frames while stalled)
    stalled: bool = False  #: shed, and its socket has not been writable since: frames for it are dropped
    stalls: int = 0
    bad: int = 0  #: malformed commands
    progress_at: float = 0.0  #: monotonic time of its last write, or when its queue last became non-empty
    reply_cost: int = 0  #: reply bytes queued since its queue was last empty
    events: int = 0  #: selector events registered (0 = not registered)
    bcm: BcmJobs | None = None
    isotp: IsotpChannel | None = None
    stat_ival: float = 0.0
    stat_next: float = 0.0


@dataclass
class Action:
    """What a command asks of the broker."""

    reply: bytes | None = None
    close: bool = False
    frames: list[Frame] = field(default_factory=list)
    mode_changed: bool = False
    isotp_poll: bool = False


def dispatch(c: Client, tokens: list[bytes], now: float) -> Action:
    """Run one command of client ``c``; CommandError for a malformed one (logged, the client stays)."""
    cmd = tokens[0] if tokens else b""
    args = tokens[1:]
    if cmd == b"echo" and not args:
        return Action(reply=b"< echo >")
    if c.mode == NO_BUS:
        return _nobus(c, cmd, args)
    if cmd in MODE_COMMANDS and not args:
        new = MODE_COMMANDS[cmd]
        if new == c.mode:
            return Action(reply=UNKNOWN)
        c.mode, c.bcm, c.isotp, c.stat_ival = new, BcmJobs() if new == BCM else None, None, 0.0
        return Action(reply=b"< ok >", mode_changed=True)
    if c.mode in (RAW, BCM):
        if cmd == b"send":
            return Action(frames=[parse_frame_args(args, "send")])
        if cmd == b"senderror":
            if len(args) != 1:
                raise CommandError("malformed senderror")
            return Action(frames=[Frame(hex_int(args[0], "error class") & EFF_MASK, True, bytes(8), error=True)])
        if c.mode == BCM:
            assert c.bcm is not None
            if c.bcm.command(cmd, args, now):
                return Action()
    elif c.mode == CONTROL:
        if cmd == b"statistics":
            if len(args) != 1:
                raise CommandError("malformed statistics")
            ms = dec_int(args[0], "statistics interval")
            c.stat_ival = ms / 1000
            c.stat_next = now + c.stat_ival
            return Action()
    elif c.mode == ISOTP:
        return _isotp(c, cmd, args)
    return Action(reply=UNKNOWN)


def _nobus(c: Client, cmd: bytes, args: list[bytes]) -> Action:
    if cmd == b"open" and len(args) == 1:
        name = args[0].decode("ascii", "replace")
        if not 0 < len(name) <= MAX_CHANNEL_NAME:
            return Action(reply=b"< error could not open bus >", close=True)
        c.channel, c.mode, c.bcm = name, BCM, BcmJobs()
        return Action(reply=b"< ok >", mode_changed=True)
    if args and args[0] in (b"B", b"C"):
        name = cmd.decode("ascii", "replace")[:MAX_CHANNEL_NAME]
        return Action(reply=f"< error configuring interface {name} > \n".encode(), close=True)
    return Action(reply=UNKNOWN)


def _isotp(c: Client, cmd: bytes, args: list[bytes]) -> Action:
    if c.isotp is None:  # upstream reads commands until a valid isotpconf, ignoring the rest
        if cmd == b"isotpconf":
            c.isotp = IsotpChannel(args)
        return Action()
    if cmd == b"sendpdu":
        if len(args) != 1:
            raise CommandError("malformed sendpdu")
        c.isotp.send(parse_pdu(args[0]))
        return Action(isotp_poll=True)
    return Action(reply=UNKNOWN)


__all__ = ["BCM", "CONTROL", "ISOTP", "NO_BUS", "RAW", "UNKNOWN", "Action", "Client", "dispatch"]
