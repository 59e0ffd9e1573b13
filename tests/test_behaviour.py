"""``rover analyze behaviour``: its counts equal hand counts on small scenes, its trajectories are the fast path's."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from firmware_model.genome import dequantize, quantize, save_file
from firmware_model.spec import CYCLE_PERIOD_S, N_GENES, THRESHOLD_GENE
from ga_host.behaviour import END_CAUSES, behaviour, record, summarise
from ga_host.behaviour_record import SIGHTING_WINDOW_CYCLES
from plant.actuators import motor_commands
from plant.evaluate import evaluate, run_batch
from plant.rover import POINT_TURN_START_DEG
from plant.terrain import flat_terrain
from plant.world import BatchPlant

SPEED_BIAS, STEER_BIAS = 20, 41  #: gene indices of the two biases
STEER_WHEEL_WEIGHT = 21 + 19  #: the steering neuron's weight on the wheel-position input


def straight_genome(threshold: float = 1.0) -> np.ndarray:
    """Forward at ~0.23 m/s (speed bias -1: net +1), steering straight (all steering genes 0)."""
    g = np.zeros(N_GENES)
    g[SPEED_BIAS] = -1.0
    g[THRESHOLD_GENE] = threshold
    return quantize(g[None, :])


def left_turner_genome() -> np.ndarray:
    """Forward, steering hard left: bias -1 plus the wheel position's own feedback (net > 1.4: beyond 48 deg)."""
    g = straight_genome()[0].astype(np.float64) / (1 << 14)
    g[STEER_BIAS] = -1.0
    g[STEER_WHEEL_WEIGHT] = 1.0
    return quantize(g[None, :])


def hand_run(terrain, poses: np.ndarray, genome: np.ndarray, cycles: int) -> dict:
    """The same trials driven with a plain counting observer: the figures the recorder must reproduce."""
    plant = BatchPlant(terrain, 0, np.arange(len(poses)), cycles, start_poses=poses)
    n = plant.n
    out = {
        "zero": [],
        "alive": np.zeros(n, int),
        "hard": np.zeros(n, int),
        "left": np.zeros(n, int),
        "x": [],
        "dist": np.zeros(n),
    }
    alive = ~plant.done.copy()

    def watch(p: BatchPlant, words, motor) -> None:
        nonlocal alive
        cmd = motor_commands(motor)
        out["zero"].append(np.where(alive, (np.asarray(words.ground) == 0).any(axis=1), False))
        out["alive"] += alive
        out["hard"] += alive & (np.abs(cmd[:, 1]) > POINT_TURN_START_DEG)
        out["left"] += alive & (cmd[:, 1] > POINT_TURN_START_DEG)
        out["dist"] += np.where(alive, np.abs(p.forward) * CYCLE_PERIOD_S, 0.0)
        out["x"].append(p.x.copy())
        alive = ~p.done.copy()

    out["res"] = run_batch(plant, np.repeat(genome, n, axis=0), cycles, observe=watch)
    return out


def recorded(terrain, poses: np.ndarray, genome: np.ndarray, cycles: int):
    plant = BatchPlant(terrain, 0, np.arange(len(poses)), cycles, start_poses=poses)
    rec, res, ends = record(plant, np.repeat(genome, plant.n, axis=0), cycles)
    return rec, res, ends, summarise("scene", np.arange(plant.n), rec, res.termination, ends, plant.n)


def test_open_ground_straight_run_matches_hand_counts() -> None:
    terr = flat_terrain(name="open")
    poses = np.array([[10.0, 30.0, 0.0], [50.0, 20.0, 0.0]])
    cycles = 600
    hand = hand_run(terr, poses, straight_genome(), cycles)
    rec, res, _, s = recorded(terr, poses, straight_genome(), cycles)
    assert s.ends == {**dict.fromkeys(END_CAUSES, 0), "survived": 2}
    assert s.hard_turn_share == 0.0 and s.hard_left_share is None
    assert s.reverse_share == 0.0 and s.phantom_rate == 0.0 and s.false_rock_rate == 0.0
    # straight along +x: the distance is the x travelled, and no square is entered twice
    np.testing.assert_allclose(rec.distance, res.final_pose[:, 0] - poses[:, 0], rtol=1e-12)
    np.testing.assert_allclose(rec.distance, hand["dist"], rtol=1e-12)
    assert s.revisit_share == 0.0
    assert s.squares_per_m == pytest.approx(res.visited.sum() / hand["dist"].sum(), rel=1e-12)
    # near the east edge (x past 55 m; this scene has ground beyond 60 m), counted from the hand run's positions
    xs = np.array(hand["x"])
    assert int(rec.near_cliff.sum()) == int((60.0 - xs < 5.0).sum())
    assert rec.near_cliff[0] == 0 and rec.near_cliff[1] > 0
    assert len(s.coverage_pct) == cycles // 100
    assert s.coverage_pct[-1] == pytest.approx(100.0 * res.exploration.mean())


