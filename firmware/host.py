"""The C firmware on the host: ctypes binding of the library ``build.build_host_library`` compiles.

:class:`CFirmware` exposes the C control step in the two forms the Python
model has -- :meth:`CFirmware.controller_step` (one rover, the ECU's per-cycle
call) and :meth:`CFirmware.controller_step_batch` (N rovers, looped in C) --
plus the sigmoid, the image check (DID 0xF1A3 reason codes), the genome slots
and the test-vector stream of ``vectors``. Arrays cross as contiguous numpy
buffers of the C types; nothing is converted through floats.
"""

from __future__ import annotations

import ctypes
from functools import cache
from pathlib import Path

import numpy as np

from firmware.build import build_host_library
from firmware_model.genome import IMAGE_SIZE
from firmware_model.perceptron import SensorWords, SensorWordsBatch
from firmware_model.spec import N_GENES, N_GROUND, N_INPUTS, N_LATERAL, N_OUTPUTS

_u8p, _u16p = ctypes.POINTER(ctypes.c_uint8), ctypes.POINTER(ctypes.c_uint16)
_i16p, _i32p = ctypes.POINTER(ctypes.c_int16), ctypes.POINTER(ctypes.c_int32)
_sizep = ctypes.POINTER(ctypes.c_size_t)


class SensorWordsC(ctypes.Structure):
    """``rfw_sensor_words_t``."""

    _fields_ = [
        ("ground", ctypes.c_uint16 * N_GROUND),
        ("lateral", ctypes.c_uint8 * N_LATERAL),
        ("speed", ctypes.c_uint16),
        ("wheel", ctypes.c_uint16),
    ]


class GenomeC(ctypes.Structure):
    """``rfw_genome_t``."""

    _fields_ = [("genes_q14", ctypes.c_int16 * N_GENES), ("thr_counts", ctypes.c_uint16)]


class SlotsC(ctypes.Structure):
    """``rfw_slots_t``."""

    _fields_ = [
        ("active_image", ctypes.c_uint8 * IMAGE_SIZE),
        ("staged", ctypes.c_uint8 * IMAGE_SIZE),
        ("has_active", ctypes.c_uint8),
        ("staged_len", ctypes.c_uint8),
        ("genome", GenomeC),
    ]


_SIGNATURES: dict[str, tuple[object, list[object]]] = {
    "rfw_threshold_counts": (ctypes.c_uint16, [ctypes.c_int16]),
    "rfw_genome_prepare": (None, [ctypes.POINTER(GenomeC), _i16p]),
    "rfw_sigmoid_q26_to_q15": (ctypes.c_uint16, [ctypes.c_int32]),
    "rfw_control_step": (None, [ctypes.POINTER(GenomeC), ctypes.POINTER(SensorWordsC), _u16p]),
    "rfw_crc32_update": (ctypes.c_uint32, [ctypes.c_uint32, _u8p, ctypes.c_size_t]),
    "rfw_image_check": (ctypes.c_int, [_u8p, ctypes.c_size_t, _i16p]),
    "rfw_slots_init": (None, [ctypes.POINTER(SlotsC)]),
    "rfw_slots_stage": (ctypes.c_int, [ctypes.POINTER(SlotsC), _u8p, ctypes.c_size_t, ctypes.c_size_t]),
    "rfw_slots_activate": (ctypes.c_int, [ctypes.POINTER(SlotsC)]),
    "rfw_vectors_digest": (ctypes.c_uint32, [ctypes.c_uint32, ctypes.c_uint32, ctypes.c_uint32]),
    "rfw_host_step_batch": (None, [ctypes.c_size_t, _u16p, _u8p, _u16p, _u16p, _i16p, _u16p]),
    "rfw_host_sigmoid_batch": (None, [ctypes.c_size_t, _i32p, _u16p]),
    "rfw_host_vectors": (None, [ctypes.c_uint32, ctypes.c_uint32, ctypes.c_size_t, _u16p, _u8p, _u16p, _u16p, _i16p]),
    "rfw_host_image_check_batch": (None, [ctypes.c_size_t, ctypes.c_size_t, _u8p, _sizep, _i32p]),
    "rfw_host_inputs_acc_batch": (None, [ctypes.c_size_t, _u16p, _u8p, _u16p, _u16p, _i16p, _i32p, _i32p]),
}


