"""The per-cycle recorder of ``rover analyze behaviour``: what every rover of a batch did, cycle by cycle.

:class:`BehaviourRecorder` is the ``observe`` hook of :func:`plant.evaluate.run_batch`: after each
cycle it is given the plant, the cycle's sensor words and its motor words, and keeps per-rover
tallies (no per-cycle history but one bit per rover-cycle for the hazard sightings), so a batch of
1,000 rovers x 10,000 cycles stays within ~20 MB. It reads only the plant's public state.

Definitions (the README's "Behaviour analyses" says them for users):

* *alive cycle*: a cycle at whose start the rover was running (its words were sensed).
* *commanded* speed and steering: the cycle's motor words as the plant reads them
  (:func:`plant.actuators.motor_commands`); a *hard turn* is a commanded steering beyond
  ``POINT_TURN_START_DEG`` (48 deg, where the point-turn blend starts); its *onset* is the first
  such cycle after one that was not.
* *zero reading*: a ground count of 0 (no return). It is *genuine* when the terrain along the ray's
  flat-ground path (``RAY_PATH_U_M`` from the mast, along the ray's azimuth) drops below
  ``-GROUND_REACH_BELOW_M`` somewhere (a hole or the cliff is really there), otherwise a *phantom*.
* *false rock*: a non-zero count at or over the rover's threshold (the firmware's input is 1) with
  no collision rock or wall within ``ROCK_MARGIN_M`` of the ray's path from the first march step on
  (the terrain's obstacle-clearance field).
* *revisit*: the distance driven while the rover's centre is in a square it had left before.
"""

from __future__ import annotations

import numpy as np

from firmware_model.perceptron import SensorWordsBatch, threshold_counts_batch
from firmware_model.spec import ARENA_SIZE_M, CYCLE_PERIOD_S, GRID_SQUARE_M, GRID_SQUARES
from plant.actuators import motor_commands
from plant.rover import (
    GROUND_AZIMUTH_DEG,
    GROUND_REACH_BELOW_M,
    HOLE_DEPTH_M,
    MAST_X_M,
    POINT_TURN_START_DEG,
    WHEEL_XY,
)
from plant.terrain import bilinear
from plant.world import BatchPlant

#: horizontal distances (m) from the mast along a ray where a real drop makes a zero reading genuine
RAY_PATH_U_M = np.array([2.0, 2.25, 2.5, 2.75, 3.0, 3.25])
#: the ray's path checked for rocks (false-rock readings): from the first march step to the flat-ground hit
ROCK_PATH_U_M = np.array([0.7, 1.0, 1.3, 1.6, 1.9, 2.2])
ROCK_MARGIN_M = 0.3
SIGHTING_WINDOW_CYCLES = 300  #: a hole death "was seen" when a genuine zero reading came this many cycles before
NEAR_BORDER_M = 5.0
TRIGGERS = ("genuine_hole", "phantom_hole", "false_rock", "lateral", "none")
_AZ = np.deg2rad(GROUND_AZIMUTH_DEG)


def _ray_points(x: np.ndarray, y: np.ndarray, heading: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 12, len(u)) world points along each ray's horizontal path, ``u`` metres from the mast."""
    mx, my = x + MAST_X_M * np.cos(heading), y + MAST_X_M * np.sin(heading)
    a = heading[:, None] + _AZ[None, :]
    px = mx[:, None, None] + np.cos(a)[:, :, None] * u[None, None, :]
    py = my[:, None, None] + np.sin(a)[:, :, None] * u[None, None, :]
    return px, py


