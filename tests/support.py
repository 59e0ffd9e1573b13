"""Shared test harnesses (plain helpers; fixtures live in ``conftest.py``): no test module imports another.

* Firmware: :func:`sigmoid_q26_to_q15_batch`, the LUT sigmoid over arrays (the reference the C batch
  entry point and the dense sweeps check against).
* UDS: the images and the explicit-clock tester :class:`UdsBench` of the server tests.
* Broker: :class:`Raw`, a raw-socket socketcand client for the protocol tests.
* Traces: :func:`record_in_process`, ``rover trace record`` on a ``virtual`` bus fed by a thread, stopped by SIGINT.
* Plant: the single-call forms of the ground rays and lateral cones, and motor-word inverses,
  that only tests need (the plant itself works on (2, N) rows).
"""

from __future__ import annotations

import itertools
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np

from bus.broker import Broker
from firmware_model import genome
from firmware_model.fixedpoint import shr_round_array
from firmware_model.perceptron import SensorWords
from firmware_model.sigmoid import FRAC_BITS, LUT_SIZE, LUT_STEP_BITS, SIGMOID_LUT_Q15, X_MAX_Q26, X_MIN_Q26
from firmware_model.spec import (
    ACC_FRAC_BITS,
    ADC_MAX,
    GENOME_FORMAT_VERSION,
    N_GENES,
    OUT_MAX,
    STEER_MAX_DEG,
    UDS_DOWNLOAD_ADDRESS,
    VMAX_M_S,
    WEIGHT_ONE,
)
from firmware_model.uds_security import key_for_seed
from firmware_model.uds_server import MAX_BLOCK_LENGTH, UdsServer
from plant.noise import trial_key
from plant.rover import N_GROUND_RAYS, N_LATERAL_SENSORS
from plant.sensors import ground_down, ground_march, lateral_bits_into
from plant.terrain import Terrain

# --- firmware --------------------------------------------------------------------------------
_LUT_Q15 = np.array(SIGMOID_LUT_Q15, dtype=np.int32)
_INDEX_SHIFT = ACC_FRAC_BITS - LUT_STEP_BITS  #: 22: Q26 -> table index
_FRAC_SHIFT = _INDEX_SHIFT - FRAC_BITS  #: 8: remainder Q22 -> Q14


def sigmoid_q26_to_q15_batch(x_q26: np.ndarray) -> np.ndarray:
    """Batch LUT sigmoid, bit-identical to ``firmware_model.sigmoid.sigmoid_q26_to_q15`` (int32 array out)."""
    x = np.clip(np.asarray(x_q26, dtype=np.int64), X_MIN_Q26, X_MAX_Q26)
    u = x - X_MIN_Q26
    i = np.minimum(u >> _INDEX_SHIFT, LUT_SIZE - 2)
    frac_q14 = (u - (i << _INDEX_SHIFT)) >> _FRAC_SHIFT  # == 1 << 14 only at x = +8 exactly
    lo = _LUT_Q15[i]
    y = lo + shr_round_array((_LUT_Q15[i + 1] - lo) * frac_q14, FRAC_BITS)
    return y.astype(np.int32)


WORDS = SensorWords((1500,) * 12, (0, 1, 0, 0, 1, 0), 3000, 2048)


def make_image(seed: int) -> bytes:
    return genome.pack(genome.quantize(genome.random_genes(np.random.default_rng(seed))))


GOOD = make_image(1)
NEW = make_image(2)


def reseal(body: bytes) -> bytes:
    """An image body (without CRC) with a correct CRC32 appended."""
    return body + struct.pack("<I", zlib.crc32(body))


