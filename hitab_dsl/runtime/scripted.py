"""A world whose features are read from a script: the conformance suite's world.

``ScriptedWorld(script, agents=1)`` implements the world protocol of
:mod:`hitab_dsl.runtime.protocol` without any simulation. ``script[t]`` is a dict for tick
``t`` from feature *call text* to value::

    [{"Near": 1, "DistanceTo(Deposit)": 3.5}, {}, {"Near": 0}]

A feature is looked up by ``Name`` or ``Name(arg, ...)``, written with the argument values the
runtime passes (targets by name, numbers as the language writes them, ``true``/``false``): see
:func:`call_text`. A value is a number or bool for every agent, or a sequence with one value per
agent. A feature missing from a tick keeps its last value; before its first mention it reads 0.
After the script ends the last values stay.

``latches`` maps a feature call text to a behavior name: the feature reads 1 (for every agent)
from the tick after any agent performed that behavior. This is how a fixture checks that agents
decide against the world as it was at the start of the tick (S1): an agent's action becomes
visible to the others only after ``advance()``.

Everything the runtime does to the world is recorded: ``acts`` holds one :class:`Act` per
``act()`` call, ``log`` every call in order (``("feature", tick, text, agents)``, ``("act",
tick, text, agents)``, ``("advance", tick)``), so tests can assert which basic behaviors ran,
with which arguments, grouped how, and in which phase (S1, S7, S8).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from hitab_dsl.runtime.protocol import ArgumentValue, Arguments

ScriptValue = float | bool | int | Sequence[float | bool | int]


def argument_text(value: ArgumentValue) -> str:
    """An argument as the language writes it: ``Deposit``, ``2``, ``0.5``, ``true``."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, float, np.integer, np.floating)):
        number = float(value)
        if number.is_integer() and abs(number) < 1e15:
            return str(int(number))
        return repr(number)
    return str(value)


def call_text(name: str, arguments: Arguments = ()) -> str:
    """``Near``, ``DistanceTo(Deposit)``, ``Cruise(0.5)``: the key of a feature or an act."""
    if not arguments:
        return name
    return f"{name}(" + ", ".join(argument_text(a) for a in arguments) + ")"


@dataclass(frozen=True)
class Act:
    """One ``world.act`` call: on which tick, what, and for which agents (in the order given)."""

    tick: int
    behavior: str
    arguments: Arguments
    agents: tuple[int, ...]

    @property
    def text(self) -> str:
        return call_text(self.behavior, self.arguments)


class ScriptedWorld:
    """A world protocol implementation whose features follow ``script``; see the module doc."""

    name = "scripted"

    def __init__(self, script: Sequence[Mapping[str, ScriptValue]], agents: int = 1, *,
                 latches: Mapping[str, str] | None = None):
        if agents < 1:
            raise ValueError(f"The 'agents' parameter of ScriptedWorld must be an int >= 1. "
                             f"Got {agents!r} instead.")
        self.script = [dict(row) for row in script]
        self.agents = agents
        self.latches = dict(latches or {})
        self.tick = 0
        self.acts: list[Act] = []
        self.log: list[tuple[Any, ...]] = []
        self._values: dict[str, np.ndarray] = {}
        self._latched: set[str] = set()
        self._performed: set[str] = set()  # behaviors acted on during the current tick
        self._load(0)

    @property
    def agent_count(self) -> int:
        return self.agents

    # ---- the script --------------------------------------------------------------------------

    def _load(self, tick: int) -> None:
        if tick >= len(self.script):
            return
        for text, value in self.script[tick].items():
            self._values[text] = self._column(text, value)

    def _column(self, text: str, value: ScriptValue) -> np.ndarray:
        if isinstance(value, (list, tuple, np.ndarray)):
            if len(value) != self.agents:
                raise ValueError(f"script value of `{text}` has {len(value)} entries for "
                                 f"{self.agents} agents")
            return np.array([float(v) for v in value], dtype=np.float64)
        return np.full(self.agents, float(value), dtype=np.float64)  # type: ignore[arg-type]

    def value(self, text: str, agent: int = 0) -> float:
        """What feature ``text`` reads for ``agent`` now."""
        if text in self._latched:
            return 1.0
        column = self._values.get(text)
        return 0.0 if column is None else float(column[agent])

    # ---- the protocol ------------------------------------------------------------------------

    def feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> np.ndarray:
        text = call_text(name, arguments)
        agents = np.asarray(agents, dtype=np.int64)
        self.log.append(("feature", self.tick, text, tuple(int(a) for a in agents)))
        if text in self._latched:
            return np.ones(len(agents))
        column = self._values.get(text)
        if column is None:
            return np.zeros(len(agents))
        return column[agents].copy()

    def act(self, behavior: str, arguments: Arguments, agents: np.ndarray) -> None:
        who = tuple(int(a) for a in np.asarray(agents))
        act = Act(self.tick, behavior, tuple(arguments), who)
        self.acts.append(act)
        self.log.append(("act", self.tick, act.text, who))
        self._performed.add(behavior)

    def advance(self) -> None:
        self.log.append(("advance", self.tick))
        for text, behavior in self.latches.items():
            if behavior in self._performed:
                self._latched.add(text)
        self._performed.clear()
        self.tick += 1
        self._load(self.tick)

    # ---- inspection --------------------------------------------------------------------------

    def acts_at(self, tick: int) -> list[Act]:
        return [a for a in self.acts if a.tick == tick]

    def performed(self, agent: int) -> list[tuple[int, str]]:
        """(tick, behavior call text) of every act that included ``agent``."""
        return [(a.tick, a.text) for a in self.acts if agent in a.agents]
