"""RAW mode (upstream's ``state_raw.c``): ``< send >`` in, every other client's frame out as ``< frame >``.

``< send ID DLC b0 .. >`` puts a frame on the client's channel (also in BCM mode,
as upstream); ``< senderror CLASS >`` (raw and BCM mode) puts an error frame on
the bus: an extension, not upstream (there only the controller makes error
frames). A raw client gets every frame of its channel but its own, in raw
format ``< frame ID SEC.USEC DATA >``, and every error frame as
``< error CLASS SEC.USEC >`` (upstream: only with ``-e MASK``).
"""

from __future__ import annotations

from typing import ClassVar

from bus.broker_core import Action, Client, Delivery, Mode, Wire
from bus.broker_protocol import EFF_MASK, CommandError, Frame, format_error, format_frame, hex_int, parse_frame_args


def send_command(cmd: bytes, args: list[bytes]) -> Action | None:
    """``send`` and ``senderror`` (raw and BCM mode); None if ``cmd`` is neither."""
    if cmd == b"send":
        return Action(frames=[parse_frame_args(args, "send")])
    if cmd == b"senderror":
        if len(args) != 1:
            raise CommandError("malformed senderror")
        return Action(frames=[Frame(hex_int(args[0], "error class") & EFF_MASK, True, bytes(8), error=True)])
    return None


class RawMode(Mode):
    """A raw client: no state beyond the broker's (its rawmode grace is :attr:`Client.raw_at`)."""

    name: ClassVar[str] = "raw"

    def command(self, c: Client, cmd: bytes, args: list[bytes], now: float) -> Action | None:
        return send_command(cmd, args)

    def on_frame(self, c: Client, d: Delivery, now: float, wire: Wire) -> None:
        line = d.raw_line
        if line is None:  # formatted once per frame, for every raw client
            f, ts = d.frame, d.timestamp
            line = format_error(f.can_id, ts) if f.error else format_frame(f.can_id, f.extended, f.data, ts)
            d.raw_line = line
        wire.push(c, line)


__all__ = ["RawMode", "send_command"]
