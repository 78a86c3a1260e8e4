"""What the demonstrator panel draws of a world, as plain data: a :class:`Scene`.

A scene is the world at one tick in world coordinates — walls, discs (boxes, the deposit, the
home base, the intruder, the boss), agents with their headings, each agent's label (the state
it is in) and whether it is the one being trained (or in the demonstrated controller's group).
:func:`scene_of` reads it off any of the package's worlds (the tiny world, the pymunk foraging
world, the patrol world) from their numpy arrays, changing nothing. The canvas
(:mod:`hitab_dsl.notebook.canvas`) only turns a scene into drawing commands, so what the panel
shows can be tested without a browser.

Colours are assigned to labels in the order they first appear (:class:`Palette`), so a state
keeps its colour for the whole life of a panel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

#: Matplotlib's tab10 colours, the same the world figures use, as hex strings.
TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
         "#7f7f7f", "#bcbd22", "#17becf")
WALL = "#000000"
BOX = "#8c8c8c"
DEPOSIT = "#d62728"
MARK = "#ffbf00"  # the ring around the agent (or group) being trained


class Palette:
    """Label -> colour, assigned in the order labels are first asked for (then reused)."""

    def __init__(self, labels: Sequence[str] = ()) -> None:
        self.colors: dict[str, str] = {}
        for label in labels:
            self.color(label)

    def color(self, label: str) -> str:
        if label not in self.colors:
            self.colors[label] = TAB10[len(self.colors) % len(TAB10)]
        return self.colors[label]


@dataclass(frozen=True)
class Disc:
    x: float
    y: float
    radius: float
    fill: str | None  # None: outline only
    edge: str | None = None
    kind: str = ""  # "box", "deposit", "home", "intruder", "boss", "sight"


@dataclass(frozen=True)
class Rect:
    x0: float
    y0: float
    x1: float
    y1: float
    fill: str | None
    edge: str | None = None
    kind: str = ""  # "arena", "obstacle"


@dataclass(frozen=True)
class Agents:
    """Every agent: position, heading, label and colour; ``marked`` the trained ones."""

    position: np.ndarray  # (n, 2)
    heading: np.ndarray  # (n,)
    labels: tuple[str, ...]
    colors: tuple[str, ...]
    marked: np.ndarray  # (n,) bool
    size: float  # triangle length or disc radius, in world units
    shape: str = "triangle"  # or "disc" (the patrol robots)


@dataclass(frozen=True)
class Scene:
    width: float
    height: float
    title: str
    rects: tuple[Rect, ...] = ()
    discs: tuple[Disc, ...] = ()
    agents: Agents | None = None
    legend: dict[str, str] = field(default_factory=dict)  # label -> colour, labels shown now


def scene_of(world: Any, labels: Sequence[str], marked: Sequence[int], palette: Palette, *,
             sight: bool = True) -> Scene:
    """The scene of ``world`` now. ``labels`` names each agent's state (one per agent),
    ``marked`` the agents to ring; ``sight`` draws the sight circle of a single marked agent
    in the foraging worlds (what it can see)."""
    from hitab_dsl.worlds.forage import ForageWorld
    from hitab_dsl.worlds.patrol import PatrolWorld
    from hitab_dsl.worlds.tiny import TinyWorld

    if len(labels) != world.agent_count:
        raise ValueError(f"The 'labels' parameter of scene_of must name one state per agent "
                         f"({world.agent_count}). Got {len(labels)} instead.")
    mask = np.zeros(world.agent_count, dtype=bool)
    mask[list(marked)] = True
    if isinstance(world, TinyWorld):
        return _tiny(world, labels, mask, palette, sight)
    if isinstance(world, ForageWorld):
        return _forage(world, labels, mask, palette, sight)
    if isinstance(world, PatrolWorld):
        return _patrol(world, labels, mask, palette)
    raise TypeError(f"the panel cannot draw a {type(world).__name__}: it draws TinyWorld, "
                    "ForageWorld and PatrolWorld")


def _agents(position: np.ndarray, heading: np.ndarray, labels: Sequence[str], mask: np.ndarray,
            palette: Palette, size: float, shape: str = "triangle") -> tuple[Agents, dict]:
    colors = tuple(palette.color(label) for label in labels)
    legend = {label: palette.color(label) for label in dict.fromkeys(labels)}
    return Agents(np.array(position, dtype=float), np.array(heading, dtype=float),
                  tuple(labels), colors, mask.copy(), size, shape), legend


def _sight(position: np.ndarray, mask: np.ndarray, radius: float) -> tuple[Disc, ...]:
    if mask.sum() != 1:
        return ()
    x, y = position[int(np.flatnonzero(mask)[0])]
    return (Disc(float(x), float(y), radius, None, "#ff7f0e", "sight"),)


def _tiny(world: Any, labels: Sequence[str], mask: np.ndarray, palette: Palette,
          sight: bool) -> Scene:
    c = world.config
    discs = [Disc(float(x), float(y), c.deposit_radius, None, DEPOSIT, "deposit")
             for x, y in world.points.values()]
    box_radius = max(0.4, 0.012 * c.size)
    discs += [Disc(float(x), float(y), box_radius, BOX, "#000000", "box") for x, y in world.boxes]
    if sight:
        discs += _sight(world.position, mask, c.sight)
    agents, legend = _agents(world.position, world.heading, labels, mask, palette,
                             0.04 * c.size)
    return Scene(c.size, c.size, f"tick {world.tick}, {world.collected} collected",
                 (Rect(0.0, 0.0, c.size, c.size, None, WALL, "arena"),), tuple(discs), agents,
                 legend)


def _forage(world: Any, labels: Sequence[str], mask: np.ndarray, palette: Palette,
            sight: bool) -> Scene:
    c = world.config
    arena = float(c.arena)
    x, y = (float(v) for v in world.deposit)
    discs = [Disc(x, y, float(c.deposit_radius), None, DEPOSIT, "deposit")]
    discs += [Disc(float(bx), float(by), float(r), BOX, "#000000", "box")
              for (bx, by), r in zip(world.box_position, world.box_radius)]
    if sight:
        discs += _sight(world.position, mask, float(c.sight))
    agents, legend = _agents(world.position, world.heading, labels, mask, palette,
                             max(0.02 * arena, 1.5))
    return Scene(arena, arena, f"{c.name}: tick {world.tick}, {world.collected} collected",
                 (Rect(0.0, 0.0, arena, arena, None, WALL, "arena"),), tuple(discs), agents,
                 legend)


def _patrol(world: Any, labels: Sequence[str], mask: np.ndarray, palette: Palette) -> Scene:
    c = world.config
    rects = [Rect(0.0, 0.0, c.width, c.height, None, WALL, "arena")]
    rects += [Rect(*box.bounds(), "#8c8c8c", "#000000", "obstacle") for box in c.obstacles]
    discs = [Disc(float(c.home[0]), float(c.home[1]), c.home_radius, "#ffd700", "#000000",
                  "home")]
    if world.intruder_present:
        discs.append(Disc(*(float(v) for v in world.intruder_position), c.intruder.radius,
                          "#2ca02c", "#000000", "intruder"))
    if world.boss_present and c.boss is not None:
        discs.append(Disc(*(float(v) for v in world.boss_position), c.boss.radius, "#d62728",
                          "#000000", "boss"))
    agents, legend = _agents(world.position, world.heading, labels, mask, palette,
                             c.robot_radius, shape="disc")
    return Scene(c.width, c.height, f"{c.name}: tick {world.tick} ({world.tick * c.dt:.1f} s), "
                 f"{world.captured} captured", tuple(rects), tuple(discs), agents, legend)


def triangle(x: float, y: float, heading: float, length: float) -> np.ndarray:
    """A narrow triangle with its tip 2/3 of ``length`` ahead of (x, y) along ``heading``."""
    points = np.array([(2 * length / 3, 0.0), (-length / 3, length / 3),
                       (-length / 3, -length / 3)])
    c, s = math.cos(heading), math.sin(heading)
    return points @ np.array([[c, s], [-s, c]]) + (x, y)


__all__ = ["Agents", "Disc", "Palette", "Rect", "Scene", "TAB10", "scene_of", "triangle"]