class BehaviourRecorder:
    """Per-rover tallies of a batch's trajectories (see the module docstring); call it after each cycle."""

    def __init__(self, plant: BatchPlant, genomes_q14: np.ndarray, cycles: int, curve_every: int = 100) -> None:
        n = plant.n
        self.terrain = plant.terrain
        self.cycles, self.curve_every = int(cycles), max(1, int(curve_every))
        self.thr = threshold_counts_batch(np.asarray(genomes_q14, dtype=np.int16))
        self.free_squares = GRID_SQUARES * GRID_SQUARES - self.terrain.n_obstacle_squares
        self.live_prev = ~plant.done
        self.cycle = 0
        f = lambda: np.zeros(n)  # noqa: E731
        i = lambda: np.zeros(n, dtype=np.int64)  # noqa: E731
        self.alive_cycles, self.hard_cycles, self.hard_left = i(), i(), i()
        self.reverse_cycles, self.fast_cycles = i(), i()
        self.speed_sum, self.hazard_cycles, self.hazard_speed_sum = f(), i(), f()
        self.phantom_cycles, self.false_rock_cycles, self.false_rock_cobble = i(), i(), i()
        self.near_border, self.near_cliff = i(), i()
        self.distance, self.revisit_distance = f(), f()
        self.triggers = np.zeros((n, len(TRIGGERS)), dtype=np.int64)
        self.sighting = np.zeros((n, self.cycles), dtype=bool)  #: a genuine zero reading that cycle
        self._hard_prev = np.zeros(n, dtype=bool)
        self._seen = np.zeros((n, GRID_SQUARES * GRID_SQUARES), dtype=bool)
        self._square = self._centre_square(plant)
        self._seen[np.arange(n), self._square] = True
        self._revisiting = np.zeros(n, dtype=bool)
        self.curve: list[np.ndarray] = []  #: footprint exploration of every rover after each curve_every cycles
        self.end_cycle = np.full(n, -1, dtype=np.int64)
        self.end_pose = np.zeros((n, 3))
        self.end_delta_deg, self.end_speed, self.end_speed_cmd = f(), f(), f()
        self.end_wheels = np.zeros((n, WHEEL_XY.shape[0]), dtype=bool)  #: wheels over a drop when it ended

    @staticmethod
    def _centre_square(plant: BatchPlant) -> np.ndarray:
        top = GRID_SQUARES - 1
        sx = np.clip((plant.x / GRID_SQUARE_M).astype(np.int64), 0, top)
        sy = np.clip((plant.y / GRID_SQUARE_M).astype(np.int64), 0, top)
        return sx * GRID_SQUARES + sy

    def __call__(self, plant: BatchPlant, words: SensorWordsBatch, motor_words: np.ndarray) -> None:
        live = np.flatnonzero(self.live_prev)
        c = self.cycle
        self.cycle += 1
        if live.size:
            self._cycle(plant, words, motor_words, live, c)
        ended = self.live_prev & plant.done
        if ended.any():
            self._ends(plant, np.flatnonzero(ended), motor_words, c)
        self.live_prev = ~plant.done
        if self.cycle % self.curve_every == 0:
            self.curve.append(plant.visited.sum(axis=1) / self.free_squares)

    def _cycle(self, plant: BatchPlant, words: SensorWordsBatch, motor: np.ndarray, live: np.ndarray, c: int) -> None:
        cmd = motor_commands(motor[live])
        v_cmd, steer = cmd[:, 0], cmd[:, 1]
        self.alive_cycles[live] += 1
        self.speed_sum[live] += v_cmd
        self.reverse_cycles[live] += v_cmd < 0
        hard = np.abs(steer) > POINT_TURN_START_DEG
        self.hard_cycles[live] += hard
        self.hard_left[live] += hard & (steer > 0)
        onset = hard & ~self._hard_prev[live]
        self._hard_prev[live] = hard
        genuine, phantom, false_rock, cobble = self._readings(plant, words, live)
        self.sighting[live, c] = genuine
        self.hazard_cycles[live] += genuine
        self.hazard_speed_sum[live] += np.where(genuine, v_cmd, 0.0)
        self.phantom_cycles[live] += phantom
        self.false_rock_cycles[live] += false_rock
        self.false_rock_cobble[live] += false_rock & cobble
        if onset.any():
            lateral = words.lateral[live].any(axis=1)
            cause = np.select([genuine, phantom, false_rock, lateral], [0, 1, 2, 3], default=4)
            np.add.at(self.triggers, (live[onset], cause[onset]), 1)
        # the cycle's motion (a rover that ended this cycle moved too), then where it is now
        step = np.abs(plant.forward[live]) * CYCLE_PERIOD_S
        self.distance[live] += step
        sq = self._centre_square(plant)[live]
        entered = sq != self._square[live]
        if entered.any():
            rows = live[entered]
            self._revisiting[rows] = self._seen[rows, sq[entered]]
            self._seen[rows, sq[entered]] = True
            self._square[rows] = sq[entered]
        self.revisit_distance[live] += np.where(self._revisiting[live], step, 0.0)
        still = live[~plant.done[live]]
        x, y = plant.x[still], plant.y[still]
        edge = np.minimum(np.minimum(x, y), np.minimum(ARENA_SIZE_M - x, ARENA_SIZE_M - y))
        self.near_border[still] += edge < NEAR_BORDER_M
        self.near_cliff[still] += np.minimum(ARENA_SIZE_M - x, y) < NEAR_BORDER_M  # the east and south cliffs

    def _readings(
        self, plant: BatchPlant, words: SensorWordsBatch, live: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per live rover: a genuine zero reading, a phantom one, a false-rock reading, that one on a cobble field."""
        g = np.asarray(words.ground)[live]
        zero = g == 0
        over = (g > 0) & (g >= self.thr[live, None])
        genuine = np.zeros(live.size, dtype=bool)
        phantom = np.zeros(live.size, dtype=bool)
        false_rock = np.zeros(live.size, dtype=bool)
        cobble = np.zeros(live.size, dtype=bool)
        x, y, h = plant.x[live], plant.y[live], plant.heading[live]
        k = np.flatnonzero(zero.any(axis=1))
        if k.size:
            px, py = _ray_points(x[k], y[k], h[k], RAY_PATH_U_M)
            drop = (self.terrain.height_at(px, py) < -GROUND_REACH_BELOW_M).any(axis=2)
            genuine[k] = (zero[k] & drop).any(axis=1)
            phantom[k] = (zero[k] & ~drop).any(axis=1)
        k = np.flatnonzero(over.any(axis=1))
        if k.size:
            px, py = _ray_points(x[k], y[k], h[k], ROCK_PATH_U_M)
            near_rock = (bilinear(self.terrain.obstacle_clearance, px, py) < ROCK_MARGIN_M).any(axis=2)
            bad = over[k] & ~near_rock
            false_rock[k] = bad.any(axis=1)
            hx, hy = px[:, :, -1], py[:, :, -1]  # where the ray meets flat ground
            on_cobble = np.zeros(hx.shape, dtype=bool)
            for fx, fy, fr, _amp in self.terrain.cobble_fields:
                on_cobble |= np.hypot(hx - fx, hy - fy) < fr
            cobble[k] = (bad & on_cobble).any(axis=1)
        return genuine, phantom, false_rock, cobble

    def _ends(self, plant: BatchPlant, rows: np.ndarray, motor: np.ndarray, c: int) -> None:
        self.end_cycle[rows] = c
        self.end_pose[rows] = plant.pose[rows]
        self.end_delta_deg[rows] = plant.delta[rows]
        self.end_speed[rows] = plant.v[rows]
        self.end_speed_cmd[rows] = motor_commands(motor[rows])[:, 0]
        self.end_wheels[rows] = plant.wheel_low[rows] < HOLE_DEPTH_M

    def finish(self, visited_squares: np.ndarray, exploration: np.ndarray) -> None:
        """After the run: each rover's visited squares and eq. 3 exploration; the coverage curve completed to
        the planned cycles (a batch whose rovers all ended early stopped before them)."""
        self.visited_squares = np.asarray(visited_squares, dtype=np.int64)
        self.exploration = np.asarray(exploration, dtype=np.float64)
        while len(self.curve) < self.cycles // self.curve_every:
            self.curve.append(self.exploration.copy())

    def wheel_positions(self, rows: np.ndarray) -> np.ndarray:
        """(len(rows), 6, 2) world positions of the wheels at the rovers' end poses."""
        x, y, h = self.end_pose[rows].T
        c, s = np.cos(h)[:, None], np.sin(h)[:, None]
        wx, wy = WHEEL_XY[:, 0][None, :], WHEEL_XY[:, 1][None, :]
        return np.stack([x[:, None] + c * wx - s * wy, y[:, None] + s * wx + c * wy], axis=2)

    def sighting_lead(self, row: int) -> int | None:
        """Cycles from the first genuine zero reading in the window before rover ``row``'s end to the end."""
        end = int(self.end_cycle[row])
        if end < 0:
            return None
        lo = max(0, end - SIGHTING_WINDOW_CYCLES)
        hits = np.flatnonzero(self.sighting[row, lo : end + 1])
        return int(end - (lo + hits[0])) if hits.size else None
