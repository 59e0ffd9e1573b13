"""Analytic rocker-bogie on flat ground, slopes and a step; limits."""

from __future__ import annotations

import numpy as np
import pytest

from plant.rover import WHEEL_XY
from plant.suspension import solve


def _ground(fn):
    return np.array([[fn(x, y) for x, y in WHEEL_XY]])


def test_flat_ground_is_level():
    s = solve(np.zeros((3, 6)))
    np.testing.assert_allclose(s.pitch, 0, atol=1e-12)
    np.testing.assert_allclose(s.roll, 0, atol=1e-12)
    np.testing.assert_allclose(s.z_body, 0, atol=1e-12)
    np.testing.assert_allclose(s.bogie, 0, atol=1e-12)
    assert not s.over_limit.any() and not s.over_hole.any()


def test_raised_ground_lifts_the_body():
    s = solve(np.full((1, 6), 0.7))
    assert s.z_body[0] == pytest.approx(0.7)
    assert s.pitch[0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("deg", [5.0, 10.0, 20.0])
def test_slope_pitch_and_roll(deg):
    t = np.tan(np.deg2rad(deg))
    up = solve(_ground(lambda x, y: x * t))  # uphill ahead: nose up
    assert np.rad2deg(up.pitch[0]) == pytest.approx(deg, abs=0.1 * deg)  # small-angle closed form
    assert up.roll[0] == pytest.approx(0.0, abs=1e-9)
    side = solve(_ground(lambda x, y: y * t))  # left side higher
    assert np.rad2deg(side.roll[0]) == pytest.approx(deg, abs=0.1 * deg)
    assert abs(side.pitch[0]) < 0.005  # the middle wheels sit 13 cm further out
    assert not up.over_limit[0] and not side.over_limit[0]


def test_step_under_the_left_front_wheel():
    h = 0.3
    s = solve(_ground(lambda x, y: h if (x > 1.0 and y > 0) else 0.0))
    # the left rocker lifts; the differential splits it: body pitch is half of it, rockers +- half
    assert s.rocker[0, 0] > 0 and s.rocker[0, 1] == pytest.approx(-s.rocker[0, 0])
    assert s.pitch[0] == pytest.approx(s.rocker[0, 0], rel=1e-9)
    assert 0 < np.rad2deg(s.pitch[0]) < np.rad2deg(np.arctan(h / 1.635))
    assert s.roll[0] > 0  # left side up
    assert s.bogie[0, 1] == pytest.approx(0.0, abs=1e-12)  # right side untouched
    assert not s.over_limit[0]


def test_step_under_the_middle_wheel_turns_the_bogie():
    s = solve(_ground(lambda x, y: 0.3 if (abs(x + 0.089) < 0.1 and y > 0) else 0.0))
    beta = np.arctan2(0.3, 1.074)
    # bogie angle relative to the rocker = beta - rho; the rocker barely moves
    assert s.bogie[0, 0] + s.rocker[0, 0] + s.pitch[0] == pytest.approx(beta, abs=0.05)
    assert s.bogie[0, 0] > 0.1


def test_limits():
    too_steep = solve(_ground(lambda x, y: x * np.tan(np.deg2rad(50))))
    assert too_steep.over_limit[0]
    bogie_broken = solve(_ground(lambda x, y: 1.2 if (abs(x + 0.089) < 0.1 and y > 0) else 0.0))
    assert bogie_broken.over_limit[0]
    over_hole = solve(_ground(lambda x, y: -3.0 if (x < -1 and y < 0) else 0.0))
    assert over_hole.over_hole[0]
