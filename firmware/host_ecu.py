"""The C ECU core on the host: ctypes binding of ``rfw_ecu.c`` (``rfw_host_ecu.c`` drives it in C loops).

:class:`CEcu` owns one ``rfw_ecu_t`` (an opaque buffer of ``rfw_host_ecu_size()``
bytes) and offers the ECU's API -- frames in (:meth:`CEcu.on_frame`), the timer
(:meth:`CEcu.on_timer`), reset, the genome slots -- each returning the frames the
ECU sent, plus :meth:`CEcu.run`, which runs a whole event sequence (:class:`Events`)
in one C call. Time is an integer microsecond clock (uint32, wrapping), as the
board's SysTick gives it. CAN ids carry SocketCAN's flag bits (``CAN_EFF_FLAG``...).
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from firmware.host import CFirmware, host_firmware
from firmware_model.ecu import FaultCounters
from firmware_model.genome import IMAGE_SIZE

CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
N_FAULTS = len(FaultCounters().as_bytes())
_SNAPSHOT_WORDS = 24
#: the C ECU's node counters, in its struct's order: those ``hil.ecu_node.EcuNode.stats`` keeps too ...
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
ECU_STATS = (*NODE_STATS, "out_overflows")  #: ... and the C out-queue's own (rfw_ecu_stats_t)
_u8p, _u32p, _i32p = ctypes.POINTER(ctypes.c_uint8), ctypes.POINTER(ctypes.c_uint32), ctypes.POINTER(ctypes.c_int32)


class EventKind(IntEnum):
    """What one event of :meth:`CEcu.run` does (``rfw_host_ecu.c``)."""

    FRAME = 0  #: a received frame (id, len, data)
    TIMER = 1  #: the timer runs (result: when it is next due)
    RESET = 2  #: ECU reset
    STAGE = 3  #: stage data[:len] at offset arg (result 0 or -1)
    CLEAR = 4  #: clear the staging buffer
    ACTIVATE = 5  #: verify and activate the staged image (result: the DID 0xF1A3 code)
    INIT = 6  #: a fresh ECU: flash image ``arg`` of the run's images (``NO_IMAGE``: erased), configuration ``can_id``
    SNAPSHOT = 7  #: :meth:`CEcu.snapshot` into row ``arg`` of the run's snapshots


NO_IMAGE = 0xFFFFFFFF


class EcuConfig(ctypes.Structure):
    """``rfw_ecu_config_t``."""

    _fields_ = [
        ("cycle_period_us", ctypes.c_uint32),
        ("status_period_us", ctypes.c_uint32),
        ("faults_period_us", ctypes.c_uint32),
        ("watchdog_cycles", ctypes.c_uint8),
    ]


class SentFrame(NamedTuple):
    """A frame the ECU sent: the event that caused it, the id (with flag bits) and the data."""

    event: int
    can_id: int
    data: bytes


@dataclass
class Events:
    """An event sequence for :meth:`CEcu.run`, one row per event."""

    kind: list[int] = field(default_factory=list)
    can_id: list[int] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)
    arg: list[int] = field(default_factory=list)
    now_us: list[int] = field(default_factory=list)

    def add(self, kind: EventKind, now_us: int, can_id: int = 0, data: bytes = b"", arg: int = 0) -> None:
        if len(data) > 8:
            raise ValueError("at most 8 data bytes per event")
        self.kind.append(int(kind))
        self.can_id.append(can_id)
        self.data.append(bytes(data))
        self.arg.append(arg)
        self.now_us.append(now_us & 0xFFFFFFFF)

    def __len__(self) -> int:
        return len(self.kind)


@dataclass
class RunResult:
    """What :meth:`CEcu.run` saw: per event its result, state, last cycle and fault bytes; the frames sent."""

    result: np.ndarray
    state: np.ndarray
    last_cycle: np.ndarray
    faults: np.ndarray  #: (n, 7) uint8, DID 0xF1A2 order
    frames: list[SentFrame]
    snapshots: list[dict[str, int | bytes]]  #: what the SNAPSHOT events saw, by row


_SIGNATURES: dict[str, tuple[object, list[object]]] = {
    "rfw_host_ecu_size": (ctypes.c_size_t, []),
    "rfw_host_ecu_init": (None, [ctypes.c_void_p, _u8p, ctypes.c_size_t, ctypes.POINTER(EcuConfig)]),
    "rfw_host_ecu_snapshot": (None, [ctypes.c_void_p, _u32p]),
    "rfw_host_ecu_run": (
        ctypes.c_size_t,
        [
            *(ctypes.c_void_p, ctypes.c_size_t, _u8p, _u32p, _u8p, _u8p, _u32p, _u32p, _u8p),
            *(ctypes.POINTER(EcuConfig), _u32p, _i32p, _u8p, _i32p, _u8p, ctypes.c_size_t, _u32p, _u32p, _u8p, _u8p),
        ],
    ),
    "rfw_ecu_config_default": (None, [ctypes.POINTER(EcuConfig)]),
    "rfw_e2e_crc": (ctypes.c_uint8, [_u8p, ctypes.c_uint8, ctypes.c_uint16]),
}


def _bind(fw: CFirmware) -> ctypes.CDLL:
    """The firmware's library with the ECU entry points' signatures set (idempotent)."""
    lib = fw.lib
    for name, (restype, argtypes) in _SIGNATURES.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    return lib


def _p(a: np.ndarray, ptr: type) -> object:
    return a.ctypes.data_as(ptr)


def _snapshot_dict(w: list[int]) -> dict[str, int | bytes]:
    names = ("state", "last_cycle", "idle_cycles", "has_image", "crc", "staged_len", "flash_dirty")
    snap: dict[str, int | bytes] = dict(zip(names, w[:7], strict=True))
    snap["last_cycle"] = w[1] - (1 << 32) if w[1] & 0x80000000 else w[1]
    snap["faults"] = bytes(w[7 : 7 + N_FAULTS])
    snap.update(zip(ECU_STATS, w[7 + N_FAULTS : 7 + N_FAULTS + len(ECU_STATS)], strict=True))
    return snap


def default_config(firmware: CFirmware | None = None) -> EcuConfig:
    """``rfw_ecu_config_default``: the spec's cycle period and watchdog, the DBC's heartbeat periods."""
    cfg = EcuConfig()
    _bind(firmware or host_firmware()).rfw_ecu_config_default(ctypes.byref(cfg))
    return cfg


class CEcu:
    """One C ECU (``rfw_ecu_t``) booted from a flash holding ``image`` (None: erased flash)."""

    def __init__(
        self, image: bytes | None = None, config: EcuConfig | None = None, firmware: CFirmware | None = None
    ) -> None:
        self.lib = _bind(firmware or host_firmware())
        self._mem = ctypes.create_string_buffer(int(self.lib.rfw_host_ecu_size()))
        self.config = config if config is not None else default_config(firmware)
        img = np.frombuffer(image or b"\0", dtype=np.uint8).copy()
        self.lib.rfw_host_ecu_init(self._mem, _p(img, _u8p), len(image or b""), ctypes.byref(self.config))

    def snapshot(self) -> dict[str, int | bytes]:
        """state, last_cycle, idle_cycles, has_image, crc, staged_len, flash_dirty, faults (bytes), the stats."""
        out = np.zeros(_SNAPSHOT_WORDS, dtype=np.uint32)
        self.lib.rfw_host_ecu_snapshot(self._mem, _p(out, _u32p))
        return _snapshot_dict(out.tolist())

    def run(self, events: Events, images: Sequence[bytes] = (), configs: Sequence[EcuConfig] = ()) -> RunResult:
        """Run ``events`` in one C loop (``images`` and ``configs``: what ``INIT`` events boot with)."""
        n = len(events)
        if any(len(i) != IMAGE_SIZE for i in images):
            raise ValueError(f"flash images are {IMAGE_SIZE} bytes")
        pool = np.frombuffer(b"".join(images) or b"\0", dtype=np.uint8).copy()
        cfgs = (EcuConfig * max(len(configs), 1))(*configs)
        rows = 1 + max((a for k, a in zip(events.kind, events.arg, strict=True) if k == EventKind.SNAPSHOT), default=-1)
        snaps = np.zeros((max(rows, 1), _SNAPSHOT_WORDS), dtype=np.uint32)
        kind = np.array(events.kind, dtype=np.uint8)
        ids = np.array(events.can_id, dtype=np.uint32)
        lens = np.array([len(d) for d in events.data], dtype=np.uint8)
        data = np.zeros((max(n, 1), 8), dtype=np.uint8)
        for i, d in enumerate(events.data):
            data[i, : len(d)] = np.frombuffer(d, dtype=np.uint8)
        arg = np.array(events.arg, dtype=np.uint32)
        now = np.array(events.now_us, dtype=np.uint32)
        result = np.zeros(max(n, 1), dtype=np.int32)
        state = np.zeros(max(n, 1), dtype=np.uint8)
        last = np.zeros(max(n, 1), dtype=np.int32)
        faults = np.zeros((max(n, 1), N_FAULTS), dtype=np.uint8)
        cap = 4 * n + 16
        ev, oid = np.zeros(cap, dtype=np.uint32), np.zeros(cap, dtype=np.uint32)
        olen, odata = np.zeros(cap, dtype=np.uint8), np.zeros((cap, 8), dtype=np.uint8)
        sent = int(
            self.lib.rfw_host_ecu_run(
                self._mem, n, _p(kind, _u8p), _p(ids, _u32p), _p(lens, _u8p), _p(data, _u8p), _p(arg, _u32p),
                _p(now, _u32p), _p(pool, _u8p), cfgs, _p(snaps, _u32p), _p(result, _i32p), _p(state, _u8p),
                _p(last, _i32p), _p(faults, _u8p), cap, _p(ev, _u32p), _p(oid, _u32p), _p(olen, _u8p), _p(odata, _u8p),
            )
        )  # fmt: skip
        if sent > cap:
            raise RuntimeError(f"the ECU sent {sent} frames for {n} events, more than {cap}")
        frames = [SentFrame(int(ev[k]), int(oid[k]), bytes(odata[k, : olen[k]])) for k in range(sent)]
        snapshots = [_snapshot_dict(row) for row in snaps[:rows].tolist()]
        return RunResult(result[:n], state[:n], last[:n], faults[:n], frames, snapshots)

    # --- one call each ---------------------------------------------------------------
    def _one(self, kind: EventKind, now_us: int, can_id: int = 0, data: bytes = b"", arg: int = 0) -> RunResult:
        ev = Events()
        ev.add(kind, now_us, can_id, data, arg)
        return self.run(ev)

    def on_frame(self, can_id: int, data: bytes, now_us: int) -> list[SentFrame]:
        return self._one(EventKind.FRAME, now_us, can_id, data).frames

    def on_timer(self, now_us: int) -> tuple[int, list[SentFrame]]:
        """(when the timer is next due, frames sent)."""
        r = self._one(EventKind.TIMER, now_us)
        return int(np.uint32(np.int32(r.result[0]))), r.frames

    def reset(self) -> None:
        self._one(EventKind.RESET, 0)

    def stage(self, data: bytes, offset: int = 0) -> int:
        """0, or -1 for a block past the written data or the image size."""
        code = 0
        for k in range(0, max(len(data), 1), 8):
            code = int(self._one(EventKind.STAGE, 0, data=data[k : k + 8], arg=offset + k).result[0])
            if code:
                break
        return code

    def clear_staged(self) -> None:
        self._one(EventKind.CLEAR, 0)

    def activate_staged(self) -> int:
        """The verification code (0 = activated)."""
        return int(self._one(EventKind.ACTIVATE, 0).result[0])

    def e2e_crc(self, data: bytes, data_id: int) -> int:
        arr = np.frombuffer(data, dtype=np.uint8).copy()
        return int(self.lib.rfw_e2e_crc(_p(arr, _u8p), len(data), data_id))


__all__ = [
    "CAN_EFF_FLAG",
    "CAN_ERR_FLAG",
    "CAN_RTR_FLAG",
    "NO_IMAGE",
    "CEcu",
    "EcuConfig",
    "EventKind",
    "Events",
    "SentFrame",
]
