"""World configurations from TOML: the foraging world's experiments and the patrol world
(docs/worlds.md). The optional top-level key ``world`` says which (default ``forage``);
:func:`load_world_config` reads either.

A config file is data only, read with the standard library's ``tomllib``. Every key is checked:
an unknown key is an error with close-match suggestions, never ignored; numbers must be finite
and in range; the boxes must fit in the arena. Problems come back as
:class:`hitab_dsl.diagnostics.Diagnostic` values with codes ``C1xx`` (config errors) and, where
the key can be found in the text, its line; :func:`load_config` raises them together as one
:class:`hitab_dsl.diagnostics.HitabError`, never a bare traceback.

Codes: ``C100`` TOML syntax, ``C101`` unknown key, ``C102`` wrong type, ``C103`` bad ``dt``,
``C104`` a count that is not a positive integer, ``C105`` a length or rate out of range or not
finite, ``C106`` boxes, deposit, obstacles, home base, paths or spawn points that do not fit in
the arena (or overlap), ``C107`` bad seed, ``C108`` an unknown or mismatched ``world``,
``C109`` a ``[mechanics]`` choice that is not one of its values, or a setting for a choice not
made.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from hitab_dsl.diagnostics import Diagnostic, HitabError, Span, did_you_mean, shorten
from hitab_dsl.reading import InputTooLarge, UnreadableInput, read_capped

# Box radius in world units for a box needing ``size`` agents: BOX_RADIUS_SCALE * sqrt(size),
# unless the config gives ``box_radius_scale``. Area grows with the number of pullers:
# size 5 -> 2.24, size 25 -> 5.0, size 125 -> 11.18 units.
BOX_RADIUS_SCALE = 1.0
# Boxes together may cover at most this share of the arena (so that random placement works).
MAX_BOX_COVER = 0.25

#: The largest value each whole-number key accepts: a config asking for more is refused up
#: front (C104, naming the limit), not a memory blow-up or a numpy overflow later. The paper's
#: largest world has 625 agents and runs 100,000 steps; these leave room for far more.
LIMITS = {
    "agents": 100_000,
    "robots": 1_000,
    "size": 10_000,          # agents needed to pull one box
    "count": 100_000,        # boxes of one size
    "steps": 1_000_000_000,
    "runs": 100_000,
    "stay": 1_000_000_000,   # ticks the boss stays
}
MAX_BOXES = 100_000
"""All boxes of a forage world together."""
MAX_TICK = 1_000_000_000
"""The latest tick a config may name (the boss's entrance)."""
MAX_SEED = 2**63 - 1
"""Seeds are stored with results as 64-bit integers."""
MAX_NESTING = 32
"""Deepest nesting of ``[...]`` and ``{...}`` in a config (C100): configs need three or four
levels; without a limit, thousands would overflow the TOML reader's recursion."""


@dataclass(frozen=True)
class BoxKind:
    size: int = 5  # agents needed to pull a box of this kind
    count: int = 10  # how many such boxes are in the arena at any time


@dataclass(frozen=True)
class ExperimentConfig:
    steps: int = 100_000  # ticks per run (paper: 100,000)
    runs: int = 100  # independent runs per treatment (paper: 100)


@dataclass(frozen=True)
class Mechanics:
    """The forage world's mechanics that the paper leaves open and the authors' code settles
    otherwise (docs/fidelity.md): each default is this package's reading, each alternative the
    authors' code, named with its file and line there. The defaults are the world as it was
    before these options, bit for bit."""

    # "grows": radius box_radius_scale * sqrt(size) (ours, B2); "fixed": every box
    # box_diameter across (F/Box.java L32: diameter 5 whatever the requirement).
    box_geometry: str = "grows"
    box_diameter: float = 5.0
    # "edge": distances to a box's edge, directions to its centre (ours, B8); "corner": both to
    # one point, the corner (x - r, y - r) of the box's bounding square (F/Box.java L54-57).
    box_reference: str = "edge"
    # False: ICanSeeABox ignores boxes that have all their pullers (F/features/CanSeeBox.java
    # L41); NearestVisibleBox and GrabBox still find them, as the code's ClosestBox and Grab do.
    full_boxes_visible: bool = True
    # "arrival": a holder within the deposit radius, collected a tick later (ours, M4);
    # "release": when a holder lets go with the box within collect_radius of the deposit
    # (F/Box.java L68-109: 2 * HOME_RANGE = 10).
    collection: str = "arrival"
    collect_radius: float = 10.0
    # "uniform": agents start anywhere (the paper, §5.1); "deposit": at the deposit, random
    # headings (F/hardcoded/CodedAgent.java L38, the hand-coded agents).
    start: str = "uniform"
    # "clear": boxes placed and respawned clear of the deposit and of each other (ours, B7);
    # "anywhere": uniformly in the arena, overlaps and the deposit allowed (F/Box.java L43-52).
    placement: str = "clear"
    # "slide": an agent walking into a wall stays at it, sliding along (ours, W2); "turn": a
    # step that would leave the arena is taken facing the centre (behaviors/Forward.java L37-50).
    wall: str = "slide"
    # "straight": a box with at least size pullers goes home at agent speed along its lead
    # holder's line, holders carried with it (ours, M1); "nudge": holders of a box with all
    # its holders walk freely, and each draws the box 10% of the way to its own goal, its place
    # plus the box's offset at the grab, every step (agent/SimAgent.java L339-359).
    pulling: str = "straight"


#: Each choice's values, the first the default.
MECHANICS_CHOICES = {"box_geometry": ("grows", "fixed"), "box_reference": ("edge", "corner"),
                     "collection": ("arrival", "release"), "start": ("uniform", "deposit"),
                     "placement": ("clear", "anywhere"), "wall": ("slide", "turn"),
                     "pulling": ("straight", "nudge")}
#: A setting that only a choice's other value reads: (setting, choice, that value).
MECHANICS_SETTINGS = (("box_diameter", "box_geometry", "fixed"),
                      ("collect_radius", "collection", "release"))


@dataclass(frozen=True)
class ForageConfig:
    """The foraging world of paper section 5. Lengths in world units, times in ticks."""

    name: str = "forage"
    arena: float = 200.0  # the arena is [0, arena] x [0, arena], walled
    agents: int = 50
    speed: float = 0.1  # units per tick, Forward and box pulling alike
    turn_rate: float = 0.1  # radians per tick, RotateLeft / RotateRight
    dt: float = 1.0  # physics time step per tick (pymunk); velocities are speed / dt
    sight: float = 10.0  # a box is seen when its edge is within this distance
    grab: float = 5.0  # and can be grabbed when its edge is within this distance
    deposit: tuple[float, float] | None = None  # None: the centre of the arena
    deposit_radius: float = 3.0  # matches the library's release distance (ReturnWithBox)
    box_radius_scale: float = BOX_RADIUS_SCALE
    boxes: tuple[BoxKind, ...] = (BoxKind(5, 10),)
    seed: int = 0
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    mechanics: Mechanics = field(default_factory=Mechanics)

    @property
    def deposit_point(self) -> tuple[float, float]:
        if self.deposit is None:
            return (self.arena / 2, self.arena / 2)
        return self.deposit

    def box_radius(self, size: int) -> float:
        if self.mechanics.box_geometry == "fixed":
            return self.mechanics.box_diameter / 2
        return self.box_radius_scale * math.sqrt(size)


_TOP_KEYS = ("world", "name", "arena", "agents", "speed", "turn_rate", "dt", "sight", "grab",
             "box_radius_scale", "seed", "deposit", "boxes", "experiment", "mechanics",
             "preset")

#: Named readings of the foraging world (docs/fidelity.md, "Presets"): each the world keys it
#: sets, every one backed by a row of the mechanics table. A config that names a preset gets
#: its keys unless it gives them itself (the file's, and a grid cell's, win).
PRESETS: dict[str, dict[str, Any]] = {
    # The paper as its text reads: this package's defaults, unchanged.
    "paper": {},
    # The authors' Java/MASON code (horde/sim/app/horde/scenarios/forage).
    "authors": {
        "turn_rate": 0.0349,  # 2 degrees a step (behaviors/Rotate.java L17)
        "sight": 10.0,  # agent/Forager.java L33 (RANGE)
        "grab": 14.0,  # behaviors/Grab.java L13 (SLOP), to the corner point
        "mechanics.box_geometry": "fixed",  # Box.java L32: diameter 5 whatever the size
        "mechanics.box_reference": "corner",  # Box.java L54-57: Box.loc
        "mechanics.full_boxes_visible": False,  # features/CanSeeBox.java L41
        "mechanics.collection": "release",  # Box.java L68-109: let go within 10 of home
        "mechanics.placement": "anywhere",  # Box.java L43-52
        "mechanics.wall": "turn",  # behaviors/Forward.java L37-50
        "mechanics.pulling": "nudge",  # SimAgent.java L339-359
    },
}
"""What a preset leaves to the world file: the arena, the home's place and the box mix differ
between the authors' arenas (75, 75 in 200 x 200; 125, 125 in 300 x 300), and where agents
start depends on the treatment (hand-coded agents start at home there: ``start``)."""
_DEPOSIT_KEYS = ("x", "y", "radius")
_BOX_KEYS = ("size", "count")
_EXPERIMENT_KEYS = ("steps", "runs")
_MECHANICS_KEYS = ("box_geometry", "box_diameter", "box_reference", "full_boxes_visible",
                   "collection", "collect_radius", "start", "placement", "wall", "pulling")
_FLOATS = ("arena", "speed", "turn_rate", "sight", "grab", "box_radius_scale")


class _Checker:
    def __init__(self, text: str, path: str):
        self.text, self.path = text, path
        self.lines = text.splitlines()
        self.items: list[Diagnostic] = []

    # -- where a key is: scan the text, tracking [table] and [[array]] headers ---------------

    def line_of(self, keys: tuple[Any, ...]) -> int:
        """1-based line of a key path, e.g. ("boxes", 1, "size"); 0 when it cannot be found."""
        want = list(keys)
        table: list[Any] = []
        counts: dict[str, int] = {}
        header = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-]+)\s*\]")
        key_line = re.compile(r'^\s*("[^"\n]+"|[A-Za-z0-9_.\-]+)\s*=')  # dotted, quoted
        for number, line in enumerate(self.lines, start=1):
            h = header.match(line)
            if h:
                name = h.group(2)
                if h.group(1) == "[[":
                    counts[name] = counts.get(name, -1) + 1
                    table = [name, counts[name]]
                else:
                    table = name.split(".")
                if table[:len(want)] == want:
                    return number
                continue
            k = key_line.match(line)
            parts = ([k.group(1)[1:-1]] if k.group(1).startswith('"') else
                     k.group(1).split(".")) if k else []
            if k and [*table, *parts] == want[:len(table) + len(parts)]:
                return number  # the key itself, or an inline table holding it
        return 0

    def error(self, code: str, keys: tuple[Any, ...], message: str, hint: str | None = None):
        line = self.line_of(keys) if keys else 0
        where = ".".join(f"[{k}]" if isinstance(k, int) else str(k) for k in keys)
        where = where.replace(".[", "[")
        span = Span(line, 1, line, 1) if line else Span(0, 0, 0, 0)
        self.items.append(Diagnostic(code, f"`{where}`: {message}" if where else message,
                                     self.path, span, hint))

    # -- typed reads ---------------------------------------------------------------------------

    def unknown(self, table: dict[str, Any], known: tuple[str, ...], prefix: tuple[Any, ...]):
        for key in table:
            if key not in known:
                self.error("C101", (*prefix, key), "unknown key",
                           did_you_mean(key, known) or "known keys: " + ", ".join(known))

    def positive_int(self, table: dict[str, Any], key: str, default: int,
                     prefix: tuple[Any, ...] = ()) -> int:
        if key not in table:
            return default
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int):
            self.error("C102", (*prefix, key), f"must be a positive integer, not {value!r}")
            return default
        if value <= 0:
            self.error("C104", (*prefix, key), f"must be a positive integer, got "
                       f"{shorten(str(value))}")
            return default
        limit = LIMITS.get(key, MAX_SEED)
        if value > limit:
            self.error("C104", (*prefix, key), f"must be at most {limit:,}, got "
                       f"{shorten(str(value))}", "the limits are in hitab_dsl/worlds/config.py "
                       "(LIMITS) and docs/worlds.md")
            return default
        return value

    def number(self, table: dict[str, Any], key: str, default: float,
               prefix: tuple[Any, ...] = (), *, positive: bool = True, code: str = "C105") -> float:
        if key not in table:
            return default
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.error("C102", (*prefix, key), f"must be a number, not {value!r}")
            return default
        value = float(value)
        if not math.isfinite(value):
            self.error(code, (*prefix, key), f"must be finite, got {value}")
            return default
        if positive and value <= 0:
            self.error(code, (*prefix, key), f"must be greater than 0, got {value:g}")
            return default
        return value

    def world_is(self, data: dict[str, Any], expected: str) -> None:
        """The optional ``world`` key names the world the config is for (C108 if another)."""
        world = data.get("world", expected)
        if world != expected:
            known = tuple(WORLD_CONFIGS)
            hint = did_you_mean(str(world), known) if world not in known else \
                f"this is read as a `{expected}` config; load it with load_world_config"
            self.error("C108", ("world",), f"a `{expected}` config cannot be for world "
                       f"{world!r}", hint or "known worlds: " + ", ".join(known))

    def table(self, data: dict[str, Any], key: str) -> dict[str, Any]:
        value = data.get(key, {})
        if not isinstance(value, dict):
            self.error("C102", (key,), f"must be a table, not {value!r}")
            return {}
        return value


