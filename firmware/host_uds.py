"""The C UDS server on the host: ctypes binding of ``c/rfw_uds.c`` (with ``c/rfw_isotp.c``, ``c/rfw_security.c``).

:class:`CUdsBench` is one C ECU (``c/rfw_ecu.c``) with its UDS server, the two driven the way
:class:`firmware_model.uds_server.UdsServer` and :class:`firmware_model.ecu.Ecu` are: :meth:`CUdsBench.handle`,
:meth:`CUdsBench.handle_functional` and :meth:`CUdsBench.poll_server` take request bytes and a time and give
the response bytes (UdsServer.handle / handle_functional / poll), and :meth:`CUdsBench.on_frame` /
:meth:`CUdsBench.poll` take CAN frames through the ECU core and ISO-TP and give the frames the ECU sends.
Time is an integer number of microseconds (the firmware's clock; uint32, wrapping).
"""

from __future__ import annotations

import ctypes
from enum import IntEnum
from functools import cache
from pathlib import Path
from typing import NamedTuple

from firmware.build import build_host_library
from firmware_model.genome import IMAGE_SIZE
from firmware_model.spec import (
    UDS_S3_TIMEOUT_S,
    UDS_SECURITY_DELAY_S,
    UDS_SECURITY_MAX_ATTEMPTS,
    UDS_TRANSFER_TIMEOUT_S,
)
from firmware_model.uds_security import DRBG_KEY_BYTES

US_PER_S = 1_000_000
FLASH_UDS_BYTES = 32  #: RFW_FLASH_UDS_BYTES: the UDS server's bytes of the flash image
#: layout of those bytes (rfw_security.h)
FLASH_KEY, FLASH_COUNTER, FLASH_ATTEMPTS, FLASH_DELAY_LEFT = 0, 16, 20, 24
_STATE_WORDS = 32
_MAX_FRAMES = 64
_RESP_MAX = 256
#: names of rfw_host_uds_state's words, in order (the rest are the ECU's fault counters)
STATE_FIELDS = (
    "session",
    "verify_result",
    "unlocked",
    "failed_attempts",
    "download_active",
    "download_received",
    "requests",
    "negative",
    "s3_timeouts",
    "downloads_abandoned",
    "activations",
    "resets",
    "session_changes",
    "responses_dropped",
    "isotp_errors",
    "ecu_state",
    "active_crc",
    "flash_dirty",
)


class SeedKind(IntEnum):
    """``enum rfw_seed_kind``."""

    DRBG = 0
    XORSHIFT = 1


class UdsConfig(ctypes.Structure):
    """``rfw_uds_config_t``."""

    _fields_ = [
        ("s3_us", ctypes.c_uint32),
        ("transfer_timeout_us", ctypes.c_uint32),
        ("security_delay_us", ctypes.c_uint32),
        ("max_attempts", ctypes.c_uint8),
        ("seed_kind", ctypes.c_uint8),
        ("xorshift_state", ctypes.c_uint32),
    ]


def default_config(seed_kind: SeedKind = SeedKind.DRBG, xorshift_state: int = 0x2545F491) -> UdsConfig:
    """The spec's timers and attempts (what ``rfw_uds_config_default`` gives) with the chosen seed source."""
    return UdsConfig(
        round(UDS_S3_TIMEOUT_S * US_PER_S),
        round(UDS_TRANSFER_TIMEOUT_S * US_PER_S),
        round(UDS_SECURITY_DELAY_S * US_PER_S),
        UDS_SECURITY_MAX_ATTEMPTS,
        int(seed_kind),
        xorshift_state & 0xFFFFFFFF,
    )


class SentFrame(NamedTuple):
    """A frame the ECU sent: CAN id (with rfw_ecu.h's flag bits) and its bytes."""

    can_id: int
    data: bytes


_u8p, _u32p = ctypes.POINTER(ctypes.c_uint8), ctypes.POINTER(ctypes.c_uint32)
_sizep = ctypes.POINTER(ctypes.c_size_t)
_vp = ctypes.c_void_p
_SIGNATURES: dict[str, tuple[object, list[object]]] = {
    "rfw_host_uds_bench_size": (ctypes.c_size_t, []),
    "rfw_host_uds_bench_init": (None, [_vp, _u8p, _u8p, ctypes.POINTER(UdsConfig), ctypes.c_uint32]),
    "rfw_host_uds_handle": (
        ctypes.c_int,
        [_vp, ctypes.c_int, _u8p, ctypes.c_size_t, ctypes.c_uint32, _u8p, _sizep],
    ),
    "rfw_host_uds_poll_server": (None, [_vp, ctypes.c_uint32]),
    "rfw_host_uds_frame": (
        ctypes.c_size_t,
        [_vp, ctypes.c_uint32, _u8p, ctypes.c_uint8, ctypes.c_uint32, _u32p, _u8p, _u8p, ctypes.c_size_t],
    ),
    "rfw_host_uds_poll": (ctypes.c_size_t, [_vp, ctypes.c_uint32, _u32p, _u32p, _u8p, _u8p, ctypes.c_size_t]),
    "rfw_host_uds_state": (None, [_vp, _u32p]),
    "rfw_host_uds_flash": (None, [_vp, _u8p]),
    "rfw_host_siphash24": (ctypes.c_uint64, [_u8p, _u8p, ctypes.c_size_t]),
    "rfw_host_security_key": (ctypes.c_uint32, [ctypes.c_uint32]),
}


