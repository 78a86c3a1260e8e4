"""The paper's robot patrol world (section 4): four robots with sonar and a colour camera.

Four differential-drive robots (Pioneer-like discs) in a walled rectangular room with a few
boxes on the floor. Each robot has three sonar groups (front-left, front-right, rear) and a
colour camera that reports, per marker colour, the horizontal position and the area of the
biggest blob of that colour. The colours mark the teammates (every robot), the intruder, the
boss and the home base. Intruders appear one at a time at seeded ticks and places and are
captured when one fills most of a robot's image; the boss walks in along a path at a seeded
tick, stands a while and walks out. Every modelling choice is in docs/worlds.md.

Robot pose lives in numpy arrays (``position``, ``heading``). pymunk holds the robots as
dynamic discs that cannot rotate (so they bump into walls, boxes and each other), the boss and
the intruder as kinematic discs, and the walls, boxes and home base as static shapes; robot
velocities are written and positions read back in bulk with :mod:`pymunk.batch`, once per
tick. Sonar rays and camera lines of sight are pymunk segment queries.

The world speaks the runtime's protocol (:mod:`hitab_dsl.runtime.protocol`) like
:class:`hitab_dsl.worlds.forage.ForageWorld`: features by name over an index array of agents,
computed once per tick for all robots from the world as it was at the start of the tick;
unknown names raise :class:`UnknownPrimitive`.
"""

from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as batch

from hitab_dsl.runtime.protocol import Arguments, UnknownPrimitive
from hitab_dsl.worlds.config import PLACEMENT_CLEARANCE, PatrolConfig
from hitab_dsl.worlds.geometry import wrap_angle
from hitab_dsl.worlds.registry import PATROL

log = logging.getLogger(__name__)

#: Sonar directions of each group, degrees counter-clockwise from the heading: a Pioneer's
#: front ring at +-10, 30, 50 and its rear ring at +-130, 150, 170. The two side-facing sonars
#: of each ring (+-90) belong to no group: the paper names front-left, front-right and rear
#: only, and with them a robot beside a wall or a teammate never reads "clear ahead".
SONAR_GROUPS: dict[str, tuple[float, ...]] = {
    "FrontLeft": (10.0, 30.0, 50.0),
    "FrontRight": (-10.0, -30.0, -50.0),
    "Rear": (130.0, 150.0, 170.0, -170.0, -150.0, -130.0),
}
_SONAR_ANGLES = np.radians([a for angles in SONAR_GROUPS.values() for a in angles])
_SONAR_GROUP = np.array([g for g, angles in enumerate(SONAR_GROUPS.values()) for _ in angles])

# Collision categories: what a sonar ray or a camera's line of sight can hit.
WALL, OBSTACLE, ROBOT, INTRUDER, BOSS, HOME = 1, 2, 4, 8, 16, 32
_LINE_OF_SIGHT = pymunk.ShapeFilter(mask=WALL | OBSTACLE)  # obstacles hide blobs; bodies do not
_ABSENT = pymunk.ShapeFilter(categories=0, mask=0)  # an intruder or boss not in the room
#: Where an absent intruder or boss is parked, far outside the room.
OFFSTAGE = (-100.0, -100.0)
#: pymunk steps per tick (velocities are written once per tick).
PHYSICS_SUBSTEPS = 2
#: Attempts to place one robot or intruder before giving up.
PLACEMENT_ATTEMPTS = 10_000
#: Robots are placed at least this far apart (edge to edge), and intruders this far from any
#: robot: nobody starts touching, and an intruder does not appear under a robot's nose.
ROBOT_GAP = 0.3
INTRUDER_ROBOT_GAP = 0.6


class PlacementError(RuntimeError):
    """No free place for a robot or an intruder was found."""


