"""The Python reference and the random event sequences of ``tests/test_firmware_c_ecu.py`` (C ECU == Python ECU).

:class:`Sequence` builds one random event sequence (sensor sets from a plant-side ``E2ESender`` and their
disturbances, timer passes, gaps, resets, downloads, foreign frames); :func:`run_python` runs it through the
Python ECU in an ``EcuNode`` on a python-can virtual bus, :func:`run_c` runs many in one C loop, and
:func:`check_sequences` says they agree event for event.
"""

from __future__ import annotations

import random

import can
import numpy as np

from bus import dbc
from bus.e2e import E2ESender
from bus.messages import encode_sensor_frames
from firmware_model import genome
from firmware_model.ecu import Ecu, FaultCounters, Flash
from firmware_model.perceptron import SensorWords
from firmware_model.spec import CYCLE_PERIOD_S, N_GROUND, N_LATERAL, WATCHDOG_CYCLES
from firmware_model.uds_server import _VERIFY_CODE
from hil.ecu_node import FAULTS_PERIOD_S, STATUS_PERIOD_S, EcuNode

US = 1_000_000
MASK32 = 0xFFFFFFFF
FRAME, TIMER, RESET, STAGE, CLEAR, ACTIVATE = range(6)
EFF, RTR, ERR = 0x80000000, 0x40000000, 0x20000000
SENSOR_IDS = [dbc.frame_id(n) for n in dbc.SENSOR_FRAMES]
OTHER_IDS = [
    *(dbc.frame_id(n) for n in (dbc.MOTOR_FRAME, *dbc.STATUS_FRAMES)),
    *dbc.diag_ids(),
    dbc.diag_functional_id(),
    0x000,
    0x123,
    0x7FF,
]
NODE_STATS = (
    "frames",
    "sets",
    "commands",
    "ignored",
    "heartbeats",
    "safe_stop_answers",
    "trip_announcements",
    "foreign_frames",
)
FAULT_FIELDS = tuple(FaultCounters().as_dict())


#: valid genome images to download and boot from (drawn from a pool: packing one per sequence costs)
IMAGE_POOL = [genome.pack(genome.quantize(g)) for g in genome.random_genes(np.random.default_rng(22), 64)]


def pool_image(rng: random.Random) -> bytes:
    return rng.choice(IMAGE_POOL)


def corrupt(rng: random.Random, image: bytes) -> bytes:
    b = bytearray(image)
    k = rng.randrange(len(b))
    b[k] ^= 1 << rng.randrange(8)
    if rng.random() < 0.3:
        b = b[: rng.randrange(len(b))]
    return bytes(b)


def words(rng: random.Random) -> SensorWords:
    bits = rng.getrandbits(12 * N_GROUND + 2 * N_GROUND + N_LATERAL + 24)
    ground = []
    for i in range(N_GROUND):  # a quarter each of 0 (no return) and full scale, the rest random counts
        pick = (bits >> (12 * N_GROUND + 2 * i)) & 3
        ground.append(0 if pick == 0 else 4095 if pick == 1 else (bits >> (12 * i)) & 0xFFF)
    top = bits >> (14 * N_GROUND)
    return SensorWords(
        ground=tuple(ground),
        lateral=tuple((top >> i) & 1 for i in range(N_LATERAL)),
        speed=(top >> N_LATERAL) & 0xFFF,
        wheel=(top >> (N_LATERAL + 12)) & 0xFFF,
    )


