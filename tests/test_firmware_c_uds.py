"""The C UDS server (firmware/c/rfw_uds.c) against firmware_model.uds_server.UdsServer + firmware_model.ecu.Ecu.

Same requests at the same times -> every answer and NRC equal, and the same server and ECU state after each:
over the Python server's own hypothesis fuzz corpus (tests/uds_corpus.py, as tests/test_uds_fuzz.py uses it)
and over random request sequences that walk sessions, SecurityAccess (right and wrong keys, the lock-out and
its delay to the microsecond), the whole genome download (RequestDownload / TransferData / RequestTransferExit
/ RoutineControl, good and bad images), ECUReset, ReadDataByIdentifier of every DID, TesterPresent, functional
requests, unknown services, S3 and the transfer-abandon timeout, with the rover running (sensor frames through
the C ECU core, Ecu.step in Python). Time is microseconds on both sides (the Python server takes any unit), so
boundaries compare exactly.
"""

from __future__ import annotations

import random
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import GOOD, NEW
from uds_corpus import steps as fuzz_steps

from bus.e2e import E2ESender
from bus.messages import encode_sensor_frames
from firmware import uds_header
from firmware.build import (
    ARM_NM,
    arm_size,
    arm_toolchain_missing,
    build_arm_objects,
    build_host_library,
    host_compiler,
)
from firmware_model import genome
from firmware_model.ecu import Ecu, Flash
from firmware_model.perceptron import SensorWords
from firmware_model.spec import UDS_DOWNLOAD_ADDRESS
from firmware_model.uds_dids import DIDS
from firmware_model.uds_security import DrbgSeedSource, XorShift32, key_for_seed, parse_seed_source, siphash24
from firmware_model.uds_server import MAX_BLOCK_LENGTH, UdsServer

pytestmark = pytest.mark.skipif(host_compiler() is None, reason="no host C compiler (cc/gcc or $CC) on PATH")

US = 1_000_000
UDS_OBJECTS = ("rfw_uds.o", "rfw_isotp.o", "rfw_security.o")
DRBG_KEY = bytes.fromhex("00112233445566778899aabbccddeeff")


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    from firmware.host_uds import load_library

    return load_library(build_host_library(tmp_path_factory.mktemp("cbuild")))


