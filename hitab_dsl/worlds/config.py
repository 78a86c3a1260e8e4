"""World configurations from TOML: the foraging world's experiments (docs/worlds.md).

A config file is data only, read with the standard library's ``tomllib``. Every key is checked:
an unknown key is an error with close-match suggestions, never ignored; numbers must be finite
and in range; the boxes must fit in the arena. Problems come back as
:class:`hitab_dsl.diagnostics.Diagnostic` values with codes ``C1xx`` (config errors) and, where
the key can be found in the text, its line; :func:`load_config` raises them together as one
:class:`hitab_dsl.diagnostics.HitabError`, never a bare traceback.

Codes: ``C100`` TOML syntax, ``C101`` unknown key, ``C102`` wrong type, ``C103`` bad ``dt``,
``C104`` a count that is not a positive integer, ``C105`` a length or rate out of range or not
finite, ``C106`` boxes or deposit that do not fit in the arena, ``C107`` bad seed.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hitab_dsl.diagnostics import Diagnostic, HitabError, Span, did_you_mean

# Box radius in world units for a box needing ``size`` agents: BOX_RADIUS_SCALE * sqrt(size),
# unless the config gives ``box_radius_scale``. Area grows with the number of pullers:
# size 5 -> 2.24, size 25 -> 5.0, size 125 -> 11.18 units.
BOX_RADIUS_SCALE = 1.0
# Boxes together may cover at most this share of the arena (so that random placement works).
MAX_BOX_COVER = 0.25


@dataclass(frozen=True)
class BoxKind:
    size: int = 5  # agents needed to pull a box of this kind
    count: int = 10  # how many such boxes are in the arena at any time


@dataclass(frozen=True)
class ExperimentConfig:
    steps: int = 100_000  # ticks per run (paper: 100,000)
    runs: int = 100  # independent runs per treatment (paper: 100)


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

    @property
    def deposit_point(self) -> tuple[float, float]:
        if self.deposit is None:
            return (self.arena / 2, self.arena / 2)
        return self.deposit

    def box_radius(self, size: int) -> float:
        return self.box_radius_scale * math.sqrt(size)


_TOP_KEYS = ("name", "arena", "agents", "speed", "turn_rate", "dt", "sight", "grab",
             "box_radius_scale", "seed", "deposit", "boxes", "experiment")
_DEPOSIT_KEYS = ("x", "y", "radius")
_BOX_KEYS = ("size", "count")
_EXPERIMENT_KEYS = ("steps", "runs")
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
        key_line = re.compile(r"^\s*([A-Za-z0-9_\-]+)\s*=")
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
            if k and [*table, k.group(1)] == want[:len(table) + 1]:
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
            self.error("C104", (*prefix, key), f"must be a positive integer, got {value}")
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

    def table(self, data: dict[str, Any], key: str) -> dict[str, Any]:
        value = data.get(key, {})
        if not isinstance(value, dict):
            self.error("C102", (key,), f"must be a table, not {value!r}")
            return {}
        return value


def check_config(text: str, path: str = "<config>") -> tuple[ForageConfig | None, list[Diagnostic]]:
    """Parse and check a config text: (the config or None, the diagnostics)."""
    checker = _Checker(text, path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        found = re.search(r"line (\d+), column (\d+)", str(error))
        span = Span(int(found[1]), int(found[2]), int(found[1]), int(found[2])) if found else \
            Span(0, 0, 0, 0)
        return None, [Diagnostic("C100", f"not valid TOML: {error}", path, span)]

    checker.unknown(data, _TOP_KEYS, ())
    name = data.get("name", "forage")
    if not isinstance(name, str):
        checker.error("C102", ("name",), f"must be a string, not {name!r}")
        name = "forage"
    floats = {key: checker.number(data, key, getattr(ForageConfig, key)) for key in _FLOATS}
    dt = checker.number(data, "dt", ForageConfig.dt, code="C103")
    agents = checker.positive_int(data, "agents", ForageConfig.agents)
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        checker.error("C107", ("seed",), f"must be a non-negative integer, not {seed!r}")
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
    sizes = [kind.size for kind in kinds]
    for size in sorted(set(sizes)):
        if sizes.count(size) > 1:
            checker.error("C106", ("boxes",), f"box size {size} is listed twice; give one "
                          "entry per size with its count")

    scale = floats["box_radius_scale"]
    cover = sum(kind.count * math.pi * (scale * math.sqrt(kind.size)) ** 2 for kind in kinds)
    for index, kind in enumerate(kinds):
        r = scale * math.sqrt(kind.size)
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
                          experiment=experiment, **floats)
    return config, []


def load_config(path: str | Path) -> ForageConfig:
    """Read a world config file; raises HitabError carrying every diagnostic found."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise HitabError([Diagnostic("C100", f"cannot read the config: {error}", str(path))])
    config, diagnostics = check_config(text, str(path))
    if config is None:
        raise HitabError(diagnostics)
    return config