def test_hole_ahead_is_seen_and_its_lead_matches_the_hand_count() -> None:
    terr = flat_terrain(holes=[(22.0, 30.0, 2.0)], name="hole")
    poses = np.array([[10.0, 30.0, 0.0]])
    cycles = 1500
    hand = hand_run(terr, poses, straight_genome(), cycles)
    _, res, ends, s = recorded(terr, poses, straight_genome(), cycles)
    assert END_CAUSES[ends[0]] == "hole"
    assert s.ends["hole"] == 1 and s.drop_axle == {"front": 1, "middle": 0, "rear": 0}
    end = int(res.cycles_run[0]) - 1
    zero = np.array(hand["zero"])[:, 0]
    lo = max(0, end - SIGHTING_WINDOW_CYCLES)
    first = lo + int(np.flatnonzero(zero[lo : end + 1])[0])
    assert s.drop_seen == 1 and s.lead_hole_cycles == end - first
    assert s.phantom_rate == 0.0  # every zero reading had the hole under the ray
    assert s.speed_hazard_m_s is not None and s.speed_hazard_m_s > 0.2  # it never slowed down


def test_cliff_rock_and_wall_are_told_apart() -> None:
    cliff = flat_terrain(height_fn=lambda X, Y: np.where(X > 30.0, -5.0, 0.0), name="cliff")
    _, _, _, s = recorded(cliff, np.array([[20.0, 30.0, 0.0]]), straight_genome(), 1500)
    assert s.ends["cliff"] == 1 and s.ends["hole"] == 0
    rock = flat_terrain(rocks=[(20.0, 30.0, 1.0, 1.0)], walls=[(10.0, 10.0, 10.0, 50.0, 0.2)], name="rock")
    poses = np.array([[12.0, 30.0, 0.0], [14.0, 20.0, np.pi]])  # one drives into the rock, one into the wall
    _, _, ends, s = recorded(rock, poses, straight_genome(), 1500)
    assert [END_CAUSES[e] for e in ends] == ["rock", "wall"]
    assert s.rock_front_corner == 0  # head on: bearing ~0


def test_hard_left_turner_counts_match_and_it_revisits() -> None:
    terr = flat_terrain(name="open")
    poses = np.array([[30.0, 30.0, 0.0]])
    cycles = 2000
    hand = hand_run(terr, poses, left_turner_genome(), cycles)
    rec, _, _, s = recorded(terr, poses, left_turner_genome(), cycles)
    assert int(rec.hard_cycles[0]) == int(hand["hard"][0]) > 0.9 * cycles
    assert s.hard_left_share == pytest.approx(hand["left"][0] / hand["hard"][0]) and s.hard_left_share == 1.0
    assert s.hard_turn_share == pytest.approx(hand["hard"][0] / hand["alive"][0])
    assert s.revisit_share > 0.5  # circling on the spot: most of the distance is in squares seen before


def test_behaviour_drives_the_fast_paths_trajectories() -> None:
    g = straight_genome(0.3)[0].astype(np.float64) / (1 << 14)
    rng = np.random.default_rng(3)
    other = np.clip(g + rng.uniform(-0.5, 0.5, g.size), -1, 1)
    other[THRESHOLD_GENE] = 0.25
    run = behaviour([("a", g), ("b", other)], trials=4, cycles=400, seed=7)
    ref = evaluate(quantize(np.stack([g, other])), "original", 4, 400, 7)
    assert run.fitness == [float(x) for x in ref.mean_fitness]  # bit for bit
    assert [c.exploration_pct for c in run.controllers] == [100.0 * float(e.mean()) for e in ref.exploration]
    assert sum(run.pooled.ends.values()) == 8


def test_cli_writes_figure_table_and_json(tmp_path) -> None:
    genome = tmp_path / "g.json"
    save_file(genome, dequantize(straight_genome(0.3)[0]))
    out = tmp_path / "b.png"
    cmd = [sys.executable, "-m", "ga_host.cli.main", "analyze", "behaviour", str(genome)]
    p = subprocess.run(
        [*cmd, "--trials", "2", "--cycles", "200", "--out", str(out), "--json", "-q"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert p.returncode == 0, p.stderr
    obj = json.loads(p.stdout)
    assert obj["analysis"] == "behaviour" and obj["controllers"][0]["label"] == "g"
    assert out.stat().st_size > 10_000 and (tmp_path / "b.md").read_text().startswith("Behaviour on original")
    bad = subprocess.run([*cmd, "--terrain", "moon", "--out", str(out)], capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and "unknown terrain 'moon'" in bad.stderr and "Traceback" not in bad.stderr


def test_a_plant_leaves_the_callers_start_poses_alone() -> None:
    """With one rover the (1, 2) -> (2, 1) transpose is contiguous: the plant once drove the caller's array."""
    poses = np.array([[10.0, 30.0, 0.0]])
    plant = BatchPlant(flat_terrain(name="open"), 0, np.arange(1), 50, start_poses=poses)
    run_batch(plant, straight_genome(), 50)
    assert poses.tolist() == [[10.0, 30.0, 0.0]] and plant.x[0] > 10.5