def bad_images() -> dict[str, tuple[bytes, str]]:
    genes = list(struct.unpack_from(f"<{N_GENES}h", NEW, 8))
    out_of_range = list(genes)
    out_of_range[5] = WEIGHT_ONE + 1
    neg_threshold = list(genes)
    neg_threshold[-1] = -1
    header = struct.pack("<4sHH", b"RVG1", GENOME_FORMAT_VERSION, N_GENES)
    bad_crc = bytearray(NEW)
    bad_crc[20] ^= 0x01
    return {
        "bad_crc": (bytes(bad_crc), "crc"),
        "bad_magic": (reseal(b"XVG1" + NEW[4:-4]), "magic"),
        "bad_version": (reseal(struct.pack("<4sHH", b"RVG1", 2, N_GENES) + NEW[8:-4]), "version"),
        "bad_gene_count": (reseal(struct.pack("<4sHH", b"RVG1", 1, 42) + NEW[8:-4]), "version"),
        "gene_out_of_range": (reseal(header + struct.pack(f"<{N_GENES}h", *out_of_range)), "gene range"),
        "threshold_negative": (reseal(header + struct.pack(f"<{N_GENES}h", *neg_threshold)), "gene range"),
    }


class UdsBench:
    """Drives a server with an explicit clock."""

    def __init__(self, server: UdsServer) -> None:
        self.server = server
        self.t = 0.0

    def req(self, payload: bytes | str, dt: float = 0.01) -> bytes | None:
        self.t += dt
        data = bytes.fromhex(payload) if isinstance(payload, str) else payload
        return self.server.handle(data, self.t)

    def ok(self, payload: bytes | str, dt: float = 0.01) -> bytes:
        data = bytes.fromhex(payload) if isinstance(payload, str) else payload
        resp = self.req(data, dt)
        assert resp is not None and resp[0] == data[0] + 0x40, (data.hex(), resp and resp.hex())
        return resp

    def nrc(self, payload: bytes | str, dt: float = 0.01) -> int:
        data = bytes.fromhex(payload) if isinstance(payload, str) else payload
        resp = self.req(data, dt)
        assert resp is not None and len(resp) == 3 and resp[0] == 0x7F and resp[1] == data[0], resp
        return resp[2]

    def unlock(self) -> None:
        self.ok("1002")
        seed = self.ok("2701")[2:]
        self.ok(b"\x27\x02" + key_for_seed(seed))

    def request_download(self, size: int = genome.IMAGE_SIZE, address: int = UDS_DOWNLOAD_ADDRESS) -> bytes | None:
        return self.req(b"\x34\x00\x44" + address.to_bytes(4, "big") + size.to_bytes(4, "big"))

    def blocks(self, image: bytes, first: int = 1) -> Iterator[bytes]:
        block = MAX_BLOCK_LENGTH - 2
        for i, off in enumerate(range(0, len(image), block)):
            yield bytes([0x36, (first + i) & 0xFF]) + image[off : off + block]

    def transfer(self, image: bytes) -> None:
        for b in self.blocks(image):
            self.ok(b)

    def flash(self, image: bytes) -> bytes | None:
        """The whole sequence after unlock; returns the RoutineControl response."""
        assert self.request_download(len(image))[0] == 0x74
        self.transfer(image)
        self.ok("37")
        return self.req("3101FF01")


