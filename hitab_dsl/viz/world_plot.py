"""Pictures and animations of the foraging world (:class:`hitab_dsl.worlds.forage.ForageWorld`)
and of the patrol world (:class:`hitab_dsl.worlds.patrol.PatrolWorld`: :func:`draw_patrol`,
:func:`snapshot_patrol`, :func:`animate_patrol`, at the end of this module).

Drawn with our own matplotlib code (pymunk 7 deprecated ``pymunk.matplotlib_util``), from the
world's numpy arrays only; nothing here changes the world. A leaf of the package: nothing
imports it.

- :func:`draw_forage` draws one state — the walled arena, the deposit (an X and its radius),
  the boxes as circles of the world's radii coloured by size, the agents as small triangles
  pointing along their headings and coloured by their current top-level state, optionally each
  agent's sight (a line to its nearest visible box, else its sight circle).
- :func:`snapshot` copies the arrays of one tick into a :class:`Frame`; record frames during a
  run and hand them to :func:`animate_forage` (a GIF or an MP4, written atomically) or
  :func:`to_html` (an HTML/JavaScript player for notebooks).

No backend is chosen here: figures are made with :class:`matplotlib.figure.Figure` directly
(not pyplot), which draws and saves without any display and leaves a notebook's backend alone.

Every artist carries a ``gid`` so that tests and callers can find them: ``"arena"``,
``"deposit"``, ``"box"`` (one circle per box), ``"agent"`` (one triangle per agent), ``"ray"``
(a line to a visible box) and ``"sight"`` (a sight circle).
"""

from __future__ import annotations

import math
import shutil
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from hitab_dsl.atomic import replacing

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from hitab_dsl.runtime.interpreter import StepRecord
    from hitab_dsl.worlds.config import ForageConfig
    from hitab_dsl.worlds.config import PatrolConfig
    from hitab_dsl.worlds.forage import ForageWorld
    from hitab_dsl.worlds.patrol import PatrolWorld

__all__ = [
    "ANIMATION_FORMATS", "FFMPEG_HINT", "FFmpegMissing", "Frame", "PatrolFrame",
    "animate_forage", "animate_patrol", "draw_forage", "draw_patrol", "snapshot",
    "snapshot_patrol", "state_palette", "to_html", "top_hfas", "top_states",
]

ANIMATION_FORMATS = (".gif", ".mp4")
FFMPEG_HINT = ("writing .mp4 needs the ffmpeg program, which was not found: install it "
               "(`apt-get install ffmpeg`) or write a .gif instead")
#: Colour of agents when no states are given.
AGENT_COLOR = "#1f77b4"
#: Box colours by size rank (smallest first): greys, as the paper's "large grey circles".
BOX_COLORS = ("#9e9e9e", "#6d6d6d", "#3f3f3f", "#bdbdbd", "#262626")
#: Agent triangle length as a share of the arena side.
AGENT_SCALE = 0.015


class FFmpegMissing(RuntimeError):
    """An .mp4 was asked for and the ffmpeg program is not installed."""


@dataclass(frozen=True)
class Frame:
    """The world's arrays at one tick (copies), and the agents' top-level states if known.

    Has the attributes :func:`draw_forage` reads from a :class:`ForageWorld`, so either can be
    drawn.
    """

    tick: int
    collected: int
    position: np.ndarray  # (n, 2)
    heading: np.ndarray  # (n,)
    attached: np.ndarray  # (n,) box index or -1
    box_position: np.ndarray  # (b, 2)
    box_radius: np.ndarray  # (b,)
    box_size: np.ndarray  # (b,)
    deposit: np.ndarray  # (2,)
    config: "ForageConfig"
    states: tuple[str, ...] | None = None


def top_states(record: "StepRecord") -> list[str]:
    """Each agent's top-level state in a step record (``"?"`` for an empty stack)."""
    return [agent.states[0] if agent.states else "?" for agent in record.agents]


def snapshot(world: "ForageWorld", states: Sequence[str] | None = None) -> Frame:
    """Copy the world's arrays now (and the agents' top-level states) into a :class:`Frame`."""
    if states is not None and len(states) != world.agent_count:
        raise ValueError(f"The 'states' parameter of snapshot must name one state per agent "
                         f"({world.agent_count}). Got {len(states)} instead.")
    return Frame(
        tick=int(world.tick), collected=int(world.collected),
        position=np.array(world.position, dtype=float), heading=np.array(world.heading,
                                                                         dtype=float),
        attached=np.array(world.attached), box_position=np.array(world.box_position,
                                                                 dtype=float),
        box_radius=np.array(world.box_radius, dtype=float),
        box_size=np.array(world.box_size), deposit=np.array(world.deposit, dtype=float),
        config=world.config, states=None if states is None else tuple(str(s) for s in states))