@cache
def _load(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    for name, (restype, argtypes) in _SIGNATURES.items():
        fn = getattr(lib, name)
        fn.restype = restype
        fn.argtypes = argtypes
    return lib


def load_library(path: Path | None = None) -> ctypes.CDLL:
    """The host library (built on demand by :func:`firmware.build.build_host_library`)."""
    return _load(path or build_host_library())


def _bytes_in(data: bytes) -> ctypes.Array[ctypes.c_uint8]:
    return (ctypes.c_uint8 * max(1, len(data))).from_buffer_copy(data or b"\0")


def siphash24(key: bytes, message: bytes, lib: ctypes.CDLL | None = None) -> int:
    """The C SipHash-2-4 (``rfw_siphash24``)."""
    lib = lib or load_library()
    if len(key) != DRBG_KEY_BYTES:
        raise ValueError(f"a SipHash key is {DRBG_KEY_BYTES} bytes")
    return int(lib.rfw_host_siphash24(_bytes_in(key), _bytes_in(message), len(message)))


def security_key(seed: int, lib: ctypes.CDLL | None = None) -> int:
    """The C key algorithm (``rfw_security_key``)."""
    return int((lib or load_library()).rfw_host_security_key(seed & 0xFFFFFFFF))


class CUdsBench:
    """One C ECU with its C UDS server (``rfw_host_uds_bench_t``), booted from a flash image."""

    def __init__(
        self,
        active_image: bytes | None = None,
        *,
        config: UdsConfig | None = None,
        uds_flash: bytes | None = None,
        now_us: int = 0,
        lib: ctypes.CDLL | None = None,
    ) -> None:
        self.lib = lib or load_library()
        self._buf = ctypes.create_string_buffer(int(self.lib.rfw_host_uds_bench_size()))
        if active_image is not None and len(active_image) != IMAGE_SIZE:
            raise ValueError(f"an image is {IMAGE_SIZE} bytes")
        if uds_flash is not None and len(uds_flash) != FLASH_UDS_BYTES:
            raise ValueError(f"the UDS flash bytes are {FLASH_UDS_BYTES}")
        image = _bytes_in(active_image) if active_image is not None else None
        flash = _bytes_in(uds_flash) if uds_flash is not None else None
        self.config = config if config is not None else default_config()
        self.lib.rfw_host_uds_bench_init(self._buf, image, flash, ctypes.byref(self.config), now_us & 0xFFFFFFFF)
        self._ids = (ctypes.c_uint32 * _MAX_FRAMES)()
        self._data = (ctypes.c_uint8 * (8 * _MAX_FRAMES))()
        self._lens = (ctypes.c_uint8 * _MAX_FRAMES)()

    # --- request level (UdsServer.handle / handle_functional / poll) ---------------------------------
    def _handle(self, functional: bool, request: bytes, now_us: int) -> bytes | None:
        resp = (ctypes.c_uint8 * _RESP_MAX)()
        n = ctypes.c_size_t(0)
        got = self.lib.rfw_host_uds_handle(
            self._buf, int(functional), _bytes_in(request), len(request), now_us & 0xFFFFFFFF, resp, ctypes.byref(n)
        )
        return bytes(resp[: n.value]) if got else None

    def handle(self, request: bytes, now_us: int) -> bytes | None:
        """One physical request -> its response, or None (suppressed or empty)."""
        return self._handle(False, bytes(request), now_us)

    def handle_functional(self, request: bytes, now_us: int) -> bytes | None:
        """One functional request -> its response, or None (not served there, suppressed)."""
        return self._handle(True, bytes(request), now_us)

    def poll_server(self, now_us: int) -> None:
        """The server's timers (S3, transfer-abandon, end of a lock-out)."""
        self.lib.rfw_host_uds_poll_server(self._buf, now_us & 0xFFFFFFFF)

    # --- frame level (through rfw_ecu_on_frame and ISO-TP) ----------------------------------------------
    def _frames(self, n: int) -> list[SentFrame]:
        return [SentFrame(self._ids[i], bytes(self._data[8 * i : 8 * i + self._lens[i]])) for i in range(n)]

    def on_frame(self, can_id: int, data: bytes, now_us: int) -> list[SentFrame]:
        """One received CAN frame (any id: the ECU core routes it) -> the frames the ECU sent."""
        n = self.lib.rfw_host_uds_frame(
            self._buf, can_id, _bytes_in(data), len(data), now_us & 0xFFFFFFFF, self._ids, self._data, self._lens,
            _MAX_FRAMES,
        )  # fmt: skip
        return self._frames(n)

    def poll(self, now_us: int) -> tuple[int, list[SentFrame]]:
        """``rfw_uds_poll``: (microseconds until it wants the next poll, the frames sent)."""
        due = ctypes.c_uint32(0)
        n = self.lib.rfw_host_uds_poll(
            self._buf, now_us & 0xFFFFFFFF, ctypes.byref(due), self._ids, self._data, self._lens, _MAX_FRAMES
        )
        return due.value, self._frames(n)

    # --- state ------------------------------------------------------------------------------------------
    def state(self) -> dict[str, int | bytes]:
        """Session, security, download, counters, ECU state and CRC, flash dirty flag, fault counters."""
        out = (ctypes.c_uint32 * _STATE_WORDS)()
        self.lib.rfw_host_uds_state(self._buf, out)
        values: dict[str, int | bytes] = dict(zip(STATE_FIELDS, out, strict=False))
        values["faults"] = bytes(out[len(STATE_FIELDS) : len(STATE_FIELDS) + 7])
        return values

    def uds_flash(self) -> bytes:
        """The UDS server's bytes of the flash image (DRBG key and counter, attempts, lock-out left)."""
        out = (ctypes.c_uint8 * FLASH_UDS_BYTES)()
        self.lib.rfw_host_uds_flash(self._buf, out)
        return bytes(out)