def _parse(text: str, path: str) -> tuple[dict[str, Any] | None, list[Diagnostic]]:
    deep = _too_deep(text)
    if deep is not None:
        return None, [Diagnostic("C100", f"arrays or tables nested deeper than {MAX_NESTING} "
                                 "levels", path, Span(*deep, *deep),
                                 "a world config needs a few levels at most")]
    try:
        return tomllib.loads(text), []
    except tomllib.TOMLDecodeError as error:
        found = re.search(r"line (\d+), column (\d+)", str(error))
        span = Span(int(found[1]), int(found[2]), int(found[1]), int(found[2])) if found else \
            Span(0, 0, 0, 0)
        return None, [Diagnostic("C100", f"not valid TOML: {error}", path, span)]
    except ValueError:  # Python's int() refuses integers of more than 4,300 digits
        long = re.search(r"[0-9_]{4000,}", text)
        line = text.count("\n", 0, long.start()) + 1 if long else 0
        column = long.start() - text.rfind("\n", 0, long.start()) if long else 0
        return None, [Diagnostic("C100", "a number with thousands of digits", path,
                                 Span(line, column, line, column),
                                 "whole numbers in configs fit in 64 bits")]


_TOML_STRING_OR_COMMENT = re.compile(
    r'"""(?:\\.|[^\\])*?"""' r"|'''[\s\S]*?'''" r'|"(?:\\.|[^"\\\n])*"' r"|'[^'\n]*'" r"|#[^\n]*")


