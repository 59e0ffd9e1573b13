"""The DBC is the one source: ids, lengths, E2E attributes, and the generated codecs agree with cantools."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bus import dbc
from firmware_model.ecu import EcuState
from firmware_model.spec import ADC_MAX, CYCLE_COUNTER_BITS, N_GROUND, N_LATERAL, OUT_MAX

ALL = [m.name for m in dbc.load_db().messages]


def test_ids_and_lengths_come_from_the_dbc() -> None:
    assert dbc.diag_ids() == (0x7E0, 0x7E8)
    assert dbc.diag_functional_id() == 0x7DF
    ids = [m.frame_id for m in dbc.load_db().messages]
    assert len(ids) == len(set(ids))
    for m in dbc.load_db().messages:
        assert m.length == 8 and not m.is_extended_frame and m.frame_id <= 0x7FF
    assert set((*dbc.SENSOR_FRAMES, dbc.MOTOR_FRAME, *dbc.STATUS_FRAMES)) <= set(ALL)


def test_e2e_attributes_unique_and_layout_profile1() -> None:
    protected = [n for n in ALL if dbc.e2e_data_id(n) is not None]
    assert set(protected) == set((*dbc.SENSOR_FRAMES, dbc.MOTOR_FRAME, *dbc.STATUS_FRAMES))
    data_ids = [dbc.e2e_data_id(n) for n in protected]
    assert len(set(data_ids)) == len(data_ids)
    for n in protected:
        f = dbc.codec(n).fields
        assert (f[0].name, f[0].start, f[0].length) == ("E2E_CRC", 0, 8)
        assert (f[1].name, f[1].start, f[1].length) == ("E2E_Counter", 8, 4)
        assert f[1].maximum == 14  # Profile 1: 15 is no valid counter
    assert dbc.e2e_data_id("DIAG_REQ") is None


def test_signal_widths_match_the_firmware_words() -> None:
    grounds = [f for n in dbc.GROUND_FRAMES for f in dbc.codec(n).fields if f.name.startswith("Ground")]
    assert [f.name for f in grounds] == [f"Ground{i}" for i in range(N_GROUND)]
    assert all(f.length == 12 and f.maximum == ADC_MAX for f in grounds)
    body = {f.name: f for f in dbc.codec(dbc.BODY_FRAME).fields}
    assert [n for n in body if n.startswith("Lateral")] == [f"Lateral{i}" for i in range(N_LATERAL)]
    assert body["Cycle"].length == CYCLE_COUNTER_BITS
    assert body["Speed"].maximum == ADC_MAX and body["Wheel"].maximum == ADC_MAX
    cmd = {f.name: f for f in dbc.codec(dbc.MOTOR_FRAME).fields}
    assert cmd["Speed"].maximum == OUT_MAX and cmd["Steer"].maximum == OUT_MAX
    assert cmd["Cycle"].length == CYCLE_COUNTER_BITS


def test_no_signal_overlaps_and_all_fit_8_bytes() -> None:
    for name in ALL:
        used = 0
        for f in dbc.codec(name).fields:
            bits = ((1 << f.length) - 1) << f.start
            assert used & bits == 0, f"{name}.{f.name} overlaps"
            assert f.start + f.length <= 64
            used |= bits


def test_ecu_state_values_are_the_firmware_enum() -> None:
    assert dbc.state_names() == {s.value: s.name for s in EcuState}


@st.composite
def message_values(draw: st.DrawFn) -> tuple[str, dict[str, int]]:
    name = draw(st.sampled_from(ALL))
    fields = dbc.codec(name).fields
    return name, {f.name: draw(st.integers(f.minimum, f.maximum)) for f in fields}


@settings(max_examples=400, deadline=None)
@given(message_values())
def test_generated_codec_agrees_with_cantools(case: tuple[str, dict[str, int]]) -> None:
    name, values = case
    msg = dbc.message(name)
    c = dbc.codec(name)
    packed = c.pack(*(values[n] for n in c.names))
    assert packed == msg.encode(values, scaling=False, strict=True, padding=False)
    assert dict(zip(c.names, c.unpack(packed), strict=True)) == values
    assert msg.decode(packed, decode_choices=False, scaling=False) == values


@pytest.mark.parametrize("name", ALL)
def test_codec_rejects_values_outside_the_dbc_range(name: str) -> None:
    c = dbc.codec(name)
    good = [f.minimum for f in c.fields]
    for i, f in enumerate(c.fields):
        bad = list(good)
        bad[i] = f.maximum + 1
        with pytest.raises(ValueError, match=f.name):
            c.pack(*bad)
        bad[i] = -1
        with pytest.raises(ValueError, match=f.name):
            c.pack(*bad)


def test_dbc_path_is_the_packaged_file() -> None:
    import cantools

    assert cantools.database.load_file(dbc.dbc_path()).get_message_by_name("MOTOR_CMD").frame_id == 0x110
