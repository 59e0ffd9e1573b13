"""The scripted inputs of the whole-ECU figures image (``c/mps2_an386/figures_main.c``) and their host run.

:func:`make_script` is what a tester and a rover send the ECU, as CAN frames with times: one whole UDS genome
download (DiagnosticSessionControl, SecurityAccess seed and key, RequestDownload, TransferData, TransferExit,
RoutineControl activate), each request segmented into ISO-TP frames as the tester sends them, then ``cycles``
control cycles (the timer, the four E2E-protected sensor frames of a set). :func:`render_script_header` writes
it as the C array the image runs; :func:`run_on_host` runs the same events through the host build of the same
C sources (:class:`firmware.host_uds.CUdsBench`, the ECU core with its UDS server), so the frames the emulated
MCU sends can be compared with the host's, motor word for motor word.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from bus.dbc import MOTOR_FRAME, codec
from bus.e2e import E2ESender
from bus.isotp_link import ISOTP_PADDING, diag_ids
from bus.messages import encode_sensor_frames
from firmware_model import genome
from firmware_model.perceptron import SensorWords
from firmware_model.spec import ADC_MAX, CYCLE_PERIOD_S, N_GROUND, N_LATERAL, UDS_DOWNLOAD_ADDRESS
from firmware_model.uds_security import DrbgSeedSource, key_for_seed
from firmware_model.uds_server import MAX_BLOCK_LENGTH

#: the DRBG key provisioned into the figures image's flash (counter 0): the first seed is known in advance
DRBG_KEY = bytes(range(0x40, 0x50))
CYCLE_US = round(CYCLE_PERIOD_S * 1_000_000)
REQUEST_GAP_US = 2_000  #: between two requests of the tester
FRAME_GAP_US = 200  #: between two frames of one segmented request


class Kind(IntEnum):
    """What one script row does in the image (``enum fig_kind`` of figures_main.c)."""

    FRAME = 0  #: rfw_ecu_on_frame(id, data)
    TIMER = 1  #: rfw_ecu_on_timer
    CYCLE = 2  #: marker: a control cycle starts here (instructions counted per cycle)
    DOWNLOAD = 3  #: marker: the UDS download starts here
    DONE = 4  #: marker: the counted part ends


@dataclass(frozen=True)
class Event:
    kind: Kind
    now_us: int
    can_id: int = 0
    data: bytes = b""


def isotp_frames(payload: bytes) -> list[bytes]:
    """A tester's ISO-TP frames of one request (normal addressing, padded to 8): SF, or FF + CFs (the ECU's
    flow control asks for BS 0 and STmin 0, so the CFs follow without waiting)."""
    pad = bytes([ISOTP_PADDING])
    if len(payload) <= 7:
        return [(bytes([len(payload)]) + payload).ljust(8, pad)]
    frames = [bytes([0x10 | (len(payload) >> 8), len(payload) & 0xFF]) + payload[:6]]
    rest, sn = payload[6:], 1
    while rest:
        frames.append((bytes([0x20 | (sn & 0xF)]) + rest[:7]).ljust(8, pad))
        rest, sn = rest[7:], sn + 1
    return frames


def download_requests(image: bytes) -> list[bytes]:
    """The tester's requests of one genome download (the seed is the provisioned DRBG's first)."""
    seed = DrbgSeedSource(DRBG_KEY, 0)().to_bytes(4, "big")
    reqs = [bytes.fromhex("1002"), bytes.fromhex("2701"), b"\x27\x02" + key_for_seed(seed)]
    reqs.append(b"\x34\x00\x44" + UDS_DOWNLOAD_ADDRESS.to_bytes(4, "big") + len(image).to_bytes(4, "big"))
    for i, off in enumerate(range(0, len(image), MAX_BLOCK_LENGTH - 2)):
        reqs.append(bytes([0x36, (i + 1) & 0xFF]) + image[off : off + MAX_BLOCK_LENGTH - 2])
    reqs += [b"\x37", bytes.fromhex("3101FF01")]
    return reqs


def sensor_words(cycle: int) -> SensorWords:
    """Deterministic, varied sensor readings of cycle ``cycle``."""
    rng = np.random.default_rng(cycle)
    ground = tuple(int(v) for v in rng.integers(0, ADC_MAX + 1, N_GROUND))
    lateral = tuple(int(v) for v in rng.integers(0, 2, N_LATERAL))
    return SensorWords(ground, lateral, int(rng.integers(0, ADC_MAX + 1)), int(rng.integers(0, ADC_MAX + 1)))


def script_genome(genome_seed: int = 7) -> bytes:
    """The image of the random genome the script downloads."""
    return genome.pack(genome.quantize(genome.random_genes(np.random.default_rng(genome_seed))))


def make_script(cycles: int, genome_seed: int = 7) -> list[Event]:
    """The download of a random genome (``genome_seed``), then ``cycles`` control cycles on it."""
    image = script_genome(genome_seed)
    request_id = diag_ids()[0]
    t = 1_000
    events = [Event(Kind.TIMER, t), Event(Kind.DOWNLOAD, t)]
    for req in download_requests(image):
        t += REQUEST_GAP_US
        for k, frame in enumerate(isotp_frames(req)):
            events.append(Event(Kind.FRAME, t + k * FRAME_GAP_US, request_id, frame))
        events.append(Event(Kind.TIMER, t + len(isotp_frames(req)) * FRAME_GAP_US))
    events.append(Event(Kind.DONE, t))
    sender = E2ESender()
    for cycle in range(1, cycles + 1):
        t += CYCLE_US
        events += [Event(Kind.CYCLE, t), Event(Kind.TIMER, t)]
        for msg in encode_sensor_frames(cycle, sensor_words(cycle), sender):
            events.append(Event(Kind.FRAME, t + 500, msg.arbitration_id, bytes(msg.data)))
        events.append(Event(Kind.DONE, t))
    return events


def render_script_header(events: list[Event]) -> str:
    """The script as ``rfw_figures_script.h`` (generated into the build directory, never committed)."""
    rows = []
    for e in events:
        data = ", ".join(f"0x{b:02x}u" for b in e.data.ljust(8, b"\0"))
        rows.append(f"    {{{int(e.kind)}u, {len(e.data)}u, 0x{e.can_id:08x}u, {e.now_us}u, {{{data}}}}},")
    return (
        "/* rfw_figures_script.h -- generated by firmware/figures_script.py: the figures image's inputs */\n"
        f"#define RFW_FIG_EVENTS {len(events)}u\n"
        "static const fig_event_t fig_script[RFW_FIG_EVENTS] = {\n" + "\n".join(rows) + "\n};\n"
    )


def request_count(events: list[Event]) -> int:
    """The tester's requests in ``events``: the single and first frames on the diagnostic request id."""
    request_id = diag_ids()[0]
    return sum(1 for e in events if e.kind == Kind.FRAME and e.can_id == request_id and e.data[0] >> 4 in (0, 1))