def _too_deep(text: str) -> tuple[int, int] | None:
    """(line, column) where ``[``/``{`` nesting first exceeds MAX_NESTING, strings and
    comments left out, or None."""
    blanked = _TOML_STRING_OR_COMMENT.sub(lambda m: re.sub(r"[^\n]", " ", m.group()), text)
    depth = 0
    for match in re.finditer(r"[\[\]{}]", blanked):
        depth += 1 if match.group() in "[{" else -1
        if depth > MAX_NESTING:
            offset = match.start()
            return text.count("\n", 0, offset) + 1, offset - text.rfind("\n", 0, offset)
    return None


def check_config(text: str, path: str = "<config>") -> tuple[ForageConfig | None, list[Diagnostic]]:
    """Parse and check a forage config text: (the config or None, the diagnostics). A
    ``preset`` the file names is applied, as :func:`check_world_config` applies it."""
    data, diagnostics = _parse(text, path)
    if data is None:
        return None, diagnostics
    data, problems = _preset_applied(data, text, path)
    if data is None:
        return None, problems
    return _check_forage(data, _Checker(text, path))


def _preset_applied(data: dict[str, Any], text: str,
                    path: str) -> tuple[dict[str, Any] | None, list[Diagnostic]]:
    """``data`` with the keys of the preset it names filled in (its own keys win), or None and
    the C109 diagnostics of a preset that does not exist."""
    if "preset" not in data:
        return data, []
    data, problems = _with_preset(data)
    if not problems:
        return data, []
    checker = _Checker(text, path)
    for message, hint in problems:
        checker.error("C109", ("preset",), message, hint)
    return None, checker.items


