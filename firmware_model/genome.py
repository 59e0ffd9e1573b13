"""Genomes: the one quantization of host floats, the binary image UDS downloads, and the JSON file.

Gene order (43): ``w[speed][0..19], bias[speed], w[steer][0..19], bias[steer], threshold``;
input order: ground 0..11, lateral 0..5, speed, wheel position.

Image layout (little-endian, ``IMAGE_SIZE`` = 98 bytes)::

    offset  size  field
    0       4     magic  b"RVG1"
    4       2     format version (uint16) = 1
    6       2     gene count (uint16) = 43
    8       86    43 x int16 Q14 genes
    94      4     CRC32 (IEEE 802.3, zlib.crc32) of bytes 0..93

JSON genome file (human-editable)::

    {"format": "rover-genome", "version": 1,
     "weights": [[20 floats], [20 floats]], "biases": [b_speed, b_steer], "threshold": t}

Reading a genome file is bounded: a file above ``MAX_GENOME_FILE_BYTES`` (64 KiB; a genome file
is about 2 KiB) is refused from its size before a byte is read, and whatever its content
(not UTF-8, UTF-16, huge integers, deep nesting, wrong types) the result is a genes array or
one :class:`GenomeError` line, never another exception.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.errors import BadInputError
from firmware_model.spec import (
    GENES_PER_NEURON,
    GENOME_FORMAT_VERSION,
    GENOME_MAGIC,
    N_GENES,
    N_INPUTS,
    N_OUTPUTS,
    THRESHOLD_GENE,
    THRESHOLD_RANGE,
    WEIGHT_ONE,
    WEIGHT_RANGE,
)

_HEADER = struct.Struct("<4sHH")
_GENES = struct.Struct(f"<{N_GENES}h")
_CRC = struct.Struct("<I")
IMAGE_SIZE = _HEADER.size + _GENES.size + _CRC.size  #: 98 bytes
FILE_FORMAT = "rover-genome"
MAX_GENOME_FILE_BYTES = 64 * 1024  #: larger genome files (JSON or image) are refused before reading

#: integer range of each gene in Q14: weights/biases [-1, 1], threshold [0, 1]
GENE_MIN_Q14 = np.array([-WEIGHT_ONE] * THRESHOLD_GENE + [0], dtype=np.int32)
GENE_MAX_Q14 = np.array([WEIGHT_ONE] * N_GENES, dtype=np.int32)


class GenomeError(BadInputError, ValueError):
    """Base of every genome image / file error."""


class ImageLengthError(GenomeError):
    """The image is not ``IMAGE_SIZE`` bytes."""


class BadMagicError(GenomeError):
    """The image does not start with the genome magic."""


class BadVersionError(GenomeError):
    """Unknown image format version or gene count."""


class CrcMismatchError(GenomeError):
    """The stored CRC32 does not match the image."""


class GeneRangeError(GenomeError):
    """A gene lies outside its range."""


def quantize(genes: np.ndarray) -> np.ndarray:
    """Host float genes (..., 43) -> int16 Q14, the one quantization: clip to range, round half away from 0."""
    g = np.asarray(genes, dtype=np.float64)
    if g.shape[-1] != N_GENES:
        raise GenomeError(f"a genome has {N_GENES} genes, got {g.shape[-1]}")
    lo = np.where(np.arange(N_GENES) == THRESHOLD_GENE, THRESHOLD_RANGE[0], WEIGHT_RANGE[0])
    g = np.clip(g, lo, WEIGHT_RANGE[1]) * WEIGHT_ONE
    return (np.sign(g) * np.floor(np.abs(g) + 0.5)).astype(np.int16)


def dequantize(genes_q14: np.ndarray) -> np.ndarray:
    """int16 Q14 genes -> float64 values (exact)."""
    return np.asarray(genes_q14, dtype=np.float64) / WEIGHT_ONE


def check_ranges(genes_q14: np.ndarray) -> None:
    """Raise :class:`GeneRangeError` naming the first gene outside its range."""
    g = np.asarray(genes_q14, dtype=np.int32).reshape(-1, N_GENES)
    bad = (g < GENE_MIN_Q14) | (g > GENE_MAX_Q14)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise GeneRangeError(f"gene {c} = {g[r, c]} outside [{GENE_MIN_Q14[c]}, {GENE_MAX_Q14[c]}] (Q14)")


def pack(genes_q14: np.ndarray) -> bytes:
    """43 Q14 genes -> the binary image (header, genes, CRC32)."""
    g = np.asarray(genes_q14)
    if g.shape != (N_GENES,):
        raise GenomeError(f"a genome has {N_GENES} genes, got shape {g.shape}")
    check_ranges(g)
    body = _HEADER.pack(GENOME_MAGIC, GENOME_FORMAT_VERSION, N_GENES) + _GENES.pack(*(int(x) for x in g))
    return body + _CRC.pack(zlib.crc32(body))


def image_crc(image: bytes) -> int:
    """The CRC32 an image carries (its last 4 bytes) -- what ReadDataByIdentifier 0xF1A0 reports."""
    return _CRC.unpack_from(image, len(image) - _CRC.size)[0]


def unpack(image: bytes) -> np.ndarray:
    """Verify an image (length, magic, version, CRC32, gene ranges) -> int16 Q14 genes."""
    if len(image) != IMAGE_SIZE:
        raise ImageLengthError(f"image is {len(image)} bytes, expected {IMAGE_SIZE}")
    magic, version, count = _HEADER.unpack_from(image, 0)
    if magic != GENOME_MAGIC:
        raise BadMagicError(f"bad magic {magic!r}, expected {GENOME_MAGIC!r}")
    if version != GENOME_FORMAT_VERSION or count != N_GENES:
        raise BadVersionError(
            f"image version {version} with {count} genes; this firmware takes "
            f"version {GENOME_FORMAT_VERSION} with {N_GENES}"
        )
    body = image[: -_CRC.size]
    stored = image_crc(image)
    if zlib.crc32(body) != stored:
        raise CrcMismatchError(f"CRC32 {stored:08X} stored, {zlib.crc32(body):08X} computed")
    genes = np.array(_GENES.unpack_from(image, _HEADER.size), dtype=np.int16)
    check_ranges(genes)
    return genes


def random_genes(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Random float genes in the paper's ranges: weights U[-1, 1], threshold U[0, 1]."""
    shape = (N_GENES,) if n is None else (n, N_GENES)
    g = rng.uniform(-1.0, 1.0, size=shape)
    g[..., THRESHOLD_GENE] = rng.uniform(0.0, 1.0, size=shape[:-1])
    return g


