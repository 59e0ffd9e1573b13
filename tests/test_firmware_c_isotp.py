"""ISO-TP of the C UDS server (firmware/c/rfw_isotp.c) on the wire, through the C ECU core's frame entry point.

* Frame for frame against the Python ECU's own stacks: can-isotp's TransportLayerLogic with the ECU's
  parameters (bus.isotp_link.ISOTP_PARAMS; a physical stack on DIAG_REQ and a functional one on DIAG_FUNC_REQ,
  answering on DIAG_RESP) in front of UdsServer, as bus.isotp_link.UdsEcuEndpoint wires them: the same frames in
  -- segmented requests, flow control with block sizes, and malformed frames of every kind -- give the same
  frames out.
* Against can-isotp as the tester: segmented requests and responses with the tester's block sizes.
* Timing on the C side's injected clock: STmin (ms and 100-us forms), BS, WAIT and OVERFLOW flow control,
  N_Bs and N_Cr to the microsecond.
"""

from __future__ import annotations

import random

import isotp
import pytest
from support import GOOD

from bus.dbc import diag_functional_id
from bus.isotp_link import ISOTP_PADDING, ISOTP_PARAMS, diag_ids
from firmware.build import build_host_library, host_compiler
from firmware_model.ecu import Ecu, Flash
from firmware_model.uds_security import XorShift32
from firmware_model.uds_server import UdsServer

pytestmark = pytest.mark.skipif(host_compiler() is None, reason="no host C compiler (cc/gcc or $CC) on PATH")

REQ, RESP = diag_ids()
FUNC = diag_functional_id()
PAD = bytes([ISOTP_PADDING])
N_BS_US = ISOTP_PARAMS["rx_flowcontrol_timeout"] * 1000
N_CR_US = ISOTP_PARAMS["rx_consecutive_frame_timeout"] * 1000


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    from firmware.host_uds import load_library

    return load_library(build_host_library(tmp_path_factory.mktemp("cbuild")))


def c_bench(lib):
    from firmware import host_uds

    cfg = host_uds.default_config(host_uds.SeedKind.XORSHIFT, 3)
    return host_uds.CUdsBench(GOOD, config=cfg, lib=lib)


def frame(hexdata: str) -> bytes:
    data = bytes.fromhex(hexdata)
    return data + PAD * (8 - len(data))


def diag(frames) -> list[bytes]:
    """The DIAG_RESP frames' bytes."""
    return [f.data for f in frames if f.can_id == RESP]


def drain(bench, now: int) -> list[bytes]:
    """Poll while the C side has frames due now (a long burst leaves room in the ECU's out-queue)."""
    out: list[bytes] = []
    while True:
        due, frames = bench.poll(now)
        out += diag(frames)
        if due != 0 or not frames:
            return out


class PythonEcuStacks:
    """The Python ECU's ISO-TP: can-isotp stacks with the ECU's parameters in front of UdsServer (no timeouts:
    those are tested on the C side's injected clock; here only the frames matter)."""

    def __init__(self) -> None:
        self.server = UdsServer(Ecu(Flash(active_image=GOOD)), seed_source=XorShift32(3))
        self.out: list[bytes] = []
        self._pending: isotp.CanMessage | None = None
        params = {**ISOTP_PARAMS, "rx_flowcontrol_timeout": 10**7, "rx_consecutive_frame_timeout": 10**7}
        params["logger_name"] = "test.isotp.python_ecu"

        def make(rxid: int) -> isotp.TransportLayerLogic:
            address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=RESP, rxid=rxid)
            return isotp.TransportLayerLogic(self._rx, self._tx, address, params=dict(params))

        self.phys, self.func = make(REQ), make(FUNC)

    def _rx(self, timeout: float) -> isotp.CanMessage | None:
        msg, self._pending = self._pending, None
        return msg

    def _tx(self, msg: isotp.CanMessage) -> None:
        self.out.append(bytes(msg.data))

    def on_frame(self, can_id: int, data: bytes, now: float) -> list[bytes]:
        self.out = []
        stack = self.phys if can_id == REQ else self.func
        self._pending = isotp.CanMessage(arbitration_id=can_id, data=data, dlc=len(data))
        stack.process()
        payload = stack.recv()
        if payload is not None:
            handle = self.server.handle if stack is self.phys else self.server.handle_functional
            response = handle(bytes(payload), now)
            if response:
                self.phys.send(response)
        for _ in range(64):  # the whole burst the stack sends now
            n = len(self.out)
            self.phys.process()
            if len(self.out) == n:
                break
        return self.out


