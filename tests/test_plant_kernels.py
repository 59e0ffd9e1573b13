"""The compiled plant kernels equal the numpy passes they replaced, bit for bit, on random inputs.

The references below are the numpy code of the plant before the kernels (commit 2e49008), brought
to the current sensor model: the full ray march with argmax, the lateral disk gathers, splitmix64
noise on arrays and the bilinear wheel heights; the words, actuators and steering kinematics are
in ``plant_reference.py``. Inputs range over the whole map (rays clipped at the edge, rovers near
rocks and walls, on steep slopes and over holes) and over and past the words' and angles' ranges.
"""

from __future__ import annotations

import numpy as np
import plant_reference as ref
import pytest
from support import ground_ranges_xy, lateral_bits_xy

from firmware_model.spec import ARENA_SIZE_M, CYCLE_PERIOD_S, OUT_MAX
from plant import clip
from plant import noise as pnoise
from plant.actuators import actuate
from plant.arena import load_terrain
from plant.motion import PT_RAD, move
from plant.rover import GROUND_NOISE_SIGMA, MAST_HEIGHT_M, MAST_X_M, WHEEL_WIDTH_M, WHEEL_XY
from plant.sensors import (
    COS_AZ,
    D_REACH_M,
    DOWN_RAD,
    LATERAL_DISK_M,
    LATERAL_POINTS_XY,
    LATERAL_REACH_M,
    RAY_STEP_M,
    SIN_AZ,
    U_CELLS_F32,
    U_F32,
    ground_counts,
    proprio_words,
)
from plant.suspension import wheel_heights
from plant.terrain import CELL_M, N_NODES, ORIGIN_M

_MARGIN = float(U_F32[-1]) + 0.3
_LO, _HI = ORIGIN_M + _MARGIN, ORIGIN_M + (N_NODES - 1) * CELL_M - _MARGIN


def ref_ground_ranges(terrain, xy, cs, z_body, pitch, roll):
    n = xy.shape[1]
    m = n * 12
    mxy = clip(xy + cs * MAST_X_M, _LO, _HI)
    z0 = (z_body + MAST_HEIGHT_M + MAST_X_M * np.sin(pitch)).astype(np.float32)
    dxy = cs[:, :, None] * COS_AZ
    dxy += cs[::-1, :, None] * np.stack([-SIN_AZ, SIN_AZ])[:, None, :]
    dxy = dxy.astype(np.float32).reshape(2, m)
    down = DOWN_RAD - pitch[:, None] * COS_AZ - roll[:, None] * SIN_AZ
    slope = np.tan(down).astype(np.float32).reshape(m)
    oxy = np.repeat(((mxy - ORIGIN_M) * (1.0 / CELL_M) + 0.5).astype(np.float32), 12, axis=1)
    z0 = np.repeat(z0, 12)
    g = np.multiply.outer(U_CELLS_F32, dxy) + oxy
    ixy = g.astype(np.int32)
    gap = terrain.heights_flat.take(ixy[:, 1] * N_NODES + ixy[:, 0])
    gap = np.subtract(z0, gap)
    gap -= np.multiply.outer(U_F32, slope)
    below = gap <= 0
    first, hit = below.argmax(axis=0), below.any(axis=0)
    after = first > 0
    prev = first - after
    at = np.arange(m)
    g1 = gap[first, at].astype(np.float64)
    g0 = gap[prev, at].astype(np.float64)
    denom = g0 - g1
    frac = np.divide(g0, denom, out=np.zeros(m), where=after & (denom > 0)) * RAY_STEP_M
    u_hit = U_F32.astype(np.float64)[prev] + frac
    slant = u_hit.reshape(n, 12) / np.cos(down)
    return slant, hit.reshape(n, 12) & (slant <= D_REACH_M)


