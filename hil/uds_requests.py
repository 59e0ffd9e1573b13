"""The tester's everyday UDS requests (``rover uds``): read a DID, reset, change session, scan; one answer each.

Every request goes through udsoncan's client (:func:`hil.tester.open_client`), except the service probes of
:func:`scan`, which send a service id alone over the same ISO-TP connection (udsoncan has no request for an
unknown service). Each request gives one :class:`UdsAnswer`: positive (with the value read, and its reading
as text), negative (the NRC by udsoncan's name) or no answer; nothing here raises on a refusal or a silence.

A probe sends the bare service id: too short for every service the ECU serves but RequestTransferExit
(0x37, programming session only, where a download must be in progress), so in the default session a scan
changes nothing on the ECU. The verdict of a probe: a positive answer or an NRC about the request itself
(length, format, sub-function, security) is ``supported``, serviceNotSupportedInActiveSession ``supported in
another session``, serviceNotSupported ``not supported``; silence ``no answer``, anything else ``unexpected
answer``.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any

from udsoncan.BaseService import BaseService
from udsoncan.client import Client
from udsoncan.exceptions import (
    InvalidResponseException,
    NegativeResponseException,
    TimeoutException,
    UnexpectedResponseException,
)
from udsoncan.ResponseCode import ResponseCode
from udsoncan.services import DiagnosticSessionControl, ECUReset

from firmware_model.ecu import EcuState, FaultCounters
from firmware_model.spec import (
    DID_ACTIVE_CRC,
    DID_ACTIVE_SESSION,
    DID_ECU_STATE,
    DID_FAULTS,
    DID_SOFTWARE_VERSION,
    DID_UDS_HISTORY,
    DID_VERIFY_RESULT,
)
from firmware_model.uds_dids import DIDS, DIDS_BY_ID
from firmware_model.uds_server import NEGATIVE_RESPONSE, POSITIVE_OFFSET, SERVICES, SID_READ_DID, VERIFY_RESULTS
from hil.tester import RawDid

POSITIVE, NEGATIVE, NO_ANSWER, INVALID = "positive", "negative", "no answer", "invalid"
NRC_RESPONSE_PENDING = 0x78
#: what a probe's answer says about the service (NRCs not listed: ``supported``, the ECU looked at the request)
PROBE_VERDICTS = {
    ResponseCode.ServiceNotSupported: "not supported",
    ResponseCode.ServiceNotSupportedInActiveSession: "supported in another session",
}
RESET_TYPES = {"hard": ECUReset.ResetType.hardReset, "soft": ECUReset.ResetType.softReset}
_SERVICE_NAMES = {service.sid: service.name for service in SERVICES}


@dataclass
class UdsAnswer:
    """One request and the ECU's answer to it (JSON-ready through :meth:`as_dict`)."""

    request: str  #: e.g. ``ReadDataByIdentifier 0xF195 (software version)``
    sid: int
    outcome: str  #: positive / negative / no answer / invalid
    nrc: int | None = None
    nrc_name: str | None = None  #: udsoncan's name of the NRC
    value: Any = None  #: what a positive answer carried (JSON types)
    text: str = ""  #: the value as a reader wants it, or what the answer says
    did: int | None = None
    verdict: str | None = None  #: a probe's: supported / supported in another session / not supported / no answer

    @property
    def ok(self) -> bool:
        return self.outcome == POSITIVE

    def refusal(self) -> str:
        """``securityAccessDenied (0x33)``-style: the NRC by name and number."""
        return f"{self.nrc_name} (0x{self.nrc:02X})" if self.nrc is not None else self.outcome

    def line(self) -> str:
        """One line: the request, then the value or what went wrong."""
        if self.verdict is not None:
            how = f"{self.refusal()} to the bare service id" if self.nrc is not None else self.text
            return f"{self.request}: {self.verdict} ({how})"
        if self.ok:
            return f"{self.request}: {self.text}"
        return f"{self.request}: refused: {self.refusal()}" if self.nrc is not None else f"{self.request}: {self.text}"

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "ok": self.ok}


def did_request_name(did: int) -> str:
    entry = DIDS_BY_ID.get(did)
    return f"ReadDataByIdentifier 0x{did:04X} ({entry.name if entry else 'not in the DID table'})"


def did_value(did: int, payload: bytes) -> tuple[Any, str]:
    """A DID's bytes -> (JSON value, text): unpacked by the DID table's own layout (:mod:`firmware_model.uds_dids`),
    then named; bytes the table does not lay out (or of another length) are shown as hex."""
    entry = DIDS_BY_ID.get(did)
    fields = struct.unpack(entry.fmt, payload) if entry and entry.fmt and len(payload) == entry.length else None
    n = fields[0] if fields is not None and len(fields) == 1 else None
    if did == DID_SOFTWARE_VERSION:
        text = payload.decode("ascii", errors="replace")
        return text, text
    if did == DID_ACTIVE_CRC and n is not None:
        return f"{n:08X}", f"{n:08X}" if n else "none (no active genome)"
    if did == DID_ECU_STATE and n is not None:
        return n, f"{n} {EcuState.name_of(n)}"
    if did == DID_ACTIVE_SESSION and n is not None:
        return n, f"0x{n:02X} {DiagnosticSessionControl.Session.get_name(n)}"
    if did == DID_VERIFY_RESULT and n is not None:
        return n, f"{n} {VERIFY_RESULTS[n] if n < len(VERIFY_RESULTS) else 'unknown'}"
    if did == DID_FAULTS:
        try:
            counters = FaultCounters.from_bytes(payload).as_dict()
        except ValueError:
            pass
        else:
            return counters, " ".join(f"{k}={v}" for k, v in counters.items())
    if did == DID_UDS_HISTORY and fields is not None:
        resets, changes = fields
        return {"resets": resets, "session_changes": changes}, f"{resets} ECUResets, {changes} session changes"
    return payload.hex(), payload.hex(" ").upper() or "(no data)"


