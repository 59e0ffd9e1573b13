"""The rover's geometry and physical parameters (MSL-like), in the chassis frame: x forward, y left, z up, metres.

Sources: ``/work/shared/data/msl_geometry.md`` (Project Chrono's Curiosity model) and the
paper (2.9 x 2.7 x 2.2 m). Every plant module takes its rover numbers from here.

Sensors (paper II.A):

* 12 ground sensors on the mast head, ``MAST_X_M`` ahead of the centre and ``MAST_HEIGHT_M``
  above the ground (on flat ground), pointing ``GROUND_DOWN_DEG`` = 45 deg down, fanned
  over ``GROUND_AZIMUTH_DEG`` (-40..+40 deg). On flat ground each ray meets the ground
  after 3.11 m of slant range, about 3 m ahead of the rover centre.
* 6 lateral sensors: three per side, axes at +-77, +-110, +-143 deg (0 = straight ahead),
  each a 33.3 deg cone of 3 m: together they cover 200 deg, leaving the front (+-60 deg)
  and the tail (+-20 deg) uncovered.
"""

from __future__ import annotations

import numpy as np

WHEEL_RADIUS_M = 0.25
WHEEL_WIDTH_M = 0.40  #: the hole test samples the terrain across the whole width
#: wheel centres (x, y); order: left front, left middle, left rear, right front, right middle, right rear
WHEEL_XY = np.array(
    [
        [1.095, 1.063],
        [-0.089, 1.194],
        [-1.163, 1.063],
        [1.095, -1.063],
        [-0.089, -1.194],
        [-1.163, -1.063],
    ]
)
N_WHEELS = 6

#: collision footprint (the paper's 2.9 m x 2.7 m), centred between the outer wheel edges
BODY_LENGTH_M = 2.9
BODY_WIDTH_M = 2.7
BODY_CENTER_X_M = -0.034
BODY_MASS_KG = 775.0
BODY_HALF_DIAGONAL_M = float(np.hypot(BODY_LENGTH_M / 2 + abs(BODY_CENTER_X_M), BODY_WIDTH_M / 2))

# --- rocker-bogie (side view x, z at nominal pose, wheel centres at z = 0.249) ---
ROCKER_PIVOT_XZ = (0.214, 0.875)  #: rocker-body joint; y = +-0.604
ROCKER_PIVOT_Y_M = 0.604
BOGIE_PIVOT_XZ = (-0.54, 0.643)
WHEEL_Z_NOMINAL_M = 0.249
FRONT_X_M, MIDDLE_X_M, REAR_X_M = 1.095, -0.089, -1.163

# --- steering (four corner wheels) ---
D_FRONT_M = FRONT_X_M - MIDDLE_X_M  #: d3, middle axle to front axle, 1.184 m
D_REAR_M = MIDDLE_X_M - REAR_X_M  #: d2, middle axle to rear axle, 1.074 m
D_CORNER_M = 1.063  #: d1, corner half-track
POINT_TURN_START_DEG = 48.0  #: atan(d3 / d1): above this the rover blends into a point turn
POINT_TURN_RADIUS_M = float(np.hypot(D_FRONT_M, D_CORNER_M))  #: corner wheel distance from the middle

# --- actuators: first-order responses to the motor neurons' force levels ---
SPEED_TAU_S = 0.5  #: speed time constant
STEER_TAU_S = 0.3  #: steering time constant

# --- limits (termination) ---
TIPOVER_TILT_DEG = 45.0  #: MSL withstands 45 deg in any direction; beyond, it tips over
BOGIE_LIMIT_DEG = 35.0  #: bogie relative to its rocker
ROCKER_LIMIT_DEG = 25.0  #: each rocker relative to the body (the differential's travel)
HOLE_DEPTH_M = -1.0  #: terrain below this under a wheel = over a hole / cliff

# --- ground sensors (the paper's ground sensors; reading linear over the reach, plant.sensors) ---
N_GROUND_RAYS = 12
MAST_X_M = 0.8
MAST_HEIGHT_M = 2.2
GROUND_DOWN_DEG = 45.0
GROUND_AZIMUTH_DEG = np.linspace(-40.0, 40.0, N_GROUND_RAYS)  #: sensor 0 = rightmost, 11 = leftmost
GROUND_RANGE_MAX_CM = 553.0  #: the paper's "maximum reach" (the GP2Y0A700's range) ...
GROUND_REACH_BELOW_M = 0.4  #: ... but a ray returns only down to this depth below ground level (paper II.A)
GROUND_NOISE_SIGMA = 0.01  #: Gaussian-like noise on the normalised reading (~41 counts)

# --- lateral sensors (Sharp GP2Y3A003-like, binary) ---
N_LATERAL_SENSORS = 6
LATERAL_RANGE_M = 3.0
LATERAL_OPENING_DEG = 200.0 / 6
#: sensor order: left front, left middle, left rear, right front, right middle, right rear
LATERAL_AXIS_DEG = np.array([76.67, 110.0, 143.33, -76.67, -110.0, -143.33])
#: mounting points on the body edge (x, y)
LATERAL_MOUNT_XY = np.array(
    [
        [0.9, 1.35],
        [-0.034, 1.35],
        [-1.0, 1.35],
        [0.9, -1.35],
        [-0.034, -1.35],
        [-1.0, -1.35],
    ]
)
