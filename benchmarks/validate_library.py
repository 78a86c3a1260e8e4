"""Benchmark: load (parse + resolve + check) a large, realistic behavior library.

Generates, from a seed, a library of 1,000 HFAs over a world of ~30 behaviors and ~30 features
(boolean, categorical, continuous, angle; several with target or number parameters), spread
over several .hfa files that import each other, with parameterized calls, any-blocks,
hand-written rules with and/or/not, learned trees of depth 3-6 with distribution leaves, HFAs
that use earlier HFAs as states, a few controllers (one over other controllers) and layouts.
Asserts that it validates with zero errors, then times :func:`hitab_dsl.model.load_library`
on it and splits the time into parsing (:func:`hitab_dsl.language.parser.parse_file` over all
files) and resolving (:func:`hitab_dsl.model.resolve.resolve` over the parsed files).

Then, whole-process (what an editor running `hitab validate` on every save waits for): the
median wall time of `hitab validate` on a 4-line file (start-up) and on the generated library,
in fresh processes with Python's bytecode cache on (in a temporary folder, warmed by one run:
as after an installation), plus their CPU time. Last, two stress sizes, each also at a quarter
of its size so that the ratio shows how the cost grows (4.0 is linear): one HFA of 100,000
states, and 300,000 declarations.

    .venv/bin/python benchmarks/validate_library.py            # the default: 1,000 HFAs, 5 runs
    .venv/bin/python benchmarks/validate_library.py --profile  # plus cProfile's top costs
    .venv/bin/python benchmarks/validate_library.py --out /tmp/lib --hfas 200 --runs 3
    .venv/bin/python benchmarks/validate_library.py --no-stress   # skip the two stress sizes

Targets (benchmarks/README.md), on the 2-core reference machine: the median load under 2 s;
whole-process, start-up under 0.3 s and a 20,000-line library under 2 s (``--hfas 650``).
Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import hashlib
import io
import os
import pstats
import random
import re
import resource
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from hitab_dsl.language.parser import _building_parser, build_parser, parse_file
from hitab_dsl.model import load_library
from hitab_dsl.model.loader import discover, load_files
from hitab_dsl.model.resolve import resolve

TARGET_SECONDS = 2.0
STARTUP_TARGET = 0.3
LEARNED_SHARE = 0.15
"""The share of HFAs with one state trained (a learned tree); the others are hand-written."""
MIN_LINES = 20_000
MARKER = "// Benchmark library"
"""The first line of every generated file; --out never overwrites a folder without it."""
INDENT = "    "

# ---- the world -------------------------------------------------------------------------------

FLAGS = ("collected", "lost", "arrived", "blocked")
TARGETS = ("Deposit", "Box", "Home", "Beacon", "Charger", "Mate", "Waypoint", "Obstacle")


@dataclass(frozen=True)
class Param:
    name: str
    kind: str  # "target" | "int" | "float" | "bool"
    low: float | None = None
    high: float | None = None

    def text(self) -> str:
        if self.low is None:
            return f"{self.name}: {self.kind}"
        return f"{self.name}: {self.kind} [{_num(self.low)}, {_num(self.high)}]"


@dataclass(frozen=True)
class Behavior:
    name: str
    params: tuple[Param, ...] = ()
    once: bool = False
    raises: tuple[str, ...] = ()


@dataclass(frozen=True)
class Feature:
    name: str
    kind: str  # "boolean" | "categorical" | "continuous" | "angle"
    params: tuple[Param, ...] = ()
    values: tuple[str, ...] = ()
    low: float = 0.0
    high: float = 1.0
    flag: str | None = None  # a feature that reads a flag


T = lambda name: Param(name, "target")  # noqa: E731

BEHAVIORS = (
    Behavior("Forward"), Behavior("Backward"), Behavior("Stop"), Behavior("Wander"),
    Behavior("TurnLeft"), Behavior("TurnRight"), Behavior("Flock"), Behavior("Disperse"),
    Behavior("Align"), Behavior("Hover"), Behavior("Charge"), Behavior("Idle"),
    Behavior("Goto", (T("X"),)), Behavior("Avoid", (T("X"),)), Behavior("Follow", (T("X"),)),
    Behavior("Pull", (T("X"),)),
    Behavior("Orbit", (T("X"), Param("radius", "float", 0.5, 20))),
    Behavior("Push", (T("X"), Param("force", "float", 0, 10))),
    Behavior("Patrol", (T("X"), T("Y"))),
    Behavior("Turn", (Param("deg", "float", -180, 180),)),
    Behavior("Wait", (Param("ticks", "int", 1, 1000),)),
    Behavior("Beep", (Param("on", "bool"),)),
    Behavior("Explore", (Param("radius", "float", 1, 100),)),
    Behavior("Spiral", (Param("rate", "float", 0.1, 2),)),
    Behavior("Grab", (T("X"),), once=True, raises=("collected",)),
    Behavior("Dock", (T("X"),), raises=("arrived",)),
    Behavior("Bump", raises=("blocked",)),
    Behavior("Retreat", raises=("lost",)),
    Behavior("Drop", once=True),
    Behavior("Mark", (T("X"),), once=True),
    Behavior("Scan", once=True),
)
STOP = BEHAVIORS[2]

FEATURES = (
    Feature("Carrying", "boolean"), Feature("SeesBox", "boolean"), Feature("Blocked", "boolean"),
    Feature("AtDeposit", "boolean"), Feature("Charging", "boolean"),
    Feature("SeesMate", "boolean"), Feature("Stuck", "boolean"),
    Feature("LowBattery", "boolean"),
    Feature("Touching", "boolean", (T("X"),)), Feature("Visible", "boolean", (T("X"),)),
    Feature("Color", "categorical", values=("red", "green", "blue", "yellow")),
    Feature("Terrain", "categorical", values=("flat", "rough", "sand", "water")),
    Feature("Alarm", "categorical", values=("quiet", "call", "alarm")),
    Feature("Zone", "categorical", values=("north", "south", "east", "west")),
    Feature("Light", "categorical", (T("X"),), values=("off", "dim", "bright")),
    Feature("DistanceTo", "continuous", (T("X"),), low=0, high=200),
    Feature("Battery", "continuous", low=0, high=1),
    Feature("Speed", "continuous", low=0, high=5),
    Feature("Load", "continuous", low=0, high=10),
    Feature("Crowding", "continuous", (Param("r", "float", 0, 50),), low=0, high=100),
    Feature("Temperature", "continuous", low=-20, high=60),
    Feature("Elapsed", "continuous", low=0, high=100000),
    Feature("Density", "continuous", (T("X"), Param("r", "float", 1, 50)), low=0, high=1),
    Feature("Noise", "continuous", low=0, high=1),
    Feature("BoxesLeft", "continuous", low=0, high=100),
    Feature("Bearing", "angle", (T("X"),), low=-3.14159, high=3.14159),
    Feature("Heading", "angle", low=-3.14159, high=3.14159),
    Feature("WindDirection", "angle", low=-3.14159, high=3.14159),
    Feature("RelativeHeading", "angle", (T("X"),), low=-3.14159, high=3.14159),
    Feature("GotBox", "boolean", flag="collected"),
    Feature("LostTrack", "boolean", flag="lost"),
)

STATE_NAMES = (
    "Seek", "Approach", "Take", "Haul", "Rest", "Scan", "Hold", "Spin", "Return", "Search",
    "Align", "Escape", "Circle", "Follow", "Probe", "Settle", "Gather", "Push", "Recharge",
    "Drift", "Track", "Sweep", "Guard", "Wait", "Climb", "Dodge", "Signal", "Park",
)
FLAG_STATE_NAMES = {"done": "Done", "failed": "Failed"}
VERBS = ("Fetch", "Forage", "Patrol", "Escort", "Sweep", "Deliver", "Guard", "Chase", "Herd",
         "Survey", "Shuttle", "Rescue", "Scout", "Ferry", "Hunt", "Cover")
NOUNS = ("Box", "Zone", "Ring", "Trail", "Field", "Ridge", "Lane", "Yard", "Dock", "Grid")
SHORT = {"DistanceTo": "dist", "Bearing": "bearing", "RelativeHeading": "rel", "Touching": "touch",
         "Visible": "sees", "Light": "light", "Density": "dens", "Crowding": "crowd",
         "Battery": "bat", "Speed": "spd", "Load": "load", "Temperature": "temp",
         "Heading": "hdg", "Terrain": "ground", "Elapsed": "t"}
HFA_PARAM_TARGETS = ("P", "Q")
HFA_PARAM_FLOATS = (("gain", 0, 10), ("reach", 0.5, 20))


def _num(value: float | None) -> str:
    assert value is not None
    if float(value).is_integer():
        return str(int(value))
    return repr(float(value))


def _f32(value: float) -> float:
    """A float32 value as float64, as scikit-learn thresholds are."""
    return struct.unpack("f", struct.pack("f", value))[0]


# ---- what an HFA can observe and run ---------------------------------------------------------


@dataclass
class Column:
    feature: Feature
    call: str  # "DistanceTo(P)", "Battery"
    alias: str | None

    @property
    def ref(self) -> str:
        """How a rule or tree names this column."""
        return self.alias or self.call

    @property
    def use(self) -> str:
        """How the features line lists it."""
        return f"{self.alias} = {self.call}" if self.alias else self.call


@dataclass
class HfaInfo:
    name: str
    params: tuple[Param, ...]
    flags: tuple[str, ...]  # flags its flag states raise (what a parent can test)
    file_index: int


@dataclass
class State:
    name: str
    binding: str
    flags: tuple[str, ...]  # what its behavior can raise: what `raised(...)` may test there
    raises: tuple[str, ...] = ()  # what entering it raises for the parent (a flag state)
    written: tuple[str, ...] = ()  # the `raises` written on the state itself
    start: bool = False


@dataclass
class Generated:
    files: dict[str, str] = field(default_factory=dict)
    hfas: int = 0
    controller_hfas: int = 0
    learned_trees: int = 0
    rules: int = 0
    states: int = 0


class LibraryWriter:
    """Deterministic text of a benchmark library; every choice draws from one seeded RNG."""

    def __init__(self, seed: int, hfas: int, files: int):
        self.rng = random.Random(seed)
        self.n_hfas = hfas
        self.n_files = files
        self.hfas: list[HfaInfo] = []
        self.out = Generated()

    # ---- top level ---------------------------------------------------------------------

    def write(self) -> Generated:
        self.out.files["world.hfa"] = self.world()
        per_file = -(-self.n_hfas // self.n_files)
        for index in range(self.n_files):
            lines = [f"{MARKER}, part {index + 1} of {self.n_files}: generated, do not edit.",
                     "format 1;", 'import "world.hfa";']
            if index:
                lines.append(f'import "hfas_{index - 1:02d}.hfa";')
            first = index * per_file
            for number in range(first, min(self.n_hfas, first + per_file)):
                lines.append("")
                lines.extend(self.hfa(number, index))
            self.out.files[f"hfas_{index:02d}.hfa"] = "\n".join(lines) + "\n"
        last = f"hfas_{self.n_files - 1:02d}.hfa"
        self.out.files["controllers.hfa"] = self.controllers(last)
        self.out.files["layouts.hfa"] = self.layouts()
        self.out.hfas = len(self.hfas)
        return self.out

    def world(self) -> str:
        lines = [f"{MARKER}: the world, what the simulator provides.", "format 1;",
                 "world BenchWorld;", "", "agent Bot;", "agent Scout;", "",
                 "flag " + ", ".join(FLAGS) + ";", ""]
        lines += [f"target {t};" for t in TARGETS]
        lines.append("")
        for b in BEHAVIORS:
            text = f"behavior {b.name}"
            if b.params:
                text += "(" + ", ".join(p.text() for p in b.params) + ")"
            if b.once:
                text += " once"
            if b.raises:
                text += " raises " + ", ".join(b.raises)
            lines.append(text + ";")
        lines.append("")
        for f in FEATURES:
            text = f"feature {f.name}"
            if f.params:
                text += "(" + ", ".join(p.text() for p in f.params) + ")"
            if f.flag:
                lines.append(f"{text} = raised({f.flag});")
                continue
            if f.kind == "categorical":
                text += ": categorical {" + ", ".join(f.values) + "}"
            elif f.kind == "continuous":
                text += f": continuous [{_num(f.low)}, {_num(f.high)}]"
            else:
                text += f": {f.kind}"
            lines.append(text + ";")
        return "\n".join(lines) + "\n"

    # ---- bindings ----------------------------------------------------------------------

    def _value(self, param: Param, own: tuple[Param, ...]) -> str:
        """An argument for ``param``: one of the enclosing HFA's parameters, or a literal."""
        rng = self.rng
        mine = [p for p in own if p.kind == param.kind]
        if mine and rng.random() < 0.6:
            return rng.choice(mine).name
        if param.kind == "target":
            return rng.choice(TARGETS)
        if param.kind == "bool":
            return rng.choice(("true", "false"))
        assert param.low is not None and param.high is not None
        if param.kind == "int":
            return str(rng.randint(int(param.low), int(param.high)))
        return _num(round(rng.uniform(param.low, param.high), 1))

    def _call(self, name: str, params: tuple[Param, ...], own: tuple[Param, ...],
              keywords: bool | None = None) -> str:
        if not params:
            return name
        if keywords is None:
            keywords = self.rng.random() < 0.25
        values = [self._value(p, own) for p in params]
        if keywords:
            return f"{name}(" + ", ".join(f"{p.name} = {v}" for p, v in zip(params, values)) + ")"
        return f"{name}(" + ", ".join(values) + ")"

    # ---- conditions --------------------------------------------------------------------

    def _threshold(self, column: Column) -> str:
        f = column.feature
        value = self.rng.uniform(f.low, f.high)
        digits = 0 if f.high - f.low >= 100 else 2
        return _num(round(value, digits))

    def _atom(self, column: Column | None, flags: tuple[str, ...]) -> str:
        """One test of a column, or ``raised(flag)`` when ``column`` is None."""
        rng = self.rng
        if column is None:
            return f"raised({rng.choice(flags)})"
        f = column.feature
        if f.kind == "boolean":
            return rng.choice((column.ref, column.ref, f"not {column.ref}",
                               f"{column.ref} == true"))
        if f.kind == "categorical":
            roll = rng.random()
            if roll < 0.4:
                return f"{column.ref} == {rng.choice(f.values)}"
            if roll < 0.6:
                return f"{column.ref} != {rng.choice(f.values)}"
            picked = rng.sample(f.values, rng.randint(2, len(f.values) - 1))
            return f"{column.ref} in {{" + ", ".join(picked) + "}"
        return f"{column.ref} {rng.choice(('<', '>', '<=', '>='))} {self._threshold(column)}"

    def condition(self, columns: list[Column], flags: tuple[str, ...]) -> str:
        """A hand-written condition: one to four tests of different columns (or a flag) joined
        by and/or, maybe negated."""
        rng = self.rng
        count = rng.choices((1, 2, 3, 4), weights=(50, 30, 15, 5))[0]
        picks: list[Column | None] = list(columns) + ([None] if flags else [])
        chosen = rng.sample(picks, min(count, len(picks)))
        atoms = [self._atom(c, flags) for c in chosen]
        if len(atoms) == 1:
            return atoms[0]
        if len(atoms) == 2:
            text = f" {rng.choice(('and', 'and', 'or'))} ".join(atoms)
            return f"not ({text})" if rng.random() < 0.1 else text
        first, rest = atoms[0], atoms[1:]
        inner = f" {rng.choice(('or', 'and'))} ".join(rest)
        if " or " in inner or rng.random() < 0.3:
            inner = f"({inner})"
        if rng.random() < 0.15:
            inner = f"not {inner}" if inner.startswith("(") else f"not ({inner})"
        return f"{first} {rng.choice(('and', 'or'))} {inner}"

    # ---- learned trees -----------------------------------------------------------------

    def tree(self, columns: list[Column], states: list[str], must: str, depth: int,
             indent: str) -> list[str]:
        """A tree of exactly ``depth`` levels on one path; ``must`` is in some leaf."""
        rng = self.rng
        numeric = [c for c in columns if c.feature.kind != "categorical"]
        deep_path = [rng.random() < 0.5 for _ in range(depth)]

        def node(level: int, on_path: bool) -> list[str]:
            if level == depth or (not on_path and rng.random() < 0.6):
                # The leaf at the end of the deepest path always can go on to ``must``.
                return [self._leaf(states, must if on_path else None)]
            column = rng.choice(numeric)
            f = column.feature
            threshold = 0.5 if f.kind == "boolean" else _f32(rng.uniform(f.low, f.high))
            go_left = deep_path[level]
            left = node(level + 1, on_path and go_left)
            right = node(level + 1, on_path and not go_left)
            return ([f"if {column.ref} <= {threshold!r} {{"] + [INDENT + x for x in left]
                    + ["} else {"] + [INDENT + x for x in right] + ["}"])

        return [indent + x for x in node(0, True)]

    def _leaf(self, states: list[str], must: str | None) -> str:
        """A leaf: one next state, or a distribution over 2-4 (probabilities sum to 1)."""
        rng = self.rng
        if rng.random() < 0.45:
            return f"-> {must or rng.choice(states)} samples {rng.randint(1, 60)};"
        picked = rng.sample(states, rng.randint(2, min(4, len(states))))
        if must is not None and must not in picked:
            picked[0] = must
        counts = [rng.randint(1, 30) for _ in picked]
        total = sum(counts)
        parts = ", ".join(f"{s}: {c / total!r}" for s, c in zip(picked, counts))
        return f"-> {{{parts}}} samples {total};"

    def provenance(self, name: str, state: str, depth: int, indent: str) -> list[str]:
        rng = self.rng
        digest = hashlib.sha256(f"{name}/{state}/{rng.random()}".encode()).hexdigest()
        entries = [f'traces "sha256:{digest}";', f"examples {rng.randint(20, 2000)};",
                   f"random_state {rng.randint(0, 2**31 - 1)};", 'sklearn "1.5.2";',
                   'criterion "gini";', f"max_depth {depth};",
                   f"min_samples_leaf {rng.randint(1, 5)};"]
        if rng.random() < 0.3:
            entries.append(f"corrections {rng.randint(1, 12)};")
        return ([indent + "provenance {"] + [indent + INDENT + e for e in entries]
                + [indent + "}"])

    # ---- HFAs --------------------------------------------------------------------------

    def _columns(self, own: tuple[Param, ...], count: int) -> list[Column]:
        rng = self.rng
        chosen: list[Column] = []
        calls: set[str] = set()
        aliases: set[str] = set()
        attempts = 0
        while len(chosen) < count and attempts < 50:
            attempts += 1
            f = rng.choice(FEATURES)
            call = self._call(f.name, f.params, own, keywords=False)
            if call in calls:
                continue
            calls.add(call)
            alias = None
            if f.name in SHORT and (f.params or rng.random() < 0.3):
                alias = SHORT[f.name]
                targets = [a.strip() for a in call[len(f.name) + 1:-1].split(",")
                           if a.strip()[:1].isupper()] if f.params else []
                if targets:
                    alias += "_" + targets[0].lower()
                while alias in aliases:
                    alias += "2"
                aliases.add(alias)
            chosen.append(Column(f, call, alias))
        if not any(c.feature.kind != "categorical" for c in chosen):
            call = "Battery" if "Battery" not in calls else "Speed"
            chosen.append(Column(next(f for f in FEATURES if f.name == call), call, None))
        return chosen

    def _state_binding(self, number: int, own: tuple[Param, ...]
                       ) -> tuple[str, tuple[str, ...], tuple[str, ...]]:
        """(binding text, flags `raised(...)` may test, flags entering the state raises)."""
        rng = self.rng
        if number >= 10 and rng.random() < 0.3:
            # An earlier HFA, so there is no recursion; prefer recent ones (deeper hierarchies).
            low = max(0, number - 150)
            child = self.hfas[rng.randint(low, number - 1)]
            return self._call(child.name, child.params, own), child.flags, ()
        behavior = rng.choice(BEHAVIORS)
        return (self._call(behavior.name, behavior.params, own), behavior.raises,
                behavior.raises)

    def hfa(self, number: int, file_index: int) -> list[str]:
        rng = self.rng
        name = f"{rng.choice(VERBS)}{rng.choice(NOUNS)}{number:04d}"
        params: list[Param] = []
        if rng.random() < 0.45:
            params += [T(n) for n in HFA_PARAM_TARGETS[: rng.randint(1, 2)]]
        if rng.random() < 0.2:
            pname, low, high = rng.choice(HFA_PARAM_FLOATS)
            params.append(Param(pname, "float", low, high))
        own = tuple(params)

        n_states = rng.randint(4, 8)
        names = rng.sample(STATE_NAMES, n_states - 1)
        flag = "failed" if rng.random() < 0.1 else "done"
        names.append(FLAG_STATE_NAMES[flag])
        states: list[State] = []
        for i, state_name in enumerate(names[:-1]):
            binding, flags, raises = self._state_binding(number, own)
            states.append(State(state_name, binding, flags, raises, start=i == 0))
        written = (flag, "arrived") if rng.random() < 0.1 else (flag,)
        states.append(State(names[-1], STOP.name, (), written, written))
        columns = self._columns(own, rng.randint(3, 7))
        hfa_flags = tuple(dict.fromkeys(f for s in states for f in s.raises))

        body: list[str] = []
        # States.
        for s in states:
            text = f"{'start ' if s.start else ''}state {s.name}: {s.binding}"
            if s.written:
                text += " raises " + ", ".join(s.written)
            body.append(text + ";")
        state_names = [s.name for s in states]
        # An any-block: conditions that interrupt every state.
        if rng.random() < 0.5:
            any_flags = tuple(dict.fromkeys(f for s in states for f in s.flags))
            rules = self._rules(columns, any_flags, state_names, None, rng.randint(1, 2))
            if len(rules) == 1:
                body.append(f"any {{ {rules[0]} }}")
            else:
                body += ["any {"] + [INDENT + r for r in rules] + ["}"]
        # Per-state transitions: the chain state[i] -> state[i+1] keeps every state reachable.
        learned_at = rng.randrange(len(states) - 1) if rng.random() < LEARNED_SHARE else -1
        for i, s in enumerate(states[:-1]):
            successor = state_names[i + 1]
            if i == learned_at:
                depth = rng.randint(3, 6)
                body.append(f"from {s.name} learned {{")
                body += self.provenance(name, s.name, depth, INDENT)
                body += self.tree(columns, state_names, successor, depth, INDENT)
                body.append("}")
                self.out.learned_trees += 1
            else:
                rules = self._rules(columns, s.flags, state_names, successor,
                                    rng.choices((1, 2, 3), weights=(60, 32, 8))[0],
                                    exclude=s.name)
                if len(rules) == 1:
                    body.append(f"from {s.name} {{ {rules[0]} }}")
                else:
                    body.append(f"from {s.name} {{")
                    body += [INDENT + r for r in rules]
                    body.append("}")

        # Only the columns some rule or tree reads (an unused one is a warning).
        text = "\n".join(body)
        used = [c for c in columns if self._mentions(text, c.ref)]
        header = f"hfa {name}"
        if own:
            header += "(" + ", ".join(p.text() for p in own) + ")"
        lines = [header + " {"]
        if used:
            uses = [c.use for c in used]
            one_line = INDENT * 2 + "features " + ", ".join(uses) + ";"
            if len(one_line) <= 100:
                lines.append(one_line[len(INDENT):])
            else:
                lines.append(INDENT + "features")
                for j, use in enumerate(uses):
                    lines.append(INDENT * 2 + use + (";" if j == len(uses) - 1 else ","))
        lines += [INDENT + x for x in body]
        lines.append("}")
        self.hfas.append(HfaInfo(name, own, hfa_flags, file_index))
        self.out.states += len(states)
        return lines

    @staticmethod
    def _mentions(text: str, ref: str) -> bool:
        if "(" in ref:
            return ref in text
        return re.search(r"(?<![A-Za-z0-9_])" + re.escape(ref) + r"(?![A-Za-z0-9_(])",
                         text) is not None

    def _rules(self, columns: list[Column], flags: tuple[str, ...], states: list[str],
               successor: str | None, count: int, exclude: str | None = None) -> list[str]:
        rng = self.rng
        others = [s for s in states if s != exclude] or states
        targets = [successor] if successor else []
        targets += [rng.choice(others) for _ in range(count - len(targets))]
        rng.shuffle(targets)
        seen: set[str] = set()
        rules = []
        for target in targets:
            for _ in range(5):
                condition = self.condition(columns, flags)
                if condition not in seen:
                    break
            seen.add(condition)
            rules.append(f"{condition} -> {target};")
        self.out.rules += len(rules)
        return rules

    # ---- controllers and layouts -------------------------------------------------------

    def controllers(self, last_file: str) -> str:
        rng = self.rng
        plain = [h for h in self.hfas if not h.params]
        with_target = [h for h in self.hfas if [p.kind for p in h.params] == ["target"]]
        lines = [f"{MARKER}: controllers, statistics over subordinates and what they direct.",
                 "format 1;", f'import "{last_file}";']
        team_features = [
            "feature AnyCarrying = any(Carrying);",
            "feature AllDone = all(raised(done));",
            "feature RecentlyDone = any(raised(done)) within 100;",
            "feature NearDeposit = count(DistanceTo(Deposit) < 5);",
            "feature ShareSeeing = fraction(SeesBox and not Blocked);",
            "feature MeanBattery = mean(Battery);",
            "feature Closest = min(DistanceTo(Box));",
            "feature MeanHeading = mean(Heading);",
            "feature Urgency: continuous [0, 1];",
            "feature Phase: categorical {gather, deliver, rest};",
        ]
        team_targets = ["target Laggard = argmax(DistanceTo(Home));",
                        "target Helper = closest(Carrying and not Stuck);",
                        "target Weakest = argmin(Battery);"]
        self.team_hfas: dict[str, tuple[str, ...]] = {}
        for team, kinds in (("TeamA", "Bot"), ("TeamB", "Bot"), ("TeamC", "Bot | Scout")):
            lines += ["", f"controller {team} over {kinds} {{"]
            lines += [INDENT + x for x in team_features + team_targets]
            work, carry = rng.choice(plain).name, rng.choice(with_target).name
            hfa_names = ("Gather", "Deliver", "Regroup")
            lines += [
                "",
                INDENT + "hfa Gather {",
                INDENT * 2 + "features AnyCarrying, ShareSeeing, MeanBattery, Phase;",
                INDENT * 2 + f"start state Work: direct {work};",
                INDENT * 2 + f"state Help: direct Goto(Helper);",
                INDENT * 2 + f"state Haul: direct {carry}(Deposit);",
                INDENT * 2 + "state Recharge: direct Goto(Charger);",
                INDENT * 2 + "state Done: Regroup raises done;",
                INDENT * 2 + "any { MeanBattery < 0.15 -> Recharge; }",
                INDENT * 2 + "from Work { AnyCarrying and Phase != rest -> Help; }",
                INDENT * 2 + "from Help {",
                INDENT * 3 + "ShareSeeing >= 0.8 -> Haul;",
                INDENT * 3 + "not AnyCarrying -> Work;",
                INDENT * 2 + "}",
                INDENT * 2 + "from Haul { not AnyCarrying -> Done; }",
                INDENT * 2 + "from Recharge { MeanBattery > 0.9 -> Work; }",
                INDENT + "}",
                INDENT + "hfa Deliver {",
                INDENT * 2 + "features RecentlyDone, n = NearDeposit, Urgency;",
                INDENT * 2 + "start state Go: direct Goto(Deposit);",
                INDENT * 2 + "state Wait: direct Wait(ticks = 20);",
                INDENT * 2 + "state Done: direct Stop raises done;",
                INDENT * 2 + "from Go { n >= 3 or Urgency > 0.7 -> Wait; }",
                INDENT * 2 + "from Wait learned {",
            ]
            lines += self.provenance(team, "Wait", 3, INDENT * 3)
            lines += [
                INDENT * 3 + f"if Urgency <= {_f32(0.35)!r} {{",
                INDENT * 4 + f"if n <= {_f32(2.5)!r} {{",
                INDENT * 5 + "-> Go samples 7;",
                INDENT * 4 + "} else {",
                INDENT * 5 + f"if RecentlyDone <= 0.5 {{ -> Wait samples 12; }} else "
                             "{ -> {Wait: 0.25, Done: 0.75} samples 8; }",
                INDENT * 4 + "}",
                INDENT * 3 + "} else {",
                INDENT * 4 + "-> Done samples 21;",
                INDENT * 3 + "}",
                INDENT * 2 + "}",
                INDENT + "}",
                INDENT + "hfa Regroup {",
                INDENT * 2 + "features Closest, MeanHeading;",
                INDENT * 2 + "start state Come: direct Goto(Laggard);",
                INDENT * 2 + "state Turn: direct Align;",
                INDENT * 2 + "state Done: direct Stop raises done;",
                INDENT * 2 + "from Come { Closest < 2 -> Turn; }",
                INDENT * 2 + "from Turn { MeanHeading > -0.2 and MeanHeading < 0.2 -> Done; }",
                INDENT + "}",
                "}",
            ]
            self.team_hfas[team] = hfa_names
            self.out.controller_hfas += 3
        lines += [
            "",
            "controller Boss over TeamA | TeamB {",
            INDENT + "feature TeamsCarrying = count(AnyCarrying);",
            INDENT + "feature AllTeamsDone = all(AllDone);",
            INDENT + "feature LowestBattery = min(MeanBattery);",
            "",
            INDENT + "hfa Lead {",
            INDENT * 2 + "features TeamsCarrying, AllTeamsDone, LowestBattery;",
            INDENT * 2 + "start state Gather: direct Gather;",
            INDENT * 2 + "state Deliver: direct Deliver;",
            INDENT * 2 + "state Regroup: direct Regroup;",
            INDENT * 2 + "any { LowestBattery < 0.1 -> Regroup; }",
            INDENT * 2 + "from Gather { TeamsCarrying >= 1 -> Deliver; }",
            INDENT * 2 + "from Deliver {",
            INDENT * 3 + "AllTeamsDone -> Regroup;",
            INDENT * 3 + "TeamsCarrying < 1 and not AllTeamsDone -> Gather;",
            INDENT * 2 + "}",
            INDENT * 2 + "from Regroup { AllTeamsDone or LowestBattery > 0.5 -> Gather; }",
            INDENT + "}",
            "}",
        ]
        self.out.controller_hfas += 1
        self.agent_hfa = plain[-1].name
        return "\n".join(lines) + "\n"

    def layouts(self) -> str:
        lines = [f"{MARKER}: hierarchy layouts.", "format 1;", 'import "controllers.hfa";']
        shapes = [("Flat", 25, [("Bot", self.agent_hfa, None)]),
                  ("Teams", 4, [("TeamA", "Gather", 5), ("Bot", self.agent_hfa, None)]),
                  ("Mixed", 2, [("TeamC", "Deliver", 10), ("Scout", self.agent_hfa, None)]),
                  ("ThreeLevels", 1, [("Boss", "Lead", 5), ("TeamA", "Gather", 25),
                               ("Bot", self.agent_hfa, None)])]
        for name, roots, levels in shapes:
            units, agents, controllers = roots, 0, 0
            for level, (_, _, group) in enumerate(levels):
                if group is None:
                    agents = units
                else:
                    controllers += units
                    units *= group
            lines += ["", f"layout {name} {{", f"{INDENT}roots {roots};",
                      f"{INDENT}agents {agents};", f"{INDENT}controllers {controllers};"]
            for depth, (kind, runs, group) in enumerate(levels):
                level = len(levels) - 1 - depth
                over = f" over {group}" if group is not None else ""
                lines.append(f"{INDENT}level {level}: {kind} runs {runs}{over};")
            lines.append("}")
        return "\n".join(lines) + "\n"


