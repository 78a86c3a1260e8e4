"""The paper's recording rule (section 3, "Single-Agent Training"), as a pure function.

In training mode, each time the demonstrator chooses a new behavior the agent records

- the switch ⟨S_t, f_t, S_t+1⟩: in the old state, seeing f_t, go to the new one; and,
- unless S_t+1 runs exactly once, the default ⟨S_t+1, f_t, S_t+1⟩: in the new state, seeing
  the same features, keep doing it.

No change of behavior, no example. A choice made in testing mode is a *correction*: the switch
is recorded with kind ``correction`` (and its default, as above). A correction that names the
state the agent is already in ("no, stay here") is recorded too, as one ⟨S_t, f_t, S_t⟩
correction — otherwise the demonstrator's intervention would leave no trace.

"Runs exactly once" is decided by the caller: a state whose basic behavior is declared
``once``, and a flag state (it returns to the start state at once, docs/semantics.md S6, so its
transition function is never consulted and a default example for it would teach nothing).

That is the ``paper`` rule; :mod:`hitab_dsl.learning.recording` has the others (``stays``
records what the demonstrator shows while keeping a state). A :class:`Recorder` records by
the rule it is given.

Feature values are recorded as the 32-bit floats scikit-learn learns from (it casts every
feature to float32 before fitting, and the tree walker compares float32-cast features): the
trees are exactly those full precision would give, and a trace no longer carries the last bits
of a float64 value. Those bits depend on the machine: sin, cos, arctan2 and the like are not
correctly rounded, and their last bit differs between C libraries and CPUs (glibc's FMA
variants, numpy's AVX-512 routines). With all 17 digits in the trace, the committed patrol
traces regenerated elsewhere with last-digit differences and the trained files, which name
their traces by hash, changed with them (issue 10).

Nothing here touches a world or an interpreter: :class:`Recorder` only numbers the examples it
makes, so the rule can be tested on its own and reused by any front end (notebook, scripted
demonstrator, the training session of :mod:`hitab_dsl.runtime.session`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from hitab_dsl.learning.examples import Example, ExampleKind
from hitab_dsl.learning.ranges import ColumnRange
from hitab_dsl.learning.recording import PAPER, RecordingRule, RuleState


def record(previous: str, chosen: str, features: Mapping[str, float], *, once: bool,
           correction: bool = False) -> list[tuple[str, str, ExampleKind]]:
    """The examples one decision gives, as ``(source, target, kind)`` triples (features f_t).

    ``previous`` is S_t, ``chosen`` is S_t+1, ``once`` says whether S_t+1 runs exactly once,
    ``correction`` whether the choice was made in testing mode.
    """
    kind = ExampleKind.CORRECTION if correction else ExampleKind.SWITCH
    if chosen == previous:
        return [(previous, previous, kind)] if correction else []
    out = [(previous, chosen, kind)]
    if not once:
        out.append((chosen, chosen, ExampleKind.DEFAULT))
    return out


def as_learned(value: float) -> float:
    """``value`` as scikit-learn learns it: rounded to the nearest float32. A value outside the
    float32 range is kept as it is, for training to report (L104) rather than see infinity."""
    rounded = np.float32(value) if abs(value) <= FLOAT32_MAX else None
    return float(rounded) if rounded is not None else float(value)


FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass
class Recorder:
    """Turns the demonstrator's decisions for one agent's HFA into numbered examples.

    ``next_id`` is the id the next example gets; ids increase by one per example. ``rule`` is
    the recording rule (the paper's unless given); ``ranges`` the HFA's column ranges
    (:func:`~hitab_dsl.learning.ranges.column_ranges`), which the ``stays`` rule measures
    moves against.
    """

    hfa: str  # qualified HFA name
    agent: int = 0
    bindings: Mapping[str, str | float | bool] = field(default_factory=dict)
    next_id: int = 0
    rule: RecordingRule = PAPER
    ranges: Mapping[str, ColumnRange] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._follow = RuleState(self.rule, self.ranges)

    def observe(self, tick: int, previous: str, chosen: str, features: Mapping[str, float], *,
                once: bool, correction: bool = False) -> list[Example]:
        """The examples of one tick's decision (maybe none), with ids assigned. Call it for
        every tick the demonstrator decides, keeping the state too (the ``stays`` rule records
        some of those)."""
        out = []
        learned = {k: as_learned(v) for k, v in features.items()}
        for source, target, kind, at, values in self._follow.decide(
                tick, previous, chosen, learned, once=once, correction=correction):
            out.append(Example(self.next_id, at, self.agent, self.hfa, dict(self.bindings),
                               source, target, dict(values), kind))
            self.next_id += 1
        return out
