"""The broker's channels: the registry of bus names, and the frame path from a sender to the other clients.

A frame a client sends goes through the channel's bus emulation if there is one
(:class:`~bus.broker_limits.BusEmulator`: bit rate and arbitration), else at
once, to every other client of the channel (never back to the sender): a
stalled client's copy is dropped and counted at the cost of a counter, every
other client's mode takes it (:meth:`bus.broker_core.Mode.on_frame`). The
delivery goes round a snapshot of the channel's clients and skips those gone
meanwhile (a write the budget's shedding makes may find a reset client and drop
it); a recipient whose mode raises is handed to ``fault`` (the broker ends that
client alone) and the frame goes on to the others. Each
channel counts its frames and data bytes (control mode's statistics; a virtual
bus counts each frame as sent and received) until its last client leaves, when
it is forgotten. :class:`Channels` is the
:class:`~bus.broker_core.Wire` the modes act through.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from bus.broker_budget import Outbox
from bus.broker_core import BrokerCounters, Channel, Client, Delivery
from bus.broker_limits import BusEmulator
from bus.broker_protocol import Frame


class Channels:
    """Every channel by name; a channel exists once a client opens it or a frame is injected on it."""

    def __init__(
        self,
        outbox: Outbox,
        counters: BrokerCounters,
        bitrate: int | None,
        fault: Callable[[Client, Exception], None],
    ) -> None:
        self.outbox = outbox
        self.counters = counters
        self.bitrate = bitrate
        self.fault = fault  #: the broker's way to end a client whose handling raised
        self.by_name: dict[str, Channel] = {}

    def get(self, name: str) -> Channel:
        ch = self.by_name.get(name)
        if ch is None:
            ch = self.by_name[name] = Channel(name)
        return ch

    def opened(self) -> set[str]:
        """The names of the channels some client has opened (the beacon lists them)."""
        return {ch.name for ch in self.by_name.values() if ch.opened}

    def join(self, c: Client, name: str) -> None:
        ch = self.get(name)
        ch.opened = True
        ch.clients.add(c)
        if self.bitrate and ch.bus is None:
            ch.bus = BusEmulator(self.bitrate)
        c.channel = ch

    def leave(self, c: Client) -> None:
        """``c`` is gone; a channel with no client left is forgotten, its counts with it (names do not pile up)."""
        ch = c.channel
        if ch is not None:
            ch.clients.discard(c)
            if ch.bus is not None:
                ch.bus.forget(c)
            if not ch.clients and self.by_name.get(ch.name) is ch:
                del self.by_name[ch.name]

    # --- the Wire of the modes -------------------------------------------------------
    def push(self, c: Client, line: bytes) -> None:
        """A frame line (BCM, ISO-TP, statistics) for ``c``."""
        self.outbox.push(c, line)

    def emit(self, sender: Client, frame: Frame, now: float, timed: bool = False) -> bool:
        """A frame from a client onto its channel: through the bus emulation if any, else at once.

        A ``timed`` frame (a BCM job's) is dropped and counted (``tx_dropped``), returning False, when the
        sender's transmit queue has no :meth:`room`. A command's frame never is: a full sender is not read.
        """
        ch = sender.channel
        assert ch is not None
        bus = ch.bus
        if bus is None or frame.error:
            self.counters.frames_in += 1
            self.deliver(sender, ch, frame, time.time())
            return True
        if timed and not self.room(sender):
            self.counters.tx_dropped += 1
            return False
        self.counters.frames_in += 1
        bus.submit(sender, frame, now)
        if bus.full(sender):
            self.outbox.set_events(sender)
        return True

    def room(self, sender: Client) -> int:
        """Frames the sender's timers may queue now (no bus emulation: no limit).

        One short of the transmit queue's limit: timers alone never fill it, so they never pause reading
        the client (reading is also how the broker sees it hang up).
        """
        bus = sender.channel.bus if sender.channel is not None else None
        return max(0, bus.room(sender) - 1) if bus is not None else sys.maxsize

    # --- the frame path --------------------------------------------------------------
    def deliver(self, sender: Client | None, ch: Channel, frame: Frame, timestamp: float) -> None:
        """``frame`` to every client of ``ch`` but its sender (``None``: injected by the broker)."""
        ch.data_bytes += len(frame.data)
        ch.frames += 1
        if frame.error:
            self.counters.error_frames += 1
        d = Delivery(frame, timestamp)
        now = time.monotonic()
        stalled = 0
        members = ch.clients
        for c in tuple(members):  # a snapshot: a client may leave (be dropped) while the frame goes round
            if c is sender or c not in members:
                continue
            if c.stalled:  # the cheap path: hundreds of clients that do not read cost a counter each
                c.dropped += 1
                stalled += 1
            else:
                try:
                    c.mode.on_frame(c, d, now, self)
                except Exception as exc:  # that client's trouble: it ends, the frame goes on to the others
                    self.fault(c, exc)
        if stalled:
            self.counters.dropped += stalled
            self.counters.frames_out += stalled

    def complete(self, now: float) -> None:
        """Deliver the frames whose emulated transmission has ended; their senders may be read again."""
        wall = time.time()
        for ch in list(self.by_name.values()):  # a delivery may drop a client, and so forget its channel
            if ch.bus is None:
                continue
            for sender, frame, end in ch.bus.complete(now):
                client = sender if isinstance(sender, Client) else None
                self.deliver(client, ch, frame, wall - (now - end))
                if client is not None and client.sock in self.outbox.clients:  # it may be gone by now
                    self.outbox.recheck.add(client)

    def next_events(self) -> list[float]:
        """When emulated transmissions end."""
        return [t for ch in self.by_name.values() if ch.bus is not None and (t := ch.bus.next_event()) is not None]


__all__ = ["Channels"]