def _check_forage(data: dict[str, Any],
                  checker: "_Checker") -> tuple[ForageConfig | None, list[Diagnostic]]:
    checker.unknown(data, _TOP_KEYS, ())
    checker.world_is(data, "forage")
    name = data.get("name", "forage")
    if not isinstance(name, str):
        checker.error("C102", ("name",), f"must be a string, not {name!r}")
        name = "forage"
    floats = {key: checker.number(data, key, getattr(ForageConfig, key)) for key in _FLOATS}
    dt = checker.number(data, "dt", ForageConfig.dt, code="C103")
    agents = checker.positive_int(data, "agents", ForageConfig.agents)
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        checker.error("C107", ("seed",), f"must be an integer from 0 to {MAX_SEED:,}, not "
                      f"{shorten(repr(seed))}")
        seed = 0

    deposit_table = checker.table(data, "deposit")
    checker.unknown(deposit_table, _DEPOSIT_KEYS, ("deposit",))
    arena = floats["arena"]
    dx = checker.number(deposit_table, "x", arena / 2, ("deposit",), positive=False)
    dy = checker.number(deposit_table, "y", arena / 2, ("deposit",), positive=False)
    radius = checker.number(deposit_table, "radius", ForageConfig.deposit_radius, ("deposit",))
    deposit = None if ("x" not in deposit_table and "y" not in deposit_table) else (dx, dy)
    if not (radius <= dx <= arena - radius and radius <= dy <= arena - radius):
        checker.error("C106", ("deposit",), f"the deposit disc at ({dx:g}, {dy:g}) with radius "
                      f"{radius:g} does not fit in the {arena:g} x {arena:g} arena")

    experiment_table = checker.table(data, "experiment")
    checker.unknown(experiment_table, _EXPERIMENT_KEYS, ("experiment",))
    experiment = ExperimentConfig(
        steps=checker.positive_int(experiment_table, "steps", ExperimentConfig.steps,
                                   ("experiment",)),
        runs=checker.positive_int(experiment_table, "runs", ExperimentConfig.runs,
                                  ("experiment",)))

    mechanics = _check_mechanics(checker.table(data, "mechanics"), checker)

    raw_boxes = data.get("boxes", [{"size": 5, "count": 10}])
    kinds: list[BoxKind] = []
    if not isinstance(raw_boxes, list):
        checker.error("C102", ("boxes",), "must be an array of tables: [[boxes]] size = 5, "
                      "count = 10")
        raw_boxes = []
    for index, entry in enumerate(raw_boxes):
        if not isinstance(entry, dict):
            checker.error("C102", ("boxes", index), f"must be a table, not {entry!r}")
            continue
        checker.unknown(entry, _BOX_KEYS, ("boxes", index))
        kinds.append(BoxKind(checker.positive_int(entry, "size", 5, ("boxes", index)),
                             checker.positive_int(entry, "count", 10, ("boxes", index))))
    if sum(kind.count for kind in kinds) > MAX_BOXES:
        checker.error("C104", ("boxes",), f"{sum(k.count for k in kinds):,} boxes in all; at "
                      f"most {MAX_BOXES:,}")
    sizes = [kind.size for kind in kinds]
    for size in sorted(set(sizes)):
        if sizes.count(size) > 1:
            checker.error("C106", ("boxes",), f"box size {size} is listed twice; give one "
                          "entry per size with its count")

    # The radius the world will give each size (ForageConfig.box_radius).
    shape = ForageConfig(box_radius_scale=floats["box_radius_scale"], mechanics=mechanics)
    cover = sum(kind.count * math.pi * shape.box_radius(kind.size) ** 2 for kind in kinds)
    for index, kind in enumerate(kinds):
        r = shape.box_radius(kind.size)
        if 2 * r >= arena / 2:
            checker.error("C106", ("boxes", index, "size"), f"a size-{kind.size} box has radius "
                          f"{r:g}, too big for the {arena:g} x {arena:g} arena")
    if cover > MAX_BOX_COVER * arena * arena:
        checker.error("C106", ("boxes",), f"the boxes cover {cover:.0f} square units, more than "
                      f"{MAX_BOX_COVER:.0%} of the arena ({arena * arena:.0f}): they cannot be "
                      "placed at random without overlapping")

    if checker.items:
        return None, checker.items
    config = ForageConfig(name=name, agents=agents, dt=dt, deposit=deposit,
                          deposit_radius=radius, boxes=tuple(kinds), seed=seed,
                          experiment=experiment, mechanics=mechanics, **floats)
    return config, []


def _check_mechanics(table: dict[str, Any], checker: _Checker) -> Mechanics:
    """The ``[mechanics]`` table (docs/worlds.md, "Mechanics"): each choice one of its values
    (C109, with a close match), each length finite and > 0 (C105), ``full_boxes_visible`` a
    boolean (C102), and a setting only where its choice reads it (C109)."""
    where = ("mechanics",)
    checker.unknown(table, _MECHANICS_KEYS, where)
    d = Mechanics
    values: dict[str, Any] = {}
    for key, choices in MECHANICS_CHOICES.items():
        value = table.get(key, getattr(d, key))
        quoted = f'write it in quotes: {key} = "{choices[1]}"'
        if not isinstance(value, str):
            checker.error("C102", (*where, key), f"must be a string, one of "
                          f"{', '.join(map(repr, choices))}; not {shorten(repr(value))}", quoted)
            value = getattr(d, key)
        elif value not in choices:
            checker.error("C109", (*where, key), f"must be one of {', '.join(map(repr, choices))}"
                          f", not {shorten(repr(value))}", did_you_mean(value, choices) or
                          f"{choices[0]!r} is this package's reading, {choices[1]!r} the "
                          "authors' code (docs/fidelity.md)")
            value = getattr(d, key)
        values[key] = value
    for key, choice, value in MECHANICS_SETTINGS:
        values[key] = checker.number(table, key, getattr(d, key), where)
        # (a choice already refused reads as its default: no second error about it)
        if key in table and values[choice] != value and table.get(choice, values[choice]) \
                == values[choice]:
            checker.error("C109", (*where, key), f"is read only with {choice} = {value!r} "
                          f"(here {values[choice]!r})", f"set {choice} = {value!r}, or leave "
                          f"{key} out")
    visible = table.get("full_boxes_visible", d.full_boxes_visible)
    if not isinstance(visible, bool):
        checker.error("C102", (*where, "full_boxes_visible"), f"must be true or false, not "
                      f"{shorten(repr(visible))}", "TOML booleans are bare: true or false")
        visible = d.full_boxes_visible
    values["full_boxes_visible"] = visible
    return Mechanics(**values)


