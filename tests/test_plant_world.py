"""BatchPlant on hand-built scenes: termination causes, motion, fitness, exploration, words."""

from __future__ import annotations

import numpy as np
import plant_reference as ref
import pytest
from support import motor_word_for_steering, speed_from_word

from firmware_model.spec import (
    CYCLE_PERIOD_S,
    GRID_SQUARES,
    MOTOR_SPEED_STOP,
    MOTOR_STEER_STRAIGHT,
    N_GRID_SQUARES,
    OUT_MAX,
    VMAX_M_S,
)
from plant import TERMINATION_CODES, TERMINATION_NAMES
from plant.rover import BODY_CENTER_X_M, BODY_LENGTH_M
from plant.terrain import flat_terrain
from plant.world import BatchPlant

X0, Y0 = 30.0, 30.0


def _drive(terrain, speed_word, steer_word, cycles, heading=0.0, n=1):
    plant = BatchPlant(terrain, 0, np.arange(n), cycles, start_poses=np.tile([X0, Y0, heading], (n, 1)))
    m = np.tile([speed_word, steer_word], (n, 1))
    for _ in range(cycles):
        plant.sense()
        plant.step(m)
    return plant


def test_termination_names():
    assert TERMINATION_NAMES == ("timeout", "crash", "hole", "tipover")


def test_straight_run_is_a_timeout_with_high_fitness():
    p = _drive(flat_terrain(), OUT_MAX, MOTOR_STEER_STRAIGHT, 200)
    r = p.results()
    assert r.termination[0] == TERMINATION_CODES["timeout"] and r.cycles_run[0] == 200
    assert 0.85 < r.fitness[0] < 1.0  # full speed after the first-order lag
    assert r.final_pose[0, 0] == pytest.approx(X0 + 200 * CYCLE_PERIOD_S * VMAX_M_S * r.fitness[0], rel=0.01)
    assert r.final_pose[0, 1] == pytest.approx(Y0, abs=1e-9)
    assert p.sense().speed[0] > 4000  # the measured speed word is near full scale


def test_reverse_and_hard_steering_score_zero():
    assert _drive(flat_terrain(), 0, MOTOR_STEER_STRAIGHT, 50).results().fitness[0] == 0.0  # no drive
    p = _drive(flat_terrain(), OUT_MAX, motor_word_for_steering(60.0), 80)
    assert p.delta[0] > 30.0
    assert p.results().fitness[0] < 0.2  # St = 0 once the wheels pass 30 deg


def test_point_turn_spins_in_place():
    p = _drive(flat_terrain(), OUT_MAX, OUT_MAX, 150)
    r = p.results()
    assert np.hypot(r.final_pose[0, 0] - X0, r.final_pose[0, 1] - Y0) < 1.5
    assert abs(p.heading[0]) > np.pi  # more than half a turn in 15 s
    assert p.sense().wheel[0] > 4000


def test_crash_into_a_rock():
    r = _drive(flat_terrain(rocks=[(X0 + 5.0, Y0, 0.8, 1.0)]), OUT_MAX, MOTOR_STEER_STRAIGHT, 200).results()
    assert r.termination[0] == TERMINATION_CODES["crash"]
    assert r.cycles_run[0] < 120
    assert X0 + 2.0 < r.final_pose[0, 0] < X0 + 5.0 - 0.8 - 1.3  # stopped at the rock's face


def test_crash_into_a_wall():
    wall = flat_terrain(walls=[(X0 + 4.0, Y0 - 10, X0 + 4.0, Y0 + 10, 0.25)])
    assert _drive(wall, OUT_MAX, MOTOR_STEER_STRAIGHT, 200).results().termination[0] == TERMINATION_CODES["crash"]