@dataclass(frozen=True)
class Capture:
    """One intruder, from its appearance to its capture (``captured`` None while at large)."""

    appeared: int  # the first tick it can be seen
    place: tuple[float, float]
    captured: int | None = None  # the tick at whose end it was removed
    robot: int | None = None  # who captured it

    @property
    def time_to_capture(self) -> int | None:
        return None if self.captured is None else self.captured - self.appeared + 1


class PatrolWorld:
    name = "patrol"

    # What it implements, as published for `hitab validate` (worlds/registry.py).
    FEATURES = tuple(PATROL.features)
    BEHAVIORS = tuple(PATROL.behaviors)
    TARGETS = PATROL.targets

    def __init__(self, config: PatrolConfig | None = None, *,
                 seed: int | np.random.SeedSequence | None = None):
        self.config = c = config or PatrolConfig()
        if seed is None:
            seed = c.seed
        self.seed_sequence = seed if isinstance(seed, np.random.SeedSequence) \
            else np.random.SeedSequence(seed)
        self.rng = np.random.default_rng(self.seed_sequence)
        self.fov = math.radians(c.camera_fov)
        self.home = np.array(c.home, dtype=float)
        self.resamples = 0  # random placements rejected so far (robots and intruders)
        self.tick = 0

        # Draws, in this order: robot places and headings, the first intruder's tick, the
        # boss's tick; then each intruder's place when it appears and the gap after a capture.
        n = c.robots
        if c.spawn is not None:
            self.position = np.array([pose[:2] for pose in c.spawn], dtype=float)
            self.heading = wrap_angle(np.radians([pose[2] for pose in c.spawn]))
        else:
            self.position = np.zeros((n, 2))
            for robot in range(n):
                self.position[robot] = self._free_place(c.robot_radius, self.position[:robot],
                                                        ROBOT_GAP, f"robot {robot}")
            self.heading = self.rng.uniform(-math.pi, math.pi, size=n)
        self._next_intruder = self._draw_tick(c.intruder.first) if c.intruder.count else None
        self.boss_enters = self._draw_tick(c.boss.enter) if c.boss else None

        self.intruder_present = False
        self.intruder_position = np.array(OFFSTAGE)
        self.captures: list[Capture] = []
        self.boss_present = False
        self.boss_position = np.array(OFFSTAGE)
        self.boss_visits: list[tuple[int, int | None]] = []  # (entered, left) ticks
        self._boss_phase = "waiting"  # waiting, entering, standing, leaving, gone
        self._boss_along = 0.0  # metres walked along the path
        self._boss_stood = 0
        self.history: list[int] = []  # intruders captured by the end of each tick

        self._speed = np.zeros(n)  # m/s along the heading this tick (negative: reversing)
        self._declaring = np.zeros(n, dtype=bool)  # performing Done this tick: "got it"
        self._turn = np.zeros(n)  # rad/s this tick
        self._sensed_tick = -1
        self._build_space()
        self._arrivals()  # an intruder or boss due at tick 0

    # ---- pymunk ------------------------------------------------------------------------------

    def _build_space(self) -> None:
        c = self.config
        space = pymunk.Space()
        space.threads = 1
        space.gravity = (0.0, 0.0)
        space.collision_slop = 0.002  # metres: pymunk's default (0.1) is for pixels
        # pymunk moves bodies before it resolves contacts, and the robots' velocities are set
        # anew every tick: with the default bias a robot driving into a wall settles 6 cm into
        # it. Correcting overlap in full, over two substeps, keeps it under 3 mm.
        space.collision_bias = 0.0
        w, h = c.width, c.height
        for start, end in (((0, 0), (w, 0)), ((w, 0), (w, h)), ((w, h), (0, h)), ((0, h), (0, 0))):
            self._static(space, pymunk.Segment(space.static_body, start, end, 0.0), WALL)
        for box in c.obstacles:
            x0, y0, x1, y1 = box.bounds()
            poly = pymunk.Poly(space.static_body, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
            self._static(space, poly, OBSTACLE)
        self._static(space, pymunk.Circle(space.static_body, c.home_radius, tuple(self.home)),
                     HOME)

        self.bodies: list[pymunk.Body] = []  # robots, in index order (the canonical order)
        self._sonar_filters = []
        for robot in range(c.robots):
            body = pymunk.Body(1.0, math.inf)  # robots do not spin when bumped
            body.position = tuple(self.position[robot])
            shape = pymunk.Circle(body, c.robot_radius)
            shape.elasticity, shape.friction = 0.0, 0.0
            # Its own group: its sonar rays start on its rim and must not see itself.
            shape.filter = pymunk.ShapeFilter(group=robot + 1, categories=ROBOT)
            self._sonar_filters.append(pymunk.ShapeFilter(group=robot + 1))
            space.add(body, shape)
            self.bodies.append(body)
        self.intruder_body, self.intruder_shape = self._visitor(space, c.intruder.radius)
        boss_radius = c.boss.radius if c.boss else 0.3
        self.boss_body, self.boss_shape = self._visitor(space, boss_radius)
        self.space = space

        # pymunk.batch walks the space's own body order (with the static body): find each
        # robot's row, and the boss's, once.
        buffer = batch.Buffer()
        batch.get_space_bodies(space, batch.BodyFields.BODY_ID, buffer)
        ids = np.frombuffer(buffer.int_buf(), dtype=np.uintp).copy()
        row_of = {int(i): r for r, i in enumerate(ids)}
        self._rows = len(ids)
        self._robot_rows = np.array([row_of[b.id] for b in self.bodies], dtype=np.int64)
        self._boss_row = row_of[self.boss_body.id]
        self._velocity_rows = np.zeros((self._rows, 2))
        self._buffer = batch.Buffer()

    @staticmethod
    def _static(space: pymunk.Space, shape: pymunk.Shape, category: int) -> None:
        shape.elasticity, shape.friction = 0.0, 0.0
        shape.filter = pymunk.ShapeFilter(categories=category)
        space.add(shape)

    @staticmethod
    def _visitor(space: pymunk.Space, radius: float) -> tuple[pymunk.Body, pymunk.Shape]:
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.position = OFFSTAGE
        shape = pymunk.Circle(body, radius)
        shape.elasticity, shape.friction = 0.0, 0.0
        shape.filter = _ABSENT
        space.add(body, shape)
        return body, shape

    def _show(self, body: pymunk.Body, shape: pymunk.Shape, category: int | None,
              where) -> None:
        """Bring the intruder or boss into the room at ``where`` (None category: take it out)."""
        body.position = tuple(float(v) for v in where)
        body.velocity = (0.0, 0.0)
        shape.filter = _ABSENT if category is None else pymunk.ShapeFilter(categories=category)
        self.space.reindex_shapes_for_body(body)

    # ---- placement ---------------------------------------------------------------------------

    def _draw_tick(self, window: tuple[int, int]) -> int:
        return int(self.rng.integers(window[0], window[1] + 1))

    def _free_place(self, radius: float, others: np.ndarray, gap: float, what: str) -> np.ndarray:
        """A random point where a disc of ``radius`` is clear of the walls, the obstacles, the
        home base and (by ``gap``, edge to edge) the robots at ``others``."""
        c = self.config
        margin = radius + PLACEMENT_CLEARANCE
        for attempt in range(PLACEMENT_ATTEMPTS):
            point = self.rng.uniform((margin, margin), (c.width - margin, c.height - margin))
            clear = (all(o.gap_to(tuple(point), radius) >= PLACEMENT_CLEARANCE
                         for o in c.obstacles)
                     and np.linalg.norm(point - self.home) - c.home_radius - radius
                     >= PLACEMENT_CLEARANCE
                     and np.all(np.linalg.norm(others - point, axis=1) - c.robot_radius
                                - radius >= gap))
            if clear:
                if attempt:
                    self.resamples += attempt
                    log.debug("%s: placed after %d resample(s)", what, attempt)
                return point
        raise PlacementError(f"no free place for {what} after {PLACEMENT_ATTEMPTS} attempts")

    # ---- protocol ------------------------------------------------------------------------------

    @property
    def agent_count(self) -> int:
        return self.config.robots

    def positions(self, agents: np.ndarray) -> np.ndarray:
        """Where ``agents`` are (rows of x, y): what controllers' ``closest(...)`` measures."""
        return self.position[np.asarray(agents, dtype=np.int64)].copy()

    def feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> np.ndarray:
        agents = np.asarray(agents, dtype=np.int64)
        group = tuple(SONAR_GROUPS).index(name) if name in SONAR_GROUPS else -1
        if group >= 0:
            return self.sonar()[agents, group]
        if name in ("X", "Size"):
            x, size = self.blob(str(arguments[0]))
            return (x if name == "X" else size)[agents].copy()
        raise UnknownPrimitive("feature", name, self.FEATURES)

    def act(self, behavior: str, arguments: Arguments, agents: np.ndarray) -> None:
        agents = np.asarray(agents, dtype=np.int64)
        c = self.config
        speed, turn = {
            "Forwards": (c.forward_speed, 0.0),
            "Backwards": (-c.backward_speed, 0.0),
            "Left": (0.0, c.turn_rate),  # counter-clockwise
            "Right": (0.0, -c.turn_rate),
            "Stop": (0.0, 0.0),
            "Done": (0.0, 0.0),  # the done flag is the interpreter's; the robot stops
        }.get(behavior, (None, None))
        if speed is None:
            raise UnknownPrimitive("behavior", behavior, self.BEHAVIORS)
        self._speed[agents] = speed
        self._turn[agents] = turn
        self._declaring[agents] = behavior == "Done"

    # ---- sensing, once per tick --------------------------------------------------------------

    def _fresh(self) -> None:
        if self._sensed_tick != self.tick:
            self._rays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
            self._sonar = np.zeros((0, 3))
            self._blob_cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
            self._sensed_tick = self.tick

    def sonar_rays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every sonar of every robot: (start points (n, k, 2) on the rim, unit directions
        (n, k, 2), readings (n, k) in metres, the sonar range when nothing is hit)."""
        self._fresh()
        if self._rays is None:
            c = self.config
            angle = self.heading[:, None] + _SONAR_ANGLES[None, :]
            direction = np.stack((np.cos(angle), np.sin(angle)), axis=-1)
            start = self.position[:, None, :] + c.robot_radius * direction
            # Queried from the robot's centre (its own disc is filtered out), not from the rim:
            # a robot pressed against a wall has its rim on the wall's line, and a query starting
            # there misses the wall and reads clear.
            length = c.robot_radius + c.sonar_range
            centre = np.broadcast_to(self.position[:, None, :], start.shape)
            end = centre + length * direction
            readings = np.full(angle.shape, c.sonar_range)
            query = self.space.segment_query_first
            for robot in range(c.robots):
                where = self._sonar_filters[robot]
                for ray, (s, e) in enumerate(zip(centre[robot].tolist(), end[robot].tolist())):
                    hit = query(s, e, 0.0, where)
                    if hit is not None:
                        readings[robot, ray] = min(max(hit.alpha * length - c.robot_radius, 0.0),
                                                   c.sonar_range)
            self._rays = (start, direction, readings)
            self._sonar = np.stack([readings[:, _SONAR_GROUP == g].min(axis=1)
                                    for g in range(len(SONAR_GROUPS))], axis=1)
        return self._rays

    def sonar(self) -> np.ndarray:
        """(n, 3): the minimum reading of FrontLeft, FrontRight and Rear, in metres."""
        self.sonar_rays()
        return self._sonar

    def cameras(self) -> np.ndarray:
        """(n, 2): where each robot's camera is (``camera_offset`` ahead of its centre)."""
        c = self.config
        return self.position + c.camera_offset * np.column_stack((np.cos(self.heading),
                                                                  np.sin(self.heading)))

    def blob(self, target: str) -> tuple[np.ndarray, np.ndarray]:
        """(X, Size) of the biggest blob of ``target``'s colour in every robot's image."""
        self._fresh()
        if target not in self._blob_cache:
            self._blob_cache[target] = self._see(target)
        return self._blob_cache[target]

    def _see(self, target: str) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        n = c.robots
        owner = np.full(1, -1)
        occludable = True
        if target == "Teammate":
            centres, radii, owner = self.position, np.full(n, c.robot_radius), np.arange(n)
        elif target.startswith("agent:"):  # one robot, as controllers' derived targets name it
            other = int(target.split(":", 1)[1])
            centres, radii, owner = self.position[[other]], np.full(1, c.robot_radius), \
                np.array([other])
        elif target == "Intruder":
            if not self.intruder_present:
                return np.zeros(n), np.zeros(n)
            centres, radii = self.intruder_position[None, :], np.full(1, c.intruder.radius)
        elif target == "Boss":
            if not self.boss_present:
                return np.zeros(n), np.zeros(n)
            radius = c.boss.radius if c.boss else 0.0
            centres, radii = self.boss_position[None, :], np.full(1, radius)
        elif target == "HomeBase":
            centres, radii = self.home[None, :], np.full(1, c.home_radius)
            occludable = not c.home_seen_over_obstacles
        else:
            raise UnknownPrimitive("target", target, self.TARGETS)

        camera = self.cameras()
        delta = centres[None, :, :] - camera[:, None, :]  # robot x object
        distance = np.hypot(delta[..., 0], delta[..., 1])
        bearing = wrap_angle(np.arctan2(delta[..., 1], delta[..., 0]) - self.heading[:, None])
        # Apparent half-width of a disc; a camera inside it sees nothing else.
        half = np.arcsin(np.clip(radii[None, :] / np.maximum(distance, 1e-12), 0.0, 1.0))
        edge = self.fov / 2
        low = np.maximum(bearing - half, -edge)
        high = np.minimum(bearing + half, edge)
        seen = (high > low) & (distance <= c.camera_range) \
            & (owner[None, :] != np.arange(n)[:, None])
        # The image is square and a marker looks as tall as it is wide: the area share is the
        # visible share of the width times the share of the height it covers.
        size = np.where(seen, (high - low) / self.fov * np.minimum(1.0, 2 * half / self.fov), 0.0)
        if occludable:
            for robot, obj in zip(*np.nonzero(seen)):
                s, e = camera[robot], centres[obj]
                hit = self.space.segment_query_first((s[0], s[1]), (e[0], e[1]), 0.0,
                                                     _LINE_OF_SIGHT)
                if hit is not None and hit.alpha * distance[robot, obj] < \
                        distance[robot, obj] - radii[obj]:
                    size[robot, obj] = 0.0
        best = np.argmax(size, axis=1)
        rows = np.arange(n)
        size_best = size[rows, best]
        x = -(low[rows, best] + high[rows, best]) / 2 / edge  # image x: left edge -1
        x = np.where(size_best > 0, np.clip(x, -1.0, 1.0), 0.0)
        return x, np.clip(size_best, 0.0, 1.0)

    # ---- time step ----------------------------------------------------------------------------

    def advance(self) -> None:
        c = self.config
        # A capture is the robot's act: it performs Done (Attack's Captured state) with the
        # intruder filling at least capture_size of its image, judged on the picture it saw at
        # the start of this tick. Proximity alone does not capture, so an Attack whose learned
        # threshold is a little above the world's does not lose the intruder before it is done.
        captured_by = None
        if self.intruder_present and self._declaring.any():
            size = np.where(self._declaring, self.blob("Intruder")[1], 0.0)
            if size.max() >= c.intruder.capture_size:
                captured_by = int(np.argmax(size))

        self.heading = wrap_angle(self.heading + self._turn * c.dt)
        velocity = self._speed[:, None] * np.column_stack((np.cos(self.heading),
                                                           np.sin(self.heading)))
        self._velocity_rows[:] = 0.0
        self._velocity_rows[self._robot_rows] = velocity
        self._velocity_rows[self._boss_row] = self._boss_velocity()
        update = batch.Buffer()
        update.set_float_buf(self._velocity_rows.tobytes())
        batch.set_space_bodies(self.space, batch.BodyFields.VELOCITY, update)
        for _ in range(PHYSICS_SUBSTEPS):
            self.space.step(c.dt / PHYSICS_SUBSTEPS)
        self._buffer.clear()
        batch.get_space_bodies(self.space, batch.BodyFields.POSITION, self._buffer)
        rows = np.frombuffer(self._buffer.float_buf(), dtype=np.float64).reshape(self._rows, 2)
        self.position = rows[self._robot_rows].copy()
        if self.boss_present:
            self.boss_position = rows[self._boss_row].copy()

        if captured_by is not None:
            self._capture(captured_by)
        self.history.append(sum(1 for k in self.captures if k.captured is not None))
        self._speed[:] = 0.0  # a robot given no behavior next tick stands still
        self._turn[:] = 0.0
        self._declaring[:] = False
        self.tick += 1
        self._arrivals()

    def _capture(self, robot: int) -> None:
        c = self.config
        self.captures[-1] = Capture(self.captures[-1].appeared, self.captures[-1].place,
                                    self.tick, robot)
        self.intruder_present = False
        self.intruder_position = np.array(OFFSTAGE)
        self._show(self.intruder_body, self.intruder_shape, None, OFFSTAGE)
        if len(self.captures) < c.intruder.count:
            self._next_intruder = self.tick + 1 + self._draw_tick(c.intruder.gap)
        else:
            self._next_intruder = None

    def _arrivals(self) -> None:
        """Whoever is due at the tick about to start comes in."""
        c = self.config
        if self._next_intruder is not None and not self.intruder_present \
                and self.tick >= self._next_intruder:
            if c.intruder.at is not None:
                place = np.array(c.intruder.at, dtype=float)
            else:
                place = self._free_place(c.intruder.radius, self.position, INTRUDER_ROBOT_GAP,
                                         f"intruder {len(self.captures)}")
            self.intruder_present = True
            self.intruder_position = place
            self._show(self.intruder_body, self.intruder_shape, INTRUDER, place)
            self.captures.append(Capture(self.tick, (float(place[0]), float(place[1]))))
            self._next_intruder = None
        if self.boss_enters is not None and self._boss_phase == "waiting" \
                and self.tick >= self.boss_enters:
            self._boss_phase = "entering"
            self._boss_along = 0.0
            self.boss_present = True
            self.boss_position = np.array(c.boss.path[0], dtype=float)
            self._show(self.boss_body, self.boss_shape, BOSS, self.boss_position)
            self.boss_visits.append((self.tick, None))
        self._sensed_tick = -1

    # ---- the boss ------------------------------------------------------------------------------

    def _path_point(self, along: float) -> np.ndarray:
        path = np.array(self.config.boss.path, dtype=float)
        for a, b in zip(path[:-1], path[1:]):
            length = float(np.linalg.norm(b - a))
            if along <= length:
                return a + (b - a) * (along / length if length else 0.0)
            along -= length
        return path[-1]

    def _path_length(self) -> float:
        path = np.array(self.config.boss.path, dtype=float)
        return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())

    def _boss_velocity(self) -> tuple[float, float]:
        """Walk in, stand ``stay`` ticks, walk out; the kinematic body moves by velocity."""
        c = self.config
        if not self.boss_present:
            return (0.0, 0.0)
        step = c.boss.speed * c.dt
        length = self._path_length()
        here = self._path_point(self._boss_along)
        if self._boss_phase == "entering":
            self._boss_along = min(length, self._boss_along + step)
            if self._boss_along >= length:
                self._boss_phase = "standing"
        elif self._boss_phase == "standing":
            self._boss_stood += 1
            if self._boss_stood >= c.boss.stay:
                self._boss_phase = "leaving"
        elif self._boss_phase == "leaving":
            self._boss_along = max(0.0, self._boss_along - step)
            if self._boss_along <= 0.0:
                self._boss_phase = "gone"
        if self._boss_phase == "gone":  # out of the door at the end of this tick
            self.boss_present = False
            self.boss_position = np.array(OFFSTAGE)
            self._show(self.boss_body, self.boss_shape, None, OFFSTAGE)
            self.boss_visits[-1] = (self.boss_visits[-1][0], self.tick)
            return (0.0, 0.0)
        there = self._path_point(self._boss_along)
        return tuple((there - here) / c.dt)

    # ---- set-ups for tests, demos and notebooks -----------------------------------------------

    def place_robots(self, robots, positions, headings=None) -> None:
        """Put ``robots`` at ``positions`` (metres), optionally facing ``headings`` (radians);
        no overlap check."""
        robots = np.asarray(robots, dtype=np.int64)
        self.position[robots] = np.asarray(positions, dtype=float)
        if headings is not None:
            self.heading[robots] = wrap_angle(np.asarray(headings, dtype=float))
        for robot in robots:
            body = self.bodies[robot]
            body.position = tuple(self.position[robot])
            body.velocity = (0.0, 0.0)
            self.space.reindex_shapes_for_body(body)
        self._sensed_tick = -1

    @property
    def boss_gone(self) -> bool:
        """The boss has come and gone (and has not been called back)."""
        return self._boss_phase == "gone"

    def call_boss(self, after: int = 0) -> None:
        """Have the boss walk in again ``after`` ticks from now, as on his first visit (a
        demonstrator calling him back); only once he has gone."""
        if self.config.boss is None:
            raise ValueError("this world has no boss (its config has no [boss])")
        if self._boss_phase != "gone":
            raise ValueError(f"the boss is {self._boss_phase}; call him back once he has gone")
        self.boss_enters = self.tick + int(after)
        self._boss_phase = "waiting"
        self._boss_stood = 0

    def place_intruder(self, position) -> None:
        """Bring an intruder in at ``position`` now (it counts as having appeared this tick)."""
        place = np.asarray(position, dtype=float)
        if self.intruder_present:
            self.captures.pop()
        self.intruder_present = True
        self.intruder_position = place
        self._show(self.intruder_body, self.intruder_shape, INTRUDER, place)
        self.captures.append(Capture(self.tick, (float(place[0]), float(place[1]))))
        self._next_intruder = None
        self._sensed_tick = -1

    # ---- metrics ------------------------------------------------------------------------------

    @property
    def captured(self) -> int:
        return sum(1 for k in self.captures if k.captured is not None)

    def captured_over_time(self) -> np.ndarray:
        """Intruders captured by the end of each tick so far."""
        return np.array(self.history, dtype=np.int64)

    def times_to_capture(self) -> np.ndarray:
        """Ticks from each captured intruder's appearance to its capture (both counted)."""
        return np.array([k.time_to_capture for k in self.captures if k.captured is not None],
                        dtype=np.int64)

    def state_digest(self) -> str:
        """A hash of the world's state, for reproducibility checks."""
        h = hashlib.sha256()
        for array in (self.position, self.heading, self.intruder_position, self.boss_position):
            h.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
        h.update(repr((self.captures, self.boss_visits, self.tick)).encode())
        return h.hexdigest()
