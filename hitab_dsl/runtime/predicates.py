"""Predicates over a run's step records, for tests (the Sismic way: run, then ask).

Every function takes the list of :class:`~hitab_dsl.runtime.interpreter.StepRecord` a run
returned and an agent index::

    records = interpreter.run(40)
    assert first_tick(records, 0, ("Fetch", "Haul")) is not None
    assert entered(records, 0, "ReturnWithBox", "Grab") == [17]
    assert ("Search",) == states_of(records, 0)[0][:1]
"""

from __future__ import annotations

from typing import Sequence

from hitab_dsl.runtime.interpreter import AgentRecord, StepRecord
from hitab_dsl.runtime.scripted import call_text


def _agent(record: StepRecord, agent: int) -> AgentRecord:
    if not 0 <= agent < len(record.agents):
        raise IndexError(f"tick {record.tick} has {len(record.agents)} agents; no agent {agent}")
    return record.agents[agent]


def states_of(records: Sequence[StepRecord], agent: int) -> list[tuple[str, ...]]:
    """The agent's stack, top to leaf, on every tick."""
    return [_agent(r, agent).states for r in records]


def entered(records: Sequence[StepRecord], agent: int, hfa: str, state: str) -> list[int]:
    """Ticks on which the agent entered ``state`` of ``hfa`` (qualified name): the first tick
    of each visit. A fresh sub-HFA's start state counts as entered on the tick its parent
    entered the state running it (S4), the initial stack on tick 0, and a start state returned
    to after a flag state on the tick after the flag state's (S6), when it becomes current."""
    return [r.tick for r in records
            if any(level.hfa == hfa and level.state == state and level.entered
                   for level in _agent(r, agent).levels)]


def first_tick(records: Sequence[StepRecord], agent: int,
               stack_prefix: Sequence[str]) -> int | None:
    """The first tick whose stack starts with ``stack_prefix`` (top first), or None."""
    prefix = tuple(stack_prefix)
    for r in records:
        if _agent(r, agent).states[:len(prefix)] == prefix:
            return r.tick
    return None


def flags_raised(records: Sequence[StepRecord], agent: int) -> list[tuple[int, tuple[str, ...]]]:
    """(tick, flags) for every tick on which the agent raised flags anywhere in its stack."""
    return [(r.tick, _agent(r, agent).flags) for r in records if _agent(r, agent).flags]


def behaviors(records: Sequence[StepRecord], agent: int) -> list[str | None]:
    """The basic behavior the agent performed on every tick (None: a ``once`` behavior that
    already ran, S7)."""
    return [_agent(r, agent).behavior for r in records]


def trace(records: Sequence[StepRecord], agent: int) -> list[tuple[tuple[str, ...], str | None,
                                                                  tuple[str, ...]]]:
    """(stack, behavior call text, flags) per tick: what the flattened machine predicts."""
    out = []
    for r in records:
        a = _agent(r, agent)
        out.append((a.states, None if a.behavior is None else call_text(a.behavior, a.arguments),
                    a.flags))
    return out