def random_frames(rng: random.Random):
    """Frames a tester (or a fuzzer) might send: segmented requests, flow control, junk."""
    kind = rng.choices(["sf", "segmented", "fc", "junk", "cf", "short"], weights=[5, 3, 4, 2, 2, 2])[0]
    can_id = FUNC if rng.random() < 0.15 else REQ
    requests = ["22f195f1a0f186f1a2f1a4f1a3f1a1", "1003", "3e00", "3e80", "2701", "22f195", "1101", "31"]
    if kind == "sf":
        payload = bytes.fromhex(rng.choice(requests)) if rng.random() < 0.8 else rng.randbytes(rng.randrange(0, 8))
        if len(payload) <= 7:
            return [(can_id, bytes([len(payload)]) + payload + PAD * (7 - len(payload)))]
        kind = "segmented"
    if kind == "segmented":
        payload = bytes.fromhex(rng.choice(requests)) + rng.randbytes(rng.choice([0, 5, 20, 40, 300]))
        out = [(can_id, bytes([0x10 | len(payload) >> 8, len(payload) & 0xFF]) + payload[:6])]
        for sn, off in enumerate(range(6, len(payload), 7), start=1):
            if rng.random() < 0.03:
                sn += 1  # wrong sequence number
            chunk = payload[off : off + 7]
            out.append((can_id, bytes([0x20 | (sn & 0xF)]) + chunk + PAD * (7 - len(chunk))))
        return out
    if kind == "fc":
        fs = rng.choices([0, 1, 2, 5], weights=[20, 1, 1, 1])[0]
        stmin = rng.choice([0, 0, 0, 0x80, 0xFA])  # only STmin 0 here: can-isotp's own timers are real time
        return [(REQ, bytes([0x30 | fs, rng.choice([0, 0, 1, 2, 3]), stmin]) + PAD * 5)]
    if kind == "short":  # unpadded single frames, some claiming a byte more than they hold
        payload = bytes.fromhex(rng.choice(requests[1:5]))
        return [(can_id, bytes([len(payload) + rng.choice([0, 1])]) + payload)]
    if kind == "cf":
        return [(can_id, bytes([0x20 | rng.randrange(16)]) + rng.randbytes(rng.randrange(0, 8)))]
    return [(can_id, rng.randbytes(rng.randrange(0, 9)))]


def test_frames_equal_to_the_python_ecus_can_isotp_stacks(lib):
    rng = random.Random(15765)
    for _ in range(60):
        bench, py = c_bench(lib), PythonEcuStacks()
        t = 0
        for _ in range(rng.randrange(10, 60)):
            if py.phys.tx_queue.qsize() > 0:
                # a response waits for the one in transmission: C queues one (can-isotp any number); finish it
                for can_id, data in [(REQ, frame("300000"))] * 2:
                    t += 100
                    assert diag(bench.on_frame(can_id, data, t)) + drain(bench, t) == py.on_frame(can_id, data, t / 1e6)
                continue
            for can_id, data in random_frames(rng):
                t += 100
                got = diag(bench.on_frame(can_id, data, t)) + drain(bench, t)
                want = py.on_frame(can_id, data, t / 1e6)
                assert got == want, f"frame {can_id:03X} {data.hex()}: C {[g.hex() for g in got]}"


