"""NO_BUS mode (upstream's ``state_nobus.c``): a connection before ``< open CH >``.

``< hi >`` greets it; ``< open CH >`` -> ``< ok >`` and BCM mode on channel CH
(any name up to 16 characters; longer: ``< error could not open bus >`` and the
connection closes). The bus-setting commands ``< CH B .. >`` / ``< CH C .. >``
are answered as upstream answers them for a virtual bus:
``< error configuring interface CH >`` and the connection closes. Anything else
is an unknown command.
"""

from __future__ import annotations

from typing import ClassVar

from bus.broker_bcm import BcmMode
from bus.broker_core import UNKNOWN, Action, Client, Mode
from bus.broker_protocol import MAX_CHANNEL_NAME


class NoBusMode(Mode):
    """A client that has not opened a bus (the handshake timeout applies to it)."""

    name: ClassVar[str] = "nobus"

    def command(self, c: Client, cmd: bytes, args: list[bytes], now: float) -> Action:
        if cmd == b"open" and len(args) == 1:
            name = args[0].decode("ascii", "replace")
            if not 0 < len(name) <= MAX_CHANNEL_NAME:
                return Action(reply=b"< error could not open bus >", close=True)
            return Action(reply=b"< ok >", open=name, mode=BcmMode())
        if args and args[0] in (b"B", b"C"):
            name = cmd.decode("ascii", "replace")[:MAX_CHANNEL_NAME]
            return Action(reply=f"< error configuring interface {name} > \n".encode(), close=True)
        return Action(reply=UNKNOWN)


__all__ = ["NoBusMode"]
