"""The UDS fuzz corpus: the hypothesis strategies of requests and gaps that tests/test_uds_fuzz.py drives the
Python server with and tests/test_firmware_c_uds.py drives the Python and the C server with."""

from __future__ import annotations

from hypothesis import strategies as st

SIDS = [0x10, 0x11, 0x22, 0x27, 0x31, 0x34, 0x36, 0x37, 0x3E]
SUBFUNCTION_SIDS = {0x10, 0x11, 0x27, 0x31, 0x3E}
ISO_NRCS = {0x11, 0x12, 0x13, 0x22, 0x24, 0x31, 0x33, 0x35, 0x36, 0x37, 0x70, 0x71, 0x72, 0x73, 0x7F}

payloads = st.one_of(
    st.binary(max_size=12),
    st.builds(lambda sid, rest: bytes([sid]) + rest, st.sampled_from(SIDS), st.binary(max_size=40)),
    st.builds(
        lambda sid, sub, rest: bytes([sid, sub]) + rest,
        st.sampled_from(SIDS),
        st.sampled_from([0x00, 0x01, 0x02, 0x03, 0x81, 0x82, 0xFF]),
        st.binary(max_size=6),
    ),
)
steps = st.lists(st.tuples(payloads, st.sampled_from([0.0, 0.01, 0.5, 2.0, 6.0])), max_size=40)
