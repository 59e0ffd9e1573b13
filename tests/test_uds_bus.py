"""The real udsoncan client against the ECU's UDS endpoint over real python-can buses (virtual and the broker)."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import can
import pytest
import udsoncan
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import GOOD, NEW, WORDS, bad_images
from support import wait_until as await_condition
from udsoncan.exceptions import NegativeResponseException

from bus.broker import Broker
from bus.isotp_link import UdsEcuEndpoint, diag_ids
from bus.spec import open_bus
from firmware_model import genome
from firmware_model.ecu import Ecu, EcuState, Flash
from firmware_model.spec import DID_ACTIVE_CRC, DID_ECU_STATE, UDS_DOWNLOAD_ADDRESS
from firmware_model.uds_security import XorShift32, udsoncan_security_algo
from firmware_model.uds_server import UdsServer
from hil.tester import open_client, upload_image

SECURITY_DELAY_S = 10.0
TRANSFER_TIMEOUT_S = 5.0
_channels = itertools.count()


class ShiftedClock:
    """time.monotonic() plus an offset a test can jump forward (the ECU's notion of time)."""

    def __init__(self) -> None:
        self.offset = 0.0

    def __call__(self) -> float:
        return time.monotonic() + self.offset


@dataclass
class Rig:
    ecu: Ecu
    server: UdsServer
    endpoint: UdsEcuEndpoint
    tester_bus: can.BusABC
    clock: ShiftedClock
    hil_reader: can.BufferedReader
    open_bus: Callable[[], can.BusABC]

    def client(self, **kw):
        return open_client(self.tester_bus, timeout=2.0, **kw)

    def crc(self) -> int | None:
        with self.endpoint.lock:
            return self.ecu.active_crc


@pytest.fixture(scope="module")
def broker() -> Iterator[Broker]:
    with Broker(port=0) as br:
        yield br


def _wait_forwarding(a: can.BusABC, a_to_b: Callable[[], object], b: can.BusABC, b_to_a: Callable[[], object]) -> None:
    """Send a probe (an id nobody uses) each way until it arrives, then drop what the probes left queued."""
    probe = can.Message(arbitration_id=0x7FF, data=b"probe", is_extended_id=False)
    await_condition(lambda: (a.send(probe), a_to_b())[1] is not None, 10.0, "the broker forwarding tester -> ECU")
    await_condition(lambda: (b.send(probe), b_to_a())[1] is not None, 10.0, "the broker forwarding ECU -> tester")
    while a_to_b() is not None or b_to_a() is not None:
        pass


@pytest.fixture(params=["virtual", "broker"])
def rig(request) -> Iterator[Rig]:
    name = f"uds{next(_channels)}"
    if request.param == "virtual":

        def new_bus() -> can.BusABC:
            return can.Bus(interface="virtual", channel=name, receive_own_messages=False)
    else:
        url = request.getfixturevalue("broker").url(name)

        def new_bus() -> can.BusABC:
            return open_bus(url)

    ecu_bus, tester_bus = new_bus(), new_bus()
    ecu = Ecu(Flash(active_image=GOOD))
    server = UdsServer(
        ecu, seed_source=XorShift32(11), security_delay=SECURITY_DELAY_S, transfer_timeout=TRANSFER_TIMEOUT_S
    )
    clock = ShiftedClock()
    hil_reader = can.BufferedReader()  # stands for the HIL loop's sensor-frame receiver on the same notifier
    notifier = can.Notifier(ecu_bus, [hil_reader], timeout=0.05)
    endpoint = UdsEcuEndpoint(ecu_bus, server, notifier=notifier, clock=clock)
    endpoint.start()
    if request.param == "broker":  # forwarding both ways once each client has sent a command: probe until it does
        _wait_forwarding(tester_bus, lambda: hil_reader.get_message(0.05), ecu_bus, lambda: tester_bus.recv(0.05))
    try:
        yield Rig(ecu, server, endpoint, tester_bus, clock, hil_reader, new_bus)
    finally:
        endpoint.stop()
        notifier.stop()
        tester_bus.shutdown()
        ecu_bus.shutdown()
    assert endpoint.server_errors == 0


def nrc_of(fn: Callable[[], object]) -> int:
    with pytest.raises(NegativeResponseException) as exc:
        fn()
    return exc.value.response.code


def location(size: int = genome.IMAGE_SIZE, address: int = UDS_DOWNLOAD_ADDRESS) -> udsoncan.MemoryLocation:
    return udsoncan.MemoryLocation(address, size, address_format=32, memorysize_format=32)


def blocks(image: bytes, size: int = 32) -> list[bytes]:
    return [image[i : i + size] for i in range(0, len(image), size)]


def unlocked(client) -> None:
    client.change_session(2)
    client.unlock_security_access(1)


def wait_until(pred: Callable[[], bool], timeout: float = 3.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def test_happy_path_with_other_traffic(rig):
    stop = threading.Event()
    sender_bus = rig.open_bus()

    def sensor_traffic() -> None:  # sensor-like frames on other ids, as fast as the bus takes them
        k = 0
        while not stop.is_set():
            sender_bus.send(can.Message(arbitration_id=0x100 + k % 4, data=bytes([k & 0xFF] * 8), is_extended_id=False))
            k += 1
            time.sleep(0.0005)

    thread = threading.Thread(target=sensor_traffic, daemon=True)
    thread.start()
    try:
        report = upload_image(rig.tester_bus, NEW)
    finally:
        stop.set()
        thread.join()
        sender_bus.shutdown()
    assert report.ok, report.summary()
    assert report.crc_before == genome.image_crc(GOOD) and report.crc_after == genome.image_crc(NEW)
    assert report.blocks == 4 and report.block_size == 32 and report.ecu_state_before == "READY"
    assert report.software_version == "rover-hil-fw 0.1.0"
    assert rig.crc() == genome.image_crc(NEW) and rig.ecu.state is EcuState.READY
    assert rig.server.session == 1  # the tool leaves the ECU in the default session
    ids = set()
    while (msg := rig.hil_reader.get_message(timeout=0)) is not None:
        ids.add(msg.arbitration_id)
    assert {0x100, 0x101, 0x102, 0x103} <= ids  # the shared notifier fed the other listener too
    req, resp = diag_ids()
    assert (req, resp) == (0x7E0, 0x7E8) and req in ids


def test_wrong_session_and_locked(rig):
    with rig.client() as c:
        assert nrc_of(lambda: c.request_download(location())) == 0x7F
        assert nrc_of(lambda: c.transfer_data(1, NEW[:32])) == 0x7F
        assert nrc_of(lambda: c.request_seed(1)) == 0x7F
        c.change_session(2)
        assert nrc_of(lambda: c.request_download(location())) == 0x33
        assert nrc_of(lambda: c.start_routine(0xFF01)) == 0x33
    assert rig.crc() == genome.image_crc(GOOD)


def test_wrong_key_three_times_then_delay(rig):
    def wrong(level, seed, params=None):
        return bytes(4)

    with rig.client(security_algo=wrong) as c:
        c.change_session(2)
        codes = [nrc_of(lambda: c.unlock_security_access(1)) for _ in range(4)]
        assert codes == [0x35, 0x35, 0x36, 0x37]
        rig.clock.offset += 4.0
        c.tester_present()
        assert nrc_of(lambda: c.request_seed(1)) == 0x37
        for _ in range(2):  # the rest of the delay, TesterPresent keeping the session (S3 = 5 s)
            rig.clock.offset += 3.5
            c.tester_present()
        c.set_config("security_algo", udsoncan_security_algo)
        c.unlock_security_access(1)
        assert c.request_seed(1).service_data.seed == bytes(4)
    assert rig.crc() == genome.image_crc(GOOD)


@pytest.mark.parametrize(
    "loc,code",
    [
        (location(address=0x00020000), 0x31),
        (location(size=genome.IMAGE_SIZE + 1), 0x31),
        (location(size=genome.IMAGE_SIZE - 8), 0x31),
        (
            udsoncan.MemoryLocation(UDS_DOWNLOAD_ADDRESS, genome.IMAGE_SIZE, address_format=32, memorysize_format=8),
            None,
        ),
    ],
)
def test_request_download_address_and_size(rig, loc, code):
    with rig.client() as c:
        unlocked(c)
        if code is None:  # another alfid with the right values is fine (ISO 14229 lets the tester choose)
            assert c.request_download(loc).service_data.max_length == 34
        else:
            assert nrc_of(lambda: c.request_download(loc)) == code
            assert (
                nrc_of(lambda: c.request_download(location(), dfi=udsoncan.DataFormatIdentifier(compression=1))) == 0x31
            )
    assert rig.crc() == genome.image_crc(GOOD)


def test_truncated_image_refused(rig):
    report = upload_image(rig.tester_bus, NEW[:90])
    assert not report.ok and report.nrc == 0x31 and report.failed_step == "RequestDownload"
    assert "RequestOutOfRange (0x31)" in report.summary()
    assert rig.crc() == genome.image_crc(GOOD)


def test_wrong_block_counter_too_much_data_early_exit(rig):
    parts = blocks(NEW)
    with rig.client() as c:
        unlocked(c)
        c.request_download(location())
        assert nrc_of(lambda: c.transfer_data(2, parts[0])) == 0x73
        c.transfer_data(1, parts[0])
        c.transfer_data(1, parts[0])  # a repeated block is acknowledged
        assert nrc_of(lambda: c.transfer_data(3, parts[2])) == 0x73
        c.transfer_data(2, parts[1])
        assert nrc_of(c.request_transfer_exit) == 0x24  # exit before all data
        c.transfer_data(3, parts[2])
        assert nrc_of(lambda: c.transfer_data(4, parts[3] + b"\x00" * 8)) == 0x71  # too much data
        assert nrc_of(lambda: c.transfer_data(4, parts[3])) == 0x24  # the download was suspended
        assert nrc_of(lambda: c.start_routine(0xFF01)) == 0x24
    assert rig.crc() == genome.image_crc(GOOD) and rig.server.download is None


@pytest.mark.parametrize("name", ["bad_crc", "bad_magic", "bad_version", "gene_out_of_range"])
def test_bad_image_refused_at_activation(rig, name):
    image, verdict = bad_images()[name]
    report = upload_image(rig.tester_bus, image)
    assert not report.ok and report.nrc == 0x72 and report.failed_step == "RoutineControl 0xFF01"
    assert report.error == f"image verification failed: {verdict}"
    assert rig.crc() == genome.image_crc(GOOD) and rig.ecu.flash.active_image == GOOD


def test_download_refused_while_running(rig):
    with rig.endpoint.lock:
        assert rig.ecu.step(1, WORDS) is not None
        assert rig.ecu.state is EcuState.RUNNING
    report = upload_image(rig.tester_bus, NEW)
    assert not report.ok and report.nrc == 0x22 and report.failed_step == "RequestDownload"
    assert report.ecu_state_before == "RUNNING"
    assert "ConditionsNotCorrect (0x22)" in report.summary()
    assert rig.crc() == genome.image_crc(GOOD)


def test_tester_vanishes_mid_transfer(rig):
    parts = blocks(NEW)
    with rig.client() as c:
        unlocked(c)
        c.request_download(location())
        c.transfer_data(1, parts[0])
        c.transfer_data(2, parts[1])
    assert len(rig.ecu.ram.staged) == 64
    rig.clock.offset += TRANSFER_TIMEOUT_S + 0.5  # the tester is gone for longer than the timeout
    assert wait_until(lambda: rig.server.download is None)
    assert rig.ecu.ram.staged == bytearray() and rig.server.counters.downloads_abandoned == 1
    with rig.client() as c:
        assert c.read_data_by_identifier([DID_ACTIVE_CRC]).service_data.values[DID_ACTIVE_CRC][0] == rig.crc()
        assert nrc_of(lambda: c.transfer_data(3, parts[2])) == 0x7F  # S3 expired as well: default session
        unlocked(c)
        assert nrc_of(lambda: c.transfer_data(3, parts[2])) == 0x24
    assert rig.crc() == genome.image_crc(GOOD)


def test_reset_mid_transfer(rig):
    parts = blocks(NEW)
    with rig.client() as c:
        unlocked(c)
        c.request_download(location())
        c.transfer_data(1, parts[0])
        c.ecu_reset(1)
        assert rig.ecu.ram.staged == bytearray() and rig.server.download is None
        assert nrc_of(lambda: c.transfer_data(2, parts[1])) == 0x7F
        unlocked(c)
        assert nrc_of(lambda: c.transfer_data(2, parts[1])) == 0x24
        assert nrc_of(c.request_transfer_exit) == 0x24
        values = c.read_data_by_identifier([DID_ECU_STATE, DID_ACTIVE_CRC]).service_data.values
        assert values[DID_ECU_STATE][0] == EcuState.READY and values[DID_ACTIVE_CRC][0] == genome.image_crc(GOOD)
    assert rig.crc() == genome.image_crc(GOOD)


def test_generic_refusals(rig):
    with rig.client() as c:
        assert nrc_of(lambda: c.control_dtc_setting(1)) == 0x11  # 0x85: not implemented by this ECU
        assert nrc_of(lambda: c.clear_dtc()) == 0x11
        assert nrc_of(lambda: c.ecu_reset(2)) == 0x12
        assert nrc_of(lambda: c.change_session(4)) == 0x12
        assert nrc_of(lambda: c.start_routine(0xFF01)) == 0x7F
        for raw, code in (
            (b"\x22\xf1", 0x13),
            (b"\x3e", 0x13),
            (b"\x10\x02\x00", 0x13),
            (b"\x23\x44", 0x11),
            (b"\x22\x12\x34", 0x31),
        ):
            c.conn.send(raw)
            assert c.conn.wait_frame(timeout=2.0) == bytes((0x7F, raw[0], code))
        with c.suppress_positive_response:
            c.tester_present()
        c.conn.send(b"\x3e\x80")
        assert c.conn.wait_frame(timeout=0.3) is None  # suppressed positive response: nothing on the bus
    assert rig.crc() == genome.image_crc(GOOD)


_SIDS = st.sampled_from([0x10, 0x11, 0x22, 0x27, 0x31, 0x34, 0x36, 0x37, 0x3E, 0x85])
#: raw CAN payloads: anything, and ISO-TP-shaped single / first / consecutive / flow-control frames
_FRAMES = st.one_of(
    st.binary(max_size=8),
    st.builds(lambda sid, rest: bytes([1 + len(rest), sid]) + rest, _SIDS, st.binary(max_size=6)),
    st.builds(
        lambda n, sid, rest: bytes([0x10 | (n >> 8), n & 0xFF, sid]) + rest,
        st.integers(0, 0xFFF),
        _SIDS,
        st.binary(min_size=5, max_size=5),
    ),
    st.builds(lambda k, rest: bytes([0x20 | k]) + rest, st.integers(0, 15), st.binary(max_size=7)),
    st.builds(lambda fs, rest: bytes([0x30 | fs]) + rest, st.integers(0, 15), st.binary(max_size=7)),
)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    frames=st.lists(_FRAMES, min_size=1, max_size=12),
    payloads=st.lists(st.binary(min_size=1, max_size=200), max_size=2),
)
def test_fuzz_raw_frames_and_isotp_payloads(rig, frames, payloads):
    """Random CAN frames on the request id and random ISO-TP payloads: the ECU keeps its genome and keeps answering."""
    req_id, _ = diag_ids()
    with rig.client() as c:
        for data in frames:
            rig.tester_bus.send(can.Message(arbitration_id=req_id, data=data, is_extended_id=False))
        for payload in payloads:
            c.conn.send(payload)
        time.sleep(0.1)  # let the ECU answer (or time out on) the junk before the real question
        c.conn.empty_rxqueue()
        value = c.read_data_by_identifier([DID_ACTIVE_CRC]).service_data.values[DID_ACTIVE_CRC][0]
    assert value == genome.image_crc(GOOD) == rig.crc()
    assert rig.ecu.flash.active_image == GOOD


def test_a_users_own_tool_with_udsoncan_defaults(rig):
    """A tester written from the README alone: plain isotp.CanStack (no padding), udsoncan's default client
    configuration (server timing from the session response), the key algorithm re-implemented from its text."""
    import isotp
    from udsoncan.client import Client
    from udsoncan.connections import PythonIsoTpConnection

    def documented_key(level: int, seed: bytes, params=None) -> bytes:
        x = int.from_bytes(seed, "big") ^ 0x5EC0DE01
        x = ((x << 7) | (x >> 25)) & 0xFFFFFFFF
        return ((x + 0x1F2E3D4C) & 0xFFFFFFFF).to_bytes(4, "big")

    stack = isotp.CanStack(
        rig.tester_bus, address=isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x7E0, rxid=0x7E8)
    )
    config = dict(udsoncan.configs.default_client_config)
    config.update(security_algo=documented_key, data_identifiers={0xF1A0: ">I"})
    with Client(PythonIsoTpConnection(stack), config=config) as client:
        client.change_session(2)
        assert client.get_session_timing().p2_server_max == 0.25
        client.unlock_security_access(1)
        max_length = client.request_download(location()).service_data.max_length
        for i, part in enumerate(blocks(NEW, max_length - 2)):
            client.transfer_data(i + 1, part)
        client.request_transfer_exit()
        client.start_routine(0xFF01)
        assert client.read_data_by_identifier(0xF1A0).service_data.values[0xF1A0][0] == genome.image_crc(NEW)
        client.ecu_reset(1)
    assert rig.crc() == genome.image_crc(NEW) and rig.ecu.state is EcuState.READY
