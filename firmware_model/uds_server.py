"""The ECU's UDS (ISO 14229-1) server: request bytes in, response bytes out, time injected.

No bus here: :mod:`bus.isotp_link` carries the bytes over ISO-TP. Every method
takes ``now`` (seconds, any monotonic origin) instead of reading a clock, so
tests drive S3, the security delay and the transfer-abandon timeout exactly.

The services, with the sessions they are served in, are :data:`SERVICES` (one :class:`UdsService`
each). Their sub-functions and parameters: 0x10 0x01 default / 0x02 programming / 0x03 extended;
0x11 0x01 hardReset (flash, i.e. the active genome, survives); 0x22 the DIDs of
:mod:`firmware_model.uds_dids`, up to 8 per request; 0x27 level 1, seed 0x01 / key 0x02
(:mod:`firmware_model.uds_security`); 0x31 start 0x01 of 0xFF01 (programming session only): verify and
activate; 0x34 dfi 0x00, address UDS_DOWNLOAD_ADDRESS, size IMAGE_SIZE; 0x36 block sequence counter
from 0x01, wrapping 0xFF -> 0x00; 0x37 no parameters; 0x3E 0x00 (0x80: no positive response).

Functional requests (the DBC's ``DIAG_FUNC_REQ``, 0x7DF, :meth:`UdsServer.handle_functional`): TesterPresent and
DiagnosticSessionControl are served as if physical; any other service gets no answer, and
neither do the negative responses ISO 14229-1 suppresses for functional requests (0x11, 0x12,
0x31, 0x7E, 0x7F) nor suppressed positive ones (``3E 80`` keeps the session alive, silently).

Checks follow ISO 14229-1's general order: unknown SID 0x11, SID not in this
session 0x7F, then (sub-function services) length 0x13, sub-function 0x12,
then the service's own checks. The suppressPosRspMsgIndicationBit (0x80 of the
sub-function) suppresses positive responses only; negatives are always sent.

Session changes (other than default -> default), S3 expiry and ECUReset relock
SecurityAccess and discard a download in progress. A download with no
TransferData / RequestTransferExit / RoutineControl for ``transfer_timeout``
seconds is abandoned (staged bytes discarded). No refusal ever touches the
active genome: only a successful RoutineControl 0xFF01 changes it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from udsoncan.ResponseCode import ResponseCode as Nrc

from firmware_model import genome
from firmware_model.ecu import Ecu, EcuState
from firmware_model.spec import (
    UDS_DOWNLOAD_ADDRESS,
    UDS_ROUTINE_ACTIVATE,
    UDS_S3_TIMEOUT_S,
    UDS_SECURITY_DELAY_S,
    UDS_SECURITY_MAX_ATTEMPTS,
    UDS_TRANSFER_TIMEOUT_S,
)
from firmware_model.uds_dids import DIDS_BY_ID
from firmware_model.uds_security import NrcError, SecurityAccess

# ISO 14229-1 service identifiers and sub-function values used here.
SID_SESSION, SID_RESET, SID_READ_DID, SID_SECURITY = 0x10, 0x11, 0x22, 0x27
SID_ROUTINE, SID_DOWNLOAD, SID_TRANSFER, SID_EXIT, SID_TESTER_PRESENT = 0x31, 0x34, 0x36, 0x37, 0x3E
NEGATIVE_RESPONSE = 0x7F
POSITIVE_OFFSET = 0x40
SUPPRESS_BIT = 0x80
DEFAULT_SESSION, PROGRAMMING_SESSION, EXTENDED_SESSION = 0x01, 0x02, 0x03
SESSIONS = (DEFAULT_SESSION, PROGRAMMING_SESSION, EXTENDED_SESSION)
HARD_RESET = 0x01
ROUTINE_START = 0x01
ROUTINE_SUBFUNCTIONS = (0x01, 0x02, 0x03)  #: start / stop / requestResults

MAX_BLOCK_LENGTH = 34  #: RequestDownload's maxNumberOfBlockLength: SID + counter + 32 data bytes
MAX_DIDS_PER_REQUEST = 8
P2_SERVER_MAX_MS = 250  #: reported in the DiagnosticSessionControl response
P2_STAR_SERVER_MAX_MS = 5000

#: DID 0xF1A3 values: outcome of the last RoutineControl 0xFF01 verification
VERIFY_RESULTS = ("none/ok", "length", "magic", "version", "crc", "gene range", "other")
_VERIFY_CODE: dict[type[genome.GenomeError], int] = {
    genome.ImageLengthError: 1,
    genome.BadMagicError: 2,
    genome.BadVersionError: 3,
    genome.CrcMismatchError: 4,
    genome.GeneRangeError: 5,
}

ALL_SESSIONS = frozenset(SESSIONS)
NON_DEFAULT_SESSIONS = frozenset((PROGRAMMING_SESSION, EXTENDED_SESSION))
PROGRAMMING_ONLY = frozenset((PROGRAMMING_SESSION,))
#: the NRCs never sent to a functional request (ISO 14229-1 7.5)
FUNCTIONAL_SILENT_NRCS = frozenset((0x11, 0x12, 0x31, 0x7E, 0x7F))


@dataclass
class Download:
    """A RequestDownload in progress (or finished by RequestTransferExit, awaiting activation)."""

    address: int
    size: int
    last_activity: float
    received: int = 0
    last_counter: int = 0  #: counter of the last accepted block; 0 = none yet (the first block is 0x01)
    blocks: int = 0
    exited: bool = False  #: RequestTransferExit accepted

    @property
    def next_counter(self) -> int:
        return (self.last_counter + 1) & 0xFF


@dataclass
class ServerCounters:
    """What the server has seen (for tests, logs and the CLI)."""

    requests: int = 0
    negative: int = 0
    s3_timeouts: int = 0
    downloads_abandoned: int = 0
    activations: int = 0
    resets: int = 0  #: ECUResets served (DID 0xF1A4)
    session_changes: int = 0  #: DiagnosticSessionControl requests that changed the session (DID 0xF1A4)
    nrcs: dict[int, int] = field(default_factory=dict)


@dataclass(frozen=True)
class UdsService:
    """One service of the server (as udsoncan keeps one class per service): :data:`SERVICES` holds them all."""

    sid: int
    name: str
    sessions: frozenset[int]  #: the sessions it is served in (elsewhere NRC 0x7F)
    #: a sub-function byte follows the SID: a shorter request is NRC 0x13, its bit 0x80 suppresses the positive answer
    subfunction: bool
    functional: bool  #: also served on the functional request id
    handler: Callable[[UdsServer, bytes, float], bytes]


class UdsServer:
    """ISO 14229-1 server of the rover ECU (physical addressing)."""

    def __init__(
        self,
        ecu: Ecu,
        *,
        seed_source: Callable[[], int] | None = None,
        s3_timeout: float = UDS_S3_TIMEOUT_S,
        security_delay: float = UDS_SECURITY_DELAY_S,
        max_attempts: int = UDS_SECURITY_MAX_ATTEMPTS,
        transfer_timeout: float = UDS_TRANSFER_TIMEOUT_S,
        now: float = 0.0,
    ) -> None:
        self.ecu = ecu
        self.s3_timeout = s3_timeout
        self.transfer_timeout = transfer_timeout
        self.security = SecurityAccess(seed_source, max_attempts=max_attempts, delay_s=security_delay)
        self.session = DEFAULT_SESSION
        self.download: Download | None = None
        self.verify_result = 0
        self.counters = ServerCounters()
        self._last_request = now

    # --- entry points --------------------------------------------------------------
    def handle_functional(self, request: bytes, now: float) -> bytes | None:
        """One functionally addressed request (0x7DF) -> its response, or None (not served there, suppressed)."""
        request = bytes(request)
        service = _SERVICES_BY_SID.get(request[0]) if request else None
        if service is None or not service.functional:
            self.poll(now)
            return None
        response = self.handle(request, now)
        if response is not None and response[0] == NEGATIVE_RESPONSE and response[2] in FUNCTIONAL_SILENT_NRCS:
            return None
        return response

    def handle(self, request: bytes, now: float) -> bytes | None:
        """One request -> its response; None when there is nothing to send (suppressed or empty)."""
        self.poll(now)
        request = bytes(request)
        if not request:
            return None
        self.counters.requests += 1
        self._last_request = now
        sid = request[0]
        service = _SERVICES_BY_SID.get(sid)
        try:
            if service is None:
                raise NrcError(Nrc.ServiceNotSupported)
            if self.session not in service.sessions:
                raise NrcError(Nrc.ServiceNotSupportedInActiveSession)
            if service.subfunction and len(request) < 2:
                raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
            response = service.handler(self, request, now)
        except NrcError as refusal:
            self.counters.negative += 1
            self.counters.nrcs[refusal.code] = self.counters.nrcs.get(refusal.code, 0) + 1
            return bytes((NEGATIVE_RESPONSE, sid, refusal.code))
        if service is not None and service.subfunction and request[1] & SUPPRESS_BIT:
            return None
        return response

    def poll(self, now: float) -> None:
        """Run the timers: S3 (back to the default session) and the transfer-abandon timeout."""
        if self.session != DEFAULT_SESSION and now - self._last_request > self.s3_timeout:
            self.counters.s3_timeouts += 1
            self._enter_session(DEFAULT_SESSION)
        dl = self.download
        if dl is not None and now - dl.last_activity > self.transfer_timeout:
            self.counters.downloads_abandoned += 1
            self._abort_download()

    # --- state helpers ---------------------------------------------------------------
    def _enter_session(self, session: int) -> None:
        if session == DEFAULT_SESSION and self.session == DEFAULT_SESSION:
            return
        self.session = session
        self.security.lock()
        if self.download is not None:
            self.counters.downloads_abandoned += 1
            self._abort_download()

    def _abort_download(self) -> None:
        self.download = None
        self.ecu.clear_staged()

    def _require_unlocked(self) -> None:
        if not self.security.unlocked:
            raise NrcError(Nrc.SecurityAccessDenied, "SecurityAccess level 1 is locked")

    # --- services --------------------------------------------------------------------
    def _session_control(self, req: bytes, now: float) -> bytes:
        sub = req[1] & ~SUPPRESS_BIT
        if len(req) != 2:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        if sub not in SESSIONS:
            raise NrcError(Nrc.SubFunctionNotSupported)
        if sub != self.session:
            self.counters.session_changes += 1
        self._enter_session(sub)
        timing = P2_SERVER_MAX_MS.to_bytes(2, "big") + (P2_STAR_SERVER_MAX_MS // 10).to_bytes(2, "big")
        return bytes((SID_SESSION + POSITIVE_OFFSET, sub)) + timing

    def _ecu_reset(self, req: bytes, now: float) -> bytes:
        sub = req[1] & ~SUPPRESS_BIT
        if len(req) != 2:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        if sub != HARD_RESET:
            raise NrcError(Nrc.SubFunctionNotSupported)
        if self.download is not None:
            self.counters.downloads_abandoned += 1
        self.counters.resets += 1
        self.download = None
        self.session = DEFAULT_SESSION
        self.verify_result = 0
        self.security.lock()
        self.ecu.reset()  # RAM (staging buffer included) cleared; flash, i.e. the active genome, kept
        return bytes((SID_RESET + POSITIVE_OFFSET, sub))

    def _tester_present(self, req: bytes, now: float) -> bytes:
        sub = req[1] & ~SUPPRESS_BIT
        if len(req) != 2:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        if sub != 0x00:
            raise NrcError(Nrc.SubFunctionNotSupported)
        return bytes((SID_TESTER_PRESENT + POSITIVE_OFFSET, sub))

    def _security_access(self, req: bytes, now: float) -> bytes:
        sub = req[1] & ~SUPPRESS_BIT
        if sub not in (0x01, 0x02):
            raise NrcError(Nrc.SubFunctionNotSupported, f"security level sub-function 0x{sub:02X}")
        if sub == 0x01:
            if len(req) != 2:
                raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
            return bytes((SID_SECURITY + POSITIVE_OFFSET, sub)) + self.security.request_seed(now)
        if len(req) != 2 + 4:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        self.security.send_key(req[2:], now)
        return bytes((SID_SECURITY + POSITIVE_OFFSET, sub))

    def _read_did(self, req: bytes, now: float) -> bytes:
        if len(req) < 3 or (len(req) - 1) % 2 or (len(req) - 1) // 2 > MAX_DIDS_PER_REQUEST:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        out = bytearray((SID_READ_DID + POSITIVE_OFFSET,))
        for i in range(1, len(req), 2):
            entry = DIDS_BY_ID.get(int.from_bytes(req[i : i + 2], "big"))
            if entry is not None:
                out += req[i : i + 2] + entry.read(self)
        if len(out) == 1:
            raise NrcError(Nrc.RequestOutOfRange, "no supported data identifier requested")
        return bytes(out)

    def _request_download(self, req: bytes, now: float) -> bytes:
        self._require_unlocked()
        if len(req) < 3:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        dfi, alfid = req[1], req[2]
        n_size, n_addr = alfid >> 4, alfid & 0x0F
        if not (1 <= n_size <= 4 and 1 <= n_addr <= 4):
            raise NrcError(Nrc.RequestOutOfRange, f"addressAndLengthFormatIdentifier 0x{alfid:02X}")
        if len(req) != 3 + n_addr + n_size:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        if self.ecu.state is EcuState.RUNNING:
            raise NrcError(Nrc.ConditionsNotCorrect, "the rover is running")
        if self.download is not None and not self.download.exited:
            raise NrcError(Nrc.ConditionsNotCorrect, "a download is already in progress")
        address = int.from_bytes(req[3 : 3 + n_addr], "big")
        size = int.from_bytes(req[3 + n_addr :], "big")
        if dfi != 0x00:
            raise NrcError(Nrc.RequestOutOfRange, f"dataFormatIdentifier 0x{dfi:02X} (only 0x00)")
        if address != UDS_DOWNLOAD_ADDRESS:
            raise NrcError(Nrc.RequestOutOfRange, f"address 0x{address:08X}")
        if size != genome.IMAGE_SIZE:
            raise NrcError(Nrc.RequestOutOfRange, f"size {size} (image is {genome.IMAGE_SIZE} bytes)")
        self.ecu.clear_staged()
        self.download = Download(address=address, size=size, last_activity=now)
        return bytes((SID_DOWNLOAD + POSITIVE_OFFSET, 0x20)) + MAX_BLOCK_LENGTH.to_bytes(2, "big")

    def _transfer_data(self, req: bytes, now: float) -> bytes:
        self._require_unlocked()
        if len(req) < 2:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        dl = self.download
        if dl is None or dl.exited:
            raise NrcError(Nrc.RequestSequenceError, "TransferData without an active RequestDownload")
        counter, data = req[1], req[2:]
        dl.last_activity = now
        ack = bytes((SID_TRANSFER + POSITIVE_OFFSET, counter))
        if dl.blocks and counter == dl.last_counter:
            return ack  # ISO 14229-1: a repeated block is acknowledged, not written again
        if counter != dl.next_counter:
            raise NrcError(Nrc.WrongBlockSequenceCounter, f"block 0x{counter:02X}, expected 0x{dl.next_counter:02X}")
        if not data or len(req) > MAX_BLOCK_LENGTH:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        if dl.received + len(data) > dl.size:
            self.counters.downloads_abandoned += 1
            self._abort_download()
            raise NrcError(Nrc.TransferDataSuspended, "more data than RequestDownload announced")
        try:
            self.ecu.stage(data, dl.received)
        except ValueError as exc:
            self._abort_download()
            raise NrcError(Nrc.GeneralProgrammingFailure, str(exc)) from exc
        dl.received += len(data)
        dl.last_counter = counter
        dl.blocks += 1
        return ack

    def _transfer_exit(self, req: bytes, now: float) -> bytes:
        self._require_unlocked()
        if len(req) != 1:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        dl = self.download
        if dl is None or dl.exited:
            raise NrcError(Nrc.RequestSequenceError, "RequestTransferExit without an active download")
        dl.last_activity = now
        if dl.received != dl.size:
            raise NrcError(Nrc.RequestSequenceError, f"{dl.received} of {dl.size} bytes transferred")
        dl.exited = True
        return bytes((SID_EXIT + POSITIVE_OFFSET,))

    def _routine_control(self, req: bytes, now: float) -> bytes:
        sub = req[1] & ~SUPPRESS_BIT
        if sub not in ROUTINE_SUBFUNCTIONS:
            raise NrcError(Nrc.SubFunctionNotSupported)
        if len(req) < 4:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat)
        rid = int.from_bytes(req[2:4], "big")
        if rid != UDS_ROUTINE_ACTIVATE or self.session != PROGRAMMING_SESSION:
            raise NrcError(Nrc.RequestOutOfRange, f"routine 0x{rid:04X} in session 0x{self.session:02X}")
        if sub != ROUTINE_START:
            raise NrcError(Nrc.SubFunctionNotSupported, "routine 0xFF01 only supports start")
        self._require_unlocked()
        if len(req) != 4:
            raise NrcError(Nrc.IncorrectMessageLengthOrInvalidFormat, "routine 0xFF01 takes no option record")
        if self.ecu.state is EcuState.RUNNING:
            raise NrcError(Nrc.ConditionsNotCorrect, "the rover is running")
        dl = self.download
        if dl is None or not dl.exited:
            raise NrcError(Nrc.RequestSequenceError, "no completed download to verify")
        dl.last_activity = now
        self.download = None
        try:
            self.ecu.activate_staged()
        except genome.GenomeError as exc:
            self.verify_result = next((c for cls, c in _VERIFY_CODE.items() if isinstance(exc, cls)), 6)
            self.ecu.clear_staged()
            raise NrcError(Nrc.GeneralProgrammingFailure, str(exc)) from exc
        self.verify_result = 0
        self.counters.activations += 1
        return bytes((SID_ROUTINE + POSITIVE_OFFSET, sub)) + req[2:4]


#: every service the server offers: SID, name, sessions, sub-function, functional, handler
SERVICES: tuple[UdsService, ...] = (
    UdsService(SID_SESSION, "DiagnosticSessionControl", ALL_SESSIONS, True, True, UdsServer._session_control),
    UdsService(SID_RESET, "ECUReset", ALL_SESSIONS, True, False, UdsServer._ecu_reset),
    UdsService(SID_READ_DID, "ReadDataByIdentifier", ALL_SESSIONS, False, False, UdsServer._read_did),
    UdsService(SID_SECURITY, "SecurityAccess", NON_DEFAULT_SESSIONS, True, False, UdsServer._security_access),
    UdsService(SID_ROUTINE, "RoutineControl", NON_DEFAULT_SESSIONS, True, False, UdsServer._routine_control),
    UdsService(SID_DOWNLOAD, "RequestDownload", PROGRAMMING_ONLY, False, False, UdsServer._request_download),
    UdsService(SID_TRANSFER, "TransferData", PROGRAMMING_ONLY, False, False, UdsServer._transfer_data),
    UdsService(SID_EXIT, "RequestTransferExit", PROGRAMMING_ONLY, False, False, UdsServer._transfer_exit),
    UdsService(SID_TESTER_PRESENT, "TesterPresent", ALL_SESSIONS, True, True, UdsServer._tester_present),
)
_SERVICES_BY_SID = {service.sid: service for service in SERVICES}