def test_single_frames_padded_and_a_functional_request_answered_on_the_response_id(lib):
    bench = c_bench(lib)
    assert diag(bench.on_frame(REQ, frame("023e00"), 1000)) == [frame("027e00")]
    assert diag(bench.on_frame(FUNC, frame("021003"), 2000)) == [frame("065003 00fa01f4")]
    assert diag(bench.on_frame(FUNC, frame("023e80"), 3000)) == []  # suppressed
    assert diag(bench.on_frame(REQ, frame("0100"), 4000)) == [frame("037f0011")]  # unknown service
    assert diag(bench.on_frame(REQ, b"\x02\x3e\x00", 5000)) == [frame("027e00")]  # unpadded: fine
    assert diag(bench.on_frame(REQ, b"\x02\x3e", 6000)) == []  # claims more than the frame holds: ignored
    assert diag(bench.on_frame(REQ, b"\x00\x02\x3e\x00", 7000)) == [frame("027e00")]  # escaped SF length
    assert diag(bench.on_frame(REQ, b"\x00\x03\x3e\x00", 8000)) == []


def test_segmented_response_honours_block_size_and_stmin(lib):
    bench = c_bench(lib)
    assert diag(bench.on_frame(REQ, b"\x07\x00", 0)) == []  # SF longer than its frame: invalid, ignored
    (ff,) = diag(bench.on_frame(REQ, frame("0322f195"), 1000))
    assert ff[:5] == bytes.fromhex("101562f195")  # 21 bytes: FF with 6, then 3 CFs
    assert drain(bench, 50_000) == []  # nothing before the flow control
    assert diag(bench.on_frame(REQ, frame("30020a"), 100_000)) == []  # BS 2, STmin 10 ms
    assert drain(bench, 110_000) == []  # exactly STmin: not more than it yet
    assert drain(bench, 110_001) == [b"\x21" + b"er-hil-"]
    assert drain(bench, 120_001) == []
    assert drain(bench, 120_002) == [b"\x22" + b"fw 0.1."]
    assert drain(bench, 500_000) == []  # the block is done: waiting for the next FC
    assert diag(bench.on_frame(REQ, frame("3000f5"), 600_000)) == []  # STmin 500 us
    assert drain(bench, 600_501) == [b"\x230" + PAD * 6]  # the last CF: "0" and padding


def test_flow_control_wait_overflow_and_n_bs(lib):
    bench = c_bench(lib)
    diag(bench.on_frame(REQ, frame("0322f195"), 0))
    assert diag(bench.on_frame(REQ, frame("350000"), 100_000)) == []  # flow status 5: an invalid frame
    assert diag(bench.on_frame(REQ, frame("300080"), 200_000)) == []  # STmin 0x80: an invalid frame
    assert diag(bench.on_frame(REQ, frame("3000fa"), 200_000)) == []  # STmin 0xFA: an invalid frame
    assert diag(bench.on_frame(REQ, b"\x30\x00", 300_000)) == []  # too short: an invalid frame
    assert drain(bench, 400_000) == []  # still waiting for a valid flow control
    assert diag(bench.on_frame(REQ, frame("310000"), 500_000)) == []  # WAIT: ignored (wftmax 0), N_Bs runs on
    assert drain(bench, N_BS_US) == []
    assert bench.poll(N_BS_US)[0] == 1  # one more microsecond and N_Bs has expired
    drain(bench, N_BS_US + 1)
    assert diag(bench.on_frame(REQ, frame("300000"), N_BS_US + 2)) == []  # too late: the message is gone
    assert diag(bench.on_frame(REQ, frame("023e00"), N_BS_US + 3)) == [frame("027e00")]  # and the ECU answers
    t = 2 * N_BS_US
    assert diag(bench.on_frame(REQ, frame("0322f195"), t))[0][:2] == b"\x10\x15"
    assert diag(bench.on_frame(REQ, frame("320000"), t + 10)) == []  # OVERFLOW: abandoned
    assert drain(bench, t + 20) == []
    assert diag(bench.on_frame(REQ, frame("023e00"), t + 30)) == [frame("027e00")]
    assert bench.state()["isotp_errors"] >= 3


