"""The data identifiers of ReadDataByIdentifier 0x22: the one table the ECU serves and the tester decodes.

Each :class:`DataIdentifier` names a DID (its id from :mod:`firmware_model.spec`), its length and
layout, and how the ECU reads its value from the server's state (:class:`DidSource`, i.e.
:class:`firmware_model.uds_server.UdsServer`). ``hil.tester`` builds udsoncan's DID codecs from the
same records, so a DID exists for both sides or for neither. Every DID is read-only (the ECU serves
no WriteDataByIdentifier) and readable in every session (0x22 is served in all of them).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from firmware_model.ecu import Ecu, FaultCounters
from firmware_model.spec import (
    DID_ACTIVE_CRC,
    DID_ACTIVE_SESSION,
    DID_ECU_STATE,
    DID_FAULTS,
    DID_SOFTWARE_VERSION,
    DID_UDS_HISTORY,
    DID_VERIFY_RESULT,
    SOFTWARE_VERSION,
)


class _Counters(Protocol):
    @property
    def resets(self) -> int: ...

    @property
    def session_changes(self) -> int: ...


class DidSource(Protocol):
    """What the DIDs are read from: the UDS server's state."""

    @property
    def ecu(self) -> Ecu: ...

    @property
    def session(self) -> int: ...

    @property
    def verify_result(self) -> int: ...

    @property
    def counters(self) -> _Counters: ...


@dataclass(frozen=True)
class DataIdentifier:
    """One DID: id, name, layout and how the ECU reads it."""

    did: int
    name: str
    #: bytes of the value; None: ASCII of any length (the rest of the response: last DID of a request)
    length: int | None
    #: struct format of the value (udsoncan's codec for it); None: bytes as they are (ASCII when length is None)
    fmt: str | None
    read: Callable[[DidSource], bytes]

    def __post_init__(self) -> None:
        if self.fmt is not None and struct.calcsize(self.fmt) != self.length:
            raise ValueError(f"DID 0x{self.did:04X}: format {self.fmt!r} is not {self.length} bytes")


_FAULT_BYTES = len(FaultCounters().as_bytes())


def _history(source: DidSource) -> bytes:
    """ECUResets, then session changes, since power-on: uint16 big-endian each, saturating."""
    return struct.pack(">HH", min(source.counters.resets, 0xFFFF), min(source.counters.session_changes, 0xFFFF))


DIDS: tuple[DataIdentifier, ...] = (
    DataIdentifier(DID_ACTIVE_SESSION, "active session", 1, "B", lambda s: bytes((s.session,))),
    DataIdentifier(DID_SOFTWARE_VERSION, "software version", None, None, lambda s: SOFTWARE_VERSION.encode("ascii")),
    DataIdentifier(
        DID_ACTIVE_CRC, "active genome CRC32", 4, ">I", lambda s: (s.ecu.active_crc or 0).to_bytes(4, "big")
    ),
    DataIdentifier(DID_ECU_STATE, "ECU state", 1, "B", lambda s: bytes((int(s.ecu.state),))),
    DataIdentifier(DID_FAULTS, "fault counters", _FAULT_BYTES, None, lambda s: s.ecu.faults.as_bytes()),
    DataIdentifier(DID_VERIFY_RESULT, "last verification result", 1, "B", lambda s: bytes((s.verify_result,))),
    DataIdentifier(DID_UDS_HISTORY, "UDS history", 4, ">HH", _history),
)
DIDS_BY_ID: dict[int, DataIdentifier] = {d.did: d for d in DIDS}
