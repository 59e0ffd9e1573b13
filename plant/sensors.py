"""IR sensor models, vectorised over rovers: 12 ground rays against the heightmap, 6 lateral cones.

Ground sensors (Sharp GP2Y0A700-like): each ray leaves the mast head and is marched
against the heightmap in ``RAY_STEPS`` = 12 horizontal steps of ``RAY_STEP_M`` = 0.25 m from
``RAY_U0_M`` = 0.7 m to 3.45 m (nearest node, 0.1 m); the first step below the terrain brackets
the hit, which is then placed by linear interpolation of the height gap (features shorter than
a step along the ray can slip between samples; collision rocks are >= 1.1 m across). The
down angle of ray j is ``45 deg - pitch * cos(az_j) - roll * sin(az_j)`` (the mast tilts with
the body). Slant
distance d -> voltage ``V = 265 / d_cm + 0.10`` (the datasheet fit over 105..553 cm) ->
reading ``r = (V - V(553)) / (V(105) - V(553))`` in [0, 1] (1 closer than 105 cm), plus
noise ``GROUND_NOISE_SIGMA * n`` (counter-based, :mod:`plant.noise`). A ray returns only
down to ``GROUND_REACH_BELOW_M`` = 0.4 m below ground level (slant ``D_REACH_M`` = 3.68 m, paper
II.A): no hit within it (holes, cliffs, a tilted body looking past the ground) = no return =
count 0. Flat ground: d = 3.11 m, r = 0.18; a rock cutting d to 2.4 m: r = 0.31.

How it is computed: the march, the interpolation and the lateral disks are compiled loops
(:mod:`plant.kernels`) that stop each ray at its first step below the terrain (the same
result as marching all the steps); the transcendentals they need (``sin(pitch)``, ``tan`` and
``cos`` of the down angles) are vectorised numpy passes. Positions and headings enter as
(2, N) arrays (x, y) and (cos, sin).

Lateral sensors (Sharp GP2Y3A003-like, binary): each is a 3 m cone of 33 deg; it fires
when any collision shape (rock or wall; holes are invisible to it) intrudes. The cone is
covered by ``LATERAL_POINTS`` disks (2 rays x 4 ranges, radius ``LATERAL_DISK_M``) tested
against the terrain's exact clearance field (distance to the same geometry that makes the
pymunk shapes). One gather per disk, 48 per rover, only for rovers with a shape within
reach of their centre (one look-up each).
"""

from __future__ import annotations

import numpy as np

from plant import clip
from plant.kernels import (
    D_MAX_M,
    D_MIN_M,
    D_REACH_M,
    LATERAL_DISK_M,
    LATERAL_POINTS,
    LATERAL_POINTS_XY,
    LATERAL_REACH_M,
    RAY_STEP_M,
    RAY_STEPS,
    RAY_U0_M,
    V_FAR,
    V_NEAR,
    ground_down,
    ground_march,
    lateral_bits_into,
    volts_at,
)
from plant.rover import N_GROUND_RAYS, N_LATERAL_SENSORS
from plant.terrain import Terrain


def reading_at(d_m: np.ndarray) -> np.ndarray:
    """Slant distance (m) -> normalised reading in [0, 1] (noise-free); 1 when closer than 105 cm."""
    d = np.maximum(np.asarray(d_m, dtype=np.float64), D_MIN_M)
    return clip((volts_at(d) - V_FAR) / (V_NEAR - V_FAR), 0.0, 1.0)


def ground_trig(pitch: np.ndarray, roll: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The transcendentals of the ray march, as numpy passes: ``sin(pitch)`` (N,), ``tan`` and ``cos`` of the
    (N, 12) down angles."""
    n = pitch.shape[0]
    down = np.empty((n, N_GROUND_RAYS))
    ground_down(pitch, roll, np.arange(n), 0, n, down, np.empty(n))
    return np.sin(pitch), np.tan(down), np.cos(down, out=down)


def ground_ranges_xy(
    terrain: Terrain, xy: np.ndarray, cs: np.ndarray, z_body: np.ndarray, pitch: np.ndarray, roll: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Slant range (m) of the 12 ground rays of N rovers and whether each returned ((N, 12), (N, 12) bool),
    for positions ``xy`` = (x, y) and headings ``cs`` = (cos, sin) as (2, N) arrays."""
    n = xy.shape[1]
    pitch, roll = np.ascontiguousarray(pitch, dtype=np.float64), np.ascontiguousarray(roll, dtype=np.float64)
    sin_pitch, tan_down, cos_down = ground_trig(pitch, roll)
    slant = np.zeros((n, N_GROUND_RAYS))
    has_return = np.zeros((n, N_GROUND_RAYS), dtype=bool)
    ground_march(
        terrain.heights_flat,
        np.ascontiguousarray(xy, dtype=np.float64),
        np.ascontiguousarray(cs, dtype=np.float64),
        np.ascontiguousarray(z_body, dtype=np.float64),
        np.arange(n),
        0,
        n,
        sin_pitch,
        tan_down,
        cos_down,
        slant,
        has_return,
    )
    return slant, has_return


def lateral_bits_xy(terrain: Terrain, xy: np.ndarray, cs: np.ndarray) -> np.ndarray:
    """(N, 6) int32 lateral bits (1: a rock or wall in the cone) of rovers at (2, N) positions ``xy``, headings ``cs``.

    Only rovers with a collision shape within ``LATERAL_REACH_M`` of their centre (one
    clearance look-up each) have their 48 disks tested; the others read all zeros.
    """
    n = xy.shape[1]
    out = np.zeros((n, N_LATERAL_SENSORS), dtype=np.int32)
    lateral_bits_into(
        terrain.obstacle_clearance.reshape(-1),
        np.ascontiguousarray(xy, dtype=np.float64),
        np.ascontiguousarray(cs, dtype=np.float64),
        np.arange(n),
        out,
    )
    return out


__all__ = [
    "D_MAX_M",
    "D_REACH_M",
    "LATERAL_DISK_M",
    "LATERAL_POINTS",
    "LATERAL_POINTS_XY",
    "LATERAL_REACH_M",
    "RAY_STEPS",
    "RAY_STEP_M",
    "RAY_U0_M",
    "ground_ranges_xy",
    "ground_trig",
    "lateral_bits_xy",
    "reading_at",
    "volts_at",
]