class Sequence:
    """One random event sequence; ``t`` is the unbounded clock (the C ECU gets it mod 2**32)."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.events: list[tuple[int, int, bytes, int, int]] = []
        r = rng.random()
        self.flash = pool_image(rng) if r < 0.45 else None if r < 0.8 else corrupt(rng, pool_image(rng))
        self.t = rng.choice(
            (0, rng.randrange(10 * US), (1 << 31) - rng.randrange(2 * US), MASK32 - rng.randrange(2 * US))
        )
        if rng.random() < 0.75:
            self.periods = (round(CYCLE_PERIOD_S * US), round(STATUS_PERIOD_S * US), round(FAULTS_PERIOD_S * US))
            self.watchdog = WATCHDOG_CYCLES
        else:
            self.periods = (rng.randrange(1000, 200_000), rng.randrange(1000, 300_000), rng.randrange(1000, US))
            self.watchdog = rng.randrange(1, 6)
        self.sender = E2ESender()
        self.cycle = rng.randrange(65536)
        self.held: list[list] = []  #: [frames to go, id, data]: frames delivered late, after other sets' frames

    def add(self, kind: int, can_id: int = 0, data: bytes = b"", arg: int = 0) -> None:
        self.events.append((kind, can_id, bytes(data), arg, self.t))

    def advance(self, us: int) -> None:
        self.t += us

    def sensor_cycle(self) -> None:
        rng = self.rng
        r = rng.random()
        step = 1 if r < 0.8 else 0 if r < 0.85 else rng.randrange(2, 8) if r < 0.93 else -rng.randrange(1, 40)
        if rng.random() < 0.02:  # far jumps, half the counter range either way (stale or ahead)
            step = rng.choice((32767, 32768, 32769, 65535, rng.randrange(65536)))
        self.cycle = (self.cycle + step) % 65536
        frames = encode_sensor_frames(self.cycle, words(rng), self.sender)
        if rng.random() < 0.05:
            rng.shuffle(frames)
        for msg in frames:
            data, can_id = bytearray(msg.data), msg.arbitration_id
            x = rng.random()
            if x < 0.03:
                continue  # lost
            if x < 0.05:
                data[rng.randrange(8)] ^= 1 << rng.randrange(8)  # corrupt
            elif x < 0.06:
                data = data[: rng.randrange(8)]  # wrong length (short; classic CAN has no longer frames)
            elif x < 0.065:
                can_id |= rng.choice((EFF, RTR, ERR))
            elif x < 0.07:
                data[1] |= 0x0F  # invalid alive counter (15), with a good CRC half the time
                if rng.random() < 0.5:
                    data = self.sender.protect(dbc.SENSOR_FRAMES[SENSOR_IDS.index(can_id)], bytes(data))
            if rng.random() < 0.03:  # late: after 1..40 more sensor frames (around the assembly window)
                self.held.append([rng.randrange(1, 41), can_id, bytes(data)])
            else:
                self._send_sensor(can_id, bytes(data))
            if rng.random() < 0.03:
                self._send_sensor(can_id, bytes(data))  # repeated
            self.advance(rng.choice((0, rng.randrange(3000))))
        self.advance(max(0, self.periods[0] + rng.randrange(-self.periods[0] // 4, self.periods[0] // 4 + 1)))

    def _send_sensor(self, can_id: int, data: bytes) -> None:
        self.add(FRAME, can_id, data)
        for h in self.held:
            h[0] -= 1
        for h in [h for h in self.held if h[0] <= 0]:
            self.held.remove(h)
            fresh = h[1] in SENSOR_IDS and len(h[2]) == 8 and self.rng.random() < 0.7
            self.add(FRAME, h[1], self.reprotect(h[1], h[2]) if fresh else h[2])

    def reprotect(self, can_id: int, data: bytes) -> bytes:
        """``data`` with the sender's next alive counter and its CRC: a late frame that passes E2E (as from a
        gateway that buffered it), so its set's frames arrive spread around the assembly window."""
        name = dbc.SENSOR_FRAMES[SENSOR_IDS.index(can_id)]
        d = bytearray(data)
        d[1] = (d[1] & 0xF0) | self.sender.next_counter(name)
        return bytes(self.sender.protect(name, bytes(d)))

    def download(self) -> None:
        rng = self.rng
        r = rng.random()
        image = pool_image(rng) if r < 0.6 else corrupt(rng, pool_image(rng))
        end = len(image) if rng.random() < 0.85 else rng.randrange(len(image) + 1)
        offset = 0
        while offset < end:
            n = rng.randrange(1, 9)
            at = offset if rng.random() < 0.97 else offset + rng.randrange(1, 10)  # a gap: refused
            self.add(STAGE, 0, image[at : at + n][: max(0, min(n, end - at))], at)
            offset += n
        if rng.random() < 0.9:
            self.add(ACTIVATE)

    def build(self, n_steps: int) -> Sequence:
        rng = self.rng
        for _ in range(n_steps):
            a = rng.random()
            if a < 0.55:
                self.sensor_cycle()
            elif a < 0.75:
                self.add(TIMER)
            elif a < 0.82:
                self.advance(rng.randrange(7 * self.periods[0]))
            elif a < 0.85:
                for _ in range(rng.randrange(1, 4)):
                    self.sender.next_counter(rng.choice(dbc.SENSOR_FRAMES))  # alive counters jump
            elif a < 0.87:
                self.add(RESET)
            elif a < 0.91:
                self.download()
            elif a < 0.92:
                self.add(CLEAR)
            else:
                can_id = rng.choice(OTHER_IDS + SENSOR_IDS[:1]) | (EFF if rng.random() < 0.1 else 0)
                self.add(FRAME, can_id, bytes(rng.getrandbits(8) for _ in range(rng.randrange(9))))
        return self