def load_config(path: str | Path) -> ForageConfig:
    """Read a world config file; raises HitabError carrying every diagnostic found."""
    return _read(Path(path), check_config)


# ---- the patrol world (paper section 4) ---------------------------------------------------------


@dataclass(frozen=True)
class Obstacle:
    """A static box standing on the floor: axis-aligned, centre (x, y), in metres."""

    x: float
    y: float
    width: float
    height: float

    def bounds(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1)."""
        return (self.x - self.width / 2, self.y - self.height / 2,
                self.x + self.width / 2, self.y + self.height / 2)

    def gap_to(self, point: tuple[float, float], radius: float = 0.0) -> float:
        """Distance from a disc of ``radius`` at ``point`` to the box (negative: overlapping)."""
        x0, y0, x1, y1 = self.bounds()
        dx = max(x0 - point[0], 0.0, point[0] - x1)
        dy = max(y0 - point[1], 0.0, point[1] - y1)
        return math.hypot(dx, dy) - radius


@dataclass(frozen=True)
class IntruderConfig:
    """Intruders appear one at a time, at a seeded tick and a seeded free place (or ``at``)."""

    count: int = 1  # intruders in a run, one after the other (0: none)
    first: tuple[int, int] = (50, 150)  # the first appears at a tick drawn from this range
    gap: tuple[int, int] = (200, 400)  # each next one this many ticks after a capture
    radius: float = 0.25  # metres; dressed all over in the intruder colour
    capture_size: float = 0.5  # a robot performing Done with it this big in view captures it
    at: tuple[float, float] | None = None  # a fixed place instead of a random free one


@dataclass(frozen=True)
class BossConfig:
    """The boss walks in along ``path``, stands at its last point, walks back out."""

    enter: tuple[int, int] = (300, 400)  # enters at a tick drawn from this range
    stay: int = 150  # ticks standing at the end of the path
    speed: float = 0.3  # metres per second, walking
    radius: float = 0.3
    path: tuple[tuple[float, float], ...] = ((5.6, 3.0), (4.3, 3.0))  # in from the east door


#: The default arena's furniture: four boxes, one in each quarter (metres).
DEFAULT_OBSTACLES = (Obstacle(1.5, 1.5, 0.6, 0.6), Obstacle(4.5, 4.5, 0.6, 0.6),
                     Obstacle(1.5, 4.5, 1.2, 0.3), Obstacle(4.5, 1.5, 0.3, 1.2))


@dataclass(frozen=True)
class PatrolConfig:
    """The patrol world of paper section 4. Lengths in metres, times in seconds or ticks."""

    name: str = "patrol"
    width: float = 6.0  # the arena is [0, width] x [0, height], walled
    height: float = 6.0
    robots: int = 4
    dt: float = 0.1  # seconds per tick: the library's 10 Hz control loop
    robot_radius: float = 0.25
    forward_speed: float = 0.3  # m/s
    backward_speed: float = 0.1  # m/s: Backwards is the slow reverse
    turn_rate: float = 0.8  # rad/s, Left / Right in place
    sonar_range: float = 5.0  # metres; the feature's declared maximum
    camera_fov: float = 60.0  # degrees, horizontal (the image is square)
    camera_range: float = 4.0  # blobs farther than this (centre distance) are not seen
    camera_offset: float = 0.15  # camera this far ahead of the robot's centre
    home: tuple[float, float] = (3.0, 3.0)  # the arena's centre when a config omits it
    home_radius: float = 0.3
    home_seen_over_obstacles: bool = True  # the home marker is tall: obstacles never hide it
    obstacles: tuple[Obstacle, ...] = DEFAULT_OBSTACLES
    intruder: IntruderConfig = field(default_factory=IntruderConfig)
    boss: BossConfig | None = None
    spawn: tuple[tuple[float, float, float], ...] | None = None  # x, y, heading (degrees)
    seed: int = 0
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)

    @property
    def agents(self) -> int:
        return self.robots


_PATROL_TOP = ("world", "name", "width", "height", "robots", "dt", "seed", "robot", "sonar",
               "camera", "home_base", "obstacles", "intruder", "boss", "spawn", "experiment")
_ROBOT_KEYS = ("radius", "forward_speed", "backward_speed", "turn_rate")
_SONAR_KEYS = ("range",)
_CAMERA_KEYS = ("fov", "range", "offset")
_HOME_KEYS = ("x", "y", "radius", "seen_over_obstacles")
_OBSTACLE_KEYS = ("x", "y", "width", "height")
_INTRUDER_KEYS = ("count", "first", "gap", "radius", "capture_size", "at")
_BOSS_KEYS = ("enter", "stay", "speed", "radius", "path")
_SPAWN_KEYS = ("x", "y", "heading")
#: Robots, the intruder and the boss keep at least this far from walls and obstacles when
#: placed (metres).
PLACEMENT_CLEARANCE = 0.1


def _point(checker: _Checker, table: dict[str, Any], key: str, default, prefix) -> Any:
    value = table.get(key, default)
    if value is default:
        return default
    if (not isinstance(value, list) or len(value) != 2
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
        checker.error("C102", (*prefix, key), f"must be a point [x, y] in metres, not {value!r}")
        return default
    if not all(math.isfinite(v) for v in value):
        checker.error("C105", (*prefix, key), f"must be finite, got {value!r}")
        return default
    return (float(value[0]), float(value[1]))


def _tick_range(checker: _Checker, table: dict[str, Any], key: str,
                default: tuple[int, int], prefix) -> tuple[int, int]:
    value = table.get(key, default)
    if value is default:
        return default
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value, value]
    if (not isinstance(value, list) or len(value) != 2
            or any(isinstance(v, bool) or not isinstance(v, int) for v in value)):
        checker.error("C102", (*prefix, key), "must be a tick or a range of ticks [low, high], "
                      f"not {value!r}")
        return default
    low, high = value
    if low < 0 or high < low or high > MAX_TICK:
        checker.error("C104", (*prefix, key), f"must be ticks 0 <= low <= high <= {MAX_TICK:,}, "
                      f"got {shorten(repr(value))}")
        return default
    return (low, high)


def _check_patrol(data: dict[str, Any],
                  checker: _Checker) -> tuple[PatrolConfig | None, list[Diagnostic]]:
    d = PatrolConfig
    checker.unknown(data, _PATROL_TOP, ())
    checker.world_is(data, "patrol")
    name = data.get("name", "patrol")
    if not isinstance(name, str):
        checker.error("C102", ("name",), f"must be a string, not {name!r}")
        name = "patrol"
    width = checker.number(data, "width", d.width)
    height = checker.number(data, "height", d.height)
    robots = checker.positive_int(data, "robots", d.robots)
    dt = checker.number(data, "dt", d.dt, code="C103")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        checker.error("C107", ("seed",), f"must be an integer from 0 to {MAX_SEED:,}, not "
                      f"{shorten(repr(seed))}")
        seed = 0

    def section(key: str, keys: tuple[str, ...]) -> dict[str, Any]:
        table = checker.table(data, key)
        checker.unknown(table, keys, (key,))
        return table

    robot = section("robot", _ROBOT_KEYS)
    radius = checker.number(robot, "radius", d.robot_radius, ("robot",))
    motion = {key: checker.number(robot, key, getattr(d, key), ("robot",))
              for key in ("forward_speed", "backward_speed", "turn_rate")}
    sonar_range = checker.number(section("sonar", _SONAR_KEYS), "range", d.sonar_range,
                                 ("sonar",))
    camera = section("camera", _CAMERA_KEYS)
    fov = checker.number(camera, "fov", d.camera_fov, ("camera",))
    if not 0 < fov < 180:
        checker.error("C105", ("camera", "fov"), f"must be between 0 and 180 degrees, got {fov:g}")
    camera_range = checker.number(camera, "range", d.camera_range, ("camera",))
    offset = checker.number(camera, "offset", d.camera_offset, ("camera",), positive=False)
    if not 0 <= offset < radius:
        checker.error("C105", ("camera", "offset"), f"must be in [0, robot radius {radius:g}), "
                      f"got {offset:g}: the camera sits on the robot")

    home_table = section("home_base", _HOME_KEYS)
    home = (checker.number(home_table, "x", width / 2, ("home_base",), positive=False),
            checker.number(home_table, "y", height / 2, ("home_base",), positive=False))
    home_radius = checker.number(home_table, "radius", d.home_radius, ("home_base",))
    over = home_table.get("seen_over_obstacles", d.home_seen_over_obstacles)
    if not isinstance(over, bool):
        checker.error("C102", ("home_base", "seen_over_obstacles"),
                      f"must be true or false, not {over!r}")
        over = d.home_seen_over_obstacles

    def inside(point: tuple[float, float], r: float) -> bool:
        return r <= point[0] <= width - r and r <= point[1] <= height - r

    if not inside(home, home_radius):
        checker.error("C106", ("home_base",), f"the home base at ({home[0]:g}, {home[1]:g}) with "
                      f"radius {home_radius:g} does not fit in the {width:g} x {height:g} arena")

    obstacles: list[Obstacle] = []
    raw = data.get("obstacles", None)
    if raw is None:
        obstacles = [o for o in DEFAULT_OBSTACLES]
    elif not isinstance(raw, list):
        checker.error("C102", ("obstacles",), "must be an array of tables: [[obstacles]] x, y, "
                      "width, height")
    else:
        for index, entry in enumerate(raw):
            where = ("obstacles", index)
            if not isinstance(entry, dict):
                checker.error("C102", where, f"must be a table, not {entry!r}")
                continue
            checker.unknown(entry, _OBSTACLE_KEYS, where)
            missing = [k for k in _OBSTACLE_KEYS if k not in entry]
            if missing:
                checker.error("C102", where, "an obstacle needs " + ", ".join(missing))
                continue
            box = Obstacle(checker.number(entry, "x", 0.0, where, positive=False),
                           checker.number(entry, "y", 0.0, where, positive=False),
                           checker.number(entry, "width", 1.0, where),
                           checker.number(entry, "height", 1.0, where))
            x0, y0, x1, y1 = box.bounds()
            if x0 < 0 or y0 < 0 or x1 > width or y1 > height:
                checker.error("C106", where, f"the obstacle [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] "
                              f"is outside the {width:g} x {height:g} arena")
            elif box.gap_to(home, home_radius) < 2 * radius:
                checker.error("C106", where, "the obstacle leaves less than a robot's width "
                              "round the home base")
            obstacles.append(box)
    if raw is None and (width, height) != (d.width, d.height):
        # The default furniture is laid out for the default 6 x 6 arena.
        checker.error("C106", ("width",), "the default obstacles are laid out for the 6 x 6 "
                      "arena", "give [[obstacles]] tables for this arena, or `obstacles = []`")

    def free_of_furniture(point: tuple[float, float], r: float) -> bool:
        return (inside(point, r + PLACEMENT_CLEARANCE)
                and all(o.gap_to(point, r) >= PLACEMENT_CLEARANCE for o in obstacles)
                and math.dist(point, home) - home_radius - r >= PLACEMENT_CLEARANCE)

    intruder_table = section("intruder", _INTRUDER_KEYS)
    p = ("intruder",)
    count = intruder_table.get("count", IntruderConfig.count)
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        checker.error("C104", ("intruder", "count"), f"must be a non-negative integer, got "
                      f"{count!r}")
        count = IntruderConfig.count
    intruder = IntruderConfig(
        count=count,
        first=_tick_range(checker, intruder_table, "first", IntruderConfig.first, p),
        gap=_tick_range(checker, intruder_table, "gap", IntruderConfig.gap, p),
        radius=checker.number(intruder_table, "radius", IntruderConfig.radius, p),
        capture_size=checker.number(intruder_table, "capture_size", IntruderConfig.capture_size,
                                    p),
        at=_point(checker, intruder_table, "at", None, p))
    if not 0 < intruder.capture_size <= 1:
        checker.error("C105", ("intruder", "capture_size"), "must be in (0, 1] (a share of the "
                      f"image), got {intruder.capture_size:g}")
    if intruder.at is not None and not free_of_furniture(intruder.at, intruder.radius):
        checker.error("C106", ("intruder", "at"), f"the intruder at {intruder.at} is outside "
                      "the arena or on an obstacle or the home base")

    boss: BossConfig | None = None
    if "boss" in data:
        boss_table = section("boss", _BOSS_KEYS)
        p = ("boss",)
        # By default the boss comes in at the middle of the east wall, 1.3 m into the room.
        path = ((width - 0.4, height / 2), (width - 1.7, height / 2))
        raw_path = boss_table.get("path", path)
        if raw_path is not path:
            if not isinstance(raw_path, list) or not raw_path:
                checker.error("C102", ("boss", "path"), "must be a list of points [[x, y], ...]")
            else:
                points = [_point(checker, {"path": v}, "path", None, p) for v in raw_path]
                path = tuple(pt for pt in points if pt is not None) or path
        boss = BossConfig(enter=_tick_range(checker, boss_table, "enter", BossConfig.enter, p),
                          stay=checker.positive_int(boss_table, "stay", BossConfig.stay, p),
                          speed=checker.number(boss_table, "speed", BossConfig.speed, p),
                          radius=checker.number(boss_table, "radius", BossConfig.radius, p),
                          path=path)
        for point in boss.path:
            if not inside(point, boss.radius):
                checker.error("C106", ("boss", "path"), f"the boss's path point {list(point)} is "
                              f"outside the {width:g} x {height:g} arena")

    spawn: list[tuple[float, float, float]] | None = None
    if "spawn" in data:
        raw_spawn = data["spawn"]
        spawn = []
        if not isinstance(raw_spawn, list):
            checker.error("C102", ("spawn",), "must be an array of tables: [[spawn]] x, y, "
                          "heading")
            raw_spawn = []
        for index, entry in enumerate(raw_spawn):
            where = ("spawn", index)
            if not isinstance(entry, dict):
                checker.error("C102", where, f"must be a table, not {entry!r}")
                continue
            checker.unknown(entry, _SPAWN_KEYS, where)
            pose = (checker.number(entry, "x", width / 2, where, positive=False),
                    checker.number(entry, "y", height / 2, where, positive=False),
                    checker.number(entry, "heading", 0.0, where, positive=False))
            if not free_of_furniture(pose[:2], radius):
                checker.error("C106", where, f"robot {index} at ({pose[0]:g}, {pose[1]:g}) is "
                              "outside the arena or overlaps an obstacle or the home base")
            for other, earlier in enumerate(spawn):
                if math.dist(pose[:2], earlier[:2]) < 2 * radius:
                    checker.error("C106", where, f"robot {index} overlaps robot {other}")
            spawn.append(pose)
        if len(raw_spawn) != robots:
            checker.error("C104", ("spawn",), f"gives {len(raw_spawn)} pose(s) for {robots} "
                          "robot(s): give one [[spawn]] per robot, or none (random places)")
    free_area = width * height - sum(o.width * o.height for o in obstacles)
    if robots * math.pi * (2 * radius) ** 2 > 0.25 * free_area:
        checker.error("C106", ("robots",), f"{robots} robots of radius {radius:g} do not fit at "
                      f"random in the {width:g} x {height:g} arena")

    experiment_table = section("experiment", _EXPERIMENT_KEYS)
    experiment = ExperimentConfig(
        steps=checker.positive_int(experiment_table, "steps", ExperimentConfig.steps,
                                   ("experiment",)),
        runs=checker.positive_int(experiment_table, "runs", ExperimentConfig.runs,
                                  ("experiment",)))
    if checker.items:
        return None, checker.items
    return PatrolConfig(name=name, width=width, height=height, robots=robots, dt=dt,
                        robot_radius=radius, sonar_range=sonar_range, camera_fov=fov,
                        camera_range=camera_range, camera_offset=offset, home=home,
                        home_radius=home_radius, home_seen_over_obstacles=over,
                        obstacles=tuple(obstacles), intruder=intruder, boss=boss,
                        spawn=None if spawn is None else tuple(spawn), seed=seed,
                        experiment=experiment, **motion), []


def check_patrol_config(text: str,
                        path: str = "<config>") -> tuple[PatrolConfig | None, list[Diagnostic]]:
    """Parse and check a patrol world config text: (the config or None, the diagnostics)."""
    data, diagnostics = _parse(text, path)
    if data is None:
        return None, diagnostics
    return _check_patrol(data, _Checker(text, path))


WorldConfig = ForageConfig | PatrolConfig
#: The checker of each world's configs, by the `world` key (absent: forage).
WORLD_CONFIGS = {"forage": _check_forage, "patrol": _check_patrol}


def check_world_config(text: str, path: str = "<config>",
                       overrides: Mapping[str, Any] | None = None,
                       ) -> tuple[WorldConfig | None, list[Diagnostic]]:
    """Parse and check a config of any world; the ``world`` key picks it (default forage).

    ``overrides``: {dotted key path: value} set on the parsed text before it is checked, as an
    experiment grid's cell does (``"arena"``, ``"deposit.radius"``, ``"boxes"`` for the whole
    array, ``"boxes.1.count"`` for one entry). Every key is then checked as if the file said
    it: an unknown key is C101 with close matches, a bad value its usual code."""
    data, diagnostics = _parse(text, path)
    if data is None:
        return None, diagnostics
    if overrides:
        data, problems = apply_overrides(data, overrides)
        if problems:
            return None, [Diagnostic("C102", f"`{key}`: {why}", path,
                                     hint="a grid's world key names a key of the config")
                          for key, why in problems]
    data, problems = _preset_applied(data, text, path)
    if data is None:
        return None, problems
    checker = _Checker(text, path)
    world = data.get("world", "forage")
    check = WORLD_CONFIGS.get(world) if isinstance(world, str) else None
    if check is None:
        checker.error("C108", ("world",), f"unknown world {world!r}",
                      did_you_mean(str(world), WORLD_CONFIGS) or
                      "known worlds: " + ", ".join(WORLD_CONFIGS))
        return None, checker.items
    return check(data, checker)


def preset_keys(name: str) -> dict[str, Any]:
    """The world keys of preset ``name``, to set over a config (a treatment's or ``--preset``:
    over the file's own keys; a grid cell's keys then go over these). KeyError, with the
    presets there are, for an unknown name."""
    if name not in PRESETS:
        hint = did_you_mean(name, PRESETS)
        raise KeyError(f"no preset {name!r}" + (f"; {hint}" if hint else "")
                       + " (presets: " + ", ".join(PRESETS) + ")")
    return {**PRESETS[name], "preset": name}


def _with_preset(data: dict[str, Any]) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """``data`` with its preset's keys filled in where the config does not give them."""
    name = data["preset"]
    if data.get("world", "forage") != "forage":
        if name == "paper":  # the defaults: every world reads the paper by default
            return {k: v for k, v in data.items() if k != "preset"}, []
        return data, [(f"the {data.get('world')} world has no preset but `paper`",
                       "leave `preset` out")]
    if not isinstance(name, str) or name not in PRESETS:
        return data, [(f"no preset {name!r}", did_you_mean(str(name), PRESETS)
                       or "presets: " + ", ".join(PRESETS))]
    given = {key for key, _ in _dotted(data)}
    missing = {key: value for key, value in PRESETS[name].items() if key not in given}
    out, problems = apply_overrides(data, missing)
    return out, [(f"`{key}`: {why}", "") for key, why in problems]