def ref_lateral(terrain, xy, cs):
    clear = terrain.obstacle_clearance.reshape(-1)
    cxy = clip(((xy - ORIGIN_M) * (1.0 / CELL_M) + 0.5).astype(np.int64), 0, N_NODES - 1)
    near_any = clear.take(cxy[1] * N_NODES + cxy[0]) < LATERAL_REACH_M
    px, py = LATERAL_POINTS_XY[:, 0], LATERAL_POINTS_XY[:, 1]
    gxy = cs[:, :, None] * px
    gxy += cs[::-1, :, None] * np.stack([-py, py])[:, None, :]
    gxy += xy[:, :, None]
    gxy -= ORIGIN_M - 0.5 * CELL_M
    gxy *= 1.0 / CELL_M
    ixy = clip(gxy.astype(np.int32), 0, N_NODES - 1)
    near = clear.take(ixy[1] * N_NODES + ixy[0]) < LATERAL_DISK_M
    return (near.reshape(-1, 6, 8).any(axis=2) & near_any[:, None]).astype(np.int32)


def ref_noise(keys, cycle, cycles, channels, stream):
    c1, c2 = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
    salt = np.array(
        [(c * c1 + stream * c2) & 0xFFFFFFFFFFFFFFFF for c in range(cycle, cycle + cycles)], dtype=np.uint64
    )
    base = pnoise.splitmix64(keys[None, :] ^ salt[:, None])
    h = pnoise.splitmix64(base[:, :, None] + np.arange(1, channels + 1, dtype=np.uint64))
    f = h.view(np.uint16).reshape((*h.shape, 4)).astype(np.float64)
    s = f[..., 0] + f[..., 1]
    s += f[..., 2]
    s += f[..., 3]
    return (s - 131070.0) * (1.0 / 37837.22)


def _poses(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-3.0, ARENA_SIZE_M + 3.0, size=(2, n))
    h = rng.uniform(-np.pi, np.pi, size=n)
    return xy, np.stack([np.cos(h), np.sin(h)]), rng.normal(0, 0.3, n), rng.normal(0, 0.3, n), rng.normal(0, 0.3, n)


@pytest.mark.parametrize("terrain", ["original", "obstacles"])
@pytest.mark.parametrize("n", [1, 5, 3000])
def test_ground_march_equals_the_full_numpy_march(terrain, n):
    terr = load_terrain(terrain)
    xy, cs, z, pitch, roll = _poses(n, n)
    slant, ret = ground_ranges_xy(terr, xy, cs, z, pitch, roll)
    ref_slant, ref_ret = ref_ground_ranges(terr, xy, cs, z, pitch, roll)
    assert slant.tobytes() == ref_slant.tobytes() and ret.tolist() == ref_ret.tolist()
    assert 0 < ret.sum() < ret.size  # both returns and no-returns were exercised
    noise = np.random.default_rng(0).normal(size=slant.shape)
    counts = np.zeros(slant.shape, dtype=np.int32)
    ground_counts(slant, ret, np.arange(n), 0, n, noise, counts)
    r = clip(ref.reading_at(slant) + GROUND_NOISE_SIGMA * noise, 0.0, 1.0)
    assert counts.tolist() == ref.ground_counts(r, ret).tolist()


@pytest.mark.parametrize("n", [1, 4000])
def test_lateral_bits_equal_the_numpy_disks(n):
    terr = load_terrain("obstacles")
    xy, cs, *_ = _poses(n, 7 + n)
    bits = lateral_bits_xy(terr, xy, cs)
    assert bits.dtype == np.int32 and bits.tolist() == ref_lateral(terr, xy, cs).tolist()
    if n > 1:
        assert 0 < bits.sum() < bits.size


def test_wheel_heights_equal_the_bilinear_numpy_pass():
    terr = load_terrain("rough")
    xy, cs, *_ = _poses(2000, 3)
    out, low = np.zeros((2000, 6)), np.zeros((2000, 6))
    wheel_heights(terr.heights_flat, xy, cs, np.arange(2000), out, low)
    w = xy[:, :, None] + cs[:, :, None] * WHEEL_XY[:, 0]
    w += cs[::-1, :, None] * np.stack([-WHEEL_XY[:, 1], WHEEL_XY[:, 1]])[:, None, :]
    assert out.tobytes() == terr.height_at_xy(w).tobytes()
    across = cs[::-1, :, None] * np.array([-1.0, 1.0])[:, None, None]  # the body's y axis: (-sin, cos)
    edges = [terr.height_at_xy(w + e * across) for e in (-WHEEL_WIDTH_M / 2, WHEEL_WIDTH_M / 2)]
    np.testing.assert_allclose(low, np.minimum(out, np.minimum(*edges)), rtol=0, atol=1e-12)
    assert (low <= out).all() and (low < out).any()


