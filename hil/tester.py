"""Host-side genome download: udsoncan's client over ISO-TP, like a flash tool.

:func:`upload_image` runs the whole sequence and returns an
:class:`UploadReport` (it does not raise on refusals)::

    ReadDataByIdentifier 0xF1A1 0xF1A0 0xF195   state, active CRC, software version
    DiagnosticSessionControl 0x02               programming session
    SecurityAccess 0x01 / 0x02                  seed -> key (firmware_model.uds_security)
    RequestDownload dfi 0x00 alfid 0x44         address UDS_DOWNLOAD_ADDRESS, size = image length
    TransferData 0x01, 0x02, ...                blocks of maxNumberOfBlockLength - 2 bytes
    RequestTransferExit
    RoutineControl start 0xFF01                 ECU verifies the staged image and activates it
    ReadDataByIdentifier 0xF1A0                 must equal the image's CRC32
    DiagnosticSessionControl 0x01               back to the default session

:func:`open_client` gives the configured ``udsoncan.Client`` for other uses
(the tests drive every refusal through it).
"""

from __future__ import annotations

import contextlib
import functools
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Any, TypedDict

import can
import udsoncan
from udsoncan.client import Client
from udsoncan.configs import default_client_config
from udsoncan.connections import PythonIsoTpConnection
from udsoncan.exceptions import (
    InvalidResponseException,
    NegativeResponseException,
    TimeoutException,
    UnexpectedResponseException,
)
from udsoncan.ResponseCode import ResponseCode

from bus import isotp_link
from firmware_model import genome
from firmware_model.ecu import EcuState
from firmware_model.spec import (
    DID_ACTIVE_CRC,
    DID_ECU_STATE,
    DID_SOFTWARE_VERSION,
    DID_VERIFY_RESULT,
    UDS_DOWNLOAD_ADDRESS,
    UDS_ROUTINE_ACTIVATE,
    UDS_SECURITY_LEVEL,
)
from firmware_model.uds_dids import DIDS, DataIdentifier
from firmware_model.uds_security import udsoncan_security_algo
from firmware_model.uds_server import DEFAULT_SESSION, PROGRAMMING_SESSION, VERIFY_RESULTS

DEFAULT_TIMEOUT_S = 2.0
NO_RESPONSE = "no response from the ECU (timeout)"


class _RemainingAscii(udsoncan.DidCodec):
    """An ASCII DID of any length (it must be the last DID of a request)."""

    def encode(self, *values: Any) -> bytes:
        return str(values[0]).encode("ascii")

    def decode(self, payload: bytes) -> str:
        return bytes(payload).decode("ascii", errors="replace")

    def __len__(self) -> int:
        raise udsoncan.DidCodec.ReadAllRemainingData


class RawDid(udsoncan.DidCodec):
    """A DID returned as bytes: ``length`` of them, or None for the rest of the response (the last DID of a
    request; ``rover uds read-did`` reads any DID this way)."""

    def __init__(self, length: int | None) -> None:
        self.length = length

    def encode(self, *values: Any) -> bytes:
        return bytes(values[0])

    def decode(self, payload: bytes) -> bytes:
        return bytes(payload)

    def __len__(self) -> int:
        if self.length is None:
            raise udsoncan.DidCodec.ReadAllRemainingData
        return self.length


def _codec(did: DataIdentifier) -> udsoncan.DidCodec | str:
    """udsoncan's codec of a DID of the ECU's table: its struct format, else ASCII or raw bytes."""
    if did.fmt is not None:
        return did.fmt
    return _RemainingAscii() if did.length is None else RawDid(did.length)


#: the codec of every DID the ECU serves (firmware_model.uds_dids: the one DID table)
DID_CODECS: dict[int, Any] = {did.did: _codec(did) for did in DIDS}


def client_config(
    timeout: float = DEFAULT_TIMEOUT_S, security_algo: Callable[..., bytes] = udsoncan_security_algo
) -> dict[str, Any]:
    """udsoncan client configuration for the rover ECU."""
    config = dict(default_client_config)
    config.update(
        security_algo=security_algo,
        data_identifiers=DID_CODECS,
        use_server_timing=False,
        p2_timeout=timeout,
        request_timeout=timeout,
        exception_on_negative_response=True,
    )
    return config