def state_palette(states: Sequence[str]) -> dict[str, Any]:
    """Colours for state names: each name has its own colour of the 20 of ``tab20``, chosen
    from the name alone (its CRC-32), so a state looks the same in every figure whatever the
    other states are. Two names of one figure that would share a colour: the later by name
    takes the next free one."""
    from matplotlib import colormaps

    cmap = colormaps["tab20"]
    taken: set[int] = set()
    out: dict[str, Any] = {}
    for name in sorted(set(states)):
        index = zlib.crc32(name.encode("utf-8")) % cmap.N
        while index in taken and len(taken) < cmap.N:
            index = (index + 1) % cmap.N
        taken.add(index)
        out[name] = cmap(index)
    return out


def _name_it(ax: "Axes", name: str, centre: Any, radius: float) -> None:
    """A small label just above a marker of the patrol world (the boss, the home base...)."""
    ax.annotate(name, (float(centre[0]), float(centre[1]) + radius), xytext=(0, 2),
                textcoords="offset points", ha="center", va="bottom", fontsize=7,
                color="black", gid=f"label:{name}")


def _new_axes() -> "Axes":
    from matplotlib.figure import Figure

    figure = Figure(figsize=(6, 6), layout="constrained")
    return figure.add_subplot()


def _agent_triangle(x: float, y: float, heading: float, length: float) -> np.ndarray:
    """A narrow triangle with its tip ``length`` * 2/3 ahead of (x, y) along ``heading``."""
    tip = (2 * length / 3, 0.0)
    back = (-length / 3, length / 3)
    points = np.array([tip, back, (-length / 3, -length / 3)])
    c, s = math.cos(heading), math.sin(heading)
    rotation = np.array([[c, -s], [s, c]])
    return points @ rotation.T + (x, y)


def draw_forage(world: "ForageWorld | Frame", ax: "Axes | None" = None, *,
                states: Sequence[str] | None = None, rays: bool = False,
                palette: Mapping[str, Any] | None = None, title: bool = True) -> "Figure":
    """Draw the foraging world's current state; returns the figure.

    ``world`` is a :class:`ForageWorld` or a :class:`Frame`. ``states`` names each agent's
    top-level state (e.g. :func:`top_states` of the last step record; a frame's own states are
    used when not given): agents are coloured by state and the legend maps colours to states.
    ``palette`` fixes the colours (animations pass one palette for every frame); by default
    :func:`state_palette`. ``rays=True`` draws, per agent, a line to its nearest visible box
    or, when none is in sight, its sight circle. ``ax`` is drawn into (cleared first by
    nobody: pass a fresh or cleared axes); without it a new figure is made (no pyplot).
    """
    from matplotlib.legend import Legend
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Polygon, Rectangle

    if ax is None:
        ax = _new_axes()
    config = world.config
    arena = float(config.arena)
    n = len(world.position)
    if states is None:
        states = getattr(world, "states", None)
    if states is not None and len(states) != n:
        raise ValueError(f"The 'states' parameter of draw_forage must name one state per agent "
                         f"({n}). Got {len(states)} instead.")

    ax.add_patch(Rectangle((0.0, 0.0), arena, arena, fill=False, edgecolor="black",
                           linewidth=2.0, gid="arena"))
    deposit = np.asarray(world.deposit, dtype=float)
    ax.add_patch(Circle(tuple(deposit), float(config.deposit_radius), fill=False,
                        edgecolor="tab:red", linestyle="--", linewidth=1.0, gid="deposit"))
    ax.plot([deposit[0]], [deposit[1]], marker="x", color="tab:red", markersize=9,
            markeredgewidth=2, linestyle="none", gid="deposit")

    sizes = sorted({int(s) for s in world.box_size})
    box_color = {size: BOX_COLORS[i % len(BOX_COLORS)] for i, size in enumerate(sizes)}
    for (x, y), radius, size in zip(world.box_position, world.box_radius, world.box_size):
        ax.add_patch(Circle((float(x), float(y)), float(radius), facecolor=box_color[int(size)],
                            edgecolor="black", linewidth=0.5, alpha=0.9, gid="box"))

    if rays and n:
        _draw_rays(ax, world, Line2D, Circle)

    colors: dict[str, Any] = {}
    if states is not None:
        colors = dict(palette) if palette is not None else state_palette(states)
        missing = sorted(set(states) - set(colors))
        if missing:
            colors.update({s: c for s, c in state_palette(missing).items()})
    length = AGENT_SCALE * arena
    for agent in range(n):
        x, y = world.position[agent]
        color = colors[states[agent]] if states is not None else AGENT_COLOR
        held = world.attached[agent] >= 0
        ax.add_patch(Polygon(_agent_triangle(float(x), float(y), float(world.heading[agent]),
                                             length), closed=True, facecolor=color,
                             edgecolor="black" if held else color, linewidth=0.8 if held else 0.3,
                             gid="agent"))

    ax.set_xlim(-0.02 * arena, 1.02 * arena)
    ax.set_ylim(-0.02 * arena, 1.02 * arena)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(f"{config.name}: tick {int(world.tick)}, {int(world.collected)} collected",
                     fontsize=10)

    # Two legends: the boxes' sizes (added as an extra artist) and the agents' states (the
    # axes' own legend, so ``ax.get_legend()`` lists exactly the distinct states).
    if sizes:
        box_handles = [Circle((0, 0), 1, facecolor=box_color[s], edgecolor="black")
                       for s in sizes]
        ax.add_artist(Legend(ax, box_handles, [f"box, size {s}" for s in sizes],
                             loc="lower left", fontsize=7, framealpha=0.8))
    if states is not None:
        shown = sorted(set(states))
        handles = [Line2D([], [], marker="^", linestyle="none", markersize=7,
                          markerfacecolor=colors[s], markeredgecolor=colors[s]) for s in shown]
        ax.legend(handles, shown, title="state", loc="upper right", fontsize=7,
                  title_fontsize=7, framealpha=0.8)
    return ax.figure


