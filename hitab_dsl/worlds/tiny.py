"""A tiny kinematic world for tests, docs and training demos: point robots on an open plane.

It implements the forage library's primitives without physics: an agent has a position and a
heading; ``Forward`` moves it ``speed`` units per tick along its heading, ``RotateLeft`` and
``RotateRight`` turn it ``turn`` radians per tick. Targets are fixed named points (``Deposit``)
plus ``NearestVisibleBox``, the nearest box point within ``sight`` units. A grabbed box simply
travels with the agent that holds it, and is delivered (and put back at a fresh random point)
when released within ``deposit_radius`` of the deposit.

All state lives in numpy arrays over agents; features are computed for a whole group of agents
at once, behaviors applied to a set of agents, both by name (the world protocol of
:mod:`hitab_dsl.runtime.protocol`). Everything random comes from one seeded generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hitab_dsl.worlds.geometry import largest_share_near, relative_bearing, wrap_angle
from hitab_dsl.worlds.registry import FORAGE
from hitab_dsl.runtime.protocol import Arguments, UnknownPrimitive


@dataclass
class TinyConfig:
    agents: int = 1
    size: float = 50.0  # the plane is [0, size] x [0, size]; agents do not leave it
    speed: float = 0.5
    turn: float = 0.2
    sight: float = 10.0
    grab: float = 5.0
    deposit_radius: float = 3.0
    boxes: int = 3
    seed: int = 0
    keep_out: float = 0.0  # boxes are put down at least this far from the deposit (as in the
    # pymunk world, where nobody can grab a box standing in the deposit); 0: anywhere


class TinyWorld:
    name = "forage"

    # What it implements, as published for `hitab validate` (worlds/registry.py).
    FEATURES = tuple(FORAGE.features)
    BEHAVIORS = tuple(FORAGE.behaviors)

    def __init__(self, config: TinyConfig | None = None, *,
                 points: dict[str, tuple[float, float]] | None = None):
        self.config = config or TinyConfig()
        c = self.config
        self.rng = np.random.default_rng(np.random.SeedSequence(c.seed))
        self.position = self.rng.uniform(0, c.size, size=(c.agents, 2))
        self.heading = self.rng.uniform(-math.pi, math.pi, size=c.agents)
        self.points = {"Deposit": (c.size / 2, c.size / 2), **(points or {})}
        self.boxes = np.array([self._free_point() for _ in range(c.boxes)]).reshape(-1, 2)
        self.holder = np.full(c.boxes, -1, dtype=np.int64)  # agent holding each box, or -1
        self.collected = 0
        self._draw = self.rng.random(c.agents)
        self._moves = np.zeros(c.agents)
        self._turns = np.zeros(c.agents)
        self.tick = 0

    @property
    def agent_count(self) -> int:
        return self.config.agents

    # ---- targets ------------------------------------------------------------------------------

    def target_points(self, target: str, agents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(points, known): where ``target`` is for each agent, and whether it exists for it."""
        if target in self.points:
            point = np.array(self.points[target], dtype=float)
            return np.tile(point, (len(agents), 1)), np.ones(len(agents), dtype=bool)
        if target.startswith("agent:"):  # another agent, as controllers' derived targets name it
            other = int(target.split(":", 1)[1])
            return np.tile(self.position[other], (len(agents), 1)), np.ones(len(agents), dtype=bool)
        if target == "NearestVisibleBox":
            if len(self.boxes) == 0:
                return np.zeros((len(agents), 2)), np.zeros(len(agents), dtype=bool)
            d = np.linalg.norm(self.position[agents][:, None, :] - self.boxes[None, :, :], axis=2)
            nearest = np.argmin(d, axis=1)
            visible = d[np.arange(len(agents)), nearest] <= self.config.sight
            return self.boxes[nearest], visible
        raise UnknownPrimitive("target", target, [*self.points, "NearestVisibleBox"])

    def positions(self, agents: np.ndarray) -> np.ndarray:
        """Where ``agents`` are (rows of x, y): what controllers' ``closest(...)`` measures."""
        return self.position[agents].copy()

    # ---- features -----------------------------------------------------------------------------

    def feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> np.ndarray:
        if name == "DistanceTo":
            points, known = self.target_points(str(arguments[0]), agents)
            distance = np.linalg.norm(points - self.position[agents], axis=1)
            return np.where(known, distance, self.config.sight)  # unseen: at the edge of sight
        if name == "DirectionTo":
            points, known = self.target_points(str(arguments[0]), agents)
            bearing = relative_bearing(points, self.position[agents], self.heading[agents])
            return np.where(known, bearing, 0.0)
        if name == "ICanSeeABox":
            return self.target_points("NearestVisibleBox", agents)[1].astype(float)
        if name == "IAmAttachedToABox":
            return np.isin(agents, self.holder).astype(float)
        if name == "AttachedBoxSize":
            return np.isin(agents, self.holder).astype(float)  # every tiny box needs one agent
        if name == "HoldingTheBoxOf":  # a tiny box has one holder: only X itself holds X's
            target = str(arguments[0])
            if not target.startswith("agent:"):
                return np.zeros(len(agents))
            other = int(target.split(":", 1)[1])
            return ((agents == other) & np.isin(agents, self.holder)).astype(float)
        if name == "RandomDraw":
            return self._draw[agents].copy()
        raise UnknownPrimitive("feature", name, self.FEATURES)

    CONTROLLER_FEATURES = tuple(FORAGE.controller_features)

    def controller_feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> float:
        """The forage world's controller features (docs/worlds.md), for tiny boxes: each needs
        one agent, so nobody ever ``NeedsHelp``; ``ShareAtHeldBox`` is the largest share of
        ``agents`` within sight of one box one of them holds."""
        agents = np.asarray(agents, dtype=np.int64)
        if name == "NeedsHelp":
            return 0.0
        if name == "ShareAtHeldBox":
            held = np.flatnonzero(np.isin(self.holder, agents))
            return largest_share_near(self.position[agents], self.boxes[held], 0.0,
                                      self.config.sight)
        raise UnknownPrimitive("controller feature", name, self.CONTROLLER_FEATURES)

    # ---- behaviors ----------------------------------------------------------------------------

    def act(self, behavior: str, arguments: Arguments, agents: np.ndarray) -> None:
        c = self.config
        if behavior == "Forward":
            self._moves[agents] = c.speed
        elif behavior == "RotateLeft":
            self._turns[agents] = c.turn
        elif behavior == "RotateRight":
            self._turns[agents] = -c.turn
        elif behavior == "GrabBox":
            for agent in agents:
                d = np.linalg.norm(self.boxes - self.position[agent], axis=1)
                free = np.flatnonzero((self.holder == -1) & (d <= c.grab))
                if len(free):
                    self.holder[free[np.argmin(d[free])]] = agent
        elif behavior in ("ReleaseBox", "ReleaseBoxAndFinish"):
            for agent in agents:
                for box in np.flatnonzero(self.holder == agent):
                    self.holder[box] = -1
                    deposit = np.array(self.points["Deposit"])
                    if np.linalg.norm(self.boxes[box] - deposit) <= c.deposit_radius:
                        self.collected += 1
                        self.boxes[box] = self._free_point()
        elif behavior == "Done":
            pass
        else:
            raise UnknownPrimitive("behavior", behavior, self.BEHAVIORS)

    def take_box(self, box: int, point: tuple[float, float] | None = None) -> None:
        """Someone else takes box ``box``: whoever holds it lets go, and it is put down at
        ``point`` (default: a fresh random point from the world's generator). What a
        demonstrator does to show an agent losing its box: another agent carried it off, or it
        went out of sight. Counts as no delivery."""
        self.holder[box] = -1
        self.boxes[box] = (self._free_point() if point is None
                           else np.clip(np.asarray(point, dtype=float), 0.0, self.config.size))

    def _free_point(self) -> np.ndarray:
        """A random point of the plane at least ``keep_out`` from the deposit."""
        c = self.config
        deposit = np.array(self.points["Deposit"])
        while True:
            point = self.rng.uniform(0, c.size, size=2)
            if c.keep_out <= 0 or np.linalg.norm(point - deposit) >= c.keep_out:
                return point

    def advance(self) -> None:
        c = self.config
        self.heading = wrap_angle(self.heading + self._turns)
        step = self._moves[:, None] * np.column_stack((np.cos(self.heading), np.sin(self.heading)))
        self.position = np.clip(self.position + step, 0.0, c.size)
        held = self.holder >= 0
        self.boxes[held] = self.position[self.holder[held]]
        self._moves[:] = 0.0
        self._turns[:] = 0.0
        self._draw = self.rng.random(c.agents)
        self.tick += 1