def _ask(request: str, sid: int, call: Any) -> tuple[UdsAnswer, Any]:
    """Run one udsoncan request; (its answer, udsoncan's response or None)."""
    try:
        response = call()
    except NegativeResponseException as exc:
        code = exc.response.code
        name = ResponseCode.get_name(code) if code is not None else None
        return UdsAnswer(request, sid, NEGATIVE, code, name), None
    except TimeoutException:
        return UdsAnswer(request, sid, NO_ANSWER, text="no answer (timeout)"), None
    except (InvalidResponseException, UnexpectedResponseException) as exc:
        return UdsAnswer(request, sid, INVALID, text=f"invalid answer: {exc}"), None
    return UdsAnswer(request, sid, POSITIVE), response


def read_did(client: Client, did: int) -> UdsAnswer:
    """ReadDataByIdentifier of one DID (of the table or not: the ECU decides)."""
    client.set_config("data_identifiers", {did: RawDid(None)})
    answer, response = _ask(did_request_name(did), SID_READ_DID, lambda: client.read_data_by_identifier([did]))
    answer.did = did
    if response is not None:
        answer.value, answer.text = did_value(did, response.service_data.values[did])
    return answer


def ecu_reset(client: Client, kind: str) -> UdsAnswer:
    """ECUReset ``hard`` (0x01) or ``soft`` (0x03)."""
    sub = RESET_TYPES[kind]
    request = f"ECUReset {ECUReset.ResetType.get_name(sub)} (0x{sub:02X})"
    answer, response = _ask(request, ECUReset.request_id(), lambda: client.ecu_reset(sub))
    if response is not None:
        answer.value, answer.text = sub, "ok"
    return answer


def change_session(client: Client, session: int) -> UdsAnswer:
    """DiagnosticSessionControl to ``session``; the text has the ECU's P2 / P2* timings."""
    request = f"DiagnosticSessionControl {DiagnosticSessionControl.Session.get_name(session)} (0x{session:02X})"
    answer, response = _ask(request, DiagnosticSessionControl.request_id(), lambda: client.change_session(session))
    if response is not None:
        data = response.service_data
        answer.value = {
            "session": session,
            "p2_server_max_s": data.p2_server_max,
            "p2_star_server_max_s": data.p2_star_server_max,
        }
        timing = ""
        if data.p2_server_max is not None and data.p2_star_server_max is not None:
            timing = f"; P2 {1e3 * data.p2_server_max:.0f} ms, P2* {1e3 * data.p2_star_server_max:.0f} ms"
        answer.text = "ok" + timing
    return answer


def service_name(sid: int) -> str:
    """The ECU's name of a service, else udsoncan's, else ``service 0xNN``."""
    if sid in _SERVICE_NAMES:
        return _SERVICE_NAMES[sid]
    cls = BaseService.from_request_id(sid)
    return cls.get_name() if cls is not None else f"service 0x{sid:02X}"


def probe_service(client: Client, sid: int, timeout: float) -> UdsAnswer:
    """Send the bare service id ``sid`` and classify the answer (see the module docstring)."""
    request = f"0x{sid:02X} {service_name(sid)}"
    conn = client.conn
    conn.empty_rxqueue()
    conn.send(bytes((sid,)))
    deadline = time.monotonic() + timeout
    while True:
        payload = conn.wait_frame(timeout=max(deadline - time.monotonic(), 0.001), exception=False)
        if payload is None:
            return UdsAnswer(request, sid, NO_ANSWER, text="no answer (timeout)", verdict=NO_ANSWER)
        payload = bytes(payload)
        if len(payload) >= 3 and payload[0] == NEGATIVE_RESPONSE and payload[1] == sid:
            code = payload[2]
            if code == NRC_RESPONSE_PENDING:  # the ECU asks for more time: wait on
                deadline = time.monotonic() + timeout
                continue
            verdict = PROBE_VERDICTS.get(code, "supported")
            return UdsAnswer(request, sid, NEGATIVE, code, ResponseCode.get_name(code), verdict=verdict)
        if payload[:1] == bytes((sid + POSITIVE_OFFSET,)):
            return UdsAnswer(
                request, sid, POSITIVE, value=payload.hex(), text="answered positively", verdict="supported"
            )
        return UdsAnswer(
            request,
            sid,
            INVALID,
            value=payload.hex(),
            text=f"unexpected answer {payload.hex()}",
            verdict="unexpected answer",
        )


def scan(client: Client, sids: Iterable[int], timeout: float) -> list[UdsAnswer]:
    """Every DID of the table, then a probe of every service the server knows and of ``sids``, in order."""
    answers = [read_did(client, did.did) for did in DIDS]
    for sid in sorted(set(sids) | set(_SERVICE_NAMES)):
        answers.append(probe_service(client, sid, timeout))
    return answers
