"""The control-step server's frames, host side (the board side and the layout: ``c/mps2_an386/rfw_pil.h``).

The board's interim application answers one cycle's sensor words with the C control step's motor
words: :func:`genome_frames` activate a genome (the board acknowledges with ``GENOME_ACK``),
:func:`words_frames` carry one cycle's words in 22 bytes (12-bit pairs), the board answers ``MOTOR``.
The ids are 11-bit ids outside the DBC's and are used on the host <-> board link only. The constants
are read from the C header, so they are defined once (:func:`header_constants`).
"""

from __future__ import annotations

import re
from functools import cache

import can

from firmware.header import C_DIR
from firmware.host_ecu import ECU_STATS
from firmware_model.ecu import FaultCounters
from firmware_model.perceptron import SensorWords
from firmware_model.spec import N_GENES, N_GROUND, N_LATERAL

PIL_HEADER = C_DIR / "mps2_an386" / "rfw_pil.h"
GENES_PER_FRAME = 4


@cache
def header_constants() -> dict[str, int]:
    """``RFW_PIL_*`` of the C header -> value (without the prefix)."""
    text = PIL_HEADER.read_text()
    return {m[1]: int(m[2], 0) for m in re.finditer(r"#define RFW_PIL_(\w+) (0x[0-9A-Fa-f]+|\d+)u", text)}


@cache
def flash_file_name() -> str:
    """``RFW_PIL_FLASH_FILE``: the board's flash image file in QEMU's working directory."""
    m = re.search(r'#define RFW_PIL_FLASH_FILE "([^"]+)"', PIL_HEADER.read_text())
    if m is None:
        raise RuntimeError(f"{PIL_HEADER}: no RFW_PIL_FLASH_FILE")
    return m[1]


def is_flash_saved(msg: can.Message) -> bool:
    """The board's FLASH_SAVED frame (it wrote its flash image)."""
    return not msg.is_extended_id and msg.arbitration_id == _c("FLASH_SAVED_ID")


def _c(name: str) -> int:
    return header_constants()[name]


def genome_frames(genome_q14: tuple[int, ...] | list[int]) -> list[can.Message]:
    """The frames that activate ``genome_q14`` (43 int16 genes, 4 a frame, little-endian)."""
    genes = [int(g) & 0xFFFF for g in genome_q14]
    if len(genes) != N_GENES:
        raise ValueError(f"a genome has {N_GENES} genes, got {len(genes)}")
    out = []
    for n in range(_c("GENOME_FRAMES")):
        chunk = genes[GENES_PER_FRAME * n : GENES_PER_FRAME * (n + 1)]
        data = b"".join(g.to_bytes(2, "little") for g in chunk)
        out.append(can.Message(arbitration_id=_c("GENOME_ID") + n, is_extended_id=False, data=data))
    return out


def _pair(a: int, b: int) -> bytes:
    return bytes((a & 0xFF, (a >> 8) | ((b & 0xF) << 4), b >> 4))


def pack_words(words: SensorWords) -> bytes:
    """One cycle's words as the 22 bytes of ``rfw_pil.h``."""
    counts = [int(c) for c in words.ground]
    if len(counts) != N_GROUND or len(words.lateral) != N_LATERAL:
        raise ValueError("sensor words of the wrong shape")
    body = b"".join(_pair(counts[k], counts[k + 1]) for k in range(0, N_GROUND, 2))
    body += _pair(int(words.speed), int(words.wheel))
    body += bytes((sum((1 << k) for k, bit in enumerate(words.lateral) if bit),))
    assert len(body) == _c("WORDS_BYTES")
    return body


def words_frames(words: SensorWords) -> list[can.Message]:
    """The frames of one cycle's words (8 + 8 + 6 bytes); the last one runs the step on the board."""
    body = pack_words(words)
    return [
        can.Message(arbitration_id=_c("WORDS_ID") + n, is_extended_id=False, data=body[8 * n : 8 * (n + 1)])
        for n in range(_c("WORDS_FRAMES"))
    ]


def is_motor(msg: can.Message) -> bool:
    return msg.arbitration_id == _c("MOTOR_ID") and not msg.is_extended_id and msg.dlc >= 5


def unpack_motor(msg: can.Message) -> tuple[int, int, int]:
    """(speed word, steering word, sequence number mod 256) of a ``MOTOR`` frame."""
    d = bytes(msg.data)
    return int.from_bytes(d[0:2], "little"), int.from_bytes(d[2:4], "little"), d[4]


def is_genome_ack(msg: can.Message) -> bool:
    return msg.arbitration_id == _c("GENOME_ACK_ID") and not msg.is_extended_id and msg.dlc >= 3


def unpack_genome_ack(msg: can.Message) -> tuple[int, int]:
    """(genes received: 43, or 0 when frames were missing; the threshold as an ADC count)."""
    d = bytes(msg.data)
    return d[0], int.from_bytes(d[1:3], "little")


#: rfw_ecu_stats_t's fields in order (hil.ecu_node.EcuNode.stats's names), two a STATS frame
NODE_STATS_FIELDS = ECU_STATS
#: rfw_ecu.h's enum rfw_fault order: firmware_model.ecu.FaultCounters's fields (DID 0xF1A2 order)
FAULT_FIELDS = tuple(FaultCounters().as_dict())


def board_service_ids() -> frozenset[int]:
    """The 11-bit ids of the board-service frames: the bridge never forwards them from the bus to the board."""
    req, first, n = _c("STATS_REQ_ID"), _c("STATS_ID"), _c("STATS_FRAMES")
    return frozenset({req, *range(first, first + n), _c("FLASH_SAVED_ID")})


def stats_request() -> can.Message:
    return can.Message(arbitration_id=_c("STATS_REQ_ID"), is_extended_id=False, data=b"\0")


def stats_frame_index(msg: can.Message) -> int | None:
    """0 .. STATS_FRAMES - 1 for a STATS frame, else None."""
    k = msg.arbitration_id - _c("STATS_ID")
    return k if not msg.is_extended_id and 0 <= k < _c("STATS_FRAMES") and msg.dlc == 8 else None


def unpack_stats(frames: dict[int, bytes]) -> tuple[int, dict[str, int], dict[str, int]]:
    """(ECU state, fault counters, node counters) from the STATS frames by index."""
    counters: list[int] = []
    for k in range(_c("STATS_FRAMES") - 1):
        counters += [int.from_bytes(frames[k][0:4], "little"), int.from_bytes(frames[k][4:8], "little")]
    last = frames[_c("STATS_FRAMES") - 1]
    stats = dict(zip(NODE_STATS_FIELDS, counters, strict=False))
    return last[0], dict(zip(FAULT_FIELDS, last[1:8], strict=True)), stats


__all__ = [
    "FAULT_FIELDS",
    "NODE_STATS_FIELDS",
    "PIL_HEADER",
    "board_service_ids",
    "flash_file_name",
    "genome_frames",
    "header_constants",
    "is_flash_saved",
    "is_genome_ack",
    "is_motor",
    "pack_words",
    "stats_frame_index",
    "stats_request",
    "unpack_genome_ack",
    "unpack_motor",
    "unpack_stats",
    "words_frames",
]