def test_segmented_request_flow_control_and_n_cr(lib):
    bench = c_bench(lib)
    request = bytes.fromhex("22f195f1a0f186f1a2f1a4f1a3f1a1")  # 15 bytes: FF + 2 CFs
    assert diag(bench.on_frame(REQ, b"\x10\x0f" + request[:6], 0)) == [frame("300000")]
    assert diag(bench.on_frame(REQ, b"\x21" + request[6:13], N_CR_US)) == []  # exactly N_Cr: in time
    # more than N_Cr after the last CF: the reception was abandoned, the CF is unexpected, nothing answers
    assert diag(bench.on_frame(REQ, b"\x22" + request[13:] + PAD * 5, 2 * N_CR_US + 1)) == []
    # in time, the request is answered (an FF of the 8-DID response)
    t = 3 * N_CR_US
    bench.on_frame(REQ, b"\x10\x0f" + request[:6], t)
    bench.on_frame(REQ, b"\x21" + request[6:13], t + 10)
    (ff,) = diag(bench.on_frame(REQ, b"\x22" + request[13:] + PAD * 5, t + 20))
    assert ff[0] >> 4 == 1


def test_interrupted_and_wrong_sequence_receptions(lib):
    bench = c_bench(lib)
    assert diag(bench.on_frame(REQ, b"\x10\x0f" + bytes(6), 0)) == [frame("300000")]
    assert diag(bench.on_frame(REQ, frame("023e00"), 10)) == [frame("027e00")]  # an SF interrupts: served
    assert diag(bench.on_frame(REQ, frame("21") + b"", 20)) == []  # the old reception is gone
    bench.on_frame(REQ, b"\x10\x0f" + bytes(6), 30)
    assert diag(bench.on_frame(REQ, b"\x22" + bytes(7), 40)) == []  # wrong SN: abandoned
    assert diag(bench.on_frame(REQ, b"\x21" + bytes(7), 50)) == []


def test_long_requests_answered_from_their_length_and_too_long_ones_refused(lib):
    bench = c_bench(lib)
    py = UdsServer(Ecu(Flash(active_image=GOOD)), seed_source=XorShift32(3))
    for payload in (b"\x22\xf1\x95" * 1365, b"\x3e\x00" + bytes(4093), b"\x99" * 4095):
        frames = [bytes([0x10 | len(payload) >> 8, len(payload) & 0xFF]) + payload[:6]]
        for sn, off in enumerate(range(6, len(payload), 7), start=1):
            chunk = payload[off : off + 7]
            frames.append(bytes([0x20 | (sn & 0xF)]) + chunk + PAD * (7 - len(chunk)))
        out = []
        for t, f in enumerate(frames, start=1):
            out = diag(bench.on_frame(REQ, f, t))
        want = py.handle(payload, 0.0)
        assert want is not None and out == [bytes([len(want)]) + want + PAD * (7 - len(want))]
    # an escaped first frame longer than 4095 bytes: FC overflow
    assert diag(bench.on_frame(REQ, bytes.fromhex("1000000010002200"), 10**6)) == [frame("320000")]


def test_against_can_isotp_as_the_tester(lib):
    """can-isotp's own tester stack, with several block sizes, against the C ECU: requests and responses
    of every length class arrive whole."""
    for blocksize in (0, 1, 2, 5):
        bench = c_bench(lib)
        to_ecu: list[isotp.CanMessage] = []
        to_tester: list[isotp.CanMessage] = []
        address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=REQ, rxid=RESP)
        params = {**ISOTP_PARAMS, "blocksize": blocksize, "logger_name": "test.isotp.tester"}

        def rx(timeout: float, queue: list[isotp.CanMessage] = to_tester) -> isotp.CanMessage | None:
            return queue.pop(0) if queue else None

        tester = isotp.TransportLayerLogic(rx, to_ecu.append, address, params=params)
        t = 0
        for request in ("3e00", "22f195", "22f195f1a0f186f1a2f1a4f1a3f1a1", "22" + "f195" * 8):
            tester.send(bytes.fromhex(request))
            for _ in range(400):
                tester.process()
                while to_ecu:
                    msg = to_ecu.pop(0)
                    t += 50
                    sent = bench.on_frame(msg.arbitration_id, bytes(msg.data), t)
                    for data in diag(sent) + drain(bench, t):
                        to_tester.append(isotp.CanMessage(arbitration_id=RESP, data=data, dlc=8))
                if tester.available():
                    break
            response = tester.recv()
            assert response is not None and response[0] == 0x40 + int(request[:2], 16), (blocksize, request)
            if request.startswith("22f195"):
                assert b"rover-hil-fw" in response