def test_fall_into_a_hole():
    r = _drive(flat_terrain(holes=[(X0 + 5.0, Y0, 2.0)]), OUT_MAX, MOTOR_STEER_STRAIGHT, 200).results()
    assert r.termination[0] == TERMINATION_CODES["hole"]
    assert r.final_pose[0, 0] < X0 + 5.0 - 2.0  # the front wheels went over the edge first


def test_tip_over_on_a_steep_ramp():
    ramp = flat_terrain(lambda X, Y: np.clip((X - (X0 + 3.0)) * 1.5, 0.0, None))  # 56 deg
    r = _drive(ramp, OUT_MAX, MOTOR_STEER_STRAIGHT, 200).results()
    assert r.termination[0] == TERMINATION_CODES["tipover"]


def test_small_rock_is_climbed_not_crashed():
    bump = flat_terrain(lambda X, Y: 0.25 * np.exp(-((X - (X0 + 5.0)) ** 2 + (Y - Y0 - 1.1) ** 2) / 0.05))
    p = BatchPlant(bump, 0, np.arange(1), 200, start_poses=np.array([[X0, Y0, 0.0]]))
    pitches = []
    for _ in range(200):
        p.step(np.array([[OUT_MAX, MOTOR_STEER_STRAIGHT]]))
        pitches.append(p.pitch[0])
    assert p.results().termination[0] == TERMINATION_CODES["timeout"]
    assert max(np.abs(pitches)) > np.deg2rad(2)  # the suspension felt it


def test_terminated_rovers_ignore_motor_words_and_others_continue():
    scene = flat_terrain(rocks=[(X0 + 5.0, Y0, 0.8, 1.0)])
    p = BatchPlant(scene, 0, np.arange(2), 300, start_poses=np.array([[X0, Y0, 0.0], [X0, Y0, np.pi]]))
    for _ in range(300):
        p.step(np.array([[OUT_MAX, MOTOR_STEER_STRAIGHT]] * 2))
    r = p.results()
    assert list(r.termination) == [TERMINATION_CODES["crash"], TERMINATION_CODES["timeout"]]
    assert r.cycles_run[1] == 300 and r.cycles_run[0] < 300


