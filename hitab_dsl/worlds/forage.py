"""The paper's foraging world (section 5) on pymunk: agents pull circular boxes to a deposit.

Agents are plain numpy arrays (position, heading, the box each holds or -1): they are points,
they do not collide with anything, and they are clipped to the walled arena. pymunk holds the
boxes, as dynamic circles that cannot rotate, and the four walls, as static segments; box
state is read and written in bulk with :mod:`pymunk.batch` (one read of all positions, one
write of all velocities per tick). A box moves only while at least ``size`` attached agents
pull it (perform ``Forward``); it then heads for the deposit at the agents' speed, along the
line from its lead puller (the holder nearest the deposit) to the deposit, and its agents move
with it. The tick a holder comes within the deposit radius the box has arrived: its holders
keep it for one more tick (the one at home sees itself there with the box and releases it, as
the paper's ReturnWithBox does), then it is collected and a new box of the same size appears at
a random free place. Every choice the paper leaves open is in docs/worlds.md.

The world speaks the runtime's protocol (:mod:`hitab_dsl.runtime.protocol`) with the same
conventions as :class:`hitab_dsl.worlds.tiny.TinyWorld`: features by name over an index array
of agents, targets by name, unknown names raise :class:`UnknownPrimitive`.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pymunk
import pymunk.batch as batch

from hitab_dsl.worlds.geometry import largest_share_near, relative_bearing, wrap_angle
from hitab_dsl.worlds.registry import FORAGE
from hitab_dsl.runtime.protocol import Arguments, UnknownPrimitive
from hitab_dsl.worlds.config import ForageConfig

log = logging.getLogger(__name__)

#: What DistanceTo reads when its target does not exist (no box in sight): the declared
#: maximum of the feature in library/forage/world.hfa (more than the 225x225 diagonal).
MISSING_DISTANCE = 320.0
#: Boxes are placed at least this far apart (edge to edge), and at least ``deposit_radius +
#: grab + PLACEMENT_GAP`` from the deposit, so that nobody can grab a box while in the deposit.
PLACEMENT_GAP = 1.0
#: Attempts to place one box before giving up (the config check keeps boxes well under this).
PLACEMENT_ATTEMPTS = 10_000


class PlacementError(RuntimeError):
    """No free place for a box was found (the arena is too crowded)."""


class ForageWorld:
    name = "forage"

    # What it implements, as published for `hitab validate` (worlds/registry.py).
    FEATURES = tuple(FORAGE.features)
    BEHAVIORS = tuple(FORAGE.behaviors)
    TARGETS = FORAGE.targets

    def __init__(self, config: ForageConfig | None = None, *,
                 seed: int | np.random.SeedSequence | None = None):
        self.config = c = config or ForageConfig()
        if seed is None:
            seed = c.seed
        self.seed_sequence = seed if isinstance(seed, np.random.SeedSequence) \
            else np.random.SeedSequence(seed)
        self.rng = np.random.default_rng(self.seed_sequence)
        self.deposit = np.array(c.deposit_point, dtype=float)

        # Boxes, in the canonical order: config entries in order, each entry's boxes in turn.
        self.box_size = np.array([kind.size for kind in c.boxes for _ in range(kind.count)],
                                 dtype=np.int64)
        self.box_radius = np.array([c.box_radius(int(s)) for s in self.box_size], dtype=float)
        n = len(self.box_size)
        self.box_position = np.zeros((n, 2))
        self.resamples = 0  # placements rejected (overlap with deposit or boxes) so far
        for box in range(n):
            self.box_position[box] = self._free_place(box, placed=np.arange(box))

        # Agents: uniformly at random over the arena, random headings.
        self.position = self.rng.uniform(0.0, c.arena, size=(c.agents, 2))
        self.heading = self.rng.uniform(-math.pi, math.pi, size=c.agents)
        self.attached = np.full(c.agents, -1, dtype=np.int64)  # box index held, or -1

        self.collected = 0
        self.history: list[int] = []  # `collected` after each tick
        # Boxes that arrived at the deposit on the last tick: collected at the end of this one.
        self.arrived = np.zeros(n, dtype=bool)
        self.tick = 0
        self._draw = self.rng.random(c.agents)
        self._forward = np.zeros(c.agents, dtype=bool)
        self._turn = np.zeros(c.agents)
        self._cache_tick = -1
        self._values: dict[tuple, np.ndarray] = {}  # (feature, arguments) -> all agents, this tick
        self._build_space()

    # ---- pymunk ------------------------------------------------------------------------------

    def _build_space(self) -> None:
        c = self.config
        space = pymunk.Space()
        space.threads = 1
        space.gravity = (0.0, 0.0)
        a = c.arena
        for start, end in (((0, 0), (a, 0)), ((a, 0), (a, a)), ((a, a), (0, a)), ((0, a), (0, 0))):
            wall = pymunk.Segment(space.static_body, start, end, 0.0)
            wall.elasticity, wall.friction = 0.0, 0.0
            space.add(wall)
        self.bodies: list[pymunk.Body] = []
        for box in range(len(self.box_size)):  # canonical order
            body = pymunk.Body(float(self.box_size[box]), math.inf)  # boxes do not rotate
            body.position = tuple(self.box_position[box])
            shape = pymunk.Circle(body, float(self.box_radius[box]))
            shape.elasticity, shape.friction = 0.0, 0.0
            space.add(body, shape)
            self.bodies.append(body)
        self.space = space
        # pymunk.batch walks the space's own body order (it includes the static body): find
        # each box's row once.
        self._buffer = batch.Buffer()
        batch.get_space_bodies(space, batch.BodyFields.BODY_ID, self._buffer)
        ids = np.frombuffer(self._buffer.int_buf(), dtype=np.uintp).copy()
        self._rows = len(ids)
        row_of = {int(i): r for r, i in enumerate(ids)}
        self._row = np.array([row_of[body.id] for body in self.bodies], dtype=np.int64)
        self._velocity_rows = np.zeros((self._rows, 2))

    def _read_box_positions(self) -> np.ndarray:
        self._buffer.clear()
        batch.get_space_bodies(self.space, batch.BodyFields.POSITION, self._buffer)
        rows = np.frombuffer(self._buffer.float_buf(), dtype=np.float64).reshape(self._rows, 2)
        return rows[self._row]

    def _write_box_velocities(self, velocity: np.ndarray) -> None:
        self._velocity_rows[:] = 0.0
        self._velocity_rows[self._row] = velocity
        update = batch.Buffer()
        update.set_float_buf(self._velocity_rows.tobytes())
        batch.set_space_bodies(self.space, batch.BodyFields.VELOCITY, update)

    # ---- placement ---------------------------------------------------------------------------

    def _free_place(self, box: int, placed: np.ndarray) -> np.ndarray:
        """A random centre for ``box`` clear of the deposit and of the ``placed`` boxes."""
        c = self.config
        r = self.box_radius[box]
        keep_out = c.deposit_radius + c.grab + PLACEMENT_GAP
        for attempt in range(PLACEMENT_ATTEMPTS):
            point = self.rng.uniform(r, c.arena - r, size=2)
            clear_of_deposit = np.linalg.norm(point - self.deposit) - r > keep_out
            gaps = np.linalg.norm(self.box_position[placed] - point, axis=1) \
                - self.box_radius[placed] - r
            if clear_of_deposit and np.all(gaps > PLACEMENT_GAP):
                if attempt:
                    self.resamples += attempt
                    log.debug("box %d (size %d): placed after %d resample(s)", box,
                              self.box_size[box], attempt)
                return point
        raise PlacementError(f"no free place for box {box} (size {self.box_size[box]}) after "
                             f"{PLACEMENT_ATTEMPTS} attempts; the arena is too crowded")

    # ---- geometry, cached per tick -----------------------------------------------------------

    @property
    def agent_count(self) -> int:
        return self.config.agents

    def _geometry(self) -> None:
        """Nearest box (by edge distance) of every agent, computed once per tick."""
        if self._cache_tick == self.tick:
            return
        self._values.clear()
        if len(self.box_size):
            dx = self.position[:, 0:1] - self.box_position[:, 0]
            dy = self.position[:, 1:2] - self.box_position[:, 1]
            edge = np.sqrt(dx * dx + dy * dy)
            edge -= self.box_radius  # negative inside a box (agents are points, boxes overlap
            self._nearest = np.argmin(edge, axis=1)  # nothing, so the argmin is the same)
            nearest_edge = np.take_along_axis(edge, self._nearest[:, None], axis=1)[:, 0]
            self._nearest_edge = np.maximum(nearest_edge, 0.0)
        else:
            self._nearest = np.zeros(self.config.agents, dtype=np.int64)
            self._nearest_edge = np.full(self.config.agents, np.inf)
        self._cache_tick = self.tick

    def target_points(self, target: str, agents: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                       np.ndarray]:
        """(points, known, distance) of ``target`` for each agent: where it is, whether it
        exists for the agent, and how far it is (to the edge, for a box)."""
        if target == "Deposit":
            points = np.broadcast_to(self.deposit, (len(agents), 2))
            distance = np.linalg.norm(points - self.position[agents], axis=1)
            return points, np.ones(len(agents), dtype=bool), distance
        if target.startswith("agent:"):  # another agent, as controllers' derived targets name it
            other = int(target.split(":", 1)[1])
            points = np.broadcast_to(self.position[other], (len(agents), 2))
            distance = np.linalg.norm(points - self.position[agents], axis=1)
            return points, np.ones(len(agents), dtype=bool), distance
        if target == "NearestVisibleBox":
            self._geometry()
            if not len(self.box_size):
                return np.zeros((len(agents), 2)), np.zeros(len(agents), dtype=bool), \
                    np.full(len(agents), MISSING_DISTANCE)
            edge = self._nearest_edge[agents]
            return self.box_position[self._nearest[agents]], edge <= self.config.sight, edge
        raise UnknownPrimitive("target", target, self.TARGETS)

    def positions(self, agents: np.ndarray) -> np.ndarray:
        """Where ``agents`` are (rows of x, y): what controllers' ``closest(...)`` measures."""
        return self.position[np.asarray(agents, dtype=np.int64)].copy()

    # ---- features -----------------------------------------------------------------------------

    def feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> np.ndarray:
        """``name(arguments)`` for ``agents``. Computed once per tick for every agent and
        then indexed: the reference interpreter asks agent by agent."""
        agents = np.asarray(agents, dtype=np.int64)
        self._geometry()  # starts a new cache on a new tick
        key = (name, tuple(arguments))
        values = self._values.get(key)
        if values is None:
            values = self._feature(name, arguments, np.arange(self.config.agents))
            self._values[key] = values
        return values[agents]

    def _feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> np.ndarray:
        if name == "DistanceTo":
            _, known, distance = self.target_points(str(arguments[0]), agents)
            return np.where(known, distance, MISSING_DISTANCE)
        if name == "DirectionTo":
            points, known, _ = self.target_points(str(arguments[0]), agents)
            bearing = relative_bearing(points, self.position[agents], self.heading[agents])
            return np.where(known, bearing, 0.0)
        if name == "ICanSeeABox":
            return self.target_points("NearestVisibleBox", agents)[1].astype(float)
        if name == "IAmAttachedToABox":
            return (self.attached[agents] >= 0).astype(float)
        if name == "HoldingTheBoxOf":  # the box I hold is the one agent X holds
            target = str(arguments[0])
            if not target.startswith("agent:"):
                return np.zeros(len(agents))
            theirs = self.attached[int(target.split(":", 1)[1])]
            return ((theirs >= 0) & (self.attached[agents] == theirs)).astype(float)
        if name == "AttachedBoxSize":
            held = self.attached[agents]
            sizes = self.box_size[np.maximum(held, 0)] if len(self.box_size) else np.zeros(len(held))
            return np.where(held >= 0, sizes, 0).astype(float)
        if name == "RandomDraw":
            return self._draw[agents].copy()
        raise UnknownPrimitive("feature", name, self.FEATURES)


    CONTROLLER_FEATURES = tuple(FORAGE.controller_features)

    def controller_feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> float:
        """A world-provided controller feature over ``agents``, all the agents below the
        controller (hitab_dsl/runtime/hierarchy.py, H1). ``NeedsHelp``: some agent of
        ``agents`` holds a box whose size exceeds ``len(agents)`` (the group cannot pull it
        alone). ``ShareAtHeldBox``: the largest share of ``agents`` that can see one box held
        by one of them (0 when none holds a box) — how far the group has gathered at it."""
        agents = np.asarray(agents, dtype=np.int64)
        if name == "NeedsHelp":
            held = self.attached[agents]
            held = held[held >= 0]
            return float(bool(len(held)) and bool((self.box_size[held] > len(agents)).any()))
        if name == "ShareAtHeldBox":
            held = np.unique(self.attached[agents])
            held = held[held >= 0]
            return largest_share_near(self.position[agents], self.box_position[held],
                                      self.box_radius[held], self.config.sight)
        raise UnknownPrimitive("controller feature", name, self.CONTROLLER_FEATURES)

    # ---- behaviors ----------------------------------------------------------------------------

    def act(self, behavior: str, arguments: Arguments, agents: np.ndarray) -> None:
        agents = np.asarray(agents, dtype=np.int64)
        c = self.config
        if behavior == "Forward":
            self._forward[agents] = True
        elif behavior == "RotateLeft":
            self._turn[agents] = c.turn_rate
        elif behavior == "RotateRight":
            self._turn[agents] = -c.turn_rate
        elif behavior == "GrabBox":
            # Attach to the nearest box whose edge is within grab range; boxes are shared (any
            # number may hold one). An agent that already holds a box keeps it.
            if not len(self.box_size):
                return
            self._values.clear()  # `attached` changes now
            free = agents[self.attached[agents] < 0]
            self._geometry()
            reach = self._nearest_edge[free] <= c.grab
            self.attached[free[reach]] = self._nearest[free[reach]]
        elif behavior in ("ReleaseBox", "ReleaseBoxAndFinish"):
            self.attached[agents] = -1
            self._values.clear()
        elif behavior == "Done":
            pass
        else:
            raise UnknownPrimitive("behavior", behavior, self.BEHAVIORS)

    # ---- time step ----------------------------------------------------------------------------

    def pulling(self) -> np.ndarray:
        """How many attached agents pull each box this tick (those performing Forward)."""
        holders = self.attached[self._forward & (self.attached >= 0)]
        return np.bincount(holders, minlength=len(self.box_size))

    def advance(self) -> None:
        c = self.config
        self.heading = wrap_angle(self.heading + self._turn)
        free = self._forward & (self.attached < 0)
        step = c.speed * np.column_stack((np.cos(self.heading[free]), np.sin(self.heading[free])))
        self.position[free] = np.clip(self.position[free] + step, 0.0, c.arena)

        if len(self.box_size):
            due = self.arrived.copy()  # arrived last tick: they wait at the deposit, then go
            moving = (self.pulling() >= self.box_size) & ~due
            to_deposit = self._lead_to_deposit(moving)
            distance = np.hypot(to_deposit[:, 0], to_deposit[:, 1])
            scale = np.where(moving & (distance > 0),
                             np.minimum(c.speed, distance) / np.maximum(distance, 1e-12), 0.0)
            self._write_box_velocities(to_deposit * scale[:, None] / c.dt)
            self.space.step(c.dt)
            new = self._read_box_positions()
            shift = new - self.box_position
            self.box_position = new.copy()
            held = self.attached >= 0
            self.position[held] = np.clip(self.position[held] + shift[self.attached[held]],
                                          0.0, c.arena)
            self._collect(due)

        self.history.append(self.collected)
        self._forward[:] = False
        self._turn[:] = 0.0
        self._draw = self.rng.random(c.agents)
        self.tick += 1

    def _lead_to_deposit(self, moving: np.ndarray) -> np.ndarray:
        """Per box, the vector from its lead puller (the holder nearest the deposit) to the
        deposit; zero for boxes not ``moving``. A moving box follows it, so its lead walks
        straight home and reaches the deposit whatever side of the box it holds."""
        to_deposit = np.zeros((len(self.box_size), 2))
        held = np.flatnonzero(self.attached >= 0)
        if not moving.any() or not len(held):
            return to_deposit
        offsets = self.deposit - self.position[held]
        distance = np.hypot(offsets[:, 0], offsets[:, 1])
        boxes = self.attached[held]
        # Holders sorted by box, then distance (agent index breaks ties): the first of each box
        # is its lead. np.lexsort is stable, so the order is the same on every run.
        order = np.lexsort((held, distance, boxes))
        first = np.ones(len(order), dtype=bool)
        first[1:] = boxes[order][1:] != boxes[order][:-1]
        lead = order[first]
        to_deposit[boxes[lead]] = offsets[lead]
        to_deposit[~moving] = 0.0
        return to_deposit

    def _collect(self, due: np.ndarray) -> None:
        """Boxes ``due`` (they arrived on the last tick) are collected: whoever still holds
        them lets go and a new box replaces each. Then the boxes that arrive now (a holder
        within ``deposit_radius`` of the deposit) are marked, to be collected next tick."""
        c = self.config
        for box in np.flatnonzero(due):  # a few per run: body by body is fine here
            self.attached[self.attached == box] = -1
            self.collected += 1
            others = np.flatnonzero(np.arange(len(self.box_size)) != box)
            self.box_position[box] = self._free_place(int(box), placed=others)
            body = self.bodies[box]
            body.position = tuple(self.box_position[box])
            body.velocity = (0.0, 0.0)
            self.space.reindex_shapes_for_body(body)
        self.arrived[:] = False
        held = np.flatnonzero(self.attached >= 0)
        if len(held):
            near = np.linalg.norm(self.position[held] - self.deposit, axis=1) <= c.deposit_radius
            self.arrived[self.attached[held[near]]] = True
        self._cache_tick = -1

    # ---- set-ups for tests, demos and notebooks -----------------------------------------------

    def place_agents(self, agents, positions, headings=None) -> None:
        """Put ``agents`` at ``positions`` (clipped to the arena), optionally with ``headings``."""
        agents = np.asarray(agents, dtype=np.int64)
        self.position[agents] = np.clip(np.asarray(positions, dtype=float), 0.0,
                                        self.config.arena)
        if headings is not None:
            self.heading[agents] = headings
        self._cache_tick = -1

    def place_box(self, box: int, position) -> None:
        """Move ``box`` (at rest) to ``position``; no overlap check."""
        self.box_position[box] = position
        body = self.bodies[box]
        body.position = tuple(float(v) for v in position)
        body.velocity = (0.0, 0.0)
        self.space.reindex_shapes_for_body(body)
        self._cache_tick = -1

    # ---- metrics ------------------------------------------------------------------------------

    def collected_over_time(self) -> np.ndarray:
        """Boxes collected by the end of each tick so far (the paper's Figures 5-7 metric)."""
        return np.array(self.history, dtype=np.int64)

    def state_digest(self) -> str:
        """A hash of the world's state arrays, for reproducibility checks."""
        import hashlib

        h = hashlib.sha256()
        for array in (self.position, self.heading, self.attached, self.box_position):
            h.update(np.ascontiguousarray(array).tobytes())
        h.update(str(self.collected).encode())
        return h.hexdigest()
