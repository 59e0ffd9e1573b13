"""The genome a trace carries: the last UDS download the recorded ECU *accepted*, rebuilt from its ISO-TP frames.

A trace of ``rover hil --trace`` holds the tester's requests on 0x7E0 (``DIAG_REQ``; functional ones on 0x7DF)
and the ECU's responses on 0x7E8 (``DIAG_RESP``): ISO-TP single, first and consecutive frames.
:func:`uds_exchanges` rebuilds the UDS messages of both directions in trace order, and :func:`trace_genome`
follows them as the ECU's server did: a request counts only when the ECU's positive response to it is in the
trace (a request sent with the suppress-positive-response bit counts unless a negative response follows before
the tester's next request). RequestDownload (0x34) starts a download, every acknowledged TransferData (0x36, a
repeated block counted once) adds its block, an acknowledged RequestTransferExit (0x37) stages the image and an
acknowledged RoutineControl start 0xFF01 (0x31) makes it the active genome. The genome of the last such
activation is the trace's; a download the ECU refused (``7F 31 22``: the rover was running, ``7F 34 33``:
locked, ...) never is, and is listed in :attr:`TraceGenome.refused` when it came after the accepted one.
:func:`trace_genome` checks the image (magic, version, CRC32 via :func:`firmware_model.genome.unpack`) and reads
the genome CRC the ECU announces in ``ECU_STATUS`` after the activation, so a caller can say whether the ECU ran
what the trace downloaded.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import can
import numpy as np
from udsoncan.ResponseCode import ResponseCode

from bus import dbc
from firmware_model import genome
from firmware_model.errors import BadInputError
from firmware_model.spec import UDS_ROUTINE_ACTIVATE
from firmware_model.uds_server import (
    NEGATIVE_RESPONSE,
    POSITIVE_OFFSET,
    ROUTINE_START,
    SID_DOWNLOAD,
    SID_EXIT,
    SID_RESET,
    SID_ROUTINE,
    SID_SESSION,
    SID_TESTER_PRESENT,
    SID_TRANSFER,
    SUPPRESS_BIT,
)

#: the services whose sub-function byte may carry the suppress-positive-response bit (of those a trace shows)
_SUBFUNCTION_SIDS = frozenset((SID_SESSION, SID_RESET, SID_ROUTINE, SID_TESTER_PRESENT))
#: the services of a genome download, in the order the server takes them
_DOWNLOAD_SIDS = (SID_DOWNLOAD, SID_TRANSFER, SID_EXIT, SID_ROUTINE)


class TraceGenomeError(BadInputError):
    """The trace holds no usable genome download (empty, no download, none accepted, a broken image)."""


class _Reassembler:
    """One CAN id's ISO-TP receiver (11-bit normal addressing, classic CAN): frames in, complete payloads out;
    a first frame without its consecutive frames is dropped when the next begins."""

    def __init__(self) -> None:
        self.buf = bytearray()
        self.want = 0
        self.expect_sn = 0

    def feed(self, data: bytes) -> bytes | None:
        """The payload ``data`` completes, else None."""
        kind = data[0] >> 4
        if kind == 0:  # single frame
            n = data[0] & 0x0F
            self.want = 0
            return data[1 : 1 + n] if 1 <= n <= len(data) - 1 else None
        if kind == 1 and len(data) >= 2:  # first frame
            self.want = ((data[0] & 0x0F) << 8) | data[1]
            self.buf = bytearray(data[2:])
            self.expect_sn = 1
        elif kind == 2 and self.want:  # consecutive frame
            if data[0] & 0x0F != self.expect_sn:
                self.want = 0  # out of sequence: the message is lost
                return None
            self.buf += data[1:]
            self.expect_sn = (self.expect_sn + 1) & 0x0F
            if len(self.buf) >= self.want:
                out, self.want = bytes(self.buf[: self.want]), 0
                return out
        return None


def _reassembled(frames: Iterable[can.Message], ids: Iterable[int]) -> Iterator[tuple[float, int, bytes]]:
    """(time of the last frame, CAN id, payload) of every complete ISO-TP message on ``ids``, in trace order."""
    receivers = {i: _Reassembler() for i in ids}
    for msg in frames:
        rx = receivers.get(msg.arbitration_id)
        if rx is None or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame or not msg.data:
            continue
        payload = rx.feed(bytes(msg.data))
        if payload is not None:
            yield float(msg.timestamp), msg.arbitration_id, payload


def isotp_payloads(frames: Iterable[can.Message], can_id: int) -> Iterator[tuple[float, bytes]]:
    """(time of the last frame, payload) of every complete ISO-TP message on ``can_id``."""
    for t, _, payload in _reassembled(frames, (can_id,)):
        yield t, payload


def uds_exchanges(frames: Iterable[can.Message]) -> Iterator[tuple[float, bool, bytes]]:
    """(time, is a request, payload) of every UDS message in trace order: requests on the physical and the
    functional request id, responses on the response id (the DBC's ``DIAG_REQ``, ``DIAG_FUNC_REQ``, ``DIAG_RESP``)."""
    req_id, resp_id = dbc.diag_ids()
    for t, can_id, payload in _reassembled(frames, (req_id, resp_id, dbc.diag_functional_id())):
        yield t, can_id != resp_id, payload


def _describe(sid: int, nrc: int) -> str:
    name = ResponseCode.get_name(nrc) or "unknown"
    return f"{_SERVICE_NAMES.get(sid, f'service 0x{sid:02X}')} refused: 7F {sid:02X} {nrc:02X} ({name})"


_SERVICE_NAMES = {
    SID_DOWNLOAD: "RequestDownload",
    SID_TRANSFER: "TransferData",
    SID_EXIT: "RequestTransferExit",
    SID_ROUTINE: f"RoutineControl 0x{UDS_ROUTINE_ACTIVATE:04X}",
}


@dataclass
class _DownloadTracker:
    """The server's download state as the trace shows it: only requests the ECU acknowledged change it."""

    blocks: dict[int, bytes] | None = None  #: the download in progress, by block sequence counter
    order: list[int] = field(default_factory=list)
    staged: bytes | None = None  #: the image of the last acknowledged RequestTransferExit
    active: bytes | None = None  #: the image of the last acknowledged activation
    active_at: float = 0.0
    requested: int = 0  #: RequestDownloads seen (acknowledged or not)
    refused: list[str] = field(default_factory=list)  #: refusals of download steps since the last activation
    #: sent with the suppress-positive-response bit, not yet answered: (time, request)
    silent: dict[int, tuple[float, bytes]] = field(default_factory=dict)
    pending: dict[int, bytes] = field(default_factory=dict)  #: the last unanswered request per service

    def request(self, t: float, payload: bytes) -> None:
        for sid, (ts, req) in list(self.silent.items()):  # no negative response came before this request
            del self.silent[sid]
            self.accepted(ts, req)
        sid = payload[0]
        if sid == SID_DOWNLOAD:
            self.requested += 1
        if sid in _SUBFUNCTION_SIDS and len(payload) >= 2 and payload[1] & SUPPRESS_BIT:
            self.silent[sid] = (t, payload)
        else:
            self.pending[sid] = payload

    def response(self, t: float, payload: bytes) -> None:
        if payload[0] == NEGATIVE_RESPONSE:
            if len(payload) < 3 or payload[2] == ResponseCode.RequestCorrectlyReceived_ResponsePending:
                return
            sid = payload[1]
            self.pending.pop(sid, None)
            self.silent.pop(sid, None)
            if sid in _DOWNLOAD_SIDS:
                self.refused.append(_describe(sid, payload[2]))
            return
        req = self.pending.pop(payload[0] - POSITIVE_OFFSET, None)
        if req is not None:
            self.accepted(t, req)

    def accepted(self, t: float, req: bytes) -> None:
        sid = req[0]
        if sid == SID_DOWNLOAD:
            self.blocks, self.order, self.staged = {}, [], None
        elif sid == SID_TRANSFER and self.blocks is not None and len(req) >= 2:
            if req[1] not in self.blocks:
                self.order.append(req[1])
                self.blocks[req[1]] = req[2:]
        elif sid == SID_EXIT and self.blocks:
            self.staged = b"".join(self.blocks[s] for s in self.order)
            self.blocks = None
        elif sid == SID_ROUTINE and self._activates(req) and self.staged is not None:
            self.active, self.active_at, self.staged = self.staged, t, None
            self.refused = []

    @staticmethod
    def _activates(req: bytes) -> bool:
        return (
            len(req) >= 4
            and req[1] & ~SUPPRESS_BIT == ROUTINE_START
            and int.from_bytes(req[2:4], "big") == (UDS_ROUTINE_ACTIVATE)
        )

    def finish(self) -> None:
        for ts, req in self.silent.values():
            self.accepted(ts, req)
        self.silent.clear()


@dataclass(frozen=True)
class TraceGenome:
    """The genome a trace's ECU accepted, and what the ECU said it ran afterwards."""

    genes_q14: np.ndarray
    image_crc: int  #: CRC32 of the downloaded image
    announced_crc: int | None  #: the last non-zero ECU_STATUS.GenomeCRC after the activation (None: none seen)
    downloaded_at: float  #: trace time of the ECU's positive response to the activation
    refused: tuple[str, ...] = ()  #: the refused download steps after the accepted download (e.g. ``7F 31 22``)

    @property
    def consistent(self) -> bool:
        """The ECU announced the downloaded image's CRC."""
        return self.announced_crc == self.image_crc


def trace_genome(frames: list[can.Message], where: str = "trace") -> TraceGenome:
    """The last genome download in ``frames`` the ECU accepted (see the module docstring); TraceGenomeError if none."""
    if not frames:
        raise TraceGenomeError(f"{where}: empty trace (no frames)")
    tracker = _DownloadTracker()
    for t, is_request, payload in uds_exchanges(frames):
        if is_request:
            tracker.request(t, payload)
        else:
            tracker.response(t, payload)
    tracker.finish()
    image, at = tracker.active, tracker.active_at
    if image is None:
        req_id, resp_id = dbc.diag_ids()
        if not tracker.requested:
            raise TraceGenomeError(
                f"{where}: no genome download in the trace (no UDS RequestDownload..TransferExit on "
                f"0x{req_id:03X}); give --genome"
            )
        why = f"; last refusal: {tracker.refused[-1]}" if tracker.refused else ""
        raise TraceGenomeError(
            f"{where}: no accepted genome download in the trace ({tracker.requested} requested, no activation "
            f"acknowledged on 0x{resp_id:03X}{why}); give --genome"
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
    return TraceGenome(genes, genome.image_crc(image), announced, at, tuple(tracker.refused))


__all__ = ["TraceGenome", "TraceGenomeError", "isotp_payloads", "trace_genome", "uds_exchanges"]