def run_python(seq: Sequence, buses) -> tuple[list, list, dict]:
    """The reference: per-event (result, state, last cycle, faults) and the frames (event, id, data) sent."""
    node_bus, tap = buses
    clock = [seq.t]
    ecu = Ecu(Flash(seq.flash), watchdog_cycles=seq.watchdog)
    cyc, status, faults = seq.periods
    node = EcuNode(
        node_bus,
        ecu,
        clock=lambda: clock[0],
        cycle_period_s=cyc,
        status_period_s=status,
        faults_period_s=faults,
    )
    assert node.server is not None
    per_event, frames = [], []
    stats, sent = node.stats, 0
    for e, (kind, can_id, data, arg, t) in enumerate(seq.events):
        clock[0] = t
        result = 0
        if kind == FRAME:
            msg = can.Message(
                arbitration_id=can_id & 0x1FFFFFFF,
                is_extended_id=bool(can_id & EFF),
                is_remote_frame=bool(can_id & RTR),
                is_error_frame=bool(can_id & ERR),
                data=data,
                check=False,
            )
            node.on_frame(msg)
        elif kind == TIMER:
            result = node.timer_step(t) & MASK32
        elif kind == RESET:
            node.ecu.reset()
        elif kind == STAGE:
            try:
                node.ecu.stage(data, arg)
            except ValueError:
                result = -1
        elif kind == CLEAR:
            node.ecu.clear_staged()
        elif kind == ACTIVATE:
            try:
                node.ecu.activate_staged()
                node.server.counters.activations += 1  # what the UDS server does on a good activation
            except genome.GenomeError as exc:
                result = next((c for cls, c in _VERIFY_CODE.items() if isinstance(exc, cls)), 6)
        r = node.ecu.ram
        per_event.append((result, int(r.state), r.last_cycle, bytes(vars(r.faults).values())))
        sends = stats["commands"] + stats["heartbeats"] + stats["trip_announcements"]
        if sends != sent:  # the node sent something (a frame sent otherwise shows up at a later event: a failure)
            sent = sends
            while (m := tap.recv(timeout=0)) is not None:
                frames.append((e, m.arbitration_id | (EFF if m.is_extended_id else 0), bytes(m.data)))
    assert stats["listener_errors"] == 0 and stats["send_errors"] == 0
    assert tap.recv(timeout=0) is None
    return per_event, frames, {k: node.stats[k] for k in NODE_STATS}


def run_c(seqs: list[Sequence], cecu_cls) -> tuple[list, list, dict]:
    """All ``seqs`` in one C loop (an INIT event before each, a SNAPSHOT after each): per event its outcome,
    the frames, where each sequence starts and each sequence's node counters."""
    from firmware.host_ecu import NO_IMAGE, EcuConfig, EventKind, Events

    ecu = cecu_cls(None)
    ev, images, configs, starts = Events(), [], [], []
    for seq in seqs:
        starts.append(len(ev))
        image = NO_IMAGE  # a flash image of a wrong length never boots: as an erased flash
        if seq.flash is not None and len(seq.flash) == genome.IMAGE_SIZE:
            image = len(images)
            images.append(seq.flash)
        configs.append(EcuConfig(*seq.periods, seq.watchdog))
        ev.add(EventKind.INIT, seq.t, len(configs) - 1, b"", image)
        for kind, can_id, data, arg, t in seq.events:
            ev.add(kind, t, can_id, data, arg)
        ev.add(EventKind.SNAPSHOT, seq.t, 0, b"", len(starts) - 1)
    out = ecu.run(ev, images, configs)
    results = out.result.view(np.uint32).tolist()
    kinds = ev.kind
    state, last, faults = out.state.tolist(), out.last_cycle.tolist(), [bytes(f) for f in out.faults]
    per_event = [
        (results[e] if kinds[e] == TIMER else int(out.result[e]), state[e], last[e], faults[e]) for e in range(len(ev))
    ]
    assert all(snap["out_overflows"] == 0 for snap in out.snapshots)
    return per_event, out.frames, starts, [{k: snap[k] for k in NODE_STATS} for snap in out.snapshots]


def check_chunk(seeds: range, buses, cecu_cls) -> dict[str, int]:
    seqs = []
    for seed in seeds:
        rng = random.Random(seed)
        seqs.append(Sequence(rng).build(rng.choice(SEQUENCE_STEPS) or rng.randrange(8, 30)))
    return check_sequences(seeds, seqs, buses, cecu_cls)


def check_sequences(seeds: range, seqs: list[Sequence], buses, cecu_cls) -> dict[str, int]:
    c_events, c_frames, starts, c_stats = run_c(seqs, cecu_cls)
    by_seq: list[list] = [[] for _ in seqs]
    k = 0
    for f in c_frames:
        while k + 1 < len(starts) and f.event >= starts[k + 1]:
            k += 1
        by_seq[k].append((f.event - starts[k] - 1, f.can_id, f.data))
    totals = {"sequences": len(seqs), "events": 0, "frames": 0, "trips": 0, "commands": 0}
    for k, (seed, seq) in enumerate(zip(seeds, seqs, strict=True)):
        py_events, py_frames, py_stats = run_python(seq, buses)
        mine = c_events[starts[k] + 1 : starts[k] + 1 + len(seq.events)]
        for e, (p, c) in enumerate(zip(py_events, mine, strict=True)):
            assert p == c, f"seed {seed}: event {e} {seq.events[e][:3]}: python {p} != C {c}"
        assert py_frames == by_seq[k], f"seed {seed}: frames differ"
        assert py_stats == c_stats[k], f"seed {seed}: node counters differ"
        totals["events"] += len(seq.events)
        totals["frames"] += len(py_frames)
        totals["trips"] += py_stats["trip_announcements"]
        totals["commands"] += py_stats["commands"]
    return totals


#: steps of a sequence (0: 8..29): mostly short ones, some long enough for trips, resets and downloads in a row
SEQUENCE_STEPS = (1, 1, 1, 1, 2, 2, 2, 3, 4, 0)
