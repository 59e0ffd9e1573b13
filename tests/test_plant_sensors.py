"""Sensor readings on hand-built scenes: flat ground, a rock ahead, a hole ahead, walls at the side."""

from __future__ import annotations

import numpy as np
import pymunk
import pytest
from plant_reference import reading_at
from support import ground_ranges, lateral_bits

from firmware_model.spec import ADC_MAX
from plant.arena import load_terrain
from plant.sensors import D_MAX_M, D_REACH_M
from plant.terrain import CELL_M, N_NODES, ORIGIN_M, flat_terrain
from plant.world import BatchPlant

N = 4
X0, Y0 = 30.0, 30.0


def _rays(terrain, heading=0.0, z_body=0.0):
    x, y = np.full(N, X0), np.full(N, Y0)
    z = np.full(N, z_body)
    zero = np.zeros(N)
    return ground_ranges(terrain, x, y, np.full(N, np.cos(heading)), np.full(N, np.sin(heading)), z, zero, zero)


def _plant(terrain, heading=0.0):
    return BatchPlant(terrain, 0, np.arange(1), 10, start_poses=np.array([[X0, Y0, heading]]))


def test_sensor_curve_values():
    # the reading's reference points (plant.sensors): flat ground ~3.1 m -> ~0.154, a 0.5 m rock face at 2.4 m -> ~0.35
    assert reading_at(3.11) == pytest.approx(0.154, abs=0.005)
    assert reading_at(2.4) == pytest.approx(0.347, abs=0.005)
    assert reading_at(0.0) == 1.0 and reading_at(D_REACH_M) == 0.0  # linear over the ray's reach
    assert reading_at(D_MAX_M) == 0.0  # beyond the reach (no return there anyway) it does not go negative
    d = np.linspace(0.0, D_REACH_M, 50)
    assert np.all(np.diff(reading_at(d)) < 0)  # monotone: nearer = stronger
    np.testing.assert_allclose(np.diff(reading_at(d), 2), 0.0, atol=1e-12)  # and linear


def test_flat_ground_reads_about_0154():
    slant, ret = _rays(flat_terrain())
    assert ret.all()
    np.testing.assert_allclose(slant, 2.2 * np.sqrt(2), atol=0.01)  # 45 deg down from 2.2 m
    words = _plant(flat_terrain()).sense()
    counts = words.ground[0]
    flat = float(reading_at(2.2 * np.sqrt(2)))
    assert np.all(np.abs(counts - flat * ADC_MAX) < 3.5 * 0.01 * ADC_MAX + 2)  # noise is bounded at 3.46 sigma
    assert counts.std() > 0  # noise is there
    assert words.lateral.sum() == 0
    assert words.speed[0] == 2048 and words.wheel[0] == 2048  # standing still, wheels straight


def test_rock_ahead_raises_the_middle_rays():
    rock = flat_terrain(rocks=[(X0 + 3.0, Y0, 0.6, 0.9)])
    slant, ret = _rays(rock)
    mid = slant[0, 5:7]
    assert ret.all()
    assert np.all(mid < 2.6) and np.all(reading_at(mid) > 0.29)
    np.testing.assert_allclose(slant[0, [0, 1, 10, 11]], 2.2 * np.sqrt(2), atol=0.01)  # outer rays miss it
    counts = _plant(rock).sense().ground[0]
    assert counts[5:7].min() > counts[[0, 1, 10, 11]].max()


def test_rock_seen_at_any_heading():
    rock = flat_terrain(rocks=[(X0, Y0 + 3.0, 0.6, 0.9)])
    slant, _ = _rays(rock, heading=np.pi / 2)
    assert np.all(slant[0, 5:7] < 2.6)


def test_hole_ahead_gives_no_return():
    hole = flat_terrain(holes=[(X0 + 4.0, Y0, 1.6)])
    _slant, ret = _rays(hole)
    assert not ret[0, 4:8].any()
    counts = _plant(hole).sense().ground[0]
    assert np.all(counts[4:8] == 0)
    assert np.all(counts[[0, 11]] > 0)  # the outermost rays still find the ground beside the hole
    assert _plant(hole).sense().lateral.sum() == 0  # lateral sensors cannot see holes


def test_wall_at_the_side_sets_only_that_sides_bits():
    left_wall = flat_terrain(walls=[(X0 - 6, Y0 + 2.8, X0 + 6, Y0 + 2.8, 0.2)])
    bits = _plant(left_wall).sense().lateral[0]
    assert list(bits[:3]) == [1, 1, 1] and list(bits[3:]) == [0, 0, 0]
    right_wall = flat_terrain(walls=[(X0 - 6, Y0 - 2.8, X0 + 6, Y0 - 2.8, 0.2)])
    bits = _plant(right_wall).sense().lateral[0]
    assert list(bits[:3]) == [0, 0, 0] and list(bits[3:]) == [1, 1, 1]
    far_wall = flat_terrain(walls=[(X0 - 6, Y0 + 6.0, X0 + 6, Y0 + 6.0, 0.2)])
    assert _plant(far_wall).sense().lateral.sum() == 0  # beyond 3 m


def test_front_is_not_covered_by_lateral_sensors():
    ahead = flat_terrain(rocks=[(X0 + 3.5, Y0, 0.8, 1.0)])
    assert _plant(ahead).sense().lateral.sum() == 0
    behind_left = flat_terrain(rocks=[(X0 - 1.5, Y0 + 3.2, 0.5, 1.0)])
    bits = _plant(behind_left).sense().lateral[0]
    assert bits[2] == 1 and bits[3:].sum() == 0


def test_lateral_bits_follow_the_heading():
    wall = flat_terrain(walls=[(X0 + 2.8, Y0 - 6, X0 + 2.8, Y0 + 6, 0.2)])  # east of the rover
    heading_north = lateral_bits(wall, np.array([X0]), np.array([Y0]), np.array([0.0]), np.array([1.0]))
    assert list(heading_north[0]) == [0, 0, 0, 1, 1, 1]  # east is the rover's right


def test_clearance_field_matches_the_pymunk_shapes():
    terr = load_terrain("original")
    space = pymunk.Space()
    for x, y, r, _h in terr.rocks:
        space.add(pymunk.Circle(space.static_body, r, (x, y)))
    for x0, y0, x1, y1, r in terr.walls:
        space.add(pymunk.Segment(space.static_body, (x0, y0), (x1, y1), r))
    rng = np.random.default_rng(5)
    ix, iy = rng.integers(0, N_NODES, 400), rng.integers(0, N_NODES, 400)
    for i, j in zip(ix, iy, strict=True):
        p = (ORIGIN_M + i * CELL_M, ORIGIN_M + j * CELL_M)
        q = space.point_query_nearest(p, 10.0, pymunk.ShapeFilter())
        expect = min(max(q.distance, 0.0), 5.0) if q is not None else 5.0
        assert terr.obstacle_clearance[j, i] == pytest.approx(expect, abs=1e-4)
