"""Recording rules: which of the demonstrator's decisions become training examples.

In training mode the demonstrator decides on every tick: to switch to another state, or to
keep the current one. A recording rule says which of those decisions are written down as
examples ⟨S, f, S'⟩ (docs/training.md, section 2 "Recording rules"):

``paper``
    Section 3 of the paper, exactly: each switch gives ⟨S_t, f_t, S_t+1⟩ and, unless S_t+1 runs
    once, the default ⟨S_t+1, f_t, S_t+1⟩ at the same features; keeping a state records
    nothing. Every threshold then lies about halfway between where a state is entered and
    where it is left, and where the input that enters a state also leaves it, every default
    contradicts the teacher.
``stays``
    Also what the demonstrator shows while *staying*: each switch gives the same
    ⟨S_t, f_t, S_t+1⟩, but no default at f_t; instead the ticks on which the demonstrator keeps
    a state give ``stay`` examples ⟨S, f, S⟩ — the first kept tick of each stay, then one
    whenever some feature has moved by more than ``moved`` of its declared range since the
    last one recorded (:mod:`hitab_dsl.learning.ranges`), or ``every`` kept ticks, at most
    ``cap`` per stay, so a long stay does not swamp the switches; and with ``before``, the last
    tick kept before a switch (it pins the threshold to where the demonstrator switched). A
    correction, after which the demonstrator hands back at once, keeps the paper's default
    only for a state that has shown no stay yet (without it, a state entered by corrections
    alone would learn to leave at once); otherwise the default would teach "stay here" at the
    very features where the teacher left the previous state, which in a world whose features
    move smoothly contradicts the teacher most of the time (measured: 63% of such defaults,
    benchmarks/learning_curves.py --corrections).
``custom``
    A trace written by another program, which records its own way (``hitab traces header
    --recording custom``); its parameters are whatever it says, and are compared, not used.

A rule is written ``paper``, ``stays`` or ``stays(moved=0.05, cap=8, every=0, before=true)``
(the CLI's ``--recording``), and stored in a trace header as a JSON object
(``{"rule": "stays", "moved": 0.05, ...}``), so a trace says which rule made it and ``hitab
train`` refuses to mix rules silently. :func:`derive` turns the examples of any rule into
those the ``paper`` rule would have recorded from the same decisions (the paper's default has
the switch's own features), so a trace recorded with ``stays`` can still reproduce the paper.

Nothing here touches a world or a session: :class:`RuleState` follows one agent's decisions
(:class:`~hitab_dsl.learning.recorder.Recorder` holds one) and says which examples each gives.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields, replace
from typing import Any, Iterable, Mapping

from hitab_dsl.learning.examples import Example, ExampleKind
from hitab_dsl.learning.ranges import ColumnRange

RULES = ("paper", "stays", "custom")


class RecordingError(ValueError):
    """A recording rule that cannot be read; the message says what and how to write it."""


@dataclass(frozen=True)
class RecordingRule:
    """A recording rule (see the module docstring). ``every``, ``moved``, ``cap`` and
    ``before`` are those of ``stays``; ``params`` holds a ``custom`` rule's own entries."""

    rule: str = "paper"
    every: int = 0  # stays: one every this many kept ticks (0: not by count)
    moved: float = 0.0  # stays: one when a feature moved this share of its range (0: not)
    cap: int = 0  # stays: at most this many per stay, the first kept tick included (0: none)
    before: bool = False  # stays: the last kept tick before a switch, beyond the cap
    params: tuple[tuple[str, Any], ...] = field(default=())  # custom: (name, value) pairs

    def __post_init__(self) -> None:
        if self.rule not in RULES:
            raise RecordingError(f"unknown recording rule `{self.rule}`; the rules are "
                                 + ", ".join(RULES))
        if self.rule != "stays" and (self.every or self.moved or self.cap or self.before):
            raise RecordingError(f"the `{self.rule}` rule takes no every, moved, cap or before; "
                                 "those are the `stays` rule's")
        if self.rule != "custom" and self.params:
            raise RecordingError(f"the `{self.rule}` rule takes no "
                                 + ", ".join(k for k, _ in self.params))
        for name, low in (("every", 0), ("cap", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise RecordingError(f"`{name}` of the stays rule must be a whole number >= "
                                     f"{low}; got {value!r}")
        if isinstance(self.moved, bool) or not isinstance(self.moved, (int, float)) or \
                not (math.isfinite(self.moved) and 0 <= self.moved <= 1):
            raise RecordingError(f"`moved` of the stays rule is a share of each feature's range, "
                                 f"in [0, 1]; got {self.moved!r}")
        if not isinstance(self.before, bool):
            raise RecordingError(f"`before` of the stays rule is true or false; got "
                                 f"{self.before!r}")

    # ---- text and JSON -----------------------------------------------------------------

    def __str__(self) -> str:
        if self.rule == "stays":
            return (f"stays(moved={_number(self.moved)}, cap={self.cap}, every={self.every}, "
                    f"before={'true' if self.before else 'false'})")
        if self.rule == "custom" and self.params:
            return "custom(" + ", ".join(f"{k}={_value_text(v)}" for k, v in self.params) + ")"
        return self.rule

    def to_json(self) -> dict[str, Any]:
        """The trace header's ``recording`` object."""
        out: dict[str, Any] = {"rule": self.rule}
        if self.rule == "stays":
            out.update(every=self.every, moved=float(self.moved), cap=self.cap,
                       before=self.before)
        elif self.rule == "custom":
            out.update(dict(self.params))
        return out

    @classmethod
    def from_json(cls, value: Any) -> "RecordingRule":
        """Read a header's ``recording`` object; raises RecordingError saying what is wrong."""
        if not isinstance(value, dict):
            raise RecordingError("`recording` must be an object such as {\"rule\": \"paper\"}")
        rule = value.get("rule")
        if not isinstance(rule, str):
            raise RecordingError("`recording` needs a `rule`: " + ", ".join(RULES))
        rest = {k: v for k, v in value.items() if k != "rule"}
        return cls._make(rule, rest)

    @classmethod
    def _make(cls, rule: str, rest: Mapping[str, Any]) -> "RecordingRule":
        if rule not in RULES:
            from hitab_dsl.diagnostics import did_you_mean

            hint = did_you_mean(rule, RULES)
            raise RecordingError(f"unknown recording rule `{rule}`"
                                 + (f"; {hint}" if hint else "; the rules are "
                                    + ", ".join(RULES)))
        if rule == "custom":
            for k, v in rest.items():
                if not _NAME.match(k) or not isinstance(v, (str, int, float, bool)):
                    raise RecordingError(f"custom recording entry `{k}`: names are identifiers, "
                                         "values strings, numbers or booleans")
            return cls("custom", params=tuple(sorted(rest.items())))
        known = {f.name for f in fields(cls)} - {"rule", "params"}
        for k in rest:
            if k not in known or rule != "stays":
                from hitab_dsl.diagnostics import did_you_mean

                hint = did_you_mean(k, sorted(known)) if rule == "stays" else None
                raise RecordingError(f"the `{rule}` rule has no `{k}`"
                                     + (f"; {hint}" if hint else
                                        "" if rule != "stays" else "; it takes "
                                        + ", ".join(sorted(known))))
        if rule == "stays":
            base = STAYS
            return replace(base, **rest) if rest else base
        return cls(rule)

    @classmethod
    def parse(cls, text: str) -> "RecordingRule":
        """``paper``, ``stays``, ``stays(moved=0.05, cap=8)``, ``custom(tool=mine)``: what
        ``--recording`` takes. Parameters left out take the ``stays`` defaults
        (:data:`STAYS`). Raises RecordingError."""
        match = re.fullmatch(r"\s*([A-Za-z_]\w*)\s*(?:\((.*)\))?\s*", text)
        if match is None:
            raise RecordingError(f"recording rule `{text}`: write a name such as `stays`, or "
                                 "`stays(moved=0.05, cap=8)`")
        name, inside = match.group(1), match.group(2)
        rest: dict[str, Any] = {}
        if inside is not None and inside.strip():
            for part in inside.split(","):
                key, sep, raw = part.partition("=")
                key, raw = key.strip(), raw.strip()
                if not sep or not _NAME.match(key) or not raw:
                    raise RecordingError(f"recording rule `{text}`: write each parameter as "
                                         "name=value, separated by commas")
                if key in rest:
                    raise RecordingError(f"recording rule `{text}`: `{key}` is given twice")
                rest[key] = _parse_value(raw)
        return cls._make(name, rest)

    # ---- what one decision records -------------------------------------------------------

    @property
    def records_stays(self) -> bool:
        return self.rule == "stays"


def _number(value: float) -> str:
    return repr(float(value)).removesuffix(".0") if float(value).is_integer() else repr(value)


def _value_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


_NAME = re.compile(r"^[A-Za-z_]\w*$")


def _parse_value(raw: str) -> Any:
    lowered = raw.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    try:
        return int(raw)
    except ValueError:
        pass
    try:
        value = float(raw)
    except ValueError:
        return raw
    if not math.isfinite(value):
        raise RecordingError(f"`{raw}` is not a finite number")
    return value


PAPER = RecordingRule("paper")
"""The paper's rule (section 3)."""

STAYS = RecordingRule("stays", every=0, moved=0.1, cap=8, before=True)
"""The ``stays`` rule as the learning curves measured it (docs/training.md, section 7): of the
variants ``benchmarks/learning_curves.py --explore`` measures, ``before`` is what raises
agreement; ``moved`` and ``cap`` mostly change how many examples are recorded."""

DEFAULT_RECORDING = STAYS
"""The rule a session records by when none is given (docs/training.md says why)."""


def as_rule(value: "RecordingRule | str | None") -> RecordingRule:
    """A rule from a rule, its text (:meth:`RecordingRule.parse`) or None (the default)."""
    if value is None:
        return DEFAULT_RECORDING
    if isinstance(value, RecordingRule):
        return value
    if isinstance(value, str):
        return RecordingRule.parse(value)
    raise RecordingError(f"a recording rule is a RecordingRule or its text, such as 'stays'; "
                         f"got {value!r}")


# ---- following one agent's decisions --------------------------------------------------------

Decision = tuple[str, str, ExampleKind, int, dict[str, float]]
"""(source, target, kind, tick, features) of one example to record."""


@dataclass
class RuleState:
    """One agent's decisions under ``rule``: :meth:`decide` says which examples a tick's
    decision records. A *stay* is a run of consecutive ticks on which the demonstrator keeps
    one state; it ends with a switch, a correction, or any tick the demonstrator does not
    decide (testing mode: the next decision comes after a gap in the ticks)."""

    rule: RecordingRule
    ranges: Mapping[str, ColumnRange] = field(default_factory=dict)
    _state: str | None = None  # the state of the stay under way
    _last_tick: int | None = None  # the last tick decided
    _count: int = 0  # stay examples recorded in this stay (the cap counts them)
    _since: int = 0  # kept ticks since the last stay example
    _recorded: dict[str, float] | None = None  # features of the last stay example
    _recorded_tick: int | None = None
    _kept: tuple[int, dict[str, float]] | None = None  # the last kept tick of this stay
    # States with a stay (or default) example recorded: a correction into one of these gets
    # no default (see the module doc).
    _stayed: set[str] = field(default_factory=set)

    def decide(self, tick: int, previous: str, chosen: str, features: Mapping[str, float], *,
               once: bool, correction: bool = False) -> list[Decision]:
        """The examples of one decision: ``previous`` is S_t, ``chosen`` S_t+1, ``once``
        whether S_t+1 runs exactly once, ``correction`` whether it was made in testing mode."""
        f = dict(features)
        continuing = (self._state == previous and self._last_tick is not None
                      and tick == self._last_tick + 1)
        if not continuing:
            self._start(previous)
        self._last_tick = tick
        kind = ExampleKind.CORRECTION if correction else ExampleKind.SWITCH
        if chosen == previous:
            if correction:  # "no, stay here": recorded as one correction, as the paper rule
                self._start(previous)
                return [(previous, previous, kind, tick, f)]
            return self._kept_tick(tick, previous, f, once)
        out: list[Decision] = []
        if self.rule.records_stays:
            if self.rule.before and self._kept is not None and self._kept[0] != self._recorded_tick:
                kept_tick, kept = self._kept
                out.append((previous, previous, ExampleKind.STAY, kept_tick, kept))
                self._stayed.add(previous)
            out.append((previous, chosen, kind, tick, f))
            if correction and not once and chosen not in self._stayed:
                # The demonstrator hands back at once: no stay will show what to keep doing
                # in the corrected state; one that has shown none yet gets the paper's default
                # (entered by corrections alone, it would otherwise learn to leave at once).
                out.append((chosen, chosen, ExampleKind.DEFAULT, tick, f))
                self._stayed.add(chosen)
        else:
            out.append((previous, chosen, kind, tick, f))
            if not once:
                out.append((chosen, chosen, ExampleKind.DEFAULT, tick, f))
        self._start(chosen)
        return out

    def _start(self, state: str | None) -> None:
        self._state = state
        self._count = self._since = 0
        self._recorded = None
        self._recorded_tick = None
        self._kept = None

    def _kept_tick(self, tick: int, state: str, f: dict[str, float],
                   once: bool) -> list[Decision]:
        rule = self.rule
        if not rule.records_stays or once:
            return []
        self._kept = (tick, f)
        self._since += 1
        if rule.cap and self._count >= rule.cap:
            return []
        due = self._recorded is None
        if not due and rule.every and self._since >= rule.every:
            due = True
        if not due and rule.moved and self._moved(f) > rule.moved:
            due = True
        if not due:
            return []
        self._count += 1
        self._since = 0
        self._recorded = f
        self._recorded_tick = tick
        self._stayed.add(state)
        return [(state, state, ExampleKind.STAY, tick, f)]

    def _moved(self, f: Mapping[str, float]) -> float:
        """The largest move of any feature since the last stay example, as a share of its
        declared range (a feature without a declared range: one unit is all of it)."""
        last = self._recorded or {}
        worst = 0.0
        for key, value in f.items():
            if key not in last:
                continue
            column = self.ranges.get(key)
            if column is None:
                d = abs(float(value) - float(last[key]))
            else:
                d = column.distance(value, last[key])
            worst = max(worst, d)
        return worst


# ---- deriving one rule's examples from another's -------------------------------------------


EVERY_DECISION = RecordingRule("stays", every=1)
"""``stays(every=1)``: a stay example for every tick the demonstrator kept a state, so the
trace holds every decision, and any rule's examples can be derived from it (:func:`derive`)."""


def holds_every_decision(rule: RecordingRule) -> bool:
    """Whether examples recorded by ``rule`` hold every decision of training mode."""
    return rule.rule == "stays" and rule.every == 1 and rule.cap == 0


def derivable(source: RecordingRule, target: RecordingRule) -> bool:
    """Whether :func:`derive` can turn ``source``'s examples into ``target``'s."""
    return source == target or target.rule == "paper" and source.rule != "custom" or \
        holds_every_decision(source) and target.rule != "custom"


def derive(examples: Iterable[Example], target: RecordingRule, *, source: RecordingRule,
           once: Mapping[str, bool], ranges: Mapping[str, ColumnRange] | None = None
           ) -> list[Example]:
    """The examples ``target`` would have recorded from the decisions behind ``examples`` (one
    demonstration, as recorded by ``source``), where that is exact:

    - to the ``paper`` rule, from any rule's: switches and corrections kept, stays and
      defaults dropped, each switch's default ⟨S_t+1, f_t, S_t+1⟩ added (same tick, same
      features) unless S_t+1 runs once (``once`` maps each state to that);
    - to any rule, from examples that hold every decision (:data:`EVERY_DECISION`): the
      decisions replayed through ``target`` (``ranges``: the HFA's column ranges, which
      ``moved`` is measured against).

    Ids are numbered afresh in order; each example keeps the trace and line of the one it came
    from. Raises RecordingError when the derivation is not exact."""
    examples = list(examples)
    if source == target:
        return examples
    if not derivable(source, target):
        raise RecordingError(
            f"examples recorded by `{source}` cannot be turned into those of `{target}`: only "
            "the paper rule's can be derived from any rule's, and any rule's from a trace "
            "that holds every decision (recorded with `stays(every=1)`)")
    out: list[Example] = []
    if target.rule == "paper":
        for e in examples:
            if e.kind in (ExampleKind.STAY, ExampleKind.DEFAULT):
                continue
            out.append(replace(e, id=len(out)))
            if e.target != e.source and not once.get(e.target, False):
                out.append(replace(e, id=len(out), source=e.target, kind=ExampleKind.DEFAULT))
        return out
    follow: dict[int, RuleState] = {}
    kept: dict[tuple[int, int], Example] = {}  # (agent, tick) -> the stay recorded then
    for e in examples:
        state = follow.setdefault(e.agent, RuleState(target, ranges or {}))
        if e.kind is ExampleKind.STAY:
            kept[(e.agent, e.tick)] = e
            decided = state.decide(e.tick, e.source, e.source, e.features,
                                   once=once.get(e.source, False))
        else:
            decided = state.decide(e.tick, e.source, e.target, e.features,
                                   once=once.get(e.target, False),
                                   correction=e.kind is ExampleKind.CORRECTION)
        for source_state, target_state, kind, tick, features in decided:
            origin = kept.get((e.agent, tick), e) if kind is ExampleKind.STAY else e
            out.append(replace(origin, id=len(out), tick=tick, source=source_state,
                               target=target_state, kind=kind, features=dict(features)))
    return out


__all__ = ["DEFAULT_RECORDING", "EVERY_DECISION", "PAPER", "RULES", "RecordingError",
           "RecordingRule", "RuleState", "STAYS", "as_rule", "derivable", "derive",
           "holds_every_decision"]