def host_uds_flash() -> bytes:
    """The UDS server's flash bytes the image boots with: the DRBG key, counter 0, no attempts, no lock-out."""
    from firmware.host_uds import FLASH_UDS_BYTES

    return DRBG_KEY.ljust(FLASH_UDS_BYTES, b"\0")


def run_on_host(events: list[Event]) -> list[tuple[int, bytes]]:
    """Every frame the host build of the ECU (core + UDS server, booted as the image boots) sends for
    ``events``, in order: (CAN id with flag bits, data)."""
    from firmware import host_uds

    bench = host_uds.CUdsBench(None, config=host_uds.default_config(), uds_flash=host_uds_flash(), now_us=0)
    out: list[tuple[int, bytes]] = []
    for e in events:
        if e.kind == Kind.FRAME:
            out += [(f.can_id, f.data) for f in bench.on_frame(e.can_id, e.data, e.now_us)]
        elif e.kind == Kind.TIMER:
            out += [(f.can_id, f.data) for f in bench.on_timer(e.now_us)[1]]
    return out


def motor_words(frames: list[tuple[int, bytes]]) -> list[tuple[int, int, int]]:
    """(cycle, speed word, steer word) of every MOTOR_CMD among ``frames``."""
    c = codec(MOTOR_FRAME)
    out = []
    for can_id, data in frames:
        if can_id == c.frame_id:
            _, _, cycle, speed, steer = c.unpack(data)
            out.append((int(cycle), int(speed), int(steer)))
    return out


def run_cycles_on_host_core(events: list[Event], genome_seed: int = 7) -> list[tuple[int, bytes]]:
    """The frames the host build of the ECU core alone (:class:`firmware.host_ecu.CEcu`, no UDS server) sends
    for the control cycles of ``events``, booted from a flash already holding the downloaded genome (as the
    ECU is after the download's activation: READY, E2E afresh)."""
    from firmware.host_ecu import CEcu

    ecu = CEcu(script_genome(genome_seed))
    first_cycle = next(i for i, e in enumerate(events) if e.kind == Kind.CYCLE)
    out: list[tuple[int, bytes]] = []
    for e in events[first_cycle:]:
        if e.kind == Kind.FRAME:
            out += [(f.can_id, f.data) for f in ecu.on_frame(e.can_id, e.data, e.now_us)]
        elif e.kind == Kind.TIMER:
            out += [(f.can_id, f.data) for f in ecu.on_timer(e.now_us)[1]]
    return out