def _dotted(table: dict[str, Any], prefix: str = ""):
    """(dotted key, value) of every value below ``table`` (tables walked, arrays not)."""
    for key, value in table.items():
        if isinstance(value, dict):
            yield from _dotted(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any]
                    ) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """A copy of parsed TOML ``data`` with each dotted key path set to its value, and the
    paths that cannot be set, as (path, why). A missing table on the way is made; a number
    segment indexes an entry an array has."""
    import copy

    out = copy.deepcopy(data)
    problems = []
    for dotted, value in overrides.items():
        keys = dotted.split(".")
        node: Any = out
        for index, key in enumerate(keys):
            last = index == len(keys) - 1
            if isinstance(node, list):
                if not (key.isdigit() and int(key) < len(node)):
                    problems.append((dotted, f"`{'.'.join(keys[:index])}` is an array of "
                                     f"{len(node)}; `{key}` is not one of its entries"))
                    break
                key = int(key)
            elif not isinstance(node, dict):
                problems.append((dotted, f"`{'.'.join(keys[:index])}` is a "
                                 f"{type(node).__name__}, not a table"))
                break
            if last:
                node[key] = copy.deepcopy(value)
            elif isinstance(node, dict):
                node = node.setdefault(key, {})
            else:
                node = node[key]
    return out, problems