def test_noise_kernel_equals_the_numpy_hash():
    keys = np.random.default_rng(5).integers(0, 2**63, size=300, dtype=np.uint64) * np.uint64(2) + np.uint64(1)
    got = pnoise.cycle_normals_block(keys, 12345, 7, 12, 1)
    assert got.tobytes() == ref_noise(keys, 12345, 7, 12, 1).tobytes()
    assert got[3].tobytes() == pnoise.cycle_normals(keys, 12348, 12, 1).tobytes()


def _angles(n: int, rng: np.random.Generator) -> np.ndarray:
    """Corner angles (deg) over and past +-90, with the kinematics' break points and 0 among them."""
    a = rng.uniform(-120.0, 120.0, n)
    a[:8] = [0.0, 48.0, -48.0, 90.0, -90.0, np.rad2deg(PT_RAD), 47.999, -48.001]
    return a


def test_proprio_words_equal_the_numpy_words():
    rng = np.random.default_rng(11)
    forward, delta = rng.uniform(-0.8, 0.8, 5000), _angles(5000, rng)
    forward[:3] = [0.5, -0.5, 0.0]
    speed, wheel = np.empty(5000, dtype=np.int32), np.empty(5000, dtype=np.int32)
    proprio_words(forward, delta, speed, wheel)
    assert speed.tolist() == ref.speed_word(forward).tolist()
    assert wheel.tolist() == ref.wheel_word(delta).tolist()


def test_actuate_equals_the_numpy_commands_and_lags():
    rng = np.random.default_rng(12)
    n = 5000
    motor = rng.integers(-10, 40000, size=(n, 2)).astype(np.float64)
    motor[:4] = [[0, 0], [OUT_MAX, OUT_MAX], [16384, 16384], [OUT_MAX + 1, -1]]
    done = rng.random(n) < 0.1
    vd = np.stack([rng.uniform(-0.5, 0.5, n), _angles(n, rng)])
    d_abs, d_min = np.zeros(n), np.zeros(n)
    want = vd.copy()
    cmd = ref.motor_commands(motor)
    ref.actuate(want[0], want[1], cmd[:, 0], cmd[:, 1])
    want[:, done] = 0.0  # a terminated rover is at rest
    actuate(motor, done, vd, d_abs, d_min)
    assert vd.tobytes() == want.tobytes()
    assert d_abs.tobytes() == np.deg2rad(np.abs(want[1])).tobytes()
    assert d_min.tobytes() == np.minimum(d_abs, PT_RAD).tobytes()


def test_move_equals_the_numpy_kinematics_and_planar_motion():
    rng = np.random.default_rng(13)
    n = 5000
    vd = np.stack([rng.uniform(-0.5, 0.5, n), _angles(n, rng)])
    xy, heading = rng.uniform(0.0, ARENA_SIZE_M, (2, n)), rng.uniform(-np.pi, np.pi, n)
    cs = np.stack([np.cos(heading), np.sin(heading)])
    d_abs = np.deg2rad(np.abs(vd[1]))
    forward_ref, omega = ref.body_rates(vd[0], vd[1])
    xy_ref = xy + forward_ref * cs * CYCLE_PERIOD_S
    heading_ref = heading + omega * CYCLE_PERIOD_S
    forward = np.zeros(n)
    move(vd, d_abs, np.tan(np.minimum(d_abs, PT_RAD)), xy, cs, heading, forward)
    assert forward.tobytes() == forward_ref.tobytes()
    assert xy.tobytes() == xy_ref.tobytes() and heading.tobytes() == heading_ref.tobytes()
