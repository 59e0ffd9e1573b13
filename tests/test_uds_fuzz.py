"""Hypothesis fuzz of the UDS server itself: random requests never raise, never change the genome, never wedge it."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from support import GOOD, NEW, UdsBench
from uds_corpus import ISO_NRCS, SUBFUNCTION_SIDS, steps

from firmware_model import genome
from firmware_model.ecu import Ecu, Flash
from firmware_model.uds_security import XorShift32
from firmware_model.uds_server import UdsServer


def check_response(request: bytes, response: bytes | None) -> None:
    if response is None:
        assert not request or (request[0] in SUBFUNCTION_SIDS and len(request) > 1 and request[1] & 0x80)
        return
    if response[0] == 0x7F:
        assert len(response) == 3 and response[1] == request[0] and response[2] in ISO_NRCS
    else:
        assert response[0] == request[0] + 0x40


def fuzz(start: str, seq: list[tuple[bytes, float]]) -> None:
    ecu = Ecu(Flash(active_image=GOOD))
    bench = UdsBench(UdsServer(ecu, seed_source=XorShift32(3)))
    if start in ("unlocked", "downloading", "exited"):
        bench.unlock()
    if start in ("downloading", "exited"):
        bench.request_download()
        blocks = list(bench.blocks(NEW))
        for b in blocks if start == "exited" else blocks[:2]:
            bench.ok(b)
        if start == "exited":
            bench.ok("37")
    for request, dt in seq:
        response = bench.req(request, dt)
        check_response(request, response)
        if request[:4] == bytes.fromhex("3101FF01") and response == bytes.fromhex("7101FF01"):
            assert start == "exited" and ecu.active_crc == genome.image_crc(NEW)  # the one valid sequence
            return
        assert ecu.flash.active_image == GOOD
    # still answering: a valid request gets the right positive response
    assert bench.req("22F1A0") == b"\x62\xf1\xa0" + genome.image_crc(GOOD).to_bytes(4, "big")
    assert bench.req("3E00") == b"\x7e\x00"


@settings(max_examples=500, deadline=None)
@given(start=st.sampled_from(["default", "unlocked", "downloading", "exited"]), seq=steps)
def test_fuzz_server_requests(start, seq):
    fuzz(start, seq)
