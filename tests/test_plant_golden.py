"""Golden digests of the plant: every output bit of ``evaluate`` and of per-cycle sensing stays as it was.

The digests were generated once from the plant as calibrated in issue 21 (a model change on
purpose: docs/calibration.md) and hard-coded here, so a change that alters a single bit of a fitness,
a final pose, a termination, a sensor word or the live rovers' float state fails. The 10-run
evolution in ``docs/runs`` (issue 21's reproduction) ran on this plant. Regenerate (only for an
intended physics change) with
``.venv/bin/python tests/test_plant_golden.py``. The digests pin this project's environment
(numpy 2.4.6; one table per machine class, :func:`cpu_class`: numpy's sin/cos/tan/arctan2 differ in the last bit
between AVX-512 and other x86-64 CPUs, which moves every digest at once).

Covered: random genomes from fixed seeds plus hand-made ones (forward avoider, straight
full speed, hard left turn, reverse) on all three terrains, two seeds, 500 cycles (crashes,
holes and timeouts occur); per-cycle traces of N = 1 and N = 7 plants (sensor words, raw
ground ranges, the live rovers' state) on the named terrains and on a hand-built scene
where rovers tip over on a ramp, crash into a rock and a wall, fall into a hole and pass
walls and rocks sideways (lateral bits).
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from support import ground_ranges

from firmware_model.genome import quantize, random_genes
from firmware_model.perceptron import controller_step_batch, threshold_counts_batch, weights_with_bias_q14
from plant import TERRAIN_NAMES
from plant.arena import load_terrain
from plant.evaluate import evaluate
from plant.terrain import flat_terrain
from plant.world import BatchPlant

CYCLES = 500
TRIALS = 6
SEEDS = (3, 11)
SCENE_CYCLES = 260


def _genomes() -> np.ndarray:
    hand = np.zeros((4, 43))
    hand[0, 20], hand[0, 21:39], hand[0, 42] = -1.0, 0.5, 0.3  # forward avoider
    hand[1, 20], hand[1, 42] = -1.0, 0.5  # straight, full speed (sigmoid(1)), no steering
    hand[2, 20], hand[2, 41], hand[2, 42] = -0.6, -1.0, 0.2  # forward, hard left
    hand[3, 20], hand[3, 41], hand[3, 42] = 1.0, 1.0, 0.4  # reverse, turning right
    rnd = np.concatenate([random_genes(np.random.default_rng(s), 2) for s in (0, 1, 2)])
    return quantize(np.concatenate([hand, rnd]))


def eval_digest(terrain: str, seed: int) -> tuple[str, np.ndarray]:
    r = evaluate(_genomes(), terrain, TRIALS, CYCLES, seed)
    h = hashlib.sha256()
    for name in ("fitness", "termination", "exploration", "final_pose", "cycles_run"):
        a = np.ascontiguousarray(getattr(r, name))
        h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest(), r.termination


def _scene():
    """Ramp (56 deg) east of x = 44, a collision rock, a hole, a wall, a bump; poses heading into each."""
    terrain = flat_terrain(
        lambda X, Y: np.clip((X - 44.0) * 1.5, 0.0, None) + 0.25 * np.exp(-((X - 25.0) ** 2 + (Y - 31.0) ** 2) / 0.05),
        rocks=[(30.0, 40.0, 1.0, 1.0)],
        holes=[(30.0, 20.0, 1.5)],
        walls=[(10.0, 20.0, 10.0, 45.0, 0.25)],
    )
    poses = np.array(
        [
            [38.0, 30.0, 0.0],
            [30.0, 34.0, np.pi / 2],
            [30.0, 26.0, -np.pi / 2],
            [16.0, 30.0, np.pi],
            [12.5, 25.0, np.pi / 2],
            [20.0, 31.0, 0.0],
            [27.5, 36.0, 0.3],
        ]
    )
    return terrain, poses


def trace_digest(terrain: str, n: int, seed: int, cycles: int = 150) -> str:
    """Per-cycle words, raw ground ranges and the live rovers' state of an n-rover plant."""
    if terrain == "scene":
        terr, poses = _scene()
        g = _genomes()[[1, 1, 1, 1, 1, 4, 0]]
        cycles = SCENE_CYCLES
        plant = BatchPlant(terr, seed, np.arange(n), cycles, start_poses=poses)
    else:
        g = _genomes()[np.arange(n) % 10]
        plant = BatchPlant(load_terrain(terrain), seed, np.arange(n) % 5, cycles)
    prepared = (weights_with_bias_q14(g), threshold_counts_batch(g))
    h = hashlib.sha256()
    for _ in range(cycles):
        w = plant.sense()
        for a in w:
            h.update(np.ascontiguousarray(a, dtype=np.int64).tobytes())
        live = ~plant.done
        slant, ret = ground_ranges(
            plant.terrain,
            plant.x[live],
            plant.y[live],
            plant.cos_h[live],
            plant.sin_h[live],
            plant.z_body[live],
            plant.pitch[live],
            plant.roll[live],
        )
        h.update(slant.tobytes() + ret.tobytes())
        for name in (
            "x",
            "y",
            "heading",
            "cos_h",
            "sin_h",
            "v",
            "delta",
            "forward",
            "z_body",
            "pitch",
            "roll",
            "fitness_sum",
        ):
            h.update(np.ascontiguousarray(getattr(plant, name)[live], dtype=np.float64).tobytes())
        h.update(plant.done.tobytes() + plant.termination.tobytes() + plant.visited.tobytes())
        h.update(plant.visited_centre.tobytes() + plant.wheel_low[live].tobytes())
        plant.step(controller_step_batch(w, g, prepared))
    return h.hexdigest()