def to_json_obj(genes: np.ndarray) -> dict[str, Any]:
    """Float genes -> the JSON genome-file object."""
    g = [float(x) for x in np.asarray(genes, dtype=np.float64)]
    weights, biases = [], []
    for j in range(N_OUTPUTS):
        base = j * GENES_PER_NEURON
        weights.append(g[base : base + N_INPUTS])
        biases.append(g[base + N_INPUTS])
    return {
        "format": FILE_FORMAT,
        "version": GENOME_FORMAT_VERSION,
        "weights": weights,
        "biases": biases,
        "threshold": g[THRESHOLD_GENE],
    }


def from_json_obj(obj: dict[str, Any]) -> np.ndarray:
    """The JSON genome-file object -> float genes (validated shape, ranges and version)."""
    try:
        if obj.get("format") != FILE_FORMAT or obj.get("version") != GENOME_FORMAT_VERSION:
            raise GenomeError(f"not a {FILE_FORMAT} version {GENOME_FORMAT_VERSION} file")
        weights, biases, thr = obj["weights"], obj["biases"], obj["threshold"]
        if len(weights) != N_OUTPUTS or any(len(w) != N_INPUTS for w in weights) or len(biases) != N_OUTPUTS:
            raise GenomeError(f"weights must be {N_OUTPUTS} x {N_INPUTS} and biases {N_OUTPUTS}")
        genes: list[object] = []
        for j in range(N_OUTPUTS):
            genes.extend(float(x) for x in weights[j])
            genes.append(float(biases[j]))
        genes.append(float(thr))
    except (KeyError, TypeError, AttributeError, ValueError, OverflowError) as exc:
        if isinstance(exc, GenomeError):
            raise
        raise GenomeError(f"malformed genome file: {_one_line(exc)}") from exc
    g = np.array(genes)
    if not np.all(np.isfinite(g)):
        raise GeneRangeError("genome has a non-finite gene")
    lo = np.where(np.arange(N_GENES) == THRESHOLD_GENE, THRESHOLD_RANGE[0], WEIGHT_RANGE[0])
    bad = np.flatnonzero((g < lo) | (g > WEIGHT_RANGE[1]))
    if bad.size:
        raise GeneRangeError(f"gene {bad[0]} = {g[bad[0]]} outside [{lo[bad[0]]}, {WEIGHT_RANGE[1]}]")
    return g