def _buf(a: np.ndarray, ptr: type) -> object:
    return a.ctypes.data_as(ptr)


def _arr(x: object, dtype: str, shape: tuple[int, ...]) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=dtype)
    if a.shape != shape:
        raise ValueError(f"expected shape {shape}, got {a.shape}")
    return a


class CFirmware:
    """The host-built C firmware library (built on first use, then cached)."""

    def __init__(self, lib_path: Path | None = None) -> None:
        self.path = lib_path or build_host_library()
        self.lib = ctypes.CDLL(str(self.path))
        for name, (restype, argtypes) in _SIGNATURES.items():
            fn = getattr(self.lib, name)
            fn.restype, fn.argtypes = restype, argtypes

    # --- the control step ---------------------------------------------------------
    def threshold_counts(self, threshold_q14: int) -> int:
        return int(self.lib.rfw_threshold_counts(threshold_q14))

    def prepare(self, genome_q14: tuple[int, ...] | list[int] | np.ndarray) -> GenomeC:
        """An ``rfw_genome_t`` for ``genome_q14`` (genes + threshold count), as the ECU keeps it in RAM."""
        g = GenomeC()
        genes = _arr(genome_q14, "<i2", (N_GENES,))
        self.lib.rfw_genome_prepare(ctypes.byref(g), _buf(genes, _i16p))
        return g

    def step_prepared(self, genome: GenomeC, words: SensorWords) -> tuple[int, int]:
        """One cycle with a prepared genome -> (speed word, steering word)."""
        w = SensorWordsC(
            (ctypes.c_uint16 * N_GROUND)(*words.ground),
            (ctypes.c_uint8 * N_LATERAL)(*words.lateral),
            words.speed,
            words.wheel,
        )
        out = (ctypes.c_uint16 * N_OUTPUTS)()
        self.lib.rfw_control_step(ctypes.byref(genome), ctypes.byref(w), out)
        return int(out[0]), int(out[1])

    def controller_step(self, words: SensorWords, genome_q14: tuple[int, ...] | list[int]) -> tuple[int, int]:
        """:func:`firmware_model.perceptron.controller_step` in C."""
        return self.step_prepared(self.prepare(genome_q14), words)

    @staticmethod
    def _batch_args(words: SensorWordsBatch, genomes_q14: np.ndarray) -> tuple[int, list[np.ndarray]]:
        n = np.asarray(genomes_q14).shape[0]
        arrays = [
            _arr(words.ground, "<u2", (n, N_GROUND)),
            _arr(words.lateral, "u1", (n, N_LATERAL)),
            _arr(words.speed, "<u2", (n,)),
            _arr(words.wheel, "<u2", (n,)),
            _arr(genomes_q14, "<i2", (n, N_GENES)),
        ]
        return n, arrays

    def controller_step_batch(self, words: SensorWordsBatch, genomes_q14: np.ndarray) -> np.ndarray:
        """:func:`firmware_model.perceptron.controller_step_batch` in C: (N, 2) int32 motor words."""
        n, (ground, lateral, speed, wheel, genes) = self._batch_args(words, genomes_q14)
        out = np.empty((n, N_OUTPUTS), dtype="<u2")
        self.lib.rfw_host_step_batch(
            n,
            _buf(ground, _u16p),
            _buf(lateral, _u8p),
            _buf(speed, _u16p),
            _buf(wheel, _u16p),
            _buf(genes, _i16p),
            _buf(out, _u16p),
        )
        return out.astype(np.int32)

    def inputs_acc_batch(self, words: SensorWordsBatch, genomes_q14: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """C's (N, 20) Q12 inputs and (N, 2) Q26 accumulators of each case."""
        n, (ground, lateral, speed, wheel, genes) = self._batch_args(words, genomes_q14)
        inputs = np.empty((n, N_INPUTS), dtype="<i4")
        acc = np.empty((n, N_OUTPUTS), dtype="<i4")
        self.lib.rfw_host_inputs_acc_batch(
            n,
            _buf(ground, _u16p),
            _buf(lateral, _u8p),
            _buf(speed, _u16p),
            _buf(wheel, _u16p),
            _buf(genes, _i16p),
            _buf(inputs, _i32p),
            _buf(acc, _i32p),
        )
        return inputs, acc

    def sigmoid_batch(self, x_q26: np.ndarray) -> np.ndarray:
        """``rfw_sigmoid_q26_to_q15`` over an int32 array -> int32 array."""
        x = np.ascontiguousarray(x_q26, dtype="<i4")
        out = np.empty(x.shape, dtype="<u2")
        self.lib.rfw_host_sigmoid_batch(x.size, _buf(x, _i32p), _buf(out, _u16p))
        return out.astype(np.int32)

    # --- genome images and slots ------------------------------------------------------
    def image_check(self, image: bytes) -> tuple[int, np.ndarray | None]:
        """(reason code, genes when the code is 0) -- the DID 0xF1A3 code of the C parser."""
        data = np.frombuffer(image, dtype=np.uint8).copy() if image else np.zeros(1, dtype=np.uint8)
        genes = np.zeros(N_GENES, dtype="<i2")
        code = int(self.lib.rfw_image_check(_buf(data, _u8p), len(image), _buf(genes, _i16p)))
        return code, (genes if code == 0 else None)

    def image_check_batch(self, images: list[bytes]) -> np.ndarray:
        """Reason codes of many images in one C loop."""
        stride = max([len(i) for i in images] + [1])
        buf = np.zeros((len(images), stride), dtype=np.uint8)
        for r, img in enumerate(images):
            buf[r, : len(img)] = np.frombuffer(img, dtype=np.uint8)
        lens = np.array([len(i) for i in images], dtype=np.uintp)
        codes = np.empty(len(images), dtype="<i4")
        self.lib.rfw_host_image_check_batch(
            len(images), stride, _buf(buf, _u8p), _buf(lens, _sizep), _buf(codes, _i32p)
        )
        return codes

    def crc32(self, data: bytes, crc: int = 0) -> int:
        arr = np.frombuffer(data, dtype=np.uint8).copy() if data else np.zeros(1, dtype=np.uint8)
        return int(self.lib.rfw_crc32_update(crc, _buf(arr, _u8p), len(data)))

    def new_slots(self) -> SlotsC:
        s = SlotsC()
        self.lib.rfw_slots_init(ctypes.byref(s))
        return s

    def stage(self, slots: SlotsC, data: bytes, offset: int = 0) -> int:
        arr = np.frombuffer(data, dtype=np.uint8).copy() if data else np.zeros(1, dtype=np.uint8)
        return int(self.lib.rfw_slots_stage(ctypes.byref(slots), _buf(arr, _u8p), len(data), offset))

    def activate(self, slots: SlotsC) -> int:
        return int(self.lib.rfw_slots_activate(ctypes.byref(slots)))

    # --- test vectors ---------------------------------------------------------------
    def vectors(self, seed: int, first: int, count: int) -> tuple[SensorWordsBatch, np.ndarray]:
        """The C side of :func:`firmware.vectors.vectors`."""
        ground = np.empty((count, N_GROUND), dtype="<u2")
        lateral = np.empty((count, N_LATERAL), dtype="u1")
        speed, wheel = np.empty(count, dtype="<u2"), np.empty(count, dtype="<u2")
        genes = np.empty((count, N_GENES), dtype="<i2")
        self.lib.rfw_host_vectors(
            seed,
            first,
            count,
            _buf(ground, _u16p),
            _buf(lateral, _u8p),
            _buf(speed, _u16p),
            _buf(wheel, _u16p),
            _buf(genes, _i16p),
        )
        return SensorWordsBatch(ground=ground, lateral=lateral, speed=speed, wheel=wheel), genes

    def vectors_digest(self, seed: int, first: int, count: int) -> int:
        """CRC32 of the C control step's motor words over vectors first .. first+count-1."""
        return int(self.lib.rfw_vectors_digest(seed, first, count))


@cache
def host_firmware() -> CFirmware:
    """The one loaded C firmware of this process."""
    return CFirmware()


class CControlStep:
    """The ECU's control step in C (:class:`firmware_model.control.ControlStep`): ``rfw_control_step``."""

    name = "c"

    def __init__(self, firmware: CFirmware | None = None) -> None:
        self.firmware = firmware or host_firmware()
        self._genome: GenomeC | None = None

    def activate(self, genome_q14: tuple[int, ...]) -> None:
        self._genome = self.firmware.prepare(genome_q14)

    def step(self, words: SensorWords) -> tuple[int, int]:
        if self._genome is None:
            raise RuntimeError("no genome activated")
        return self.firmware.step_prepared(self._genome, words)