class Pair:
    """The Python server and the C one, driven with the same requests and times; every answer compared."""

    def __init__(self, lib, image: bytes | None = GOOD, seeds: str = "xorshift", state: int = 3) -> None:
        from firmware import host_uds

        cfg = host_uds.default_config(host_uds.SeedKind.XORSHIFT if seeds == "xorshift" else host_uds.SeedKind.DRBG)
        cfg.xorshift_state = state
        flash = None
        if seeds == "xorshift":
            source = XorShift32(state)
        else:
            source = DrbgSeedSource(DRBG_KEY, 0)
            flash = DRBG_KEY + bytes(16)
        self.source = source
        self.py = UdsServer(
            Ecu(Flash(active_image=image)),
            seed_source=source,
            s3_timeout=float(cfg.s3_us),
            security_delay=float(cfg.security_delay_us),
            transfer_timeout=float(cfg.transfer_timeout_us),
            max_attempts=cfg.max_attempts,
            now=0.0,
        )
        self.c = host_uds.CUdsBench(image, config=cfg, uds_flash=flash, lib=lib)
        self.cfg = cfg
        self.t = 0
        self.sender = E2ESender()
        self.cycle = 0
        self.log: list[str] = []

    def req(self, payload: bytes | str, dt: int = 1000, functional: bool = False) -> bytes | None:
        data = bytes.fromhex(payload) if isinstance(payload, str) else bytes(payload)
        self.t += dt
        if functional:
            want, got = self.py.handle_functional(data, float(self.t)), self.c.handle_functional(data, self.t)
        else:
            want, got = self.py.handle(data, float(self.t)), self.c.handle(data, self.t)
        self.log.append(f"t={self.t} {'F' if functional else 'P'} {data.hex()} -> {want and want.hex()}")
        assert got == want, "\n".join(self.log[-30:]) + f"\nC answered {got and got.hex()}"
        self.check_state()
        return want

    def poll(self, dt: int) -> None:
        self.t += dt
        self.py.poll(float(self.t))
        self.c.poll_server(self.t)
        self.log.append(f"t={self.t} poll")
        self.check_state()

    def step(self, dcycle: int = 1, dt: int = 1000) -> None:
        """One sensor set: Ecu.step in Python, its four E2E frames through the C ECU core."""
        self.t += dt
        self.cycle = (self.cycle + dcycle) % 65536
        words = SensorWords(tuple(range(100, 112)), (0, 1, 0, 0, 1, 0), 2000, 2048)
        self.py.ecu.step(self.cycle, words)
        for msg in encode_sensor_frames(self.cycle, words, self.sender):
            self.c.on_frame(msg.arbitration_id, bytes(msg.data), self.t)
        self.log.append(f"t={self.t} step cycle {self.cycle}")
        self.check_state()

    def check_state(self) -> None:
        c, py, ecu = self.c.state(), self.py, self.py.ecu
        dl = py.download
        want = {
            "session": py.session,
            "verify_result": py.verify_result,
            "unlocked": int(py.security.unlocked),
            "download_active": int(dl is not None),
            "download_received": dl.received if dl is not None else c["download_received"],
            "requests": py.counters.requests,
            "negative": py.counters.negative,
            "s3_timeouts": py.counters.s3_timeouts,
            "downloads_abandoned": py.counters.downloads_abandoned,
            "activations": py.counters.activations,
            "resets": py.counters.resets,
            "session_changes": py.counters.session_changes,
            "ecu_state": int(ecu.state),
            "active_crc": ecu.active_crc or 0,
            "faults": ecu.faults.as_bytes(),
        }
        got = {k: c[k] for k in want}
        assert got == want, "\n".join(self.log[-30:])

    # --- request builders -------------------------------------------------------------------------------
    def unlock(self) -> None:
        self.req("1002")
        seed = self.req("2701")
        assert seed is not None and seed[0] == 0x67
        assert self.req(b"\x27\x02" + key_for_seed(seed[2:])) == b"\x67\x02"

    def download(self, image: bytes) -> bytes | None:
        self.req(b"\x34\x00\x44" + UDS_DOWNLOAD_ADDRESS.to_bytes(4, "big") + len(image).to_bytes(4, "big"))
        for i, off in enumerate(range(0, len(image), MAX_BLOCK_LENGTH - 2)):
            self.req(bytes([0x36, (i + 1) & 0xFF]) + image[off : off + MAX_BLOCK_LENGTH - 2])
        self.req("37")
        return self.req("3101FF01")


def test_generated_uds_header_is_current():
    assert uds_header.HEADER_PATH.read_text() == uds_header.render_header(), (
        "firmware/c/rfw_uds_spec.h is stale: run `rover firmware export-uds`"
    )


@pytest.mark.skipif(arm_toolchain_missing() is not None, reason=str(arm_toolchain_missing()))
@pytest.mark.parametrize("opt", ["-Os", "-O2"])
def test_cortex_m4_uds_objects_build_warning_free_with_no_globals(opt, tmp_path):
    objs = [o for o in build_arm_objects(opt, out_dir=tmp_path) if o.name in UDS_OBJECTS]  # -Werror: no warning
    assert sorted(o.name for o in objs) == sorted(UDS_OBJECTS)
    size = arm_size(objs)
    assert size["data"] == 0 and size["bss"] == 0, size  # all state in the caller's rfw_uds_t
    assert size["text"] < 8 * 1024, size
    run = subprocess.run([ARM_NM, "-u", *map(str, objs)], capture_output=True, text=True, check=True)
    undefined = {ln.split()[-1] for ln in run.stdout.splitlines() if ln.strip() and not ln.endswith(":")}
    run = subprocess.run([ARM_NM, "--defined-only", *map(str, objs)], capture_output=True, text=True, check=True)
    undefined -= {ln.split()[-1] for ln in run.stdout.splitlines() if len(ln.split()) == 3}
    ecu_api = {"rfw_ecu_state", "rfw_ecu_stage", "rfw_ecu_clear_staged", "rfw_ecu_activate_staged", "rfw_ecu_reset"}
    ecu_api |= {"rfw_ecu_active_crc", "rfw_ecu_send", "rfw_ecu_out_room"}
    assert undefined <= {"memcpy", "memset", *ecu_api}, undefined  # no soft-float, no 64-bit helpers, no heap