def test_exploration_counts_visited_squares():
    p = _drive(flat_terrain(), OUT_MAX, MOTOR_STEER_STRAIGHT, 300)  # ~14 m east along y = 30
    r = p.results()
    centre = r.visited_centre[0].reshape(GRID_SQUARES, GRID_SQUARES)  # [ix, iy]
    assert np.flatnonzero(centre.any(axis=0)).tolist() == [10]  # the centre stays on y = 30 (row iy = 10)
    assert 5 <= centre.sum() <= 7
    # the footprint (2.7 m wide) also touches row 9, over the centre's columns and one more ahead and behind
    foot = r.visited[0].reshape(GRID_SQUARES, GRID_SQUARES)
    cols = np.flatnonzero(foot.any(axis=1))
    assert np.flatnonzero(foot.any(axis=0)).tolist() == [9, 10]
    x0, x1 = X0 + BODY_CENTER_X_M - BODY_LENGTH_M / 2, r.final_pose[0, 0] + BODY_CENTER_X_M + BODY_LENGTH_M / 2
    assert cols.tolist() == list(range(int(x0 // 3), int(x1 // 3) + 1))
    assert foot.sum() == 2 * cols.size
    assert r.exploration[0] == pytest.approx(foot.sum() / N_GRID_SQUARES)
    assert r.exploration_centre[0] == pytest.approx(centre.sum() / N_GRID_SQUARES)


def test_exploration_leaves_obstacle_squares_out():
    """Eq. 3: a square covering an obstacle is in neither the numerator nor the denominator."""
    scene = flat_terrain(rocks=[(X0 + 7.5, Y0 + 4.5, 0.5, 1.0)])  # a rock in square (12, 11), off the path
    p = _drive(scene, OUT_MAX, MOTOR_STEER_STRAIGHT, 300)
    free = N_GRID_SQUARES - scene.n_obstacle_squares
    assert scene.n_obstacle_squares == 1
    r = p.results()
    assert r.exploration[0] == pytest.approx(r.visited[0].sum() / free)
    rock = flat_terrain(rocks=[(X0 + 7.5, Y0 + 2.0, 0.5, 1.0)])  # square (12, 10), beside the path ...
    q = BatchPlant(rock, 0, np.array([0]), 300, start_poses=np.array([[X0, Y0 - 0.5, 0.0]]))  # rows 9 and 10
    for _ in range(300):
        q.step(np.array([[OUT_MAX, MOTOR_STEER_STRAIGHT]]))
    vq = q.results().visited[0].reshape(GRID_SQUARES, GRID_SQUARES)
    assert q.results().termination[0] == TERMINATION_CODES["timeout"]
    assert not vq[12, 10] and vq[11, 10] and vq[13, 10] and vq[12, 9]  # ... is never counted, its neighbours are


def test_words_roundtrip_and_endpoints():
    assert ref.speed_command(np.array([MOTOR_SPEED_STOP]))[0] == 0.0  # a force level: 0 is no drive, never reverse
    assert ref.speed_command(np.array([OUT_MAX + 1]))[0] == ref.speed_command(np.array([OUT_MAX]))[0] < VMAX_M_S
    assert ref.speed_command(np.array([MOTOR_STEER_STRAIGHT]))[0] == VMAX_M_S / 2
    assert ref.steering_command(np.array([MOTOR_STEER_STRAIGHT]))[0] == 0.0
    assert ref.speed_word(np.array([VMAX_M_S, -VMAX_M_S, 0.0, 10.0])).tolist() == [4095, 0, 2048, 4095]
    assert ref.wheel_word(np.array([90.0, -90.0])).tolist() == [4095, 0]
    assert ref.ground_counts(np.array([0.0, 0.5, 1.0]), np.array([True, True, False])).tolist() == [1, 2048, 0]
    v = np.linspace(-0.5, 0.5, 101)
    np.testing.assert_allclose(speed_from_word(ref.speed_word(v)), v, atol=VMAX_M_S / 4095)
    for a in (-90.0, -12.5, 0.0, 33.0):
        assert ref.steering_command(np.array([motor_word_for_steering(a)]))[0] == pytest.approx(a, abs=0.01)


def test_word_conversions_stay_in_range_and_are_monotone():
    from hypothesis import given
    from hypothesis import strategies as st

    @given(
        st.lists(st.floats(-5.0, 5.0), min_size=2, max_size=20),
        st.lists(st.floats(-200.0, 200.0), min_size=2, max_size=20),
        st.lists(st.integers(-10, 40000), min_size=1, max_size=20),
    )
    def check(speeds, angles, motor):
        sw = ref.speed_word(np.sort(speeds))
        ww = ref.wheel_word(np.sort(angles))
        assert sw.min() >= 0 and sw.max() <= 4095 and np.all(np.diff(sw) >= 0)
        assert ww.min() >= 0 and ww.max() <= 4095 and np.all(np.diff(ww) >= 0)
        v = ref.speed_command(np.array(motor))
        a = ref.steering_command(np.array(motor))
        assert np.all((v >= 0) & (v <= VMAX_M_S)) and np.all(np.abs(a) <= 90.0)

    check()


def test_numpy_clip_ufunc_adapter_finds_the_ufunc_np_clip_uses():
    """The one adapter to numpy's private clip ufunc: fails loudly when a numpy release moves it."""
    from plant import numpy_clip_ufunc

    try:
        ufunc = numpy_clip_ufunc()
    except ImportError as exc:
        pytest.fail(f"numpy moved its clip ufunc ({exc}): update plant.numpy_clip_ufunc")
    a = np.array([-2.0, 0.25, 3.0, np.nan])
    assert np.array_equal(ufunc(a, 0.0, 1.0), np.clip(a, 0.0, 1.0), equal_nan=True)