def to_json_text(genes: np.ndarray) -> str:
    """Float genes -> the text of a JSON genome file."""
    return json.dumps(to_json_obj(genes), indent=2) + "\n"


def save_file(path: str | Path, genes: np.ndarray) -> None:
    """Write a JSON genome file (in place: a user's ``--out``; run directories write theirs atomically)."""
    Path(path).write_text(to_json_text(genes))


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 200 else text[:197] + "..."


def read_bounded(path: str | Path, limit: int = MAX_GENOME_FILE_BYTES) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes; GenomeError (refused from its size, before
    reading) otherwise."""
    p = Path(path)
    try:
        st = p.stat()
        if not p.is_file():
            raise GenomeError(f"not a regular file: {path}")
        if st.st_size > limit:
            raise GenomeError(f"{path} is {st.st_size} bytes; a genome file is at most {limit} bytes")
        with open(p, "rb") as fh:
            data = fh.read(limit + 1)
    except FileNotFoundError as exc:
        raise GenomeError(f"no such file: {path}") from exc
    except OSError as exc:
        raise GenomeError(f"cannot read {path}: {exc.strerror or exc}") from exc
    if len(data) > limit:  # grew while we looked
        raise GenomeError(f"{path} is over {limit} bytes; a genome file is at most {limit} bytes")
    return data


def parse_json_bytes(data: bytes, path: str | Path) -> np.ndarray:
    """The bytes of a JSON genome file -> float genes (GenomeError for anything else)."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise GenomeError(f"{path} is not UTF-8 text (byte {exc.start}): not a genome file") from exc
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GenomeError(f"{path} is not JSON: {exc}") from exc
    except (ValueError, RecursionError) as exc:  # integer string too long, nesting too deep
        raise GenomeError(f"{path} is not a genome file: {_one_line(exc)}") from exc
    if not isinstance(obj, dict):
        raise GenomeError(f"{path}: not a genome file")
    try:
        return from_json_obj(obj)
    except RecursionError as exc:
        raise GenomeError(f"{path}: malformed genome file (nested too deep)") from exc
    except GenomeError as exc:  # the object's own faults do not know the file
        raise in_file(path, exc) from exc


def in_file(path: str | Path, exc: GenomeError) -> GenomeError:
    """``exc`` (a fault of a genome found without its file) as the same kind of error naming ``path`` first:
    what a file reader raises, so that every error of :func:`load_file` / :func:`load_any_q14` names the
    file once and its callers add nothing."""
    return type(exc)(f"{path}: {exc}")


def load_file(path: str | Path) -> np.ndarray:
    """Read a JSON genome file -> float genes."""
    return parse_json_bytes(read_bounded(path), path)


def load_any_q14(path: str | Path) -> np.ndarray:
    """A genome file (JSON) or image (binary) -> verified int16 Q14 genes (what the rover runs)."""
    data = read_bounded(path)  # its errors name the file, as parse_json_bytes's do
    genes = None if data[:4] == GENOME_MAGIC else parse_json_bytes(data, path)
    try:
        return unpack(data) if genes is None else quantize(genes)
    except GenomeError as exc:  # the image's or the genes' own faults do not know the file
        raise in_file(path, exc) from exc