@contextlib.contextmanager
def open_client(
    bus: can.BusABC,
    *,
    notifier: can.Notifier | None = None,
    timeout: float = DEFAULT_TIMEOUT_S,
    security_algo: Callable[..., bytes] = udsoncan_security_algo,
) -> Iterator[Client]:
    """An open udsoncan client talking to the ECU on ``bus`` (0x7E0 -> ECU, 0x7E8 <- ECU)."""
    req, resp = isotp_link.diag_ids()
    with isotp_link.shared_notifier(bus, notifier) as nt:
        stack = isotp_link.make_stack(bus, nt, txid=req, rxid=resp)
        conn = PythonIsoTpConnection(stack, name="rover-tester")
        with Client(conn, config=client_config(timeout, security_algo)) as client:  # type: ignore[arg-type]
            yield client


class UploadSummary(TypedDict):
    """An upload as ``rover hil`` reports it."""

    ok: bool
    image_crc: str | None  #: CRC32 of the image, 8 hex digits
    elapsed_s: float


def _hex_or_none(crc: int | None) -> str | None:
    return None if crc is None else f"{crc:08X}"


@dataclass
class UploadStep:
    """One service of the download sequence and its outcome."""

    name: str
    ok: bool
    detail: str = ""
    nrc: int | None = None