def test_siphash_matches_the_reference_vectors(lib):
    from firmware.host_uds import siphash24 as c_siphash24

    key = bytes(range(16))
    # SipHash-2-4 reference vectors (Aumasson & Bernstein, vectors.h): messages 00 01 .. (n-1)
    vectors = {0: 0x726FDB47DD0E0E31, 8: 0x93F5F5799A932462, 15: 0xA129CA6149BE45E5}
    for n, want in vectors.items():
        assert siphash24(key, bytes(range(n))) == want
        assert c_siphash24(key, bytes(range(n)), lib) == want
    rng = random.Random(7)
    for _ in range(200):
        k, m = rng.randbytes(16), rng.randbytes(rng.randrange(0, 40))
        assert c_siphash24(k, m, lib) == siphash24(k, m)


def test_drbg_seeds_equal_and_the_counter_persists(lib):
    pair = Pair(lib, seeds="drbg")
    pair.req("1003")
    seeds = [pair.req("2701") for _ in range(20)]  # locked: every requestSeed draws a fresh seed
    assert len({s for s in seeds if s}) == 20
    flash = pair.c.uds_flash()
    assert flash[:16] == DRBG_KEY and int.from_bytes(flash[16:20], "little") == 20 == pair.source.counter
    assert pair.c.state()["flash_dirty"] == 1
    # a restart from that flash goes on with seed 20, never replays one
    pair2 = Pair(lib, seeds="drbg")
    pair2.source.counter = 20
    from firmware.host_uds import CUdsBench

    pair2.c = CUdsBench(GOOD, config=pair2.cfg, uds_flash=flash, lib=lib)
    pair2.req("1003")
    assert pair2.req("2701") not in seeds


def test_drbg_seed_source_parses_and_refuses_bad_keys():
    source = parse_seed_source(f"drbg:{DRBG_KEY.hex()}:5")
    assert isinstance(source, DrbgSeedSource) and source.counter == 5
    assert source() == siphash24(DRBG_KEY, (5).to_bytes(4, "little")) & 0xFFFFFFFF and source.counter == 6
    for bad in ("drbg", "drbg:00", f"drbg:{DRBG_KEY.hex()}:x", f"drbg:{DRBG_KEY.hex()}:-1"):
        with pytest.raises(ValueError):
            parse_seed_source(bad)
    assert isinstance(parse_seed_source("xorshift:3"), XorShift32) and callable(parse_seed_source("secrets"))


def test_attempts_and_lockout_survive_a_restart_from_the_flash(lib):
    """The attempt counter and a running lock-out live in the flash bytes: a restart buys no fresh attempts
    (as UdsServer restored from SecurityAccess.persistent), and a lock-out restarts whole (never shorter)."""
    from firmware.host_uds import FLASH_ATTEMPTS, CUdsBench

    pair = Pair(lib, seeds="drbg")
    pair.req("1003")
    for _ in range(2):
        pair.req("2701")
        assert pair.req("270200000000") == b"\x7f\x27\x35"
    flash = pair.c.uds_flash()
    assert flash[FLASH_ATTEMPTS] == 2
    # power-on from that flash on both sides
    py2 = Pair(lib, seeds="drbg")
    py2.source.counter = pair.source.counter
    py2.py.security.restore(*pair.py.security.persistent(float(pair.t)), now=0.0)
    py2.c = CUdsBench(GOOD, config=pair.cfg, uds_flash=flash, lib=lib)
    py2.req("1003")
    py2.req("2701")
    assert py2.req("270200000000") == b"\x7f\x27\x36"  # the third wrong key in a row, across the restart
    locked = py2.c.uds_flash()
    # the C ECU restarted from that flash serves the whole delay again
    delay = pair.cfg.security_delay_us
    c = CUdsBench(GOOD, config=pair.cfg, uds_flash=locked, now_us=0, lib=lib)
    assert c.handle(b"\x10\x03", 1) is not None
    assert c.handle(b"\x27\x01", 2) == b"\x7f\x27\x37"
    assert c.handle(b"\x10\x03", delay - 2) is not None  # (S3 expired meanwhile)
    assert c.handle(b"\x27\x01", delay - 1) == b"\x7f\x27\x37"
    assert c.handle(b"\x27\x01", delay)[:2] == b"\x67\x01"  # exactly the delay after power-on
    assert c.uds_flash()[FLASH_ATTEMPTS] == pair.cfg.max_attempts - 1  # one more attempt, written back


