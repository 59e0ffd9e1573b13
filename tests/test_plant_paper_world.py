"""The paper's world keeps its recipe: obstacle counts and passages, sensor reach into holes, wheel width,
rough patches (issue 12).

Every named terrain on the default arena and on the robustness analysis's arena seeds (plus a few
more) is checked for the recipe's promises: the paper's obstacle-square counts, many rocks of
several sizes, holes the rover cannot straddle, no passage narrower than the rover's width plus a
margin, crossable cobble fields the ground sensors see, boulder fields that tip the rover over.
"""

from __future__ import annotations

import numpy as np
import pytest
from plant_reference import reading_at
from support import ground_ranges_xy

from firmware_model.spec import MOTOR_SAFE, MOTOR_STEER_STRAIGHT, OUT_MAX
from plant import TERMINATION_CODES, TERRAIN_NAMES
from plant.arena import RECIPE, generate_terrain, passage_violations
from plant.rover import (
    BODY_CENTER_X_M,
    BODY_LENGTH_M,
    BODY_WIDTH_M,
    GROUND_DOWN_DEG,
    GROUND_REACH_BELOW_M,
    MAST_HEIGHT_M,
    MAST_X_M,
)
from plant.sensors import AZ_RAD, D_REACH_M
from plant.terrain import ARENA_SEED, OBSTACLE_SQUARE_TARGET, flat_terrain
from plant.world import BatchPlant

#: the default arena, the robustness analysis's default arena seeds, and a few others
ARENA_SEEDS = sorted({ARENA_SEED, *range(ARENA_SEED, ARENA_SEED + 5), 0, 1, 7, 12345})
X0, Y0 = 20.0, 30.0


@pytest.fixture(scope="module", params=[(t, s) for t in TERRAIN_NAMES for s in ARENA_SEEDS], ids=str)
def arena(request):
    name, seed = request.param
    return generate_terrain(name, seed)


def test_arena_keeps_the_papers_counts_and_passages(arena):
    assert arena.n_obstacle_squares == OBSTACLE_SQUARE_TARGET[arena.name]
    disks = np.vstack([arena.rocks[:, :3], arena.holes])
    assert passage_violations(disks) == []
    assert len(arena.rocks) >= (8 if arena.name != "obstacles" else 20)
    assert arena.rocks[:, 2].max() - arena.rocks[:, 2].min() > 0.3  # several sizes
    assert (arena.rocks[:, 3] > 0.5).all()  # every collision rock is taller than the climbable limit
    assert len(arena.holes) >= RECIPE.holes
    assert (arena.holes[:, 2] >= 0.6 * RECIPE.hole_radius_m[0]).all()  # second lobes are smaller, not tiny
    assert arena.holes[:, 2].max() >= RECIPE.hole_radius_m[0]
    assert len(arena.rough_patches) == RECIPE.cobble_fields + RECIPE.boulder_fields
    assert len(arena.boulder_fields) == RECIPE.boulder_fields


def test_passage_rule_catches_a_narrow_gap():
    w = BODY_WIDTH_M
    assert passage_violations(np.array([[20.0, 20.0, 1.0], [20.0 + 2.0 + w, 20.0, 1.0]]))  # a gap of the rover's width
    assert passage_violations(np.array([[20.0, 20.0, 1.0], [21.5, 20.0, 1.0]])) == []  # overlapping: one obstacle
    assert passage_violations(np.array([[2.0, 20.0, 1.0]]))  # 1 m from the border


def test_arena_seed_changes_the_layout_and_the_default_stays_fixed():
    a, b, c = generate_terrain("original"), generate_terrain("original", ARENA_SEED), generate_terrain("original", 3)
    assert a.heights.tobytes() == b.heights.tobytes() and a.seed == ARENA_SEED
    assert a.heights.tobytes() != c.heights.tobytes() and a.rocks.tobytes() != c.rocks.tobytes()
    rough, obst = generate_terrain("rough", 3), generate_terrain("obstacles", 3)
    assert rough.rocks.tobytes() == c.rocks.tobytes() and rough.holes.tobytes() == c.holes.tobytes()
    assert np.abs(rough.heights - c.heights).mean() > 0.01  # the same obstacles, rougher
    assert obst.rocks[: len(c.rocks)].tobytes() == c.rocks.tobytes()  # original's obstacles plus extra ones