def generate(out: Path, seed: int = 20261213, hfas: int = 1000, files: int = 10) -> Generated:
    generated = LibraryWriter(seed, hfas, files).write()
    out.mkdir(parents=True, exist_ok=True)
    for stale in sorted(out.glob("*.hfa")):
        with stale.open(encoding="utf-8", errors="replace") as handle:
            if not handle.readline().startswith(MARKER):
                raise SystemExit(f"refusing to write into {out}: {stale.name} is not a "
                                 "generated benchmark file")
        stale.unlink()
    for name, text in generated.files.items():
        (out / name).write_text(text, encoding="utf-8")
    return generated


# ---- timing ----------------------------------------------------------------------------------


def _median_time(run: Callable[[], object], repeat: int) -> tuple[float, list[float]]:
    """Median wall time of ``run()``; each run starts from a collected heap and drops its result."""
    times = []
    for _ in range(repeat):
        gc.collect()
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
        del result
    return statistics.median(times), times


def _without_gc(run: Callable[[], object]) -> Callable[[], object]:
    def wrapped() -> object:
        gc.disable()
        try:
            return run()
        finally:
            gc.enable()
    return wrapped


def profile(root: Path, top: int = 25) -> str:
    profiler = cProfile.Profile()
    profiler.enable()
    load_library(root)
    profiler.disable()
    text = io.StringIO()
    stats = pstats.Stats(profiler, stream=text)
    stats.sort_stats("cumulative").print_stats(top)
    stats.sort_stats("tottime").print_stats(top)
    return text.getvalue()


