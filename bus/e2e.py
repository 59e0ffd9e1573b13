"""AUTOSAR E2E Profile 1 protection of the cyclic frames: the sender's alive counters and the receiver's checks.

CRC-8 (SAE J1850) and the counter nibble are computed by the ``autosar-e2e``
package (import name ``e2e``), Data ID mode BOTH (the 16-bit Data ID of the
DBC attribute ``E2EDataID`` enters the CRC, nothing of it is transmitted), CRC
in byte 0, alive counter in the low nibble of byte 1 -- the DBC's ``E2E_CRC``
(0|8) and ``E2E_Counter`` (8|4) signals, checked when a protector is built.

Alive counter: 0..14 then wraps to 0 (15 is invalid in Profile 1). The
receiver classifies each frame the AUTOSAR way, with ``delta = (received -
last) mod 15``:

=================  ==========================================  ============
status             condition                                   frame used?
=================  ==========================================  ============
``ok``             first frame, or delta == 1                  yes
``ok_some_lost``   2 <= delta <= max_delta_counter             yes (lost += delta - 1)
``repeated``       delta == 0                                  no
``wrong_sequence`` delta > max_delta_counter, or counter 15    no (re-synchronises on it)
``wrong_crc``      CRC mismatch                                no
``malformed``      wrong length                                no
=================  ==========================================  ============
"""

from __future__ import annotations

from enum import StrEnum

from e2e import p01

from bus.dbc import codec, e2e_data_id

COUNTER_MOD = 15  #: Profile 1 alive counter runs 0..14
DEFAULT_MAX_DELTA_COUNTER = 2  #: one lost frame is tolerated, two in a row are a wrong sequence
_MODE = p01.E2E_P01_DATAID_BOTH


class E2EStatus(StrEnum):
    """Result of checking one received frame."""

    OK = "ok"
    OK_SOME_LOST = "ok_some_lost"
    REPEATED = "repeated"
    WRONG_SEQUENCE = "wrong_sequence"
    WRONG_CRC = "wrong_crc"
    MALFORMED = "malformed"

    @property
    def usable(self) -> bool:
        """True when the frame's data may be used."""
        return self in (E2EStatus.OK, E2EStatus.OK_SOME_LOST)

    @property
    def fault_kind(self) -> str | None:
        """The ECU fault counter a refused frame counts in: ``"crc"`` (corrupt or malformed) or
        ``"sequence"`` (repeated or out of sequence); None for a usable frame."""
        if self.usable:
            return None
        return "crc" if self in (E2EStatus.WRONG_CRC, E2EStatus.MALFORMED) else "sequence"


#: the per-message counter keys of :class:`E2EReceiver`: one per check result (``ok_some_lost`` counts as
#: ``ok``) and ``lost``, which counts frames
COUNTER_KEYS = (*(s.value for s in E2EStatus if s is not E2EStatus.OK_SOME_LOST), "lost")


def _check_layout(name: str) -> None:
    c = codec(name)
    if c.fields[0].name != "E2E_CRC" or (c.fields[0].start, c.fields[0].length) != (0, 8):
        raise ValueError(f"{name}: E2E_CRC must be bits 0|8 for Profile 1")
    if c.fields[1].name != "E2E_Counter" or (c.fields[1].start, c.fields[1].length) != (8, 4):
        raise ValueError(f"{name}: E2E_Counter must be bits 8|4 for Profile 1")


def protected_data_id(name: str) -> int:
    """The Data ID of an E2E-protected message; ValueError for an unprotected one."""
    data_id = e2e_data_id(name)
    if data_id is None:
        raise ValueError(f"{name} is not E2E protected in the DBC")
    _check_layout(name)
    return data_id