def _draw_rays(ax: "Axes", world: "ForageWorld | Frame", Line2D: Any, Circle: Any) -> None:
    sight = float(world.config.sight)
    position = np.asarray(world.position, dtype=float)
    if len(world.box_size):
        delta = position[:, None, :] - np.asarray(world.box_position)[None, :, :]
        edge = np.hypot(delta[..., 0], delta[..., 1]) - np.asarray(world.box_radius)[None, :]
        nearest = np.argmin(edge, axis=1)
        visible = edge[np.arange(len(position)), nearest] <= sight
    else:
        nearest = np.zeros(len(position), dtype=np.int64)
        visible = np.zeros(len(position), dtype=bool)
    for agent, (x, y) in enumerate(position):
        if visible[agent]:
            bx, by = world.box_position[nearest[agent]]
            ax.add_line(Line2D([x, bx], [y, by], color="tab:orange", linewidth=0.6, alpha=0.8,
                               gid="ray"))
        else:
            ax.add_patch(Circle((float(x), float(y)), sight, fill=False, edgecolor="tab:orange",
                                linewidth=0.3, alpha=0.35, gid="sight"))


# ---- animations --------------------------------------------------------------------------------


def _animation(frames: Sequence[Frame], fps: int, rays: bool, dpi: float | None = None):
    from matplotlib.animation import FuncAnimation

    if not frames:
        raise ValueError("The 'frames' parameter must hold at least one Frame. Got none.")
    if fps <= 0:
        raise ValueError(f"The 'fps' parameter must be a positive integer. Got {fps!r} instead.")
    ax = _new_axes()
    if dpi is not None:
        ax.figure.set_dpi(dpi)
    every_state = [s for frame in frames if frame.states is not None for s in frame.states]
    palette = state_palette(every_state) if every_state else None

    def draw(index: int):
        ax.clear()
        if isinstance(frames[index], PatrolFrame):
            draw_patrol(frames[index], ax, palette=palette, sonar=rays, camera=rays)
        else:
            draw_forage(frames[index], ax, rays=rays, palette=palette)
        return []

    draw(0)
    return FuncAnimation(ax.figure, draw, frames=len(frames), interval=1000 / fps, blit=False,
                         repeat=False)