# --- plant -----------------------------------------------------------------------------------
def ground_trig(pitch: np.ndarray, roll: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The transcendentals of the ray march, as numpy passes: ``sin(pitch)`` (N,), ``tan`` and ``cos`` of the
    (N, 12) down angles."""
    n = pitch.shape[0]
    down = np.empty((n, N_GROUND_RAYS))
    ground_down(pitch, roll, np.arange(n), 0, n, down, np.empty(n))
    return np.sin(pitch), np.tan(down), np.cos(down, out=down)


def ground_ranges_xy(
    terrain: Terrain, xy: np.ndarray, cs: np.ndarray, z_body: np.ndarray, pitch: np.ndarray, roll: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Slant range (m) of the 12 ground rays of N rovers and whether each returned ((N, 12), (N, 12) bool),
    for positions ``xy`` = (x, y) and headings ``cs`` = (cos, sin) as (2, N) arrays: the plant's kernels
    (:mod:`plant.sensors`) in one call, as :meth:`plant.world.BatchPlant.sense` runs them."""
    n = xy.shape[1]
    pitch, roll = np.ascontiguousarray(pitch, dtype=np.float64), np.ascontiguousarray(roll, dtype=np.float64)
    sin_pitch, tan_down, cos_down = ground_trig(pitch, roll)
    slant = np.zeros((n, N_GROUND_RAYS))
    has_return = np.zeros((n, N_GROUND_RAYS), dtype=bool)
    ground_march(
        terrain.heights_flat,
        np.ascontiguousarray(xy, dtype=np.float64),
        np.ascontiguousarray(cs, dtype=np.float64),
        np.ascontiguousarray(z_body, dtype=np.float64),
        np.arange(n),
        0,
        n,
        sin_pitch,
        tan_down,
        cos_down,
        slant,
        has_return,
    )
    return slant, has_return


def lateral_bits_xy(terrain: Terrain, xy: np.ndarray, cs: np.ndarray) -> np.ndarray:
    """(N, 6) int32 lateral bits (1: a rock or wall in the cone) of rovers at (2, N) positions ``xy``, headings ``cs``
    (the plant's kernel in one call)."""
    n = xy.shape[1]
    out = np.zeros((n, N_LATERAL_SENSORS), dtype=np.int32)
    lateral_bits_into(
        terrain.obstacle_clearance.reshape(-1),
        np.ascontiguousarray(xy, dtype=np.float64),
        np.ascontiguousarray(cs, dtype=np.float64),
        np.arange(n),
        out,
    )
    return out


def ground_ranges(
    terrain: Terrain,
    x: np.ndarray,
    y: np.ndarray,
    cos_h: np.ndarray,
    sin_h: np.ndarray,
    z_body: np.ndarray,
    pitch: np.ndarray,
    roll: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Slant range (m) of the 12 ground rays of N rovers and whether each returned: ((N,12), (N,12) bool)."""
    return ground_ranges_xy(terrain, np.stack([x, y]), np.stack([cos_h, sin_h]), z_body, pitch, roll)


def lateral_bits(terrain: Terrain, x: np.ndarray, y: np.ndarray, cos_h: np.ndarray, sin_h: np.ndarray) -> np.ndarray:
    """(N, 6) int32 lateral bits of rovers at (x, y) heading (cos_h, sin_h)."""
    return lateral_bits_xy(terrain, np.stack([x, y]), np.stack([cos_h, sin_h]))


def speed_from_word(word: np.ndarray) -> np.ndarray:
    """Inverse of the speed word (``plant.sensors.proprio_words``; to the word's resolution, ~0.24 mm/s)."""
    return (np.asarray(word, dtype=np.float64) / (0.5 * ADC_MAX) - 1.0) * VMAX_M_S


def motor_word_for_steering(angle_deg: float) -> int:
    """The motor word whose steering command is nearest ``angle_deg``."""
    scale = 2.0 / (OUT_MAX + 1)
    return int(np.clip(np.floor((angle_deg / STEER_MAX_DEG + 1.0) / scale + 0.5), 0, OUT_MAX))


def trial_keys(terrain_name: str, seed: int, trials: np.ndarray) -> np.ndarray:
    """Keys of many trials (uint64 array)."""
    return np.array([trial_key(terrain_name, seed, int(t)) for t in np.asarray(trials).ravel()], dtype=np.uint64)


# --- waiting ---------------------------------------------------------------------------------
def wait_until(condition: Callable[[], object], timeout_s: float, what: str, poll_s: float = 0.01) -> None:
    """Wait for ``condition()`` to be true (polling), or fail naming ``what``: a deadline, never a bare sleep.
    The timeout is generous: a loaded box makes things slow, not wrong."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(poll_s)


def free_port() -> int:
    """A loopback TCP port that was free a moment ago (for a server the code under test starts itself)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def child_pids() -> set[int]:
    """Live child processes of this test process (from /proc)."""
    me, out = os.getpid(), set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == me and fields[0] != "Z":
                out.add(int(d))
    return out


# --- broker ----------------------------------------------------------------------------------
class Raw:
    """A hand-driven socketcand client speaking bytes over one TCP connection (no python-can)."""

    def __init__(self, broker: Broker | tuple[str, int], rcvbuf: int | None = None) -> None:
        self.sock = socket.socket()
        if rcvbuf:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(5)
        self.sock.connect(broker.address if isinstance(broker, Broker) else broker)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = b""

    def read_until(self, token: bytes, timeout: float = 5.0) -> bytes:
        deadline = time.monotonic() + timeout
        while token not in self.buf:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError(f"closed; got {self.buf!r}")
            self.buf += chunk
        i = self.buf.index(token) + len(token)
        out, self.buf = self.buf[:i], self.buf[i:]
        return out

    def line(self, timeout: float = 5.0) -> bytes:
        return self.read_until(b">", timeout)

    def silent(self, timeout: float = 0.2) -> bool:
        """True if nothing arrives within ``timeout`` (a bounded wait, for 'no frame was sent' checks)."""
        if self.buf:
            return False
        self.sock.settimeout(timeout)
        try:
            chunk = self.sock.recv(65536)
        except TimeoutError:
            return True
        self.buf += chunk
        return False

    def cmd(self, line: bytes, reply: bytes) -> None:
        self.sock.sendall(line)
        got = self.read_until(b">")
        assert got == reply, got

    def opened(self, channel: bytes = b"can0") -> Raw:
        assert self.read_until(b">") == b"< hi >"
        self.cmd(b"< open " + channel + b" >", b"< ok >")
        return self

    def raw_mode(self, channel: bytes = b"can0") -> Raw:
        self.opened(channel)
        self.cmd(b"< rawmode >", b"< ok >")
        self.cmd(b"< echo >", b"< echo >")  # a command after rawmode ends the broker's grace: frames flow now
        return self

    def closed(self, timeout: float = 5.0) -> bool:
        self.sock.settimeout(timeout)
        try:
            while True:
                chunk = self.sock.recv(65536)
                if not chunk:
                    return True
                self.buf += chunk
        except (ConnectionResetError, BrokenPipeError):
            return True
        except TimeoutError:
            return False

    def close(self) -> None:
        self.sock.close()


def rover_bus_serve(*args: str, **popen: Any) -> subprocess.Popen[str]:
    """``rover bus serve --port 0 ARGS`` as a child of this interpreter, from this checkout, stderr piped (the
    broker prints the URL it serves there)."""
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.Popen(
        [sys.executable, "-m", "ga_host.cli.main", "bus", "serve", "--port", "0", *args],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=root,
        **popen,
    )


# --- traces ----------------------------------------------------------------------------------
RECORD_WAIT_S = 300.0  #: a bound, never a delay (a loaded 2-core box)
_CHANNEL_NUMBERS = itertools.count()


def record_in_process(path: Path, frames: list[can.Message], *extra: str) -> tuple[int, list[can.Message]]:
    """``rover trace record --bus virtual:CH path`` in this process while a thread sends ``frames`` on CH; SIGINT
    once the recorder has taken them all (its queue on the channel is empty: a Notifier hands on a frame it took
    before its thread ends), never after a delay. ``main()`` runs in the main thread, so SIGINT is the project's
    stop. Returns (exit code, frames sent)."""
    from can.interfaces.virtual import channels as virtual_channels

    from ga_host.cli.main import main

    channel = f"trace-record-{os.getpid()}-{next(_CHANNEL_NUMBERS)}"
    failure: list[str] = []

    def send() -> None:
        tx = can.Bus(interface="virtual", channel=channel)
        try:
            deadline = time.monotonic() + RECORD_WAIT_S
            while len(virtual_channels.get(channel, ())) < 2:  # the recorder's bus has joined the channel
                if time.monotonic() > deadline:
                    failure.append("the recorder never opened its bus")
                    return
                time.sleep(0.01)
            for m in frames:
                tx.send(m)
            while any(not q.empty() for q in virtual_channels.get(channel, ()) if q is not tx.queue):
                if time.monotonic() > deadline:
                    failure.append("the recorder never took the frames")
                    return
                time.sleep(0.01)
            os.kill(os.getpid(), signal.SIGINT)
        finally:
            tx.shutdown()

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    rc = main(["trace", "record", "--bus", f"virtual:{channel}", str(path), "--duration", str(RECORD_WAIT_S), *extra])
    sender.join(RECORD_WAIT_S)
    assert not failure, failure[0]
    return rc, frames
