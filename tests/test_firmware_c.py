"""The C firmware (firmware/c/) on the host: generated header, bit-exactness, edge cases, image check.

The library is compiled with the system C compiler into a temporary directory
(never the source tree); without a compiler these tests skip saying so.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
import support

from firmware import header, vectors
from firmware.build import CBuildError, build_host_library, host_compiler
from firmware_model import genome, perceptron, sigmoid, spec
from firmware_model.errors import BadInputError
from firmware_model.uds_server import _VERIFY_CODE, VERIFY_RESULTS

pytestmark = pytest.mark.skipif(host_compiler() is None, reason="no host C compiler (cc/gcc or $CC) on PATH")


@pytest.fixture(scope="module")
def cfw(tmp_path_factory):
    from firmware.host import CFirmware

    return CFirmware(build_host_library(tmp_path_factory.mktemp("cbuild")))


def test_generated_header_is_current():
    assert header.HEADER_PATH.read_text() == header.render_header(), (
        "firmware/c/rfw_spec.h is stale: run `rover firmware export-c`"
    )


def test_header_carries_the_model_lut_and_constants():
    text = header.render_header()
    lut = text[text.index("RFW_SIGMOID_LUT_Q15_INIT") :]
    values = [int(v.strip().rstrip("u")) for v in lut[lut.index("{") + 1 : lut.index("}")].replace("\\", "").split(",")]
    assert tuple(values) == sigmoid.SIGMOID_LUT_Q15
    assert f"#define RFW_N_GENES {spec.N_GENES} " in text
    assert f"#define RFW_IMAGE_SIZE {genome.IMAGE_SIZE} " in text


def test_build_fails_with_the_compiler_message(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "false")  # a "compiler" that fails
    monkeypatch.setattr("firmware.build._compiler_id", lambda cc: "false-cc")
    with pytest.raises(CBuildError, match="false failed"):
        build_host_library(tmp_path)
    assert not list(tmp_path.iterdir())  # no half-written library left behind


def test_build_into_an_unwritable_place_is_one_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")  # a file where the cache directory should be
    with pytest.raises(CBuildError, match="cannot write the build into"):
        build_host_library(blocker / "cache")


def _python_inputs_acc(words: perceptron.SensorWordsBatch, genomes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = perceptron.inputs_q12_batch(words, perceptron.threshold_counts_batch(genomes))
    xb = np.concatenate([x, np.full((x.shape[0], 1), spec.INPUT_ONE, dtype=np.int32)], axis=1).astype(np.int64)
    return x, np.einsum("nji,ni->nj", perceptron.weights_with_bias_q14(genomes), xb)


def test_million_vectors_bit_exact_with_batch_model(cfw):
    n_total, chunk = 1_000_000, 250_000
    for first in range(0, n_total, chunk):
        words, genomes = cfw.vectors(seed=20261216, first=first, count=chunk)
        assert np.array_equal(
            cfw.controller_step_batch(words, genomes), perceptron.controller_step_batch(words, genomes)
        ), f"chunk at {first}"


def test_c_and_python_vector_streams_agree(cfw):
    w_c, g_c = cfw.vectors(seed=5, first=123_456, count=20_000)
    w_p, g_p = vectors.vectors(seed=5, first=123_456, count=20_000)
    assert np.array_equal(g_c, g_p)
    for a, b in zip(w_c, w_p, strict=True):
        assert np.array_equal(a, b)
    assert cfw.vectors_digest(5, 123_456, 20_000) == vectors.digest(perceptron.controller_step_batch(w_p, g_p))
    # the stream reaches every region it is meant to
    assert (g_p == 16384).any() and (g_p == -16384).any() and (g_p[:, spec.THRESHOLD_GENE] == 0).any()
    thr = perceptron.threshold_counts_batch(g_p).reshape(-1, 1)
    assert (w_p.ground == 0).any() and (w_p.ground == thr).any() and (w_p.ground == thr - 1).any()


def test_independent_random_cases_inputs_accumulators_and_scalar_form(cfw):
    rng = np.random.default_rng(14)
    n = 200_000
    genomes = genome.quantize(genome.random_genes(rng, n))
    words = perceptron.SensorWordsBatch(
        ground=rng.integers(0, spec.ADC_MAX + 1, (n, spec.N_GROUND)),
        lateral=rng.integers(0, 2, (n, spec.N_LATERAL)),
        speed=rng.integers(0, spec.ADC_MAX + 1, n),
        wheel=rng.integers(0, spec.ADC_MAX + 1, n),
    )
    x_c, acc_c = cfw.inputs_acc_batch(words, genomes)
    x_p, acc_p = _python_inputs_acc(words, genomes)
    assert np.array_equal(x_c, x_p) and np.array_equal(acc_c, acc_p)
    motors = cfw.controller_step_batch(words, genomes)
    assert np.array_equal(motors, perceptron.controller_step_batch(words, genomes))
    for r in range(0, n, n // 2000):  # the scalar model (Python ints) on a sample, and C's scalar entry point
        w = perceptron.SensorWords(
            tuple(int(v) for v in words.ground[r]),
            tuple(int(v) for v in words.lateral[r]),
            int(words.speed[r]),
            int(words.wheel[r]),
        )
        expect = perceptron.controller_step(w, genomes[r])
        assert cfw.controller_step(w, genomes[r]) == expect == tuple(motors[r])


def _uniform(n: int, ground: int, lateral: int, proprio: int) -> perceptron.SensorWordsBatch:
    return perceptron.SensorWordsBatch(
        ground=np.full((n, spec.N_GROUND), ground),
        lateral=np.full((n, spec.N_LATERAL), lateral),
        speed=np.full(n, proprio),
        wheel=np.full(n, proprio),
    )


def test_worst_case_accumulators_of_both_signs(cfw):
    one = spec.WEIGHT_ONE
    g = np.zeros((2, spec.N_GENES), dtype=np.int16)
    for j in range(spec.N_OUTPUTS):
        base = j * spec.GENES_PER_NEURON
        g[0, base : base + spec.N_INPUTS], g[0, base + spec.N_INPUTS] = one, -one  # every term +2**26 (or nearly)
        g[1, base : base + spec.N_INPUTS], g[1, base + spec.N_INPUTS] = -one, one
    words = _uniform(2, ground=0, lateral=1, proprio=spec.ADC_MAX)  # holes: every ground input active
    _, acc_c = cfw.inputs_acc_batch(words, g)
    _, acc_p = _python_inputs_acc(words, g)
    bound = (spec.N_INPUTS + 1) * spec.INPUT_ONE * one
    worst = bound - 2 * one  # the proprio words top out at 4095, not 4096
    assert acc_c.tolist() == acc_p.tolist() == [[worst, worst], [-worst, -worst]]
    assert bound < 2**31
    top, bottom = sigmoid.SIGMOID_LUT_Q15[-1], sigmoid.SIGMOID_LUT_Q15[0]  # both saturate the LUT
    assert (
        cfw.controller_step_batch(words, g).tolist()
        == perceptron.controller_step_batch(words, g).tolist()
        == [[top, top], [bottom, bottom]]
    )


def test_sigmoid_sweep_and_saturation(cfw):
    lo, hi = sigmoid.X_MIN_Q26, sigmoid.X_MAX_Q26
    sweep = np.arange(lo - (1 << 26), hi + (1 << 26), 97, dtype=np.int64)  # every LUT interval, odd stride
    edges = np.array(
        [
            spec.INT32_MIN,
            spec.INT32_MIN + 1,
            lo - 1,
            lo,
            lo + 1,
            -1,
            0,
            1,
            hi - 1,
            hi,
            hi + 1,
            spec.INT32_MAX - 1,
            spec.INT32_MAX,
        ],
        dtype=np.int64,
    )
    x = np.concatenate([sweep, edges]).astype(np.int32)
    y = cfw.sigmoid_batch(x)
    assert np.array_equal(y, support.sigmoid_q26_to_q15_batch(x))
    for v in edges.tolist():
        assert int(cfw.lib.rfw_sigmoid_q26_to_q15(v)) == sigmoid.sigmoid_q26_to_q15(v)
    assert y[-2:].tolist() == [sigmoid.SIGMOID_LUT_Q15[-1]] * 2 and y[len(sweep)] == sigmoid.SIGMOID_LUT_Q15[0]


def test_every_threshold_and_ground_count_boundary(cfw):
    t_q14 = np.arange(0, spec.WEIGHT_ONE + 1)  # every threshold gene, 0 and 1.0 included
    thr_c = np.array([cfw.threshold_counts(int(t)) for t in t_q14[::41]] + [cfw.threshold_counts(16384)])
    thr_p = perceptron.threshold_counts_batch(
        np.pad(np.concatenate([t_q14[::41], [16384]]).reshape(-1, 1), ((0, 0), (spec.THRESHOLD_GENE, 0)))
    )
    assert np.array_equal(thr_c, thr_p) and thr_c[0] == 0 and thr_c[-1] == spec.ADC_MAX
    n = t_q14.size
    genomes = np.zeros((n, spec.N_GENES), dtype=np.int16)
    genomes[:, spec.THRESHOLD_GENE] = t_q14
    thr = perceptron.threshold_counts_batch(genomes).astype(np.int64)
    offsets = np.array([-2, -1, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9])  # 12 ground sensors: t-2 .. t+9
    ground = np.clip(thr.reshape(-1, 1) + offsets, 0, spec.ADC_MAX)
    ground[::7, 0], ground[1::7, 11] = 0, 1  # holes and the smallest return
    words = perceptron.SensorWordsBatch(
        ground=ground,
        lateral=np.zeros((n, spec.N_LATERAL), dtype=np.int64),
        speed=np.zeros(n),
        wheel=np.full(n, spec.ADC_MAX),
    )
    x_c, _ = cfw.inputs_acc_batch(words, genomes)
    x_p, _ = _python_inputs_acc(words, genomes)
    assert np.array_equal(x_c, x_p)
    assert (x_c[0, : spec.N_GROUND] == spec.INPUT_ONE).all()  # threshold 0: every count is active
    assert x_c[-1, : spec.N_GROUND].tolist() == [spec.INPUT_ONE if c in (0, spec.ADC_MAX) else 0 for c in ground[-1]]


# --- genome images --------------------------------------------------------------------------------------


def _python_code(image: bytes) -> int:
    try:
        genome.unpack(image)
    except genome.GenomeError as exc:
        return next(c for cls, c in _VERIFY_CODE.items() if isinstance(exc, cls))
    return 0


def _recrc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def _malformed_images(rng: np.random.Generator) -> list[bytes]:
    good = genome.pack(genome.quantize(genome.random_genes(rng)))
    body = good[:-4]
    out = [good, b"", good[:1], good[:-1], good + b"\0", good * 2]
    out += [_recrc(b"RVG2" + body[4:]), _recrc(b"rvg1" + body[4:]), _recrc(b"\0\0\0\0" + body[4:])]
    out += [_recrc(body[:4] + struct.pack("<HH", v, c) + body[8:]) for v, c in ((0, 43), (2, 43), (1, 42), (1, 44))]
    out += [good[:-4] + struct.pack("<I", zlib.crc32(body) ^ (1 << b)) for b in range(32)]
    for k in range(spec.N_GENES):  # each gene just outside its range, CRC made right
        lo, hi = int(genome.GENE_MIN_Q14[k]), int(genome.GENE_MAX_Q14[k])
        for v in (lo - 1, hi + 1, -32768, 32767):
            out.append(_recrc(body[: 8 + 2 * k] + struct.pack("<h", v) + body[10 + 2 * k :]))
        out.append(_recrc(body[: 8 + 2 * k] + struct.pack("<h", lo) + body[10 + 2 * k :]))  # the ends are valid
    flips = [bytes(good[:i]) + bytes([good[i] ^ (1 << b)]) + good[i + 1 :] for i in range(len(good)) for b in range(8)]
    out += flips + [_recrc(f[:-4]) for f in flips]  # every single bit flip, as sent and with the CRC recomputed
    return out


def test_malformed_images_get_the_python_parsers_reason_code(cfw):
    shared = support.bad_images()  # the UDS tests' bad images, with the verdict DID 0xF1A3 must name
    images = _malformed_images(np.random.default_rng(3)) + [img for img, _ in shared.values()]
    py = np.array([_python_code(i) for i in images])
    c_shared = cfw.image_check_batch([img for img, _ in shared.values()])
    assert [VERIFY_RESULTS[c] for c in c_shared] == [verdict for _, verdict in shared.values()]
    assert np.array_equal(cfw.image_check_batch(images), py)
    assert set(py.tolist()) == {0, 1, 2, 3, 4, 5}  # every reason occurs
    code, genes = cfw.image_check(images[0])
    assert code == 0 and np.array_equal(genes, genome.unpack(images[0]))


def test_crc32_is_zlibs(cfw):
    data = np.random.default_rng(9).integers(0, 256, 1000, dtype=np.uint8).tobytes()
    assert cfw.crc32(data) == zlib.crc32(data)
    assert cfw.crc32(data[500:], cfw.crc32(data[:500])) == zlib.crc32(data)


def test_slots_activate_only_verified_images(cfw):
    rng = np.random.default_rng(4)
    q = genome.quantize(genome.random_genes(rng))
    good = genome.pack(q)
    s = cfw.new_slots()
    assert cfw.stage(s, good[:40]) == 0 and cfw.stage(s, good[40:], 40) == 0
    assert cfw.stage(s, b"x", 99) == -1  # past the written data
    assert cfw.activate(s) == 0 and s.has_active == 1 and s.staged_len == 0
    assert list(s.genome.genes_q14) == q.tolist()
    assert s.genome.thr_counts == perceptron.threshold_counts(int(q[spec.THRESHOLD_GENE]))
    bad = bytearray(genome.pack(genome.quantize(genome.random_genes(rng))))
    bad[20] ^= 0xFF
    assert cfw.stage(s, bytes(bad)) == 0 and cfw.activate(s) == 4  # CRC
    assert bytes(s.active_image) == good and list(s.genome.genes_q14) == q.tolist()  # active slot untouched
    assert cfw.stage(s, good + b"\0", 0) == -1  # longer than a slot


# --- the ECU with the C control step -----------------------------------------------------------------------


def test_ecu_with_the_c_control_step_answers_as_the_python_one(cfw):
    from firmware.host import CControlStep
    from firmware_model.control import PythonControlStep
    from firmware_model.ecu import Ecu, EcuState, Flash
    from hil.firmware_impl import make_control_step

    rng = np.random.default_rng(8)
    image = genome.pack(genome.quantize(genome.random_genes(rng)))
    ecus = [Ecu(Flash(image), control=PythonControlStep()), Ecu(Flash(image), control=CControlStep(cfw))]
    assert [e.state for e in ecus] == [EcuState.READY] * 2
    cycle, answers = 0, [[], []]
    for k in range(3000):
        cycle += int(rng.choice([1, 0, 2, 5], p=[0.97, 0.01, 0.01, 0.01]))  # repeats, gaps, watchdog trips
        words = perceptron.SensorWords(
            tuple(int(x) for x in rng.integers(0, 4096, 12)),
            tuple(int(x) for x in rng.integers(0, 2, 6)),
            int(rng.integers(0, 4096)),
            int(rng.integers(0, 4096)),
        )
        for e, out in zip(ecus, answers, strict=True):
            out.append(e.step(cycle, words))
            if k % 100 == 99:
                e.reset()  # back to READY from SAFE_STOP; the C genome is prepared again at boot
    assert answers[0] == answers[1]
    live = [a for a in answers[0] if a is not None and a != spec.MOTOR_SAFE]
    assert len(live) > 1000 and None in answers[0]
    assert spec.MOTOR_SAFE in answers[0]  # SAFE_STOP after a watchdog trip
    assert ecus[0].faults.as_dict() == ecus[1].faults.as_dict()
    assert make_control_step("python").name == "python" and make_control_step("c").name == "c"
    with pytest.raises(BadInputError, match="unknown control-step"):
        make_control_step("verilog")


_UBSAN_RUN = """
import sys
import numpy as np
from firmware_model import genome, spec
from firmware.host import CFirmware
fw = CFirmware(__import__("pathlib").Path(sys.argv[1]))
words, genomes = fw.vectors(11, 0, 200_000)
fw.controller_step_batch(words, genomes)
fw.sigmoid_batch(np.linspace(spec.INT32_MIN, spec.INT32_MAX, 100_001).astype(np.int64).astype(np.int32))
for t in (0, 1, 8191, 8192, 16383, 16384):
    fw.threshold_counts(t)
g = np.full((2, spec.N_GENES), spec.WEIGHT_ONE, dtype=np.int16)
g[1] = -spec.WEIGHT_ONE
g[:, spec.THRESHOLD_GENE] = 0
n = 2
words = type(words)(np.zeros((n, 12)), np.ones((n, 6)), np.full(n, 4095), np.full(n, 4095))
fw.inputs_acc_batch(words, g)
img = genome.pack(genome.quantize(genome.random_genes(np.random.default_rng(0))))
fw.image_check_batch([img, img[:-1], b"", img + b"x", bytes(98), b"\\xff" * 98])
print("clean")
"""


def test_no_undefined_behaviour_under_ubsan(tmp_path):
    """The same C built with -fsanitize=undefined (signed overflow, shifts, bounds abort the process)."""
    import subprocess
    import sys

    from firmware.build import UBSAN_FLAGS

    try:
        lib = build_host_library(tmp_path, UBSAN_FLAGS)
    except CBuildError as exc:
        pytest.skip(f"no UBSan runtime for the host compiler: {exc}")
    run = subprocess.run([sys.executable, "-c", _UBSAN_RUN, str(lib)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and run.stdout.strip() == "clean", run.stderr[-2000:]
    assert "runtime error" not in run.stderr
