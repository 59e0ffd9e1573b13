"""The batch plant: N rovers in one pymunk Space on one terrain; sense() -> words, step(motor words).

One cycle (``CYCLE_PERIOD_S``), each stage computed in its own module:

1. :meth:`BatchPlant.sense` -- integer sensor words of all N rovers from the current state
   (:mod:`plant.sensors`: ground rays, lateral cones, measured speed and wheel position).
2. (the controller runs: in-process batch firmware, or the ECU over the bus for N = 1)
3. :meth:`BatchPlant.step` -- motor words -> commands -> first-order actuators (:mod:`plant.actuators`)
   -> steering kinematics and planar motion ``p += v dt, heading += omega dt`` (:mod:`plant.motion`);
   the poses are written to pymunk in one ``pymunk.batch.set_space_bodies`` call and ``space.step``
   finds the contacts; rocker-bogie from the terrain under the six wheels (:mod:`plant.suspension`);
   termination (crash > hole > tipover), fitness term ``Sp * St``, exploration squares
   (:mod:`plant.accounting`).

Pymunk layout, chosen by measurement: the rovers are *static* bodies placed by the batch
setter (``reindex_static`` each cycle) and every rock and wall is a shape of one immovable
dynamic body, with Chipmunk's spatial hash as index. Only the live rovers near a rock or
wall (``NEAR_IN_M``, from the clearance field) are in the Space: the others cannot touch
one this cycle, so the contacts are the same and the static index stays small. Each step the hash queries the few
obstacle shapes against the rovers; rover-rover pairs are never formed (a dynamic-rover
Space formed ~5,000 filtered pairs per step for 100 genomes starting trial i from the same
pose, 2.5 ms/step at N = 1000; this layout: ~0.5 ms). Crash = a ``begin`` callback (one
Python call per contact event; the contact is not solved); the rover is then removed from
the Space. Nothing couples rovers: no rover-rover shape pairs, no shared solver state, all
per-rover work elementwise (compiled per-rover loops; transcendentals in numpy on contiguous arrays),
per-cycle noise counter-based (:mod:`plant.noise`; drawn in blocks of cycles ahead, same values). Trial r's result
depends only on (terrain, seed, trial index, its motor words) -- the same alone, in any
batch, in any process.

State layout (for speed, not meaning): x and y, cos and sin of the heading, wheel speed and
corner angle are the two rows of one (2, N) array each (``self.x`` etc. are views), so most
per-cycle passes treat both with one numpy call -- the N = 1 (HIL) plant is dominated by
the number of calls, not by their size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as pb
from numba import njit

from firmware_model.perceptron import SensorWordsBatch
from firmware_model.spec import CYCLE_PERIOD_S, N_GRID_SQUARES
from plant import TERMINATION_CODES
from plant import noise as pnoise
from plant.accounting import account, any_ended, visit_all
from plant.actuators import actuate
from plant.motion import move
from plant.rover import (
    BODY_CENTER_X_M,
    BODY_HALF_DIAGONAL_M,
    BODY_LENGTH_M,
    BODY_WIDTH_M,
    N_GROUND_RAYS,
    N_LATERAL_SENSORS,
    N_WHEELS,
)
from plant.sensors import ground_counts, ground_down, ground_march, lateral_bits_into, proprio_words
from plant.suspension import solve, wheel_heights
from plant.terrain import CLEARANCE_CAP_M, INV_CELL, N_NODES, ORIGIN_M, Terrain

ROVER_COLLISION_TYPE = 1
OBSTACLE_COLLISION_TYPE = 2
_ROVER_FILTER = pymunk.ShapeFilter(categories=0b01, mask=0b10)
_OBSTACLE_FILTER = pymunk.ShapeFilter(categories=0b10, mask=0b01)
_NOISE_STREAM_GROUND = 1
_NOISE_BLOCK_MAX_CYCLES = 64  #: ground noise is drawn for up to this many cycles ahead ...
_NOISE_BLOCK_VALUES = 65536  #: ... and at most this many values per block
_POSE_FIELDS = pb.BodyFields.ANGLE | pb.BodyFields.POSITION
SPATIAL_HASH_CELL_M = 8.0
#: a rover enters the Space nearer than this to a rock or wall (its farthest corner + nearest-node rounding of the
#: clearance look-up + a cycle's motion, with room to spare) and leaves it farther than NEAR_OUT_M
NEAR_IN_M = BODY_HALF_DIAGONAL_M + 0.5
NEAR_OUT_M = NEAR_IN_M + 1.0
assert NEAR_OUT_M < CLEARANCE_CAP_M, "the clearance field is capped: membership needs its thresholds below the cap"
_NEAR_IN_F32, _NEAR_OUT_F32 = np.float32(NEAR_IN_M), np.float32(NEAR_OUT_M)
SENSE_CHUNK = 256  #: rovers sensed per pass (3072 rays: the per-ray arrays of a pass stay in the core's cache)
OBSTACLE_MASS_KG = 1e12  #: the one body carrying every rock and wall shape (never moves: no forces)
OBSTACLE_MOMENT = 1e15
_CRASH, _HOLE, _TIPOVER = TERMINATION_CODES["crash"], TERMINATION_CODES["hole"], TERMINATION_CODES["tipover"]


@njit(cache=True)
def space_membership(
    clear_flat: np.ndarray,
    xy: np.ndarray,
    rows: np.ndarray,
    in_space: np.ndarray,
    near_in: np.float32,
    near_out: np.float32,
    changed: np.ndarray,
) -> int:
    """Flip ``in_space`` of rovers ``rows`` that came nearer than ``near_in`` to a collision shape (add) or went
    farther than ``near_out`` (remove), from the clearance at their centre; their indices into ``changed``."""
    top = N_NODES - 1
    k = 0
    for i in rows:
        cx = min(max(int((xy[0, i] - ORIGIN_M) * INV_CELL + 0.5), 0), top)
        cy = min(max(int((xy[1, i] - ORIGIN_M) * INV_CELL + 0.5), 0), top)
        c = clear_flat[cy * N_NODES + cx]
        if (c < near_in) != in_space[i] and (c > near_out or c < near_in):
            in_space[i] = not in_space[i]
            changed[k] = i
            k += 1
    return k


@dataclass
class TrialResults:
    """Per-rover outcome of a batch (rover order)."""

    fitness: np.ndarray  #: (N,) sum of Sp * St over alive cycles / S
    termination: np.ndarray  #: (N,) int8 codes, ``plant.TERMINATION_NAMES``
    exploration: np.ndarray  #: (N,) eq. 3 fraction: squares the footprint touched (obstacle squares left out)
    exploration_centre: np.ndarray  #: (N,) the same with the square under the rover's centre only
    final_pose: np.ndarray  #: (N, 3) x, y, heading
    cycles_run: np.ndarray  #: (N,) cycles stepped until termination or the end
    visited: np.ndarray  #: (N, N_GRID_SQUARES) bool squares the footprint touched (ix * 20 + iy)
    visited_centre: np.ndarray  #: (N, N_GRID_SQUARES) bool squares under the centre


class BatchPlant:
    """N rovers on one terrain in one ``pymunk.Space``.

    ``trials[r]`` is rover r's trial index under ``seed`` (its start pose and noise);
    ``start_poses`` (N, 3) overrides the poses for hand-built scenes; ``cycles`` is the
    S of eq. 2 (the per-trial fitness divisor).
    """

    def __init__(
        self, terrain: Terrain, seed: int, trials: np.ndarray, cycles: int, start_poses: np.ndarray | None = None
    ) -> None:
        self.terrain = terrain
        self.trials = np.asarray(trials, dtype=np.int64).reshape(-1)
        self.n = n = self.trials.size
        self.cycles_planned = int(cycles)
        uniq = np.unique(self.trials)
        key_of = {int(t): pnoise.trial_key(terrain.name, seed, int(t)) for t in uniq}
        self.keys = np.array([key_of[int(t)] for t in self.trials], dtype=np.uint64)
        if start_poses is None:
            pose_of = {t: pnoise.start_pose(terrain, k) for t, k in key_of.items()}
            start_poses = np.array([pose_of[int(t)] for t in self.trials], dtype=np.float64)
        poses = np.asarray(start_poses, dtype=np.float64).reshape(n, 3)
        # x and y (and cos, sin of the heading; wheel speed and angle) are the rows of one array
        # each, so that the per-cycle passes treat both in one numpy call
        self._xy = np.array(poses[:, :2].T, order="C")  # a copy: with N = 1 the transpose is contiguous already
        self.x, self.y = self._xy
        self.heading = poses[:, 2].copy()
        self._cs = np.empty((2, n))
        self.cos_h, self.sin_h = self._cs
        np.cos(self.heading, out=self.cos_h)
        np.sin(self.heading, out=self.sin_h)
        self._vd = np.zeros((2, n))
        self.v, self.delta = self._vd  #: wheel speed (m/s), corner-wheel angle (deg, + = left)
        self._rows = np.arange(n)
        self._noise_block = max(1, min(_NOISE_BLOCK_MAX_CYCLES, _NOISE_BLOCK_VALUES // (n * N_GROUND_RAYS)))
        self._noise, self._noise_start = np.empty((0, n, N_GROUND_RAYS)), 0
        self.forward = np.zeros(n)  #: body forward speed (m/s)
        self.done = np.zeros(n, dtype=bool)
        self.termination = np.zeros(n, dtype=np.int8)
        self.cycles_run = np.zeros(n, dtype=np.int32)
        self.fitness_sum = np.zeros(n)
        self.visited = np.zeros((n, N_GRID_SQUARES), dtype=bool)  #: squares the footprint touched
        self.visited_centre = np.zeros((n, N_GRID_SQUARES), dtype=bool)  #: squares under the centre
        self._obstacle_flat = np.ascontiguousarray(terrain.obstacle_squares.reshape(-1))
        self.cycle = 0
        self._crashed = np.zeros(n, dtype=bool)
        self._heights_flat = terrain.heights_flat
        self._clear_flat = terrain.obstacle_clearance.reshape(-1)
        self._d_abs, self._d_min, self._tan_d = np.zeros(n), np.zeros(n), np.zeros(n)  # steering scratch
        self.wheel_ground = np.zeros((n, N_WHEELS))
        self.wheel_low = np.zeros((n, N_WHEELS))  #: lowest terrain across each wheel's width (the hole test)
        k = min(n, SENSE_CHUNK)
        self._ray_scratch = (
            np.empty(k),
            np.empty(k),
            np.empty((k, N_GROUND_RAYS)),
            np.empty((k, N_GROUND_RAYS)),
            np.empty((k, N_GROUND_RAYS)),
            np.zeros((k, N_GROUND_RAYS), dtype=bool),
        )
        self._live_rows = np.arange(n, dtype=np.int64)  #: the live rovers: the per-cycle passes run over these only
        self._build_space(poses)
        self._update_suspension()
        visit_all(self._xy, self._cs, self._obstacle_flat, self.visited, self.visited_centre)

    # --- pymunk ---------------------------------------------------------------------------
    def _build_space(self, poses: np.ndarray) -> None:
        space = self.space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        # Spatial hash: each step it queries every dynamic-index shape (the obstacles) against the
        # static index (the rovers); rover-rover pairs are never formed, however many share a pose.
        space.use_spatial_hash(SPATIAL_HASH_CELL_M, max(2000, 4 * self.n))
        self._obstacle_body = ob = pymunk.Body(OBSTACLE_MASS_KG, OBSTACLE_MOMENT)
        space.add(ob)
        s: pymunk.Shape
        for x, y, r, _h in self.terrain.rocks:
            s = pymunk.Circle(ob, float(r), (float(x), float(y)))
            s.collision_type, s.filter = OBSTACLE_COLLISION_TYPE, _OBSTACLE_FILTER
            space.add(s)
        for x0, y0, x1, y1, r in self.terrain.walls:
            s = pymunk.Segment(ob, (float(x0), float(y0)), (float(x1), float(y1)), float(r))
            s.collision_type, s.filter = OBSTACLE_COLLISION_TYPE, _OBSTACLE_FILTER
            space.add(s)
        hx, hy = BODY_LENGTH_M / 2, BODY_WIDTH_M / 2
        corners = [(BODY_CENTER_X_M + sx * hx, sy * hy) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        self._bodies: list[pymunk.Body] = []
        self._shapes: list[pymunk.Shape] = []
        for x, y, h in poses:
            b = pymunk.Body(body_type=pymunk.Body.STATIC)
            b.position = (float(x), float(y))
            b.angle = float(h)
            s = pymunk.Poly(b, corners)
            s.collision_type, s.filter = ROVER_COLLISION_TYPE, _ROVER_FILTER
            self._bodies.append(b)
            self._shapes.append(s)
        ids = np.array([b.id for b in self._bodies], dtype=np.uint64)
        self._id_sort = np.argsort(ids, kind="stable")
        self._ids_sorted = ids[self._id_sort]
        self._index_of_body = {b.id: i for i, b in enumerate(self._bodies)}
        space.on_collision(ROVER_COLLISION_TYPE, OBSTACLE_COLLISION_TYPE, begin=self._on_contact)
        self._ids_buf = pb.Buffer()
        self._pose_buf = pb.Buffer()
        self._in_space = np.zeros(self.n, dtype=bool)
        self._changed = np.empty(self.n, dtype=np.int64)
        self._update_membership()
        self._refresh_order()

    def _update_membership(self) -> bool:
        """Only live rovers near a collision shape are in the Space; True when some entered or left.

        A rover farther than ``NEAR_IN_M`` from every rock and wall (clearance at its centre)
        cannot touch one this cycle, so leaving it out changes no contact; with it the static
        index, rebuilt every cycle, holds only the few rovers near obstacles.
        """
        k = space_membership(
            self._clear_flat, self._xy, self._live_rows, self._in_space, _NEAR_IN_F32, _NEAR_OUT_F32, self._changed
        )
        for i in self._changed[:k].tolist():
            if self._in_space[i]:
                self.space.add(self._bodies[i], self._shapes[i])
            else:
                self.space.remove(self._shapes[i], self._bodies[i])
        return k > 0

    def _on_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        for s in arbiter.shapes:
            i = self._index_of_body.get(s.body.id) if s.body is not None else None
            if i is not None:
                self._crashed[i] = True
        arbiter.process_collision = False

    def _native_rows(self, int_buf: bytes | memoryview) -> np.ndarray:
        """Rover index of each body record (-1: not a rover -- the obstacle body, the static body)."""
        ids = np.frombuffer(int_buf, dtype=np.uintp).astype(np.uint64)
        pos = np.minimum(np.searchsorted(self._ids_sorted, ids), self.n - 1)
        return np.where(self._ids_sorted[pos] == ids, self._id_sort[pos], -1)

    def _refresh_order(self) -> None:
        """Pose records in pymunk's native body order (changes when bodies are removed)."""
        self._ids_buf.clear()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID | _POSE_FIELDS, self._ids_buf)
        order = self._native_rows(self._ids_buf.int_buf())
        self._order_rover = np.flatnonzero(order >= 0)  # record rows that are rovers
        self._order_idx = order[self._order_rover]  # their rover indices
        # other bodies keep their own pose (the obstacle body never moves)
        self._pose = np.frombuffer(self._ids_buf.float_buf(), dtype=np.float64).copy()
        if self._pose.size:
            self._pose_buf.set_float_buf(self._pose)

    def _write_poses(self) -> None:
        """Rover poses -> pymunk (one batch call), then rebuild the static index."""
        if not self._order_idx.size:
            return
        rec = self._pose.reshape(-1, 3)
        o, rows = self._order_idx, self._order_rover
        rec[rows, 0] = self.heading[o]
        rec[rows, 1] = self.x[o]
        rec[rows, 2] = self.y[o]
        pb.set_space_bodies(self.space, _POSE_FIELDS, self._pose_buf)
        self.space.reindex_static()

    # --- one cycle ------------------------------------------------------------------------
    def sense(self) -> SensorWordsBatch:
        """Integer sensor words of this cycle for all N rovers.

        Only live rovers are sensed; a terminated rover reads zeros on its IR sensors (its
        words are never used: the plant ignores its motor words).
        """
        n, rows = self.n, self._live_rows
        noise = self._ground_noise()
        ground = np.zeros((n, N_GROUND_RAYS), dtype=np.int32)
        pitch, sin_pitch, down, tan_down, cos_down, has_return = self._ray_scratch
        for lo in range(0, rows.size, SENSE_CHUNK):  # live rovers in chunks: the ray arrays stay in cache
            hi = min(rows.size, lo + SENSE_CHUNK)
            m = hi - lo
            ground_down(self.pitch, self.roll, rows, lo, hi, down, pitch)
            sp = np.sin(pitch[:m], out=sin_pitch[:m])
            td = np.tan(down[:m], out=tan_down[:m])
            cd = np.cos(down[:m], out=cos_down[:m])
            ground_march(
                self._heights_flat, self._xy, self._cs, self.z_body, rows, lo, hi, sp, td, cd, cd, has_return
            )  # slant written over the cos, ray by ray after reading it
            ground_counts(cd, has_return, rows, lo, hi, noise, ground)
        lateral = np.zeros((n, N_LATERAL_SENSORS), dtype=np.int32)
        lateral_bits_into(self._clear_flat, self._xy, self._cs, rows, lateral)
        speed, wheel = np.empty(n, dtype=np.int32), np.empty(n, dtype=np.int32)
        proprio_words(self.forward, self.delta, speed, wheel)
        return SensorWordsBatch(ground=ground, lateral=lateral, speed=speed, wheel=wheel)

    def _ground_noise(self) -> np.ndarray:
        """(N, 12) ground-sensor noise of this cycle, from blocks of cycles computed ahead (same values)."""
        k = self.cycle - self._noise_start
        if not 0 <= k < self._noise.shape[0]:
            self._noise_start, k = self.cycle, 0
            self._noise = pnoise.cycle_normals_block(
                self.keys, self.cycle, self._noise_block, N_GROUND_RAYS, _NOISE_STREAM_GROUND
            )
        return self._noise[k]

    def step(self, motor_words: np.ndarray) -> None:
        """Apply (N, 2) motor words (speed, steering) for one cycle; terminated rovers ignore theirs."""
        m = np.ascontiguousarray(motor_words, dtype=np.float64).reshape(self.n, 2)
        live = ~self.done
        # motor words -> actuators -> (numpy tan) -> steering kinematics and planar motion
        # (what Chipmunk's integrator would do for a free body: p += v dt, a += w dt)
        actuate(m, self.done, self._vd, self._d_abs, self._d_min)
        move(
            self._vd, self._d_abs, np.tan(self._d_min, out=self._tan_d), self._xy, self._cs, self.heading, self.forward
        )
        np.cos(self.heading, out=self.cos_h)
        np.sin(self.heading, out=self.sin_h)
        if self._update_membership():
            self._refresh_order()
        self._write_poses()
        if self._order_idx.size:  # no rover in the Space: no contact possible, and the obstacle body never moves
            self.space.step(CYCLE_PERIOD_S)
        self.cycle += 1
        self._update_suspension()
        self._terminate(live)
        account(
            self.forward,
            self.delta,
            self._xy,
            self._cs,
            live,
            self.done,
            self.fitness_sum,
            self.cycles_run,
            self._obstacle_flat,
            self.visited,
            self.visited_centre,
        )

    def _update_suspension(self) -> None:
        """Rocker-bogie from the terrain under the wheels (terminated rovers keep their wheel heights and state)."""
        rows = self._live_rows
        wheel_heights(self._heights_flat, self._xy, self._cs, rows, self.wheel_ground, self.wheel_low)
        if rows.size == self.n:
            sus = solve(self.wheel_ground, self.wheel_low)
            self.z_body, self.pitch, self.roll = sus.z_body, sus.pitch, sus.roll
            self.over_hole, self.over_limit = sus.over_hole, sus.over_limit
            return
        sus = solve(self.wheel_ground[rows], self.wheel_low[rows])
        self.z_body[rows], self.pitch[rows], self.roll[rows] = sus.z_body, sus.pitch, sus.roll
        self.over_hole = np.zeros(self.n, dtype=bool)
        self.over_limit = np.zeros(self.n, dtype=bool)
        self.over_hole[rows], self.over_limit[rows] = sus.over_hole, sus.over_limit

    def _terminate(self, live: np.ndarray) -> None:
        if not any_ended(live, self._crashed, self.over_hole, self.over_limit):
            return  # (the usual cycle: nobody ends)
        crash = live & self._crashed
        hole = live & ~crash & self.over_hole
        tip = live & ~crash & ~hole & self.over_limit
        ended = crash | hole | tip
        if not ended.any():
            return
        self.termination[crash] = _CRASH
        self.termination[hole] = _HOLE
        self.termination[tip] = _TIPOVER
        self.done |= ended
        self._live_rows = np.flatnonzero(~self.done)
        for i in np.flatnonzero(ended & self._in_space):
            self.space.remove(self._shapes[i], self._bodies[i])
            self._in_space[i] = False
        self._refresh_order()

    # --- outcome --------------------------------------------------------------------------
    @property
    def pose(self) -> np.ndarray:
        """(N, 3) current x, y, heading."""
        return np.stack([self.x, self.y, self.heading], axis=1)

    def results(self) -> TrialResults:
        """Per-rover outcome so far (timed-out / still running rovers: ``timeout``)."""
        free = N_GRID_SQUARES - self.terrain.n_obstacle_squares
        return TrialResults(
            fitness=self.fitness_sum / max(1, self.cycles_planned),
            termination=self.termination.copy(),
            exploration=self.visited.sum(axis=1) / free,
            exploration_centre=self.visited_centre.sum(axis=1) / free,
            final_pose=self.pose,
            cycles_run=self.cycles_run.copy(),
            visited=self.visited.copy(),
            visited_centre=self.visited_centre.copy(),
        )