def animate_forage(frames: Sequence["Frame | PatrolFrame"], path: str | Path, fps: int = 20, *,
                   rays: bool = False, dpi: float = 80,
                   progress: Callable[[int, int], None] | None = None) -> Path:
    """Write ``frames`` as an animation; the suffix of ``path`` picks GIF or MP4. Patrol
    frames (:class:`PatrolFrame`) are drawn by :func:`draw_patrol`, ``rays`` then showing the
    sonar rays and camera fields of view. ``progress(frame, total)`` is called as each frame
    is encoded (drawing and encoding take most of a long run's ``--render``).

    ``.gif`` uses Pillow (always available); ``.mp4`` needs the ffmpeg program
    (:class:`FFmpegMissing` otherwise, checked before any drawing). The file is written to a
    temporary file in the same folder and moved into place with ``os.replace``: a failure
    leaves any earlier file untouched. Returns the path written.
    """
    from matplotlib import rcParams
    from matplotlib.animation import FFMpegWriter, PillowWriter

    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in ANIMATION_FORMATS:
        raise ValueError(f"The 'path' parameter of animate_forage must end in "
                         f"{' or '.join(ANIMATION_FORMATS)}. Got {str(path)!r} instead.")
    if suffix == ".mp4" and shutil.which(str(rcParams["animation.ffmpeg_path"])) is None:
        raise FFmpegMissing(FFMPEG_HINT)
    animation = _animation(frames, fps, rays, dpi)
    writer = PillowWriter(fps=fps) if suffix == ".gif" else FFMpegWriter(fps=fps)
    # The writers pick the format from the name: the temporary file keeps the suffix.
    with replacing(target, suffix=suffix) as tmp:
        animation.save(str(tmp), writer=writer, dpi=dpi, progress_callback=progress)
    return target


def to_html(frames: Sequence["Frame | PatrolFrame"], fps: int = 20, *, rays: bool = False,
            dpi: float = 72) -> str:
    """The animation as self-contained HTML/JavaScript (``Animation.to_jshtml``), for
    notebooks: ``IPython.display.HTML(to_html(frames))``."""
    return _animation(frames, fps, rays, dpi).to_jshtml(fps=fps)


# ---- the patrol world ----------------------------------------------------------------------------

#: Marker colours of the patrol world's targets (the paper's coloured paper).
PATROL_COLORS = {"Intruder": "tab:green", "Boss": "tab:red", "HomeBase": "gold",
                 "obstacle": "#8c8c8c"}


@dataclass(frozen=True)
class PatrolFrame:
    """The patrol world at one tick (copies), and the robots' states if known."""

    tick: int
    captured: int
    position: np.ndarray  # (n, 2)
    heading: np.ndarray  # (n,)
    intruder: np.ndarray | None  # (2,) or None when no intruder is in the room
    boss: np.ndarray | None
    sonar_start: np.ndarray  # (n, k, 2)
    sonar_direction: np.ndarray  # (n, k, 2)
    sonar_reading: np.ndarray  # (n, k)
    config: "PatrolConfig"
    states: tuple[str, ...] | None = None


def top_hfas(record: "StepRecord") -> list[str]:
    """Each agent's top-level HFA in a step record: under a controller, what it was directed
    to run (``Disperse``, ``Attack``, ``RunAway``)."""
    return [agent.levels[0].hfa if agent.levels else "?" for agent in record.agents]


def snapshot_patrol(world: "PatrolWorld", states: Sequence[str] | None = None) -> PatrolFrame:
    """Copy the patrol world's state now (and the robots' states) into a :class:`PatrolFrame`."""
    if states is not None and len(states) != world.agent_count:
        raise ValueError(f"The 'states' parameter of snapshot_patrol must name one state per "
                         f"robot ({world.agent_count}). Got {len(states)} instead.")
    start, direction, reading = world.sonar_rays()
    return PatrolFrame(
        tick=int(world.tick), captured=int(world.captured),
        position=np.array(world.position, dtype=float),
        heading=np.array(world.heading, dtype=float),
        intruder=np.array(world.intruder_position) if world.intruder_present else None,
        boss=np.array(world.boss_position) if world.boss_present else None,
        sonar_start=start.copy(), sonar_direction=direction.copy(),
        sonar_reading=reading.copy(), config=world.config,
        states=None if states is None else tuple(str(s) for s in states))


