"""Training examples: what the demonstrator taught, one record per line of a trace file.

An example ⟨S_t, f_t, S_t+1⟩ says: in state ``source`` of ``hfa``, seeing ``features``, go to
``target``. ``kind`` tells how it was recorded (docs/training.md): ``switch`` — the demonstrator
chose a new behavior; ``default`` — the companion ⟨S_t+1, f_t, S_t+1⟩ recorded with a switch
unless S_t+1 runs once (the paper's rule); ``stay`` — ⟨S, f, S⟩ recorded while the demonstrator
kept state S (the ``stays`` rule, :mod:`hitab_dsl.learning.recording`); ``correction`` — a
switch given in testing mode to correct the agent.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field


class ExampleKind(str, enum.Enum):
    SWITCH = "switch"
    DEFAULT = "default"
    CORRECTION = "correction"
    STAY = "stay"


@dataclass(frozen=True)
class Example:
    id: int  # unique within a session or trace file, increasing
    tick: int
    agent: int
    hfa: str  # qualified HFA name
    bindings: dict[str, str | float | bool]  # the HFA's parameters as bound while recording
    source: str  # S_t
    target: str  # S_t+1
    features: dict[str, float]  # by column key, every column of the HFA
    kind: ExampleKind = ExampleKind.SWITCH
    trace: str | None = field(default=None, compare=False)  # file it came from, if any
    line: int | None = field(default=None, compare=False)  # its line in that file
