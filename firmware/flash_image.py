"""The C ECU's flash image (``rfw_flash_t`` of ``c/rfw_ecu.h``) as bytes: the one mapping to and from its fields.

The board (``c/mps2_an386/ecu_app.c``) reads this image over semihosting at boot and writes it back whenever
the ECU changes it; the host keeps it in the flash file ``rover firmware run --flash`` uses
(:class:`hil.flash_file.BoardFlashFile` maps these fields to that file's JSON). Layout (byte arrays only, as
``rfw_flash_t`` is in memory): magic ``RSH1`` (4), has_image (1), reserved (3), the genome image (98), the UDS
server's bytes (32: DRBG key 16, DRBG counter uint32 LE, wrong keys in a row, 3 reserved, lock-out left in
microseconds uint32 LE, 4 reserved -- ``c/rfw_security.h``).

The board has no TRNG: the bench provisions a random DRBG key (:func:`provisioned`); a real MCU uses its TRNG.
"""

from __future__ import annotations

import dataclasses
import secrets
import struct

from firmware.host_uds import FLASH_ATTEMPTS, FLASH_COUNTER, FLASH_DELAY_LEFT, FLASH_KEY, FLASH_UDS_BYTES
from firmware_model.genome import IMAGE_SIZE
from firmware_model.uds_security import DRBG_KEY_BYTES

FLASH_MAGIC = b"RSH1"  #: RFW_FLASH_MAGIC_LE's bytes: an initialised flash
_HEADER = 4 + 1 + 3  #: magic, has_image, reserved
FLASH_IMAGE_BYTES = _HEADER + IMAGE_SIZE + FLASH_UDS_BYTES  #: sizeof(rfw_flash_t)
U32_MAX = 0xFFFFFFFF


class FlashImageError(ValueError):
    """Bytes that are not a C flash image (wrong length or magic)."""


@dataclasses.dataclass(frozen=True)
class FlashContent:
    """What the C ECU's flash holds."""

    image: bytes | None  #: the active genome image
    failed_attempts: int  #: SecurityAccess wrong keys in a row
    delay_left_us: int  #: lock-out left (0: none)
    drbg_key: bytes  #: the seed DRBG's SipHash key
    drbg_counter: int  #: seeds drawn so far


def provisioned(image: bytes | None = None, failed_attempts: int = 0, delay_left_us: int = 0) -> FlashContent:
    """A flash with a fresh random DRBG key (counter 0): the bench's provisioning step."""
    return FlashContent(image, failed_attempts, delay_left_us, secrets.token_bytes(DRBG_KEY_BYTES), 0)


def pack(content: FlashContent) -> bytes:
    """``rfw_flash_t`` bytes of ``content`` (attempts clamped to 255, counters to uint32)."""
    if len(content.drbg_key) != DRBG_KEY_BYTES:
        raise FlashImageError(f"a DRBG key is {DRBG_KEY_BYTES} bytes")
    if content.image is not None and len(content.image) != IMAGE_SIZE:
        raise FlashImageError(f"a genome image is {IMAGE_SIZE} bytes")
    uds = bytearray(FLASH_UDS_BYTES)
    uds[FLASH_KEY : FLASH_KEY + DRBG_KEY_BYTES] = content.drbg_key
    struct.pack_into("<I", uds, FLASH_COUNTER, min(max(content.drbg_counter, 0), U32_MAX))
    uds[FLASH_ATTEMPTS] = min(max(content.failed_attempts, 0), 0xFF)
    struct.pack_into("<I", uds, FLASH_DELAY_LEFT, min(max(content.delay_left_us, 0), U32_MAX))
    has = content.image is not None
    return FLASH_MAGIC + bytes((int(has), 0, 0, 0)) + (content.image or bytes(IMAGE_SIZE)) + bytes(uds)


def unpack(raw: bytes) -> FlashContent:
    """The fields of ``rfw_flash_t`` bytes; FlashImageError for a wrong length or magic."""
    if len(raw) != FLASH_IMAGE_BYTES or raw[:4] != FLASH_MAGIC:
        raise FlashImageError(f"not a {FLASH_IMAGE_BYTES}-byte C flash image")
    image = raw[_HEADER : _HEADER + IMAGE_SIZE] if raw[4] else None
    uds = raw[_HEADER + IMAGE_SIZE :]
    return FlashContent(
        image=bytes(image) if image is not None else None,
        failed_attempts=uds[FLASH_ATTEMPTS],
        delay_left_us=struct.unpack_from("<I", uds, FLASH_DELAY_LEFT)[0],
        drbg_key=bytes(uds[FLASH_KEY : FLASH_KEY + DRBG_KEY_BYTES]),
        drbg_counter=struct.unpack_from("<I", uds, FLASH_COUNTER)[0],
    )


__all__ = ["FLASH_IMAGE_BYTES", "FLASH_MAGIC", "FlashContent", "FlashImageError", "pack", "provisioned", "unpack"]