def draw_patrol(world: "PatrolWorld | PatrolFrame", ax: "Axes | None" = None, *,
                states: Sequence[str] | None = None, sonar: bool = False, camera: bool = False,
                palette: Mapping[str, Any] | None = None, title: bool = True) -> "Figure":
    """Draw the patrol world's current state; returns the figure.

    The walled room, the obstacles (grey), the home base (gold), the intruder (green) and the
    boss (red) when they are in the room, and the robots as discs with a heading tick,
    coloured by ``states`` (one name per robot; the legend lists the distinct ones; colours by
    :func:`state_palette` unless ``palette`` is given). ``sonar=True`` draws every sonar ray
    as far as it reads; ``camera=True`` each camera's field of view out to its range. Artists
    carry the gids ``arena``, ``obstacle``, ``home``, ``intruder``, ``boss``, ``robot``,
    ``sonar``, ``camera``.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Rectangle, Wedge

    frame = world if isinstance(world, PatrolFrame) else snapshot_patrol(world)
    if ax is None:
        ax = _new_axes()
    c = frame.config
    n = len(frame.position)
    if states is None:
        states = frame.states
    if states is not None and len(states) != n:
        raise ValueError(f"The 'states' parameter of draw_patrol must name one state per robot "
                         f"({n}). Got {len(states)} instead.")
    ax.add_patch(Rectangle((0.0, 0.0), c.width, c.height, fill=False, edgecolor="black",
                           linewidth=2.0, gid="arena"))
    for box in c.obstacles:
        x0, y0, x1, y1 = box.bounds()
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=PATROL_COLORS["obstacle"],
                               edgecolor="black", linewidth=0.5, gid="obstacle"))
    ax.add_patch(Circle(tuple(c.home), c.home_radius, facecolor=PATROL_COLORS["HomeBase"],
                        edgecolor="black", linewidth=0.8, gid="home"))
    _name_it(ax, "home base", c.home, c.home_radius)
    if frame.intruder is not None:
        ax.add_patch(Circle(tuple(frame.intruder), c.intruder.radius,
                            facecolor=PATROL_COLORS["Intruder"], edgecolor="black",
                            linewidth=0.8, gid="intruder"))
        _name_it(ax, "intruder", frame.intruder, c.intruder.radius)
    if frame.boss is not None and c.boss is not None:
        ax.add_patch(Circle(tuple(frame.boss), c.boss.radius, facecolor=PATROL_COLORS["Boss"],
                            edgecolor="black", linewidth=0.8, gid="boss"))
        _name_it(ax, "boss", frame.boss, c.boss.radius)
    if sonar and n:
        ends = frame.sonar_start + frame.sonar_direction * frame.sonar_reading[..., None]
        segments = np.stack((frame.sonar_start, ends), axis=2).reshape(-1, 2, 2)
        ax.add_collection(LineCollection(segments, colors="tab:orange", linewidths=0.5,
                                         alpha=0.6, gid="sonar"))
    if camera:
        half = c.camera_fov / 2
        for (x, y), heading in zip(frame.position, frame.heading):
            centre = (x + c.camera_offset * math.cos(heading),
                      y + c.camera_offset * math.sin(heading))
            degrees = math.degrees(heading)
            ax.add_patch(Wedge(centre, c.camera_range, degrees - half, degrees + half,
                               facecolor="tab:blue", alpha=0.06, edgecolor="tab:blue",
                               linewidth=0.3, gid="camera"))

    colors: dict[str, Any] = {}
    if states is not None:
        colors = dict(palette) if palette is not None else state_palette(states)
        missing = sorted(set(states) - set(colors))
        if missing:
            colors.update(state_palette(missing))
    for robot in range(n):
        x, y = frame.position[robot]
        color = colors[states[robot]] if states is not None else AGENT_COLOR
        ax.add_patch(Circle((float(x), float(y)), c.robot_radius, facecolor=color,
                            edgecolor="black", linewidth=0.8, gid="robot"))
        heading = float(frame.heading[robot])
        ax.plot([x, x + c.robot_radius * math.cos(heading)],
                [y, y + c.robot_radius * math.sin(heading)], color="black", linewidth=1.2,
                gid="robot")
        ax.annotate(str(robot), (float(x), float(y)), ha="center", va="center", fontsize=6,
                    color="white")

    ax.set_xlim(-0.02 * c.width, 1.02 * c.width)
    ax.set_ylim(-0.02 * c.height, 1.02 * c.height)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(f"{c.name}: tick {frame.tick} ({frame.tick * c.dt:.1f} s), "
                     f"{frame.captured} captured", fontsize=10)
    if states is not None:
        shown = sorted(set(states))
        handles = [Line2D([], [], marker="o", linestyle="none", markersize=7,
                          markerfacecolor=colors[s], markeredgecolor="black") for s in shown]
        ax.legend(handles, shown, title="state", loc="upper right", fontsize=7,
                  title_fontsize=7, framealpha=0.8)
    return ax.figure


def animate_patrol(frames: Sequence[PatrolFrame], path: str | Path, fps: int = 20, *,
                   rays: bool = False, dpi: float = 80) -> Path:
    """Write patrol ``frames`` as a GIF or MP4 (as :func:`animate_forage`; ``rays`` draws the
    sonar rays and camera fields of view)."""
    return animate_forage(frames, path, fps, rays=rays, dpi=dpi)
