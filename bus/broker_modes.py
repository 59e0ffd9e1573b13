"""The broker's mode table: which command switches a client to which mode, and one command to the client's mode.

``< echo >`` works in every mode (upstream: not before ``open``). From every mode
but NO_BUS, ``< rawmode >``, ``< bcmmode >``, ``< controlmode >``, ``< isotpmode >``
-> ``< ok >`` and a fresh state of that mode (leaving BCM ends its jobs, leaving
ISO-TP closes its channel); switching to the mode one is in is an unknown
command, as upstream. Anything else goes to the client's mode; what no mode
takes is ``< error unknown command >``.
"""

from __future__ import annotations

from bus.broker_bcm import BcmMode
from bus.broker_control import ControlMode
from bus.broker_core import UNKNOWN, Action, Client, Mode
from bus.broker_isotp import IsotpMode
from bus.broker_nobus import NoBusMode
from bus.broker_raw import RawMode

MODE_COMMANDS: dict[bytes, type[Mode]] = {
    b"rawmode": RawMode,
    b"bcmmode": BcmMode,
    b"controlmode": ControlMode,
    b"isotpmode": IsotpMode,
}


def dispatch(c: Client, tokens: list[bytes], now: float) -> Action:
    """One command of client ``c``, to its mode; CommandError for a malformed one (logged, the client stays)."""
    cmd = tokens[0] if tokens else b""
    args = tokens[1:]
    if cmd == b"echo" and not args:
        return Action(reply=b"< echo >")
    if not isinstance(c.mode, NoBusMode) and cmd in MODE_COMMANDS and not args:
        new = MODE_COMMANDS[cmd]
        if type(c.mode) is new:
            return Action(reply=UNKNOWN)
        return Action(reply=b"< ok >", mode=new())  # a fresh state: BCM jobs end, an ISO-TP channel closes
    act = c.mode.command(c, cmd, args, now)
    return act if act is not None else Action(reply=UNKNOWN)


__all__ = ["MODE_COMMANDS", "dispatch"]
