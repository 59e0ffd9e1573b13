"""ISO-TP mode (upstream's ``state_isotp.c``): one client's ISO-TP channel, run by can-isotp inside the broker.

Upstream uses the kernel's CAN_ISOTP; until a valid ``isotpconf`` every other
command is ignored, as upstream; leaving the mode closes the channel.

``< isotpconf TX_ID RX_ID FLAGS BS STMIN [WFTMAX TXPAD RXPAD EXT_ADDR RX_EXT_ADDR] >``
(ids hex, 8 digits = extended; FLAGS, STMIN and the pad/address bytes hex; BS and
WFTMAX decimal, as upstream's ``sscanf``) opens the channel; ``< sendpdu HEX >``
sends a PDU; every PDU received is sent to the client as ``< pdu SEC.USEC HEX >``.
The stack is :class:`isotp.TransportLayerLogic` driven by the broker's loop:
frames addressed to ``RX_ID`` are fed to it, its frames go onto the bus as
frames of this client, and :meth:`IsotpChannel.next_deadline` tells the loop
when its timers (STmin, flow-control and consecutive-frame timeouts) need it.

Flags honoured: LISTEN_MODE (0x001), EXTEND_ADDR (0x002), TX_PADDING (0x004),
RX_EXT_ADDR (0x200); FORCE_TXSTMIN (0x080) forces our STmin on transmission.
The other flags (RX padding checks, half duplex, FORCE_RXSTMIN) are accepted and
ignored. A wrong parameter set (a flag that needs an argument without it) is
logged and the command ignored, as upstream ("try it once more"); a set
can-isotp refuses (TX_ID == RX_ID in normal addressing) is answered
``< error isotpconf: REASON >``, and the client may try again.

Bounds: at most ``ISOTP_MAX_WAITING_PDUS`` PDUs wait behind the one being sent
(can-isotp's own queue has no limit); one more is refused with
``< error isotp transmit queue full >`` and the session goes on. The stack's
frames go through the channel's transmit limit (``--bitrate``): they wait in
the channel, and the stack sends nothing new, until the client's transmit
queue has room. Receptions are bounded by can-isotp's ``max_frame_size``
(4095 bytes) and go out through the client's budgeted queue.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from typing import ClassVar

import isotp

from bus.broker_core import Action, Client, Delivery, Mode, Wire
from bus.broker_limits import ISOTP_MAX_WAITING_PDUS, CapError
from bus.broker_protocol import CommandError, Frame, dec_int, format_pdu, hex_int, parse_id, parse_pdu

CAN_ISOTP_LISTEN_MODE = 0x001
CAN_ISOTP_EXTEND_ADDR = 0x002
CAN_ISOTP_TX_PADDING = 0x004
CAN_ISOTP_RX_PADDING = 0x008
CAN_ISOTP_FORCE_TXSTMIN = 0x080
CAN_ISOTP_RX_EXT_ADDR = 0x200
#: how long the channel may wait for the bus or a peer before can-isotp's own timeouts (ms, can-isotp's unit)
ISOTP_TIMEOUT_MS = 1000
_ACTIVE_TICK_S = 0.001  #: poll period while a transfer is in progress (CF pacing, timeouts, the bus's room)
QUEUE_FULL = b"< error isotp transmit queue full >"

log = logging.getLogger("bus.broker")


def _stmin_seconds(stmin: int) -> float:
    if stmin <= 0x7F:
        return stmin / 1000
    if 0xF1 <= stmin <= 0xF9:
        return (stmin - 0xF0) / 10000
    return 0.127


class IsotpChannel:
    """One configured ISO-TP channel; feed frames with :meth:`on_frame`, call :meth:`process` when due."""

    def __init__(self, args: list[bytes]) -> None:
        if len(args) < 5:
            raise CommandError("malformed isotpconf")
        (tx_id, tx_ext), (rx_id, rx_ext) = parse_id(args[0]), parse_id(args[1])
        flags = hex_int(args[2], "flags", 3)
        bs = dec_int(args[3], "blocksize", 3)
        stmin = hex_int(args[4], "stmin", 2)
        opt = args[5:10]
        need = (
            10
            if flags & CAN_ISOTP_RX_EXT_ADDR
            else 9
            if flags & CAN_ISOTP_EXTEND_ADDR
            else 8
            if flags & CAN_ISOTP_RX_PADDING
            else 7
            if flags & CAN_ISOTP_TX_PADDING
            else 5
        )
        if len(args) < need or len(args) > 10 or bs > 15:
            raise CommandError("isotpconf: flags need more parameters (or blocksize > 15)")
        wftmax = dec_int(opt[0], "wftmax", 3) if len(opt) > 0 else 0
        txpad = hex_int(opt[1], "txpad", 2) if len(opt) > 1 else None
        ext_addr = hex_int(opt[3], "ext_address", 2) if len(opt) > 3 else None
        rx_ext_addr = hex_int(opt[4], "rx_ext_address", 2) if len(opt) > 4 else ext_addr
        if tx_ext != rx_ext:
            raise CommandError("isotpconf: tx and rx ids must both be standard or both extended")
        self.tx_id, self.rx_id, self.extended = tx_id, rx_id, tx_ext
        try:  # can-isotp's own checks (e.g. tx == rx) refuse the command, told to the client
            if flags & CAN_ISOTP_EXTEND_ADDR:
                mode = isotp.AddressingMode.Extended_29bits if tx_ext else isotp.AddressingMode.Extended_11bits
                address = isotp.Address(
                    mode, txid=tx_id, rxid=rx_id, target_address=ext_addr, source_address=rx_ext_addr
                )
            else:
                mode = isotp.AddressingMode.Normal_29bits if tx_ext else isotp.AddressingMode.Normal_11bits
                address = isotp.Address(mode, txid=tx_id, rxid=rx_id)
        except ValueError as exc:
            raise CommandError(f"isotpconf: {exc}", answer=True) from None
        params = {
            "stmin": stmin,
            "blocksize": bs,
            "wftmax": wftmax,
            "tx_padding": txpad if flags & CAN_ISOTP_TX_PADDING else None,
            "listen_mode": bool(flags & CAN_ISOTP_LISTEN_MODE),
            "rx_flowcontrol_timeout": ISOTP_TIMEOUT_MS,
            "rx_consecutive_frame_timeout": ISOTP_TIMEOUT_MS,
            "logger_name": "bus.broker.isotp",
            "override_receiver_stmin": _stmin_seconds(stmin) if flags & CAN_ISOTP_FORCE_TXSTMIN else None,
        }
        if flags & CAN_ISOTP_TX_PADDING:
            params["tx_data_min_length"] = 8
        self._rx: list[isotp.CanMessage] = []
        self._tx: deque[Frame] = deque()  #: the stack's frames not yet on the bus (waiting for the bus's room)
        self.errors = 0
        self.due: float | None = None  #: when :meth:`process` must run again (None: only on new input)
        try:
            self.stack = isotp.TransportLayerLogic(
                self._rxfn, self._txfn, address, error_handler=self._error, params=params
            )
        except ValueError as exc:
            raise CommandError(f"isotpconf: {exc}", answer=True) from None

    def _rxfn(self, timeout: float = 0.0) -> isotp.CanMessage | None:  # never blocks: the loop fed it
        return self._rx.pop(0) if self._rx else None

    def _txfn(self, msg: isotp.CanMessage) -> None:
        self._tx.append(Frame(msg.arbitration_id, bool(msg.is_extended_id), bytes(msg.data)))

    def _error(self, exc: Exception) -> None:
        self.errors += 1
        log.debug("isotp channel %03X/%03X: %s", self.tx_id, self.rx_id, exc)

    def wants(self, frame: Frame) -> bool:
        return not frame.error and frame.can_id == self.rx_id and frame.extended == self.extended

    def on_frame(self, frame: Frame) -> None:
        self._rx.append(isotp.CanMessage(frame.can_id, len(frame.data), frame.data, extended_id=frame.extended))

    def send(self, pdu: bytes) -> None:
        """Queue a PDU; CapError if ``ISOTP_MAX_WAITING_PDUS`` already wait behind the one being sent."""
        if self.stack.tx_queue.qsize() >= ISOTP_MAX_WAITING_PDUS:
            raise CapError(QUEUE_FULL)
        try:
            self.stack.send(pdu)
        except (RuntimeError, ValueError) as exc:
            raise CommandError(f"sendpdu: {exc}") from None

    def waiting(self) -> tuple[int, int]:
        """(PDUs waiting in the stack's queue, frames waiting for the bus)."""
        return self.stack.tx_queue.qsize(), len(self._tx)

    def process(self, room: int) -> tuple[list[Frame], list[tuple[bytes, float]]]:
        """Run the stack; (at most ``room`` frames to put on the bus, PDUs received with their timestamps).

        The stack transmits only once its earlier frames are all on the bus; its receptions always run.
        """
        self.stack.process(do_tx=not self._tx)
        tx = self._tx
        frames = [tx.popleft() for _ in range(min(room, len(tx)))]
        pdus = []
        self.due = self.next_deadline(time.monotonic())
        while self.stack.available():
            data = self.stack.recv()
            if data is not None:
                pdus.append((bytes(data), time.time()))
        return frames, pdus

    def next_deadline(self, now: float) -> float | None:
        s = self.stack
        if self._tx or s.is_rx_active() or s.tx_state != s.TxState.IDLE or not s.tx_queue.empty():
            delay = s.next_cf_delay()
            return now + (min(delay, _ACTIVE_TICK_S) if delay is not None else _ACTIVE_TICK_S)
        return None


class IsotpMode(Mode):
    """An ISO-TP client: its channel once configured; frames for its RX id feed the stack."""

    name: ClassVar[str] = "isotp"
    timed: ClassVar[bool] = True

    def __init__(self) -> None:
        self.channel: IsotpChannel | None = None

    def command(self, c: Client, cmd: bytes, args: list[bytes], now: float) -> Action | None:
        if self.channel is None:  # upstream reads commands until a valid isotpconf, ignoring the rest
            if cmd == b"isotpconf":
                self.channel = IsotpChannel(args)
            return Action()
        if cmd == b"sendpdu":
            if len(args) != 1:
                raise CommandError("malformed sendpdu")
            try:
                self.channel.send(parse_pdu(args[0]))
            except CapError as exc:
                return Action(reply=exc.reply, refused=True)
            return Action(poll=True)
        return None

    def on_frame(self, c: Client, d: Delivery, now: float, wire: Wire) -> None:
        if self.channel is not None and self.channel.wants(d.frame):
            self.channel.on_frame(d.frame)
            self.run(c, now, wire)

    def deadline(self) -> float | None:
        return self.channel.due if self.channel is not None else None

    def run(self, c: Client, now: float, wire: Wire) -> None:
        """Run the stack: its frames onto the bus, the PDUs it received to the client."""
        assert self.channel is not None
        frames, pdus = self.channel.process(wire.room(c))
        for f in frames:
            wire.emit(c, f, now)
        for data, ts in pdus:
            wire.push(c, format_pdu(data, ts))


__all__ = ["QUEUE_FULL", "IsotpChannel", "IsotpMode"]
