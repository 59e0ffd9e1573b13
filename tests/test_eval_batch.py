"""The fast path: batch composition never changes a trial, determinism, terrains, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from support import trial_keys

from firmware_model.genome import quantize, random_genes, save_file
from plant import TERRAIN_NAMES
from plant.arena import generate_terrain, load_terrain
from plant.evaluate import evaluate
from plant.noise import cycle_normals
from plant.terrain import OBSTACLE_SQUARE_TARGET
from plant.world import BatchPlant

CYCLES = 250


def _avoider():
    """A hand-made controller: drive forward, steer left when any ground or lateral sensor fires."""
    g = np.zeros(43)
    g[20] = -1.0  # speed bias on the -1 input: forward at sigmoid(1)
    g[21 : 21 + 18] = 0.5  # steering weights of the 12 ground + 6 lateral inputs
    g[42] = 0.3  # threshold
    return g


def _genomes(n, seed=7):
    """The avoider with per-genome variations, so trials meet obstacles and differ."""
    rng = np.random.default_rng(seed)
    g = np.tile(_avoider(), (n, 1))
    if n > 1:
        g[1:] += rng.uniform(-0.4, 0.4, size=(n - 1, 43))
    return quantize(g)


def _fields(r, rows=slice(None)):
    return [
        np.asarray(getattr(r, f))[rows] for f in ("fitness", "termination", "exploration", "final_pose", "cycles_run")
    ]


def test_batch_of_8_equals_8_batches_of_1():
    g = _genomes(1)
    one_batch = evaluate(g, "original", 8, CYCLES, 3)
    singles = evaluate(g, "original", 8, CYCLES, 3, max_batch=1)
    for a, b in zip(_fields(one_batch), _fields(singles), strict=True):
        assert a.tobytes() == b.tobytes()
    assert len(set(one_batch.termination[0].tolist())) > 1 or one_batch.fitness.std() > 0  # trials differ


def test_trials_do_not_depend_on_the_other_rovers():
    g = _genomes(12)
    alone = evaluate(g[5:6], "obstacles", 4, CYCLES, 1)
    crowd = evaluate(g, "obstacles", 4, CYCLES, 1)
    chunked = evaluate(g, "obstacles", 4, CYCLES, 1, max_batch=7)
    for a, b, c in zip(_fields(alone), _fields(crowd, slice(5, 6)), _fields(chunked, slice(5, 6)), strict=True):
        assert a.tobytes() == b.tobytes() == c.tobytes()
    assert (crowd.termination != 0).any()  # the scene has crashes, holes or tip-overs in it


def test_same_seed_same_bytes_other_seed_other_trials():
    g = _genomes(2)
    a = evaluate(g, "rough", 3, 120, 11)
    b = evaluate(g, "rough", 3, 120, 11)
    c = evaluate(g, "rough", 3, 120, 12)
    for x, y in zip(_fields(a), _fields(b), strict=True):
        assert x.tobytes() == y.tobytes()
    assert not np.array_equal(a.final_pose, c.final_pose)


def test_start_poses_are_per_trial_and_safe():
    terr = load_terrain("obstacles")
    p1 = BatchPlant(terr, 4, np.array([0, 1, 2, 3]), 10)
    p2 = BatchPlant(terr, 4, np.array([3, 3, 0]), 10)
    np.testing.assert_array_equal(p1.pose[3], p2.pose[0])
    np.testing.assert_array_equal(p1.pose[0], p2.pose[2])
    for x, y, _h in p1.pose:
        assert terr.hazard_distance(x, y) > 3.0
    assert not p1.done.any()


def test_noise_is_counter_based():
    keys = trial_keys("original", 0, np.arange(50))
    full = cycle_normals(keys, 17, 12, 1)
    np.testing.assert_array_equal(full[[7, 31]], cycle_normals(keys[[7, 31]], 17, 12, 1))
    assert not np.array_equal(full, cycle_normals(keys, 18, 12, 1))
    assert abs(full.mean()) < 0.1 and 0.9 < full.std() < 1.1


@pytest.mark.parametrize("name", TERRAIN_NAMES)
def test_terrains_are_deterministic_with_paper_obstacle_counts(name):
    a = generate_terrain(name)
    b = generate_terrain(name)
    assert a.heights.tobytes() == b.heights.tobytes()
    assert a.obstacle_clearance.tobytes() == b.obstacle_clearance.tobytes()
    assert a.n_obstacle_squares == OBSTACLE_SQUARE_TARGET[name]  # paper: 37, 37, 91
    assert (a.rocks[:, 3] > 0.5).all()  # collision rocks are the ones too tall to climb


def test_rough_has_the_same_obstacles_and_more_roughness():
    orig, rough, obst = (load_terrain(n) for n in TERRAIN_NAMES)
    np.testing.assert_array_equal(orig.rocks, rough.rocks)
    np.testing.assert_array_equal(orig.holes, rough.holes)
    assert len(obst.rocks) > len(orig.rocks) and len(obst.holes) >= len(orig.holes)
    np.testing.assert_array_equal(obst.rocks[: len(orig.rocks)], orig.rocks)
    d_orig = np.abs(np.diff(orig.heights[200:400, 200:400], axis=1)).mean()
    d_rough = np.abs(np.diff(rough.heights[200:400, 200:400], axis=1)).mean()
    assert d_rough > 1.3 * d_orig


def _rover(*args):
    return subprocess.run(
        [sys.executable, "-m", "ga_host.cli.main", *args], capture_output=True, text=True, timeout=120
    )


def test_cli_eval_json(tmp_path):
    path = tmp_path / "g.json"
    save_file(path, random_genes(np.random.default_rng(2)))
    out = _rover("eval", str(path), "--trials", "3", "--cycles", "60", "--seed", "5", "--json")
    assert out.returncode == 0, out.stderr
    obj = json.loads(out.stdout)
    assert len(obj["trials"]) == 3
    assert obj["fitness"] == pytest.approx(np.mean(obj["trials"]))
    assert set(obj["terminations"]) == {"timeout", "crash", "hole", "tipover"}
    assert sum(obj["terminations"].values()) == 3
    assert 0 <= obj["exploration"] <= 1 and obj["obstacle_squares"] == 37
    direct = evaluate(quantize(random_genes(np.random.default_rng(2))).reshape(1, -1), "original", 3, 60, 5)
    assert obj["trials"] == direct.fitness[0].tolist()  # the CLI is the same fast path


def test_cli_eval_bad_input(tmp_path):
    path = tmp_path / "g.json"
    save_file(path, random_genes(np.random.default_rng(2)))
    for args in (
        ["eval", str(tmp_path / "missing.json")],
        ["eval", str(path), "--terrain", "mars"],
        ["eval", str(path), "--trials", "0"],
        ["render", str(path), "--out", str(tmp_path / "x.png"), "--cycles", "-1"],
    ):
        out = _rover(*args)
        assert out.returncode == 2 and "Traceback" not in out.stderr
        assert out.stderr.strip().count("\n") == 0 or "rover: error" in out.stderr


def test_cli_render_writes_a_png(tmp_path):
    path = tmp_path / "g.json"
    save_file(path, random_genes(np.random.default_rng(4)))
    png = tmp_path / "map.png"
    out = _rover("render", str(path), "--terrain", "obstacles", "--cycles", "50", "--out", str(png))
    assert out.returncode == 0, out.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
