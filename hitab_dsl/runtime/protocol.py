"""How the runtime talks to a world: by name, over arrays of agents.

A world knows nothing of HFAs and the runtime knows no simulator. Each tick the runtime asks
for feature values (one per agent of a group, computed from the world as it was at the start
of the tick), collects the basic behavior every agent performs, hands them over grouped by
behavior and arguments, and lets the world advance one fixed time step. Both engines — the
reference interpreter here and the batched engine of a later release — use the same worlds.

Argument values arrive in the order of the declared parameters: a target as its name
(``"Deposit"``, ``"NearestVisibleBox"``), a number as a float, a boolean as a bool. Feature
values are floats: booleans 0/1, categorical features the index of the value in the declared
list, continuous and angle features the number itself.
"""

from __future__ import annotations

from typing import Protocol, Sequence, Union, runtime_checkable

import numpy as np

ArgumentValue = Union[str, float, bool]
Arguments = tuple[ArgumentValue, ...]


@runtime_checkable
class World(Protocol):
    """What a world implements for the runtime. ``agents`` are integer index arrays."""

    name: str

    @property
    def agent_count(self) -> int: ...

    def feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> np.ndarray:
        """The value of feature ``name(arguments)`` for each of ``agents`` (float64 array)."""
        ...

    def act(self, behavior: str, arguments: Arguments, agents: np.ndarray) -> None:
        """Make ``agents`` perform ``behavior(arguments)`` during the coming time step."""
        ...

    def advance(self) -> None:
        """Advance the world one fixed time step, applying what ``act`` asked for."""
        ...


class UnknownPrimitive(LookupError):
    """A world was asked for a feature or behavior it does not implement."""

    def __init__(self, kind: str, name: str, known: Sequence[str]):
        from hitab_dsl.diagnostics import did_you_mean

        hint = did_you_mean(name, known)
        super().__init__(f"world has no {kind} `{name}`" + (f"; {hint}" if hint else ""))
        self.kind, self.name = kind, name