def test_download_every_did_reset_and_lockout_equal(lib):
    pair = Pair(lib)
    for d in DIDS:
        pair.req(b"\x22" + d.did.to_bytes(2, "big"))
    pair.req(b"\x22" + b"".join(d.did.to_bytes(2, "big") for d in DIDS) + b"\xf1\x95")  # 8 DIDs
    pair.unlock()
    pair.req(b"\x34\x00\x44" + UDS_DOWNLOAD_ADDRESS.to_bytes(4, "big") + len(NEW).to_bytes(4, "big"))
    pair.req(b"\x36\x01" + NEW[:32])
    assert pair.req(b"\x36\x01" + bytes(32)) == b"\x76\x01"  # a repeated block: acknowledged, not written
    assert pair.req(b"\x36\x01" + bytes(40)) == b"\x76\x01"  # (its length is not even looked at)
    assert pair.req(b"\x36\x03" + NEW[32:64]) == b"\x7f\x36\x73"
    assert pair.download(NEW) == b"\x71\x01\xff\x01"
    bad = bytearray(NEW)
    bad[20] ^= 1  # CRC mismatch
    pair.download(bytes(bad))
    pair.req("22F1A3F1A0F1A4")
    pair.req("1181")
    pair.req("1003")
    for _ in range(3):  # three wrong keys: 0x35, 0x35, 0x36
        pair.req("2701")
        pair.req("270200000000")
    keep_alive = pair.cfg.s3_us - 1000
    for _ in range(pair.cfg.security_delay_us // keep_alive):  # TesterPresent keeps the session through the delay
        pair.req("3E00", dt=keep_alive)
    assert pair.req("2701", dt=pair.cfg.security_delay_us % keep_alive - 1) == b"\x7f\x27\x37"  # 1 us before
    assert pair.req("2701", dt=1)[:2] == b"\x67\x01"  # exactly at its end: a seed
    assert pair.req("270200000000") == b"\x7f\x27\x36"  # the one more attempt after the delay: locked again
    for _ in range(pair.cfg.security_delay_us // keep_alive + 1):
        pair.req("3E00", dt=keep_alive)
    pair.unlock()  # a right key clears the counter
    pair.req("3E00", dt=pair.cfg.s3_us)  # exactly S3 after the last request: still extended
    pair.req("22F186", dt=pair.cfg.s3_us + 1)  # S3 expired: default again


@settings(max_examples=400, deadline=None)
@given(start=st.sampled_from(["default", "unlocked", "downloading", "exited"]), seq=fuzz_steps)
def test_uds_fuzz_corpus_equal(lib, start, seq):
    pair = Pair(lib)
    if start != "default":
        pair.unlock()
    if start in ("downloading", "exited"):
        pair.req(b"\x34\x00\x44" + UDS_DOWNLOAD_ADDRESS.to_bytes(4, "big") + genome.IMAGE_SIZE.to_bytes(4, "big"))
        blocks = [NEW[off : off + MAX_BLOCK_LENGTH - 2] for off in range(0, len(NEW), MAX_BLOCK_LENGTH - 2)]
        for i, block in enumerate(blocks if start == "exited" else blocks[:2]):
            pair.req(bytes([0x36, i + 1]) + block)
        if start == "exited":
            pair.req("37")
    for request, dt in seq:
        pair.req(request, round(dt * US))
        pair.req(request, 0, functional=True)


def _random_request(rng: random.Random, pair: Pair, last_seed: list[bytes]) -> bytes:
    """One request of a random sequence; keys answer the last seed seen (or not)."""
    kind = rng.choices(
        ["session", "seed", "key", "download", "block", "exit", "routine", "reset", "did", "tester", "raw"],
        weights=[6, 5, 5, 3, 8, 2, 3, 1, 5, 3, 3],
    )[0]
    sub = rng.choice([0x00, 0x01, 0x02, 0x03, 0x04, 0x81, 0x82, 0x83])
    if kind == "session":
        return bytes([0x10, sub]) + (b"\x00" if rng.random() < 0.1 else b"")
    if kind == "seed":
        return bytes([0x27, rng.choice([0x01, 0x01, 0x81, 0x03])]) + (b"\x00" if rng.random() < 0.1 else b"")
    if kind == "key":
        key = key_for_seed(last_seed[0]) if last_seed and rng.random() < 0.7 else rng.randbytes(4)
        return bytes([0x27, 0x02]) + key[: rng.choice([4, 4, 4, 3])]
    if kind == "download":
        addr = UDS_DOWNLOAD_ADDRESS if rng.random() < 0.85 else rng.randrange(1 << 32)
        size = genome.IMAGE_SIZE if rng.random() < 0.85 else rng.randrange(200)
        alfid = 0x44 if rng.random() < 0.9 else rng.randrange(256)
        dfi = 0 if rng.random() < 0.9 else rng.randrange(256)
        return bytes([0x34, dfi, alfid]) + addr.to_bytes(4, "big") + size.to_bytes(4, "big")
    if kind == "block":
        dl = pair.py.download
        roll = rng.random()
        counter = rng.randrange(256)
        if dl is not None and roll < 0.8:
            counter = dl.next_counter if roll < 0.7 else dl.last_counter  # in sequence, or a repeated block
        image = NEW if rng.random() < 0.8 else bytes(rng.randrange(256) for _ in range(genome.IMAGE_SIZE))
        off = dl.received if dl is not None else 0
        n = rng.choice([MAX_BLOCK_LENGTH - 2, MAX_BLOCK_LENGTH - 2, 5, 0, MAX_BLOCK_LENGTH - 1])
        return bytes([0x36, counter]) + (image + bytes(40))[off : off + n]
    if kind == "exit":
        return b"\x37" if rng.random() < 0.9 else b"\x37\x00"
    if kind == "routine":
        return bytes([0x31, rng.choice([0x01, 0x01, 0x02, 0x03, 0x81, 0x05])]) + rng.choice(
            [b"\xff\x01", b"\xff\x01", b"\xff\x02", b"\xff", b"\xff\x01\x00"]
        )
    if kind == "reset":
        return bytes([0x11, rng.choice([0x01, 0x81, 0x02, 0x03])])
    if kind == "did":
        ids = [d.did for d in DIDS] + [0xF190, 0x0000, 0xFFFF]
        out = b"".join(rng.choice(ids).to_bytes(2, "big") for _ in range(rng.randrange(0, 10)))
        return b"\x22" + out + (b"\x01" if rng.random() < 0.1 else b"")
    if kind == "tester":
        return bytes([0x3E, rng.choice([0x00, 0x00, 0x80, 0x01])])
    return bytes([rng.randrange(256)]) + rng.randbytes(rng.randrange(0, 6))


def _random_gap(rng: random.Random, cfg) -> int:
    edge = rng.choice([cfg.s3_us, cfg.transfer_timeout_us, cfg.security_delay_us])
    return rng.choices(
        [rng.randrange(0, 2000), rng.randrange(0, 300_000), edge + rng.choice([-1, 0, 1]), rng.randrange(0, 12 * US)],
        weights=[70, 20, 6, 4],
    )[0]


@pytest.mark.parametrize("seeds", ["xorshift", "drbg"])
def test_random_request_sequences_equal(lib, seeds):
    rng = random.Random(22 if seeds == "xorshift" else 23)
    for _ in range(150):
        pair = Pair(lib, seeds=seeds, state=rng.randrange(1, 1 << 32), image=GOOD if rng.random() < 0.9 else None)
        last_seed: list[bytes] = []
        if rng.random() < 0.5:
            pair.unlock()
        for _ in range(rng.randrange(20, 120)):
            roll = rng.random()
            if roll < 0.08:
                pair.step(rng.choice([1, 1, 1, 2, 5, 0]), _random_gap(rng, pair.cfg))
                continue
            if roll < 0.12:
                pair.poll(_random_gap(rng, pair.cfg))
                continue
            request = _random_request(rng, pair, last_seed)
            answer = pair.req(request, _random_gap(rng, pair.cfg), functional=rng.random() < 0.1)
            if answer is not None and answer[:2] == b"\x67\x01":
                last_seed[:] = [answer[2:]]