HITAB = [sys.executable, "-c", "import sys; from hitab_dsl.cli.entry import main; sys.exit(main())"]


def whole_process(args: list[str], runs: int, cache: Path) -> tuple[float, float, list[float]]:
    """(median wall s, median CPU s, wall times) of `hitab ARGS` in fresh processes, with the
    bytecode cache in ``cache`` (warmed by one uncounted run)."""
    environment = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    environment["PYTHONPYCACHEPREFIX"] = str(cache)
    subprocess.run(HITAB + args, env=environment, capture_output=True)
    walls, cpus = [], []
    for _ in range(runs):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(HITAB + args, env=environment, capture_output=True)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return statistics.median(walls), statistics.median(cpus), walls


def stress_texts(kind: str, n: int) -> str:
    """One HFA of ``n`` states, or ``n`` declarations: the two sizes that once grew
    quadratically (100,000 warnings printed each with a split of the whole file)."""
    if kind == "states":
        lines = ["behavior F;", "feature B: boolean;", "hfa Big {", "    features B;",
                 "    start state S0: F;"]
        lines += [f"    state S{i}: F;" for i in range(1, n)]
        lines += ["    from S0 { B -> S1; }", "}"]
        return "\n".join(lines) + "\n"
    return "".join(f"behavior B{i};\n" for i in range(n))