@dataclass
class UploadReport:
    """What :func:`upload_image` did; ``ok`` only if the ECU runs exactly this image afterwards."""

    ok: bool = False
    image_size: int = 0
    image_crc: int | None = None
    crc_before: int | None = None
    crc_after: int | None = None
    ecu_state_before: str | None = None
    software_version: str | None = None
    blocks: int = 0
    block_size: int = 0
    elapsed_s: float = 0.0
    steps: list[UploadStep] = field(default_factory=list)
    failed_step: str | None = None
    nrc: int | None = None
    nrc_name: str | None = None
    error: str | None = None

    def summary_json(self) -> UploadSummary:
        """The upload keys of ``rover hil``'s JSON."""
        return {"ok": self.ok, "image_crc": _hex_or_none(self.image_crc), "elapsed_s": self.elapsed_s}

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form (CRCs as 8-digit hex strings)."""
        d = asdict(self)
        for k in ("image_crc", "crc_before", "crc_after"):
            d[k] = _hex_or_none(d[k])
        return d

    def summary(self) -> str:
        """One line: success with the CRC, or the failed step and the NRC / error."""
        if self.ok:
            return (
                f"uploaded {self.image_size} bytes in {self.blocks} blocks; active genome CRC32 "
                f"{self.crc_after:08X} (was {_hex(self.crc_before)}) in {self.elapsed_s:.2f} s"
            )
        why = f"{self.nrc_name} (0x{self.nrc:02X})" if self.nrc is not None else (self.error or "failed")
        if self.nrc is not None and self.error:
            why += f", {self.error}"
        return f"upload failed at {self.failed_step}: {why}; active genome CRC32 {_hex(self.crc_before)} kept"


def _scalar(value: Any) -> int:
    """A struct-codec DID value (udsoncan gives a 1-tuple) as an int."""
    return int(value[0] if isinstance(value, tuple) else value)


def _hex(crc: int | None) -> str:
    return "none" if crc is None else f"{crc:08X}"


class _StepFailedError(Exception):
    pass


def upload_image(
    bus: can.BusABC,
    image: bytes,
    *,
    notifier: can.Notifier | None = None,
    timeout: float = DEFAULT_TIMEOUT_S,
    security_algo: Callable[..., bytes] = udsoncan_security_algo,
) -> UploadReport:
    """Download ``image`` (sent as given: the ECU verifies it) into the ECU on ``bus`` and activate it."""
    image = bytes(image)
    report = UploadReport(image_size=len(image), image_crc=genome.image_crc(image) if len(image) >= 4 else None)
    t0 = time.monotonic()
    with open_client(bus, notifier=notifier, timeout=timeout, security_algo=security_algo) as client:

        def step(name: str, fn: Callable[[], Any], detail: str = "") -> Any:
            try:
                result = fn()
            except NegativeResponseException as exc:
                code = exc.response.code
                report.nrc, report.nrc_name = code, ResponseCode.get_name(code) if code is not None else None
                report.steps.append(UploadStep(name, False, f"{report.nrc_name} (0x{code:02X})", code))
                report.failed_step = name
                raise _StepFailedError from exc
            except (TimeoutException, InvalidResponseException, UnexpectedResponseException) as exc:
                report.error = NO_RESPONSE if isinstance(exc, TimeoutException) else str(exc)
                report.steps.append(UploadStep(name, False, report.error))
                report.failed_step = name
                raise _StepFailedError from exc
            report.steps.append(UploadStep(name, True, detail))
            return result

        try:
            ids = [DID_ECU_STATE, DID_ACTIVE_CRC, DID_SOFTWARE_VERSION]
            info = step("ReadDataByIdentifier", lambda: client.read_data_by_identifier(ids)).service_data.values
            state = _scalar(info[DID_ECU_STATE])
            report.ecu_state_before = EcuState.name_of(state)
            report.crc_before = _scalar(info[DID_ACTIVE_CRC]) or None
            report.software_version = info[DID_SOFTWARE_VERSION]
            step("DiagnosticSessionControl programming", lambda: client.change_session(PROGRAMMING_SESSION))
            step("SecurityAccess", lambda: client.unlock_security_access(UDS_SECURITY_LEVEL))
            where = udsoncan.MemoryLocation(UDS_DOWNLOAD_ADDRESS, len(image), address_format=32, memorysize_format=32)
            resp = step(
                "RequestDownload",
                lambda: client.request_download(where, dfi=udsoncan.DataFormatIdentifier(compression=0, encryption=0)),
                f"address 0x{UDS_DOWNLOAD_ADDRESS:08X}, {len(image)} bytes",
            )
            report.block_size = block = resp.service_data.max_length - 2
            if block < 1:
                report.failed_step, report.error = "RequestDownload", f"ECU offers blocks of {block} data bytes"
                raise _StepFailedError
            for i, offset in enumerate(range(0, len(image), block)):
                counter = (i + 1) & 0xFF
                chunk = image[offset : offset + block]
                step(
                    f"TransferData 0x{counter:02X}",
                    functools.partial(client.transfer_data, counter, chunk),
                    f"{len(chunk)} bytes",
                )
                report.blocks += 1
            step("RequestTransferExit", client.request_transfer_exit)
            try:
                step(f"RoutineControl 0x{UDS_ROUTINE_ACTIVATE:04X}", lambda: client.start_routine(UDS_ROUTINE_ACTIVATE))
            except _StepFailedError:
                _explain_verification(client, report)
                raise
            after = step("ReadDataByIdentifier", lambda: client.read_data_by_identifier([DID_ACTIVE_CRC]))
            report.crc_after = _scalar(after.service_data.values[DID_ACTIVE_CRC])
            report.ok = report.crc_after == report.image_crc
            if not report.ok:
                report.failed_step = "read back 0xF1A0"
                report.error = f"ECU reports CRC32 {report.crc_after:08X}, image has {_hex(report.image_crc)}"
        except _StepFailedError:
            pass
        if report.error != NO_RESPONSE:  # the ECU is there: leave it in the default session
            with contextlib.suppress(Exception):
                client.change_session(DEFAULT_SESSION)
    report.elapsed_s = time.monotonic() - t0
    return report


def _explain_verification(client: Client, report: UploadReport) -> None:
    """After a refused activation, add the ECU's verification verdict (DID 0xF1A3) to the report."""
    try:
        code = _scalar(client.read_data_by_identifier([DID_VERIFY_RESULT]).service_data.values[DID_VERIFY_RESULT])
    except Exception:
        return
    verdict = VERIFY_RESULTS[code] if code < len(VERIFY_RESULTS) else f"code {code}"
    report.steps[-1].detail += f"; ECU verification: {verdict}"
    report.error = f"image verification failed: {verdict}"