def cpu_class() -> str:
    """The class of machine the digests depend on: numpy's SIMD sin/cos/tan/arctan2 give other last bits
    with AVX-512 (SVML kernels) than on AVX2 / baseline x86-64 or other CPUs."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = set(next(line for line in f if line.startswith("flags")).split())
    except (OSError, StopIteration):
        flags = set()
    return "x86-64-avx512" if {"avx512f", "avx512dq", "avx512bw", "avx512vl"} <= flags else "baseline"


#: per machine class, generated once from the calibrated plant of issue 21 (the speed word as a force level, the
#: ground reading linear over the ray's reach; docs/calibration.md) with
#: ``.venv/bin/python tests/test_plant_golden.py``.
#: The earlier tables (the issue-12 plant, commit 44e53cf's on an AVX-512 box, 2e49008's on an AMD EPYC) are in git
#: history; no AVX-512 machine has generated this plant's table yet.
GOLDEN: dict[str, tuple[dict, dict] | None] = {
    "x86-64-avx512": None,
    "baseline": (
        {
            ("original", 3): "e670eb30f928f4660f65a94989eafc8145fd05974e27d555a4107b14bb29c040",
            ("original", 11): "b4a36952ae04014b1d3017716d20869a21021514b5875dba62aaaa15185397f7",
            ("rough", 3): "622b4c58440dcf8a3e2103f67e51bc2ec1eff737416d390ae7e68c034f10be4a",
            ("rough", 11): "4aefc79079e1ece2fd6592d23f20b9b5ab137c872cacac6d3f08c8c972015fd7",
            ("obstacles", 3): "bb3a49229d94802960435e09a5e6540bd3b9ca931e8807eeb99e38a5f655dbd0",
            ("obstacles", 11): "3f3beb6df8efa221177957494a7bb9aecac6d12fa73b928d7c60da5f141f5c74",
        },
        {
            ("original", 1, 5): "6e7422e8a46f0871c040a5508fc665fcc27dda4660a6bfa2bc80a04c4c8371ea",
            ("rough", 1, 2): "bb077124c9aabcb8f080483dacdbec75b03f3a42d36fc2ec614896d0a818abe8",
            ("obstacles", 7, 4): "584a998a635a6108dcdbdfff07288b22c1f714066dfff9113e609488bacae996",
            ("original", 7, 9): "fc2a1949a91efd70d049ec697e11ee648170697b3456f23d57a971f59b150d85",
            ("scene", 7, 1): "1adebb219fce94d9d760c3dc757d49b8295cc46039e1cf0e6e9c87c7f016df13",
        },
    ),
}
_TABLES = GOLDEN[cpu_class()]
EVAL_GOLDEN, TRACE_GOLDEN = _TABLES if _TABLES is not None else ({}, {})
needs_table = pytest.mark.skipif(
    _TABLES is None,
    reason=f"no golden digests for machine class {cpu_class()!r} yet: generate them on one "
    "(python tests/test_plant_golden.py) and add the table",
)
TRACE_CASES = [("original", 1, 5), ("rough", 1, 2), ("obstacles", 7, 4), ("original", 7, 9), ("scene", 7, 1)]


@needs_table
@pytest.mark.parametrize("terrain", TERRAIN_NAMES)
@pytest.mark.parametrize("seed", SEEDS)
def test_evaluate_is_bit_identical_to_the_golden_run(terrain, seed):
    digest, _ = eval_digest(terrain, seed)
    assert digest == EVAL_GOLDEN[terrain, seed]


def test_golden_runs_exercise_every_termination_cause():
    causes = set()
    for terrain in TERRAIN_NAMES:
        causes |= set(eval_digest(terrain, SEEDS[0])[1].ravel().tolist())
    assert {0, 1, 2} <= causes
    terr, poses = _scene()
    plant = BatchPlant(terr, 1, np.arange(7), SCENE_CYCLES, start_poses=poses)
    g = _genomes()[[1, 1, 1, 1, 1, 4, 0]]
    prepared = (weights_with_bias_q14(g), threshold_counts_batch(g))
    lateral = 0
    for _ in range(SCENE_CYCLES):
        w = plant.sense()
        lateral += int(w.lateral.sum())
        plant.step(controller_step_batch(w, g, prepared))
    assert plant.termination[:4].tolist() == [3, 1, 2, 1] and lateral > 0


@needs_table
@pytest.mark.parametrize(("terrain", "n", "seed"), TRACE_CASES)
def test_sensing_trace_is_bit_identical_to_the_golden_run(terrain, n, seed):
    assert trace_digest(terrain, n, seed) == TRACE_GOLDEN[terrain, n, seed]


if __name__ == "__main__":
    print("EVAL_GOLDEN = {")
    allc = set()
    for terrain in TERRAIN_NAMES:
        for seed in SEEDS:
            d, term = eval_digest(terrain, seed)
            allc |= set(term.ravel().tolist())
            print(f"    ({terrain!r}, {seed}): {d!r},  # causes {np.bincount(term.ravel(), minlength=4).tolist()}")
    print("}")
    print("TRACE_GOLDEN = {")
    for terrain, n, seed in TRACE_CASES:
        print(f"    ({terrain!r}, {n}, {seed}): {trace_digest(terrain, n, seed)!r},")
    print("}")