def stress(scratch: Path, cache: Path) -> None:
    print("\nstress sizes, whole-process `hitab validate` (one run each; a quarter size too):")
    for kind, n, what in (("states", 100_000, "one HFA of 100,000 states (99,999 warnings "
                           "printed)"), ("declarations", 300_000, "300,000 declarations")):
        times = []
        for size in (n // 4, n):
            path = scratch / f"{kind}_{size}.hfa"
            path.write_text(stress_texts(kind, size), encoding="utf-8")
            wall, cpu, _ = whole_process(["validate", str(path)], 1, cache)
            times.append(wall)
            print(f"  {kind:12s} {size:>8,}: {wall:6.2f} s wall, {cpu:6.2f} s CPU")
        print(f"  -> {what}: x4 the size costs x{times[1] / times[0]:.1f} the time")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, help="where to write the library (default: a "
                        "temporary folder, removed afterwards)")
    parser.add_argument("--seed", type=int, default=20261213)
    parser.add_argument("--hfas", type=int, default=1000)
    parser.add_argument("--files", type=int, default=10, help="files the HFAs are spread over")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--profile", action="store_true",
                        help="print cProfile's top costs (also done when over the target)")
    parser.add_argument("--no-stress", action="store_true",
                        help="skip the two stress sizes (100,000 states, 300,000 declarations)")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="hitab-bench-") as scratch:
        root = args.out or Path(scratch) / "library"
        generated = generate(root, args.seed, args.hfas, args.files)
        paths = sorted(root.glob("*.hfa"))
        lines = sum(text.count("\n") for text in generated.files.values())
        size = sum(len(text.encode()) for text in generated.files.values())
        print(f"library: {root}")
        print(f"  {len(paths)} files, {lines:,} lines, {size / 1024:,.0f} KiB; "
              f"{generated.hfas:,} HFAs (+{generated.controller_hfas} in controllers), "
              f"{generated.states:,} states, {generated.rules:,} rules, "
              f"{generated.learned_trees:,} learned trees")

        start = time.perf_counter()
        _building_parser()  # the parser the process uses: loaded from its generated tables
        grammar = time.perf_counter() - start
        start = time.perf_counter()
        build_parser()
        from_grammar = time.perf_counter() - start

        library = load_library(root)
        errors, warnings = library.errors, library.warnings
        print(f"  validates: {len(errors)} errors, {len(warnings)} warnings; "
              f"{len(library.all_hfas()):,} HFAs, {len(library.controllers)} controllers, "
              f"{len(library.layouts)} layouts")
        for diagnostic in (errors + warnings)[:10]:
            print(f"    {diagnostic.path}:{diagnostic.span.line}:{diagnostic.span.column}: "
                  f"{diagnostic.code} {diagnostic.message}")
        need = MIN_LINES * args.hfas // 1000  # 20,000 lines for the default 1,000 HFAs
        assert lines >= need, f"only {lines} lines generated; need {need}"
        assert len(library.all_hfas()) >= args.hfas, "HFAs missing from the loaded library"
        assert not errors, f"the generated library has {len(errors)} errors"

        hfa_count = len(library.all_hfas())
        del library, errors, warnings

        load = lambda: load_library(root)  # noqa: E731
        parse_all = lambda: [parse_file(p) for p in paths]  # noqa: E731
        total, total_runs = _median_time(load, args.runs)
        parse, _ = _median_time(parse_all, args.runs)
        (group_root, starts), = discover([root])
        loaded = load_files(group_root, starts)
        resolve_time, _ = _median_time(lambda: resolve(loaded), args.runs)
        del loaded
        no_gc, _ = _median_time(_without_gc(load), args.runs)
        no_gc_parse, _ = _median_time(_without_gc(parse_all), args.runs)

        met = "met" if total < TARGET_SECONDS else "MISSED"
        print(f"\nload_library, median of {args.runs}: {total:.3f} s "
              f"(runs: {', '.join(f'{t:.3f}' for t in total_runs)}); "
              f"target < {TARGET_SECONDS:.1f} s: {met}")
        print(f"  {lines / total:,.0f} lines/s, {hfa_count / total:,.0f} HFAs/s")
        print(f"  parse   (parse_file over {len(paths)} files): {parse:.3f} s "
              f"({100 * parse / total:.0f}% of the load)")
        print(f"  resolve (names, bindings, checks):    {resolve_time:.3f} s "
              f"({100 * resolve_time / total:.0f}%)")
        print(f"  (the LALR parser, once per process, not counted: loaded from its tables "
              f"{grammar:.3f} s; built from the grammar, as before, {from_grammar:.3f} s)")
        print(f"  for comparison, with Python's cyclic GC off: load {no_gc:.3f} s, parse "
              f"{no_gc_parse:.3f} s -> the GC costs {100 * (1 - no_gc / total):.0f}% of the load")

        if args.profile or total >= TARGET_SECONDS:
            print("\ncProfile of one load_library:")
            print(profile(root))

        cache = Path(scratch) / "pycache"
        tiny = Path(scratch) / "four.hfa"
        tiny.write_text("behavior Forward;\nhfa A {\n    start state S: Forward;\n}\n")
        load = os.getloadavg()[0]
        print(f"\nwhole-process `hitab validate`, median of {args.runs} (bytecode cached; load "
              f"average {load:.2f} on {os.cpu_count()} cores):")
        wall, cpu, walls = whole_process(["validate", str(tiny)], args.runs, cache)
        met = "met" if wall < STARTUP_TARGET else "MISSED"
        print(f"  start-up, a 4-line file: {wall:.3f} s wall ({cpu:.3f} s CPU; runs "
              f"{', '.join(f'{t:.3f}' for t in walls)}); target < {STARTUP_TARGET} s: {met}")
        wall, cpu, walls = whole_process(["validate", str(root)], args.runs, cache)
        print(f"  this library, {lines:,} lines: {wall:.3f} s wall ({cpu:.3f} s CPU; runs "
              f"{', '.join(f'{t:.3f}' for t in walls)}); {lines / wall:,.0f} lines/s")
        if not args.no_stress:
            stress(Path(scratch), cache)
    return 0


if __name__ == "__main__":
    sys.exit(main())
