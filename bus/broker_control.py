"""CONTROL mode (upstream's ``state_control.c``): ``< statistics MS >`` -> ``< stat RBYTES RPACKETS TBYTES TPACKETS >``.

Every MS milliseconds (0 stops) the client gets its channel's data bytes and
frames, as received and as sent (a virtual bus counts each frame as both, like
vcan). A control client gets no frames.
"""

from __future__ import annotations

from typing import ClassVar

from bus.broker_core import Action, Client, Mode, Wire
from bus.broker_protocol import CommandError, dec_int, format_stat


class ControlMode(Mode):
    """A control client: its statistics interval and when the next ``< stat >`` is due."""

    name: ClassVar[str] = "control"
    timed: ClassVar[bool] = True

    def __init__(self) -> None:
        self.interval = 0.0  #: seconds; 0 = no statistics
        self.next_at = 0.0

    def command(self, c: Client, cmd: bytes, args: list[bytes], now: float) -> Action | None:
        if cmd != b"statistics":
            return None
        if len(args) != 1:
            raise CommandError("malformed statistics")
        ms = dec_int(args[0], "statistics interval")
        self.interval = ms / 1000
        self.next_at = now + self.interval
        return Action()

    def deadline(self) -> float | None:
        return self.next_at if self.interval > 0 else None

    def run(self, c: Client, now: float, wire: Wire) -> None:
        if self.interval > 0 and self.next_at <= now:
            self.next_at = max(self.next_at + self.interval, now)
            ch = c.channel
            rbytes, rframes = (ch.data_bytes, ch.frames) if ch is not None else (0, 0)
            wire.push(c, format_stat(rbytes, rframes, rbytes, rframes))


__all__ = ["ControlMode"]
