"""The genome a trace carries: the UDS download recorded in it, reassembled from its ISO-TP frames.

A trace of ``rover hil --trace`` holds the tester's requests on 0x7E0 (``DIAG_REQ``): ISO-TP single,
first and consecutive frames (flow control is the other direction's). :func:`isotp_payloads` rebuilds
the UDS requests; the last complete RequestDownload (0x34) -> TransferData (0x36, one per block
sequence counter, a repeated block counted once) -> RequestTransferExit (0x37) sequence is the image.
:func:`trace_genome` checks the image (magic, version, CRC32 via :func:`firmware_model.genome.unpack`)
and reads the genome CRC the ECU announces in ``ECU_STATUS`` after the download, so a caller can say
whether the ECU ran what the trace downloaded.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import can
import numpy as np

from bus import dbc
from firmware_model import genome
from firmware_model.errors import BadInputError
from firmware_model.uds_server import SID_DOWNLOAD, SID_EXIT, SID_TRANSFER


class TraceGenomeError(BadInputError):
    """The trace holds no usable genome download (empty, no download, a broken image)."""


def isotp_payloads(frames: Iterable[can.Message], can_id: int) -> Iterator[tuple[float, bytes]]:
    """(time of the last frame, payload) of every complete ISO-TP message on ``can_id`` (11-bit normal
    addressing, classic CAN); a first frame without its consecutive frames is dropped when the next begins."""
    buf = bytearray()
    want = 0
    expect_sn = 0
    for msg in frames:
        if msg.arbitration_id != can_id or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            continue
        data = bytes(msg.data)
        if not data:
            continue
        kind = data[0] >> 4
        if kind == 0:  # single frame
            n = data[0] & 0x0F
            if 1 <= n <= len(data) - 1:
                yield float(msg.timestamp), data[1 : 1 + n]
            want = 0
        elif kind == 1 and len(data) >= 2:  # first frame
            want = ((data[0] & 0x0F) << 8) | data[1]
            buf = bytearray(data[2:])
            expect_sn = 1
        elif kind == 2 and want:  # consecutive frame
            if data[0] & 0x0F != expect_sn:
                want = 0  # out of sequence: the message is lost
                continue
            buf += data[1:]
            expect_sn = (expect_sn + 1) & 0x0F
            if len(buf) >= want:
                yield float(msg.timestamp), bytes(buf[:want])
                want = 0


@dataclass(frozen=True)
class TraceGenome:
    """The genome a trace downloaded, and what the ECU said it ran afterwards."""

    genes_q14: np.ndarray
    image_crc: int  #: CRC32 of the downloaded image
    announced_crc: int | None  #: the last non-zero ECU_STATUS.GenomeCRC after the download (None: none seen)
    downloaded_at: float  #: trace time of the RequestTransferExit

    @property
    def consistent(self) -> bool:
        """The ECU announced the downloaded image's CRC."""
        return self.announced_crc == self.image_crc


def trace_genome(frames: list[can.Message], where: str = "trace") -> TraceGenome:
    """The last complete genome download in ``frames`` (see the module docstring); TraceGenomeError if none."""
    if not frames:
        raise TraceGenomeError(f"{where}: empty trace (no frames)")
    req_id, _ = dbc.diag_ids()
    image: bytes | None = None
    at = 0.0
    blocks: dict[int, bytes] | None = None
    order: list[int] = []
    for t, payload in isotp_payloads(frames, req_id):
        sid = payload[0]
        if sid == SID_DOWNLOAD:
            blocks, order = {}, []
        elif sid == SID_TRANSFER and blocks is not None and len(payload) >= 2:
            seq = payload[1]
            if seq not in blocks:
                order.append(seq)
            blocks[seq] = payload[2:]
        elif sid == SID_EXIT and blocks:
            image, at = b"".join(blocks[s] for s in order), t
            blocks = None
    if image is None:
        raise TraceGenomeError(
            f"{where}: no genome download in the trace (no UDS RequestDownload..TransferExit on 0x{req_id:03X}); "
            "give --genome"
        )
    try:
        genes = genome.unpack(image)
    except genome.GenomeError as exc:
        raise TraceGenomeError(f"{where}: the downloaded image is broken: {exc}") from exc
    status = dbc.codec("ECU_STATUS")
    status_id, crc_index = status.frame_id, status.index("GenomeCRC")
    announced: int | None = None
    for msg in frames:
        ours = msg.arbitration_id == status_id and not msg.is_extended_id and len(msg.data) == status.length
        crc = status.unpack(bytes(msg.data))[crc_index] if ours and float(msg.timestamp) >= at else 0
        if crc:
            announced = crc
    return TraceGenome(genes, genome.image_crc(image), announced, at)


__all__ = ["TraceGenome", "TraceGenomeError", "isotp_payloads", "trace_genome"]
