"""E2E Profile 1: sender alive counters and the receiver's classification of every frame."""

from __future__ import annotations

import pytest

from bus.e2e import E2EReceiver, E2ESender, E2EStatus, crc_ok
from bus.messages import encode_motor_command

NAME = "MOTOR_CMD"


def _frames(n: int, sender: E2ESender | None = None) -> list[bytearray]:
    sender = sender or E2ESender()
    return [bytearray(encode_motor_command(i, i % 32768, 7, sender).data) for i in range(n)]


def test_alive_counter_runs_0_to_14_and_wraps() -> None:
    assert [f[1] & 0x0F for f in _frames(32)] == [i % 15 for i in range(32)]


def test_same_sequence_gives_identical_bytes() -> None:
    assert _frames(40) == _frames(40)


def test_in_order_stream_is_all_ok() -> None:
    rx = E2EReceiver()
    assert {rx.check(NAME, f) for f in _frames(50)} == {E2EStatus.OK}
    assert rx.counters[NAME] == {
        "ok": 50,
        "wrong_crc": 0,
        "repeated": 0,
        "wrong_sequence": 0,
        "malformed": 0,
        "lost": 0,
    }


def test_repeated_lost_and_wrong_sequence() -> None:
    f = _frames(12)
    rx = E2EReceiver(max_delta_counter=2)
    assert rx.check(NAME, f[0]) is E2EStatus.OK
    assert rx.check(NAME, f[0]) is E2EStatus.REPEATED
    assert rx.check(NAME, f[2]) is E2EStatus.OK_SOME_LOST  # one lost
    assert rx.check(NAME, f[6]) is E2EStatus.WRONG_SEQUENCE  # three lost: too many
    assert rx.check(NAME, f[7]) is E2EStatus.OK  # re-synchronised on f[6]
    assert rx.check(NAME, f[5]) is E2EStatus.WRONG_SEQUENCE  # late (reordered) frame
    c = rx.counters[NAME]
    assert (c["ok"], c["repeated"], c["wrong_sequence"], c["lost"]) == (3, 1, 2, 1)
    assert not E2EStatus.REPEATED.usable and E2EStatus.OK_SOME_LOST.usable


@pytest.mark.parametrize("bit", range(64))
def test_every_single_bit_flip_is_caught(bit: int) -> None:
    f = _frames(3)
    rx = E2EReceiver()
    assert rx.check(NAME, f[0]).usable
    bad = bytearray(f[1])
    bad[bit // 8] ^= 1 << (bit % 8)
    status = rx.check(NAME, bad)
    assert not status.usable
    assert status in (E2EStatus.WRONG_CRC, E2EStatus.WRONG_SEQUENCE, E2EStatus.REPEATED)
    assert rx.check(NAME, f[1]) is E2EStatus.OK  # the failed frame left no trace in the state


def test_counter_15_is_invalid_even_with_right_crc() -> None:
    from e2e import p01

    from bus.e2e import protected_data_id

    buf = bytearray(_frames(1)[0])
    buf[1] = (buf[1] & 0xF0) | 0x0F
    p01.e2e_p01_protect(buf, protected_data_id(NAME), increment_counter=False)
    assert E2EReceiver().check(NAME, buf) is E2EStatus.WRONG_SEQUENCE
    assert not crc_ok(NAME, buf)


def test_data_id_separates_messages() -> None:
    f = _frames(1)[0]
    assert crc_ok(NAME, f)
    assert not crc_ok("SENS_BODY", f)  # same bytes under another message's Data ID


def test_wrong_length_is_malformed() -> None:
    rx = E2EReceiver()
    assert rx.check(NAME, bytes(7)) is E2EStatus.MALFORMED
    assert rx.counters[NAME]["malformed"] == 1


def test_unprotected_message_cannot_be_sent_protected() -> None:
    with pytest.raises(ValueError, match="not E2E protected"):
        E2ESender().next_counter("DIAG_REQ")
    with pytest.raises(ValueError):
        E2EReceiver(max_delta_counter=15)