class E2ESender:
    """The alive counters of one sending node, one per message, starting at 0.

    The node (plant or ECU) holds one; the same sequence of frames from a fresh
    sender gives byte-identical payloads.
    """

    def __init__(self) -> None:
        self._next: dict[str, int] = {}
        self._data_ids: dict[str, int] = {}

    def next_counter(self, name: str) -> int:
        """The alive counter to put into the next frame of message ``name`` (advances it)."""
        c = self._next.get(name)
        if c is None:
            self._data_ids[name] = protected_data_id(name)
            c = 0
        self._next[name] = (c + 1) % COUNTER_MOD
        return c

    def protect(self, name: str, payload: bytes) -> bytearray:
        """Write CRC-8 into byte 0 of ``payload`` (whose counter nibble is already set)."""
        buf = bytearray(payload)
        p01.e2e_p01_protect(buf, self._data_ids[name], data_id_mode=_MODE, increment_counter=False)
        return buf


def crc_ok(name: str, data: bytes) -> bool:
    """Stateless check: CRC matches and the counter is a valid Profile 1 value (not 15)."""
    return p01.e2e_p01_check(bytearray(data), protected_data_id(name), data_id_mode=_MODE)


class E2EReceiver:
    """Receiver-side E2E state of one node: last valid alive counter and result counters per message."""

    def __init__(self, max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER) -> None:
        if not 1 <= max_delta_counter < COUNTER_MOD:
            raise ValueError("max_delta_counter must be 1..14")
        self.max_delta_counter = max_delta_counter
        self._last: dict[str, int] = {}
        self._data_ids: dict[str, int] = {}
        self._lengths: dict[str, int] = {}
        #: per message name: {"ok", "wrong_crc", "repeated", "wrong_sequence", "malformed", "lost"} -> count
        self.counters: dict[str, dict[str, int]] = {}

    def _setup(self, name: str) -> None:
        self._data_ids[name] = protected_data_id(name)
        self._lengths[name] = codec(name).length
        self.counters[name] = dict.fromkeys(COUNTER_KEYS, 0)

    def check(self, name: str, data: bytes) -> E2EStatus:
        """Check one received frame of message ``name`` and count the result."""
        if name not in self._data_ids:
            self._setup(name)
        cnt = self.counters[name]
        if not isinstance(data, bytearray):
            data = bytearray(data)  # the e2e extension wants a writable buffer even to check
        if len(data) != self._lengths[name]:
            cnt["malformed"] += 1
            return E2EStatus.MALFORMED
        received = data[1] & 0x0F
        if received == 0x0F:  # no valid Profile 1 counter: a sequence error if the CRC is right
            expected = bytearray(data)
            p01.e2e_p01_protect(expected, self._data_ids[name], data_id_mode=_MODE, increment_counter=False)
            key = "wrong_sequence" if expected[0] == data[0] else "wrong_crc"
            cnt[key] += 1
            return E2EStatus(key)
        if not p01.e2e_p01_check(data, self._data_ids[name], data_id_mode=_MODE):
            cnt["wrong_crc"] += 1
            return E2EStatus.WRONG_CRC
        last = self._last.get(name)
        if last is None:
            self._last[name] = received
            cnt["ok"] += 1
            return E2EStatus.OK
        delta = (received - last) % COUNTER_MOD
        if delta == 0:
            cnt["repeated"] += 1
            return E2EStatus.REPEATED
        self._last[name] = received
        if delta == 1:
            cnt["ok"] += 1
            return E2EStatus.OK
        if delta <= self.max_delta_counter:
            cnt["ok"] += 1
            cnt["lost"] += delta - 1
            return E2EStatus.OK_SOME_LOST
        cnt["wrong_sequence"] += 1
        return E2EStatus.WRONG_SEQUENCE

    def totals(self) -> dict[str, int]:
        """Counters summed over all messages."""
        out = dict.fromkeys(COUNTER_KEYS, 0)
        for cnt in self.counters.values():
            for k, v in cnt.items():
                out[k] += v
        return out


__all__ = [
    "COUNTER_KEYS",
    "COUNTER_MOD",
    "DEFAULT_MAX_DELTA_COUNTER",
    "E2EReceiver",
    "E2ESender",
    "E2EStatus",
    "crc_ok",
    "protected_data_id",
]