MAX_CONFIG_BYTES = 1024 * 1024
"""Larger config files are refused before they are read (a config is a few dozen lines)."""


def _read(path: Path, check) -> Any:
    try:
        text = read_capped(path, MAX_CONFIG_BYTES).decode("utf-8")
    except InputTooLarge as error:
        raise HitabError([Diagnostic("C100", f"the config is {error.size:,} bytes, more than "
                                     f"the limit of {MAX_CONFIG_BYTES:,}; not read", str(path),
                                     hint="a world config is a short TOML file")]) from None
    except UnreadableInput as error:
        raise HitabError([Diagnostic("C100", f"cannot read the config: it {error.reason}",
                                     str(path), hint="a config is a regular TOML file")]) from None
    except UnicodeDecodeError as error:
        raise HitabError([Diagnostic("C100", f"cannot read the config: invalid UTF-8 at byte "
                                     f"offset {error.start}", str(path),
                                     hint="save the file as UTF-8")]) from None
    except OSError as error:
        raise HitabError([Diagnostic("C100", f"cannot read the config: "
                                     f"{error.strerror or error}", str(path))]) from None
    config, diagnostics = check(text, str(path))
    if config is None:
        raise HitabError(diagnostics)
    return config


def load_patrol_config(path: str | Path) -> PatrolConfig:
    """Read a patrol world config file; raises HitabError carrying every diagnostic found."""
    return _read(Path(path), check_patrol_config)


def load_world_config(path: str | Path,
                      overrides: Mapping[str, Any] | None = None) -> WorldConfig:
    """Read a config of any world (its ``world`` key, default forage), with ``overrides`` set
    over it (:func:`check_world_config`); raises HitabError."""
    return _read(Path(path), lambda text, where: check_world_config(text, where, overrides))


# For other TOML files checked the same way (experiment files, hitab_dsl.experiments): the
# key-path line finder and typed reads, and the parse that turns a syntax error into C100.
TomlChecker = _Checker
parse_toml = _parse