def _patch_rays(terrain, patches, n=4000, seed=0):
    """Ground readings of rovers placed so that their rays' ground points fall inside ``patches``."""
    rng = np.random.default_rng(seed)
    k = rng.integers(len(patches), size=n)
    rho = patches[k, 2] * 0.7 * np.sqrt(rng.random(n))
    a, heading = rng.uniform(0, 2 * np.pi, n), rng.uniform(-np.pi, np.pi, n)
    ahead = MAST_X_M + MAST_HEIGHT_M  # the rays meet flat ground this far ahead of the rover
    x = patches[k, 0] + rho * np.cos(a) - ahead * np.cos(heading)
    y = patches[k, 1] + rho * np.sin(a) - ahead * np.sin(heading)
    xy, cs = np.stack([x, y]), np.stack([np.cos(heading), np.sin(heading)])
    zero = np.zeros(n)
    slant, ret = ground_ranges_xy(terrain, xy, cs, zero, zero, zero)
    return np.where(ret, reading_at(slant), 0.0)


def _clear_cobble_fields(arena):
    """The cobble fields with no collision obstacle or boulder field within 3 m."""
    hazards = np.vstack([arena.rocks[:, :3], arena.holes, arena.boulder_fields[:, :3]])
    return np.array(
        [p for p in arena.cobble_fields if (np.hypot(*(hazards[:, :2] - p[:2]).T) - hazards[:, 2] > p[2] + 3).all()]
    )


def test_cobble_fields_are_seen_but_stay_under_the_rock_readings():
    arena = generate_terrain("original")
    clear = _clear_cobble_fields(arena)
    assert len(clear) >= 2
    on_cobbles = _patch_rays(arena, clear)
    flat = _patch_rays(flat_terrain(), clear)
    assert on_cobbles.std() > 2 * flat.std()  # the ground sensors do see the roughness
    assert np.percentile(on_cobbles, 99) < reading_at(2**0.5 * (MAST_HEIGHT_M - 0.5))  # under a 0.5 m rock's
    boulders = _patch_rays(arena, arena.boulder_fields)
    assert np.mean(boulders > 0.3) > 5 * np.mean(on_cobbles > 0.3)


def _drive_into(arena, patches, trials):
    """Rovers started 1 m outside each patch, heading for its centre, full speed straight ahead."""
    poses = []
    for i in range(trials):
        cx, cy, r, _ = patches[i % len(patches)]
        a = 2 * np.pi * i / trials
        poses.append([cx + (r + 1.0) * np.cos(a), cy + (r + 1.0) * np.sin(a), a + np.pi])
    plant = BatchPlant(arena, 0, np.arange(trials), 400, start_poses=np.array(poses))
    cycles = int(max(patches[:, 2]) * 2 / 0.04) + 60
    m = np.tile([OUT_MAX, MOTOR_STEER_STRAIGHT], (trials, 1))
    for _ in range(cycles):
        plant.step(m)
    return plant.results()


def test_boulder_fields_tip_the_rover_over_cobble_fields_do_not():
    arena = generate_terrain("original")
    clear = _clear_cobble_fields(arena)  # (driving through one must not end on a rock or in a hole)
    over_cobbles = _drive_into(arena, clear, 24)
    assert np.mean(over_cobbles.termination == TERMINATION_CODES["tipover"]) <= 0.1
    over_boulders = _drive_into(arena, arena.boulder_fields, 24)
    assert np.mean(over_boulders.termination == TERMINATION_CODES["timeout"]) <= 0.1  # nobody gets through ...
    assert np.mean(over_boulders.termination == TERMINATION_CODES["tipover"]) >= 0.6  # ... most tip over


