"""The socketcand ASCII protocol as text: strict parsing of client commands, the server's lines, the beacon.

Pure functions, no sockets. Numbers are parsed strictly (hex ``[0-9A-Fa-f]+``,
decimal ``[0-9]+``; no signs, no ``0x``, no whitespace tricks) where upstream's
``sscanf`` is lax (``%x`` takes ``+f`` as 0x0F). A command that does not parse
raises :class:`CommandError`; the broker logs and counts it and keeps the
connection, as upstream does for a malformed ``send``.

Formats follow linux-can/socketcand ``src/state_*.c`` byte for byte:

* raw mode ``< frame ID SEC.USEC DATA >`` (data ``%02X`` concatenated);
* BCM mode ``< frame ID SEC.USEC D0 D1  >`` (each byte ``%02X `` then `` >``);
* raw mode error frames ``< error CLASS SEC.USEC >`` (``%03X`` of the error class);
* ISO-TP ``< pdu SEC.USEC DATA >``; control mode ``< stat RBYTES RPACKETS TBYTES TPACKETS >``;
* the UDP beacon ``<CANBeacon name=.. type=.. description=..><URL>can://IP:PORT</URL><Bus name=../></CANBeacon>``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from firmware_model.errors import BadInputError

DEFAULT_PORT = 29536  #: upstream socketcand's TCP port
SFF_MASK = 0x7FF
EFF_MASK = 0x1FFFFFFF
MAX_DLC = 8
ISOTP_MAX_PDU = 4095  #: upstream ISOTPLEN
#: upstream MAXLEN: the longest command (a 4095-byte ``sendpdu``) plus room
MAX_COMMAND_BYTES = 2 * ISOTP_MAX_PDU + 100
MAX_CHANNEL_NAME = 16
MAX_ERROR_TEXT = 200  #: characters of a message in an ``< error ... >`` reply
_HEX_RE = re.compile(rb"[0-9A-Fa-f]+")
_DEC_RE = re.compile(rb"[0-9]+")


class CommandError(BadInputError, ValueError):
    """A command that does not parse; ``kind`` says how it is counted (``bad_command``, ``fd_frame``, ...).

    ``answer``: the client is told, ``< error MESSAGE >`` (:func:`format_error_reply`); else only logged, as upstream.
    """

    def __init__(self, message: str, kind: str = "bad_command", *, answer: bool = False) -> None:
        super().__init__(message)
        self.kind = kind
        self.answer = answer


@dataclass(frozen=True, slots=True)
class Frame:
    """One classic CAN frame on a channel (``error`` frames carry the error class in ``can_id``)."""

    can_id: int
    extended: bool
    data: bytes
    error: bool = False


def hex_int(token: bytes, what: str, max_digits: int = 8) -> int:
    if len(token) > max_digits or not _HEX_RE.fullmatch(token):
        raise CommandError(f"bad {what} {token[:20]!r}")
    return int(token, 16)


def dec_int(token: bytes, what: str, max_digits: int = 10) -> int:
    if len(token) > max_digits or not _DEC_RE.fullmatch(token):
        raise CommandError(f"bad {what} {token[:20]!r}")
    return int(token)


def parse_id(token: bytes) -> tuple[int, bool]:
    """A CAN id: 8 hex digits = extended (upstream's ``element_length == 8`` rule), else standard."""
    can_id = hex_int(token, "can id")
    extended = len(token) == 8
    if can_id > (EFF_MASK if extended else SFF_MASK):
        raise CommandError(f"can id {token.decode('ascii')} out of range")
    return can_id, extended


def parse_frame_args(tokens: list[bytes], what: str) -> Frame:
    """``[ID, DLC, b0, ...]`` -> Frame; DLC decimal 0..8, each byte 1-2 hex digits, count == DLC."""
    if len(tokens) < 2:
        raise CommandError(f"malformed {what}")
    can_id, extended = parse_id(tokens[0])
    tdlc, tdata = tokens[1], tokens[2:]
    if not _DEC_RE.fullmatch(tdlc):
        raise CommandError(
            f"{what}: CAN FD length {tdlc[:8]!r} (classic CAN only)",
            "fd_frame" if _HEX_RE.fullmatch(tdlc) else "bad_command",
        )
    dlc = int(tdlc) if len(tdlc) <= 2 else MAX_DLC + 1
    if dlc > MAX_DLC or len(tdata) > MAX_DLC:
        raise CommandError(f"{what}: CAN FD length {tdlc[:8]!r} (classic CAN only)", "fd_frame")
    if len(tdata) < dlc and all(_HEX_RE.fullmatch(t) and len(t) <= 2 for t in tdata):
        raise CommandError(f"{what}: {len(tdata)} data bytes for length {dlc} (remote frame?)", "remote_frame")
    if len(tdata) != dlc:
        raise CommandError(f"malformed {what}: {len(tdata)} data bytes for length {dlc}")
    return Frame(can_id, extended, bytes(hex_int(t, "data byte", 2) for t in tdata))


def parse_interval(tokens: list[bytes]) -> float:
    """``[SECS, USECS]`` (decimal) -> seconds."""
    return dec_int(tokens[0], "seconds") + dec_int(tokens[1], "microseconds") / 1e6


def parse_pdu(token: bytes) -> bytes:
    """``sendpdu`` data: an even number of hex digits, at most ISOTP_MAX_PDU bytes."""
    if len(token) % 2 or not _HEX_RE.fullmatch(token):
        raise CommandError("sendpdu: odd number of or bad hex digits")
    if len(token) // 2 > ISOTP_MAX_PDU:
        raise CommandError("sendpdu: PDU too long")
    return bytes.fromhex(token.decode("ascii"))


def _stamp(timestamp: float) -> str:
    usec_total = round(timestamp * 1e6)
    return f"{usec_total // 1_000_000}.{usec_total % 1_000_000:06d}"


def _ident(can_id: int, extended: bool) -> str:
    return f"{can_id:08X}" if extended else f"{can_id:03X}"


def format_frame(can_id: int, extended: bool, data: bytes, timestamp: float) -> bytes:
    """Raw mode's ``< frame ID SEC.USEC DATA >`` line."""
    return f"< frame {_ident(can_id, extended)} {_stamp(timestamp)} {data.hex().upper()} >".encode("ascii")


def format_bcm_frame(can_id: int, extended: bool, data: bytes, timestamp: float) -> bytes:
    """BCM mode's ``< frame ID SEC.USEC D0 D1  >`` line (each byte followed by a space, as upstream)."""
    body = "".join(f"{b:02X} " for b in data)
    return f"< frame {_ident(can_id, extended)} {_stamp(timestamp)} {body} >".encode("ascii")


def format_error(error_class: int, timestamp: float) -> bytes:
    """Raw mode's ``< error CLASS SEC.USEC >`` line for an error frame."""
    return f"< error {error_class & EFF_MASK:03X} {_stamp(timestamp)} >".encode("ascii")


def format_error_reply(message: str) -> bytes:
    """``< error MESSAGE >`` for a client: printable ASCII, no ``<`` or ``>``, at most ``MAX_ERROR_TEXT`` characters."""
    text = "".join(ch if " " <= ch <= "~" and ch not in "<>" else "?" for ch in " ".join(message.split()))
    return f"< error {text[:MAX_ERROR_TEXT]} >".encode("ascii")


def format_pdu(data: bytes, timestamp: float) -> bytes:
    return f"< pdu {_stamp(timestamp)} {data.hex().upper()} >".encode("ascii")


def format_stat(rbytes: int, rpackets: int, tbytes: int, tpackets: int) -> bytes:
    m = 0xFFFFFFFF  # upstream prints unsigned 32-bit counters
    return f"< stat {rbytes & m} {rpackets & m} {tbytes & m} {tpackets & m} >".encode("ascii")


def beacon_xml(name: str, host: str, port: int, channels: list[str], description: str = "rover-hil broker") -> bytes:
    """The discovery beacon, as upstream's ``beacon.c`` builds it (type ``SocketCAN``)."""
    from xml.sax.saxutils import quoteattr  # here: it imports urllib.request; every rover command imports us

    buses = "".join(f"<Bus name={quoteattr(ch)}/>" for ch in channels)
    return (
        f'<CANBeacon name={quoteattr(name)} type="SocketCAN" description={quoteattr(description)}>\n'
        f"<URL>can://{host}:{port}</URL>{buses}</CANBeacon>"
    ).encode()


def parse_send(tokens: list[bytes]) -> tuple[int, bool, bytes]:
    """``[b'send', ID, LEN, b0, ...]`` -> (can id, extended, data); CommandError if malformed."""
    f = parse_frame_args(tokens[1:], "send")
    return f.can_id, f.extended, f.data


__all__ = [
    "DEFAULT_PORT",
    "EFF_MASK",
    "ISOTP_MAX_PDU",
    "MAX_CHANNEL_NAME",
    "MAX_COMMAND_BYTES",
    "MAX_DLC",
    "MAX_ERROR_TEXT",
    "SFF_MASK",
    "CommandError",
    "Frame",
    "beacon_xml",
    "dec_int",
    "format_bcm_frame",
    "format_error",
    "format_error_reply",
    "format_frame",
    "format_pdu",
    "format_stat",
    "hex_int",
    "parse_frame_args",
    "parse_id",
    "parse_interval",
    "parse_pdu",
    "parse_send",
]
