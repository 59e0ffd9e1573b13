"""The C SLCAN (LAWICEL) engine (``c/rfw_slcan.c``) on the host: the board's protocol code, tested here.

:class:`SlcanEngine` feeds bytes to one ``rfw_slcan_t`` in the host build (:mod:`firmware.host`'s
library) and returns what the board would do with them: the reply bytes it sends back and the frames
it passes to its application. :func:`format_frame` is the line the board sends for a frame.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

from firmware.host import CFirmware, host_firmware

LINE_MAX, REPLY_MAX, FRAME_MAX = 32, 8, 28  #: rfw_slcan.h's RFW_SLCAN_LINE_MAX, _REPLY_MAX, _FRAME_MAX
EVENT_FRAME = 2  #: RFW_SLCAN_FRAME


class CanFrameC(ctypes.Structure):
    """``rfw_can_frame_t``."""

    _fields_ = [
        ("id", ctypes.c_uint32),
        ("ext", ctypes.c_uint8),
        ("rtr", ctypes.c_uint8),
        ("dlc", ctypes.c_uint8),
        ("data", ctypes.c_uint8 * 8),
    ]


class SlcanC(ctypes.Structure):
    """``rfw_slcan_t``."""

    _fields_ = [
        ("line", ctypes.c_char * LINE_MAX),
        ("len", ctypes.c_uint8),
        ("too_long", ctypes.c_uint8),
        ("open", ctypes.c_uint8),
        ("flags", ctypes.c_uint8),
        ("bitrate", ctypes.c_uint8),
    ]


@dataclass(frozen=True)
class Frame:
    """A frame the engine parsed (or one to format)."""

    id: int
    ext: bool = False
    rtr: bool = False
    data: bytes = b""
    dlc: int | None = None  #: for a remote frame (no data); else len(data)


def _bind(fw: CFirmware) -> ctypes.CDLL:
    lib = fw.lib
    lib.rfw_slcan_init.restype, lib.rfw_slcan_init.argtypes = None, [ctypes.POINTER(SlcanC)]
    lib.rfw_slcan_overrun.restype, lib.rfw_slcan_overrun.argtypes = None, [ctypes.POINTER(SlcanC)]
    lib.rfw_slcan_feed.restype = ctypes.c_int
    lib.rfw_slcan_feed.argtypes = [
        ctypes.POINTER(SlcanC),
        ctypes.c_uint8,
        ctypes.POINTER(CanFrameC),
        ctypes.c_char_p,
        ctypes.POINTER(ctypes.c_size_t),
    ]
    lib.rfw_slcan_format.restype = ctypes.c_size_t
    lib.rfw_slcan_format.argtypes = [ctypes.POINTER(CanFrameC), ctypes.c_char_p]
    return lib


class SlcanEngine:
    """One C engine: :meth:`feed` bytes -> (reply bytes, frames passed on)."""

    def __init__(self, firmware: CFirmware | None = None) -> None:
        self.lib = _bind(firmware or host_firmware())
        self.state = SlcanC()
        self.lib.rfw_slcan_init(ctypes.byref(self.state))

    @property
    def is_open(self) -> int:
        """0 closed, 1 open, 2 listen only."""
        return int(self.state.open)

    def overrun(self) -> None:
        self.lib.rfw_slcan_overrun(ctypes.byref(self.state))

    def feed(self, data: bytes) -> tuple[bytes, list[Frame]]:
        replies, frames = bytearray(), []
        frame = CanFrameC()
        reply = ctypes.create_string_buffer(REPLY_MAX)
        n = ctypes.c_size_t(0)
        for b in data:
            event = self.lib.rfw_slcan_feed(ctypes.byref(self.state), b, ctypes.byref(frame), reply, ctypes.byref(n))
            replies += reply.raw[: n.value]
            if event == EVENT_FRAME:
                body = bytes(frame.data[: frame.dlc]) if not frame.rtr else b""
                frames.append(Frame(int(frame.id), bool(frame.ext), bool(frame.rtr), body, int(frame.dlc)))
        return bytes(replies), frames


def format_frame(frame: Frame, firmware: CFirmware | None = None) -> bytes:
    """The line the board sends for ``frame`` (b"" when it cannot be one: dlc > 8, an id too wide)."""
    lib = _bind(firmware or host_firmware())
    dlc = frame.dlc if frame.dlc is not None else len(frame.data)
    c = CanFrameC(frame.id, int(frame.ext), int(frame.rtr), dlc, (ctypes.c_uint8 * 8)(*frame.data[:8]))
    out = ctypes.create_string_buffer(FRAME_MAX)
    n = lib.rfw_slcan_format(ctypes.byref(c), out)
    return out.raw[:n]


__all__ = ["Frame", "SlcanEngine", "format_frame"]
