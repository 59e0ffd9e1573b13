"""Genome quantization, image pack/unpack with typed errors, the JSON file and its CLI."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model import genome, spec


def _random_q14(seed: int = 1) -> np.ndarray:
    return genome.quantize(genome.random_genes(np.random.default_rng(seed)))


def test_quantize_rounds_half_away_and_clips():
    g = np.zeros(spec.N_GENES)
    g[0], g[1], g[2], g[3] = 0.5 / 16384, -0.5 / 16384, 2.0, -3.0
    g[spec.THRESHOLD_GENE] = -0.2
    q = genome.quantize(g)
    assert q.dtype == np.int16
    assert q[:4].tolist() == [1, -1, 16384, -16384]
    assert q[spec.THRESHOLD_GENE] == 0
    with pytest.raises(genome.GenomeError):
        genome.quantize(np.zeros(42))


@given(st.lists(st.floats(-1, 1), min_size=spec.N_WEIGHT_GENES, max_size=spec.N_WEIGHT_GENES), st.floats(0, 1))
def test_quantize_is_idempotent_and_pack_roundtrips(weights, thr):
    q = genome.quantize(np.array([*weights, thr]))
    assert np.array_equal(genome.quantize(genome.dequantize(q)), q)
    img = genome.pack(q)
    assert len(img) == genome.IMAGE_SIZE == 98
    assert np.array_equal(genome.unpack(img), q)
    assert genome.image_crc(img) == zlib.crc32(img[:-4])


def test_image_layout_is_documented_one():
    q = _random_q14()
    img = genome.pack(q)
    assert img[:4] == spec.GENOME_MAGIC
    assert struct.unpack_from("<HH", img, 4) == (spec.GENOME_FORMAT_VERSION, spec.N_GENES)
    assert list(struct.unpack_from("<43h", img, 8)) == q.tolist()


def _recrc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def test_unpack_typed_errors():
    img = genome.pack(_random_q14())
    with pytest.raises(genome.ImageLengthError):
        genome.unpack(img[:-1])
    with pytest.raises(genome.ImageLengthError):
        genome.unpack(img + b"\0")
    with pytest.raises(genome.BadMagicError):
        genome.unpack(_recrc(b"XXXX" + img[4:-4]))
    with pytest.raises(genome.BadVersionError):
        genome.unpack(_recrc(img[:4] + struct.pack("<H", 2) + img[6:-4]))
    with pytest.raises(genome.BadVersionError):
        genome.unpack(_recrc(img[:6] + struct.pack("<H", 42) + img[8:-4]))
    bad_crc = bytearray(img)
    bad_crc[10] ^= 0x01
    with pytest.raises(genome.CrcMismatchError):
        genome.unpack(bytes(bad_crc))
    out_of_range = bytearray(img[:-4])
    struct.pack_into("<h", out_of_range, 8, 16385)
    with pytest.raises(genome.GeneRangeError):
        genome.unpack(_recrc(bytes(out_of_range)))
    neg_thr = bytearray(img[:-4])
    struct.pack_into("<h", neg_thr, 8 + 2 * spec.THRESHOLD_GENE, -1)
    with pytest.raises(genome.GeneRangeError):
        genome.unpack(_recrc(bytes(neg_thr)))


def test_json_file_roundtrip_and_errors(tmp_path):
    g = genome.dequantize(_random_q14())
    p = tmp_path / "g.json"
    genome.save_file(p, g)
    obj = json.loads(p.read_text())
    assert obj["format"] == "rover-genome" and obj["version"] == 1
    assert len(obj["weights"]) == 2 and len(obj["weights"][0]) == 20
    assert np.array_equal(genome.load_file(p), g)
    assert np.array_equal(genome.load_any_q14(p), genome.quantize(g))
    img = tmp_path / "g.img"
    img.write_bytes(genome.pack(genome.quantize(g)))
    assert np.array_equal(genome.load_any_q14(img), genome.quantize(g))
    obj["threshold"] = 1.5
    p.write_text(json.dumps(obj))
    with pytest.raises(genome.GeneRangeError):
        genome.load_file(p)
    p.write_text("{not json")
    with pytest.raises(genome.GenomeError):
        genome.load_file(p)
    with pytest.raises(genome.GenomeError):
        genome.load_any_q14(tmp_path / "missing.json")


def _rover(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ga_host.cli.main", *args], capture_output=True, text=True)


def test_cli_genome_random_and_pack(tmp_path):
    out, img = tmp_path / "g.json", tmp_path / "g.img"
    r = _rover("genome", "random", "--seed", "7", "--out", str(out))
    assert r.returncode == 0, r.stderr
    r2 = _rover("genome", "random", "--seed", "7")
    assert json.loads(r2.stdout) == json.loads(out.read_text())  # same seed, same genome
    r = _rover("genome", "pack", str(out), "--out", str(img))
    assert r.returncode == 0, r.stderr
    assert np.array_equal(genome.unpack(img.read_bytes()), genome.quantize(genome.load_file(out)))
    bad = tmp_path / "bad.json"
    bad.write_text("[]")
    r = _rover("genome", "pack", str(bad), "--out", str(img))
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stderr.startswith("rover: error:")


def test_cli_firmware_info_json():
    r = _rover("firmware", "info", "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["flash_bytes"]["sigmoid_lut"] == 514
    assert info["ops_per_cycle"]["mac"] == 42
    assert info["ram_bytes"]["total"] > 0