def test_ground_rays_reach_0p4_m_below_ground():
    assert pytest.approx((MAST_HEIGHT_M + GROUND_REACH_BELOW_M) / np.sin(np.deg2rad(GROUND_DOWN_DEG))) == D_REACH_M
    depth = 0.3  # a step down the ray still reaches ...
    shallow = flat_terrain(lambda x, y: np.where(x > X0 + 2.0, -depth, 0.0))
    deep = flat_terrain(lambda x, y: np.where(x > X0 + 2.0, -(GROUND_REACH_BELOW_M + 0.15), 0.0))  # ... one it does not
    xy, cs, zero = np.array([[X0], [Y0]]), np.array([[1.0], [0.0]]), np.zeros(1)
    _, ret_shallow = ground_ranges_xy(shallow, xy, cs, zero, zero, zero)
    _, ret_deep = ground_ranges_xy(deep, xy, cs, zero, zero, zero)
    assert ret_shallow[0, 4:8].all() and not ret_deep[0, 4:8].any()


def _ray_path_in_hole(pose, hole):
    """Per ray: does its path from ground level down to the reach depth (flat-ground geometry) lie over the hole?"""
    x, y, h = pose
    mx, my = x + MAST_X_M * np.cos(h), y + MAST_X_M * np.sin(h)
    out = []
    for az in AZ_RAD:
        u = np.linspace(MAST_HEIGHT_M, MAST_HEIGHT_M + GROUND_REACH_BELOW_M, 9)
        px, py = mx + u * np.cos(h + az), my + u * np.sin(h + az)
        out.append(bool((np.hypot(px - hole[0], py - hole[1]) < hole[2] - 0.15).all()))
    return np.array(out)


@pytest.mark.parametrize("radius", [RECIPE.hole_radius_m[0], RECIPE.hole_radius_m[1]])
def test_a_hole_approached_head_on_reads_zero_from_first_sight_until_the_drop(radius):
    hole = (X0 + 8.0, Y0, radius)
    plant = BatchPlant(flat_terrain(holes=[hole]), 0, np.arange(1), 2000, start_poses=np.array([[X0, Y0, 0.0]]))
    seen = None  # the rays that look into the hole, from the first cycle any does
    cycles = 0
    while not plant.done[0]:
        words = plant.sense()
        looking = _ray_path_in_hole(plant.pose[0], hole)
        assert (words.ground[0][looking] == 0).all(), f"cycle {cycles}: a ray looking into the hole returned"
        if seen is None and looking.any():
            seen = looking
        if seen is not None:  # a ray that saw the hole keeps reading 0 until the rover drops
            assert (words.ground[0][seen] == 0).all(), f"cycle {cycles}: the hole went out of sight"
        plant.step(np.array([[OUT_MAX, MOTOR_STEER_STRAIGHT]]))
        cycles += 1
    assert seen is not None and seen.sum() >= 2
    assert plant.termination[0] == TERMINATION_CODES["hole"]


def test_no_hole_under_the_footprint_goes_unnoticed():
    """A hole of the recipe's smallest radius centred anywhere under the footprint ends the trial as ``hole``."""
    r = RECIPE.hole_radius_m[0]  # (a second lobe is smaller, but always joined to a main one)
    rng = np.random.default_rng(4)
    offsets = np.column_stack(
        [
            BODY_CENTER_X_M + rng.uniform(-BODY_LENGTH_M / 2, BODY_LENGTH_M / 2, 40),
            rng.uniform(-BODY_WIDTH_M / 2, BODY_WIDTH_M / 2, 40),
        ]
    )
    for dx, dy in offsets:
        p = BatchPlant(flat_terrain(holes=[(X0 + dx, Y0 + dy, r)]), 0, np.arange(1), 2, start_poses=[[X0, Y0, 0.0]])
        p.step(np.array([list(MOTOR_SAFE)]))  # standing still
        assert p.termination[0] == TERMINATION_CODES["hole"], (dx, dy)


def test_wheel_width_catches_a_hole_a_point_wheel_misses():
    # a hole whose rim passes 0.1 m inside the middle wheel's centre line: only the wheel's inner half is over it
    from plant.rover import WHEEL_XY

    mid_y = WHEEL_XY[1, 1]
    r = 0.6
    hole = (X0 + WHEEL_XY[1, 0], Y0 + mid_y - 0.1 - r, r)
    p = BatchPlant(flat_terrain(holes=[hole]), 0, np.arange(1), 2, start_poses=[[X0, Y0, 0.0]])
    assert p.wheel_ground[0].min() > -1.0  # the wheel centres are all on the ground
    p.step(np.array([list(MOTOR_SAFE)]))
    assert p.termination[0] == TERMINATION_CODES["hole"]
