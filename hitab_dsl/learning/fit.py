"""Learning the transition functions: one decision tree per state (paper section 3).

"For a given state S_i, HiTAB takes all examples of the form ⟨S_i, f_t, S_j⟩ and reduces them
to ⟨f_t, S_j⟩", then fits a classifier with the f_t as data and the S_j as labels: here a
scikit-learn ``DecisionTreeClassifier`` (probabilistic leaves), seeded, one per source state.

:class:`StateTrees` follows the scikit-learn estimator contract: ``__init__`` only stores its
parameters, ``fit`` returns the estimator, learned attributes end in ``_``. ``refit`` relearns
only the states it is given (after corrections or unlearning); every other tree stays the very
same object.

Choices:

- X holds the HFA's columns in the order of its ``features`` line (float64; scikit-learn casts
  to float32, and so does the walker of :mod:`hitab_dsl.learning.trees`).
- y holds the *index* of the next state in the HFA's declaration order, so each tree's
  ``classes_`` are in declaration order and scikit-learn's ``predict`` breaks ties towards the
  state declared first — the same choice as the runtime's ``argmax`` (docs/semantics.md S9).
  ``classes_of(state)`` gives the names.
- A state with examples gets a tree, also when the HFA has hand-written rules for it: the
  learned tree replaces them (reported), as demonstrating an HFA whose rules were written by
  hand retrains it (the paper compares trained and hand-coded behaviors). States without
  examples keep their rules or earlier learned tree. Flag states never decide (S6), so
  examples from them are reported and not learned.
- Nothing here predicts with scikit-learn: predictions come from the exported arrays
  (:mod:`hitab_dsl.learning.export` -> :func:`hitab_dsl.learning.trees.from_ast`).

Diagnostics (``L1xx`` errors, ``WL1xx`` warnings; a diagnostic's severity is read from a
leading ``W``) point at the trace file and line of the example when it came from a trace,
else at the state's declaration in the .hfa file:

========  =====================================================================================
L101      an example of another HFA
L102      a source or next state that is not a state of the HFA (BAD-INPUTS 36)
L103      missing or unknown feature columns, or a value that is not a number
L104      a NaN, infinite, or beyond-float32 feature value (BAD-INPUTS 34)
L105      no examples at all
WL131     a state with no examples: it stays in itself (BAD-INPUTS 31)
WL132     every example of a state gives one next state: a one-leaf tree (BAD-INPUTS 32)
WL133     contradictory examples: same features, different next states (BAD-INPUTS 33)
WL134     a feature constant over a state's examples (BAD-INPUTS 35)
WL135     features identical over a state's examples (BAD-INPUTS 35)
WL136     a state with hand-written rules learned from examples: the tree replaces the rules
WL137     examples of a flag state: not learned (a flag state never decides)
========  =====================================================================================
"""

from __future__ import annotations

import numbers
from collections import defaultdict
from typing import Iterable, Sequence

import numpy as np
import sklearn
from sklearn.base import BaseEstimator
from sklearn.tree import DecisionTreeClassifier

from hitab_dsl.diagnostics import Diagnostic, HitabError, Span, did_you_mean
from hitab_dsl.language.parser import MAX_NESTING
from hitab_dsl.learning.examples import Example, ExampleKind
from hitab_dsl.model import model as m

CRITERIA = ("gini", "entropy", "log_loss")
FLOAT32_MAX = float(np.finfo(np.float32).max)
_SHOWN = 8  # ticks / ids listed in one message
_PLAIN = frozenset({float, int, bool})  # fast path of the number check (ABC checks are slow)


class TrainingError(HitabError):
    """Training cannot go on: ``diagnostics`` holds every error found (and the warnings)."""


MAX_TREE_DEPTH = MAX_NESTING - 4
"""The deepest learned tree: written out, a tree of depth d nests d + 4 levels of braces in a
controller's HFA (controller, hfa, from, the splits, a distribution leaf), and a .hfa file
nests at most MAX_NESTING (E107)."""


class StateTrees(BaseEstimator):
    """One ``DecisionTreeClassifier`` per source state of an HFA.

    Parameters are those of the trees: ``random_state`` (always an integer: training is
    seeded and the seed is written with the result), ``criterion``, ``min_samples_leaf``,
    ``max_depth``.

    Learned attributes:

    - ``hfa_``: the HFA (:class:`~hitab_dsl.model.model.HfaDef`);
    - ``columns_``: the column keys, in order (the columns of X);
    - ``states_``: the HFA's states in declaration order (class index -> state name);
    - ``trees_``: state -> fitted ``DecisionTreeClassifier``, for the states learned;
    - ``examples_``: state -> the examples its tree was fitted on;
    - ``targets_``: every next state some example names (states the agent was taught to enter);
    - ``single_leaf_``, ``empty_``: states with a one-leaf tree / with no examples;
    - ``diagnostics_``: every warning of the last fit and refits, sorted;
    - ``sklearn_version_``: the scikit-learn that fitted the trees.
    """

    def __init__(self, random_state: int = 0, criterion: str = "gini",
                 min_samples_leaf: int = 1, max_depth: int | None = None):
        self.random_state = random_state
        self.criterion = criterion
        self.min_samples_leaf = min_samples_leaf
        self.max_depth = max_depth

    # ---- the estimator API ---------------------------------------------------------------

    def fit(self, examples: Iterable[Example], hfa: m.HfaDef) -> "StateTrees":
        """Learn a tree for every state of ``hfa`` from ``examples``; raises TrainingError."""
        self._check_params()
        examples = list(examples)
        self.hfa_ = hfa
        self.columns_ = tuple(c.key for c in hfa.columns)
        self.states_ = tuple(hfa.states)
        if not examples:
            raise TrainingError([Diagnostic(
                "L105", f"no examples to learn hfa `{hfa.qualified}` from", hfa.path, hfa.span,
                hint="demonstrate in training mode first, or give trace files that hold "
                     f"examples of `{hfa.qualified}`")])
        trees, used, diagnostics = self._learn(examples, self.states_)
        self.trees_: dict[str, DecisionTreeClassifier] = {
            s: trees[s] for s in self.states_ if s in trees}
        self.examples_: dict[str, list[Example]] = {s: used[s] for s in self.states_ if s in used}
        self._state_diagnostics = diagnostics
        self._finish(examples)
        return self

    def refit(self, examples: Iterable[Example], states: Iterable[str]) -> "StateTrees":
        """Relearn only ``states`` from ``examples`` (the full current list); the trees of all
        other states are left exactly as they are (the same objects)."""
        if not hasattr(self, "trees_"):
            raise ValueError("This StateTrees instance is not fitted yet. Call 'fit' with the "
                             "examples and the HFA before 'refit'.")
        examples = list(examples)
        wanted = set(states)
        unknown = sorted(wanted - set(self.states_))
        if unknown:
            raise ValueError(f"The 'states' parameter of StateTrees.refit must name states of "
                             f"`{self.hfa_.qualified}`. Got {unknown!r} instead.")
        order = tuple(s for s in self.states_ if s in wanted)
        trees, used, diagnostics = self._learn(examples, order)
        for state in order:  # commit only after every state learned without error
            self.trees_.pop(state, None)
            self.examples_.pop(state, None)
            self._state_diagnostics.pop(state, None)
            if state in trees:
                self.trees_[state] = trees[state]
            if state in used:
                self.examples_[state] = used[state]
            if state in diagnostics:
                self._state_diagnostics[state] = diagnostics[state]
        self.trees_ = {s: self.trees_[s] for s in self.states_ if s in self.trees_}
        self.examples_ = {s: self.examples_[s] for s in self.states_ if s in self.examples_}
        self._finish(examples)
        return self

    def classes_of(self, state: str) -> tuple[str, ...]:
        """The next states of ``state``'s tree, in its ``classes_`` order."""
        tree = self.trees_[state]
        return tuple(self.states_[int(c)] for c in tree.classes_)

    def counts(self) -> dict[str, int]:
        """Examples learned per state, in declaration order."""
        return {s: len(e) for s, e in self.examples_.items()}

    # ---- internals -----------------------------------------------------------------------

    def _check_params(self) -> None:
        def bad(name: str, expected: str) -> ValueError:
            return ValueError(f"The '{name}' parameter of StateTrees must be {expected}. "
                              f"Got {getattr(self, name)!r} instead.")

        rs = self.random_state
        if isinstance(rs, bool) or not isinstance(rs, numbers.Integral) or not 0 <= rs < 2**32:
            raise bad("random_state", "an int in the range [0, 4294967295] (training is always "
                      "seeded)")
        if self.criterion not in CRITERIA:
            raise bad("criterion", "a str among {'gini', 'entropy', 'log_loss'}")
        msl = self.min_samples_leaf
        if isinstance(msl, bool) or not isinstance(msl, numbers.Integral) or msl < 1:
            raise bad("min_samples_leaf", "an int in the range [1, inf)")
        md = self.max_depth
        if md is not None and (isinstance(md, bool) or not isinstance(md, numbers.Integral)
                               or md < 1):
            raise bad("max_depth", "an int in the range [1, inf) or None")

    def _finish(self, examples: list[Example]) -> None:
        targets = {e.target for e in examples}
        self.targets_ = tuple(s for s in self.states_ if s in targets)
        self.single_leaf_ = tuple(s for s, t in self.trees_.items() if t.tree_.node_count == 1)
        self.empty_ = tuple(s for s in self.states_ if s not in self.trees_)
        self.sklearn_version_ = sklearn.__version__
        every = dict.fromkeys(d for s in self.states_ for d in self._state_diagnostics.get(s, ()))
        hfa = self.hfa_
        for state in self.states_:
            decl = hfa.states[state]
            # A state the agent can be in (the start, or taught to enter) that nothing leads
            # out of: no examples, rules or earlier tree. Flag states never decide.
            if (state not in self.examples_ and (state == hfa.start or state in targets)
                    and state not in hfa.rules and state not in hfa.learned
                    and not decl.is_flag_state and len(hfa.states) > 1):
                every[Diagnostic(
                    "WL131", f"state `{state}` has no examples: once entered, it stays in "
                    "itself", hfa.path, decl.span,
                    hint="demonstrate a switch away from it, or write rules for it")] = None
        self.diagnostics_ = sorted(every, key=lambda d: (*d.sort_key(), d.message))

    def _learn(self, examples: list[Example], states: Sequence[str]
               ) -> tuple[dict[str, DecisionTreeClassifier], dict[str, list[Example]],
                          dict[str, list[Diagnostic]]]:
        hfa = self.hfa_
        wanted = set(states)
        relevant = [e for e in examples if e.source in wanted or e.source not in hfa.states]
        X, errors = _matrix(relevant, hfa, self.columns_)
        if errors:
            raise TrainingError(sorted(errors, key=Diagnostic.sort_key))
        by_state: dict[str, list[int]] = defaultdict(list)
        for i, example in enumerate(relevant):
            by_state[example.source].append(i)
        index = {s: i for i, s in enumerate(self.states_)}
        trees: dict[str, DecisionTreeClassifier] = {}
        used: dict[str, list[Example]] = {}
        diagnostics: dict[str, list[Diagnostic]] = {}
        for state in states:
            found: list[Diagnostic] = []
            diagnostics[state] = found
            rows = by_state.get(state, [])
            mine = [relevant[i] for i in rows]
            decl = hfa.states[state]
            if mine and state in hfa.rules:  # learned all the same: the tree replaces them
                found.append(Diagnostic(
                    "WL136", f"state `{state}` has hand-written rules; the tree learned from "
                    f"its {_n(mine, 'example')} replaces them", hfa.path, decl.span,
                    hint="unlearn its examples to keep the rules"))
            if mine and decl.is_flag_state:
                found.append(_at(mine[0], hfa, "WL137", f"{_n(mine, 'example')} of flag state "
                                 f"`{state}` are not learned: a flag state returns to the start "
                                 "state at once and never decides", None))
                continue
            if not mine:  # reported by _finish (WL131), which sees every state
                continue
            # An HFA that observes nothing still learns next-state frequencies: one leaf (a
            # constant stand-in column, which no split can use and no export mentions).
            x = X[rows] if X.shape[1] else np.zeros((len(rows), 1))
            y = np.array([index[e.target] for e in mine], dtype=np.int64)
            # Never deeper than a .hfa file can nest: the limit only stops splitting, so a tree
            # that stays above it is exactly the tree an unlimited fit gives.
            limit = MAX_TREE_DEPTH if self.max_depth is None else min(self.max_depth,
                                                                      MAX_TREE_DEPTH)
            tree = DecisionTreeClassifier(random_state=self.random_state,
                                          criterion=self.criterion,
                                          min_samples_leaf=self.min_samples_leaf,
                                          max_depth=limit)
            tree.fit(x, y)
            trees[state] = tree
            used[state] = mine
            capped = self.max_depth is None or self.max_depth > MAX_TREE_DEPTH
            if capped and tree.get_depth() >= MAX_TREE_DEPTH:
                found.append(Diagnostic(
                    "WL138", f"the tree of state `{state}` reached depth {MAX_TREE_DEPTH}, the "
                    "deepest a .hfa file holds; deeper splits were not learned", hfa.path,
                    decl.span, hint="many contradictory examples make deep trees: give "
                    "min_samples_leaf (--min-samples-leaf) or a smaller max_depth (--max-depth)"))
            found.extend(self._check_state(state, mine, x, y))
        return trees, used, diagnostics

    def _check_state(self, state: str, mine: list[Example], x: np.ndarray,
                     y: np.ndarray) -> list[Diagnostic]:
        hfa = self.hfa_
        out: list[Diagnostic] = []
        decl = hfa.states[state]
        distinct = np.unique(y)
        if len(distinct) == 1:
            only = self.states_[int(distinct[0])]
            out.append(Diagnostic(
                "WL132", f"all {_n(mine, 'example')} of state `{state}` go to `{only}`: a "
                "one-leaf tree", hfa.path, decl.span,
                hint=None if only != state else "the state never leaves itself; demonstrate a "
                "switch away from it"))
            return out
        if not self.columns_:
            return out
        x32 = x.astype(np.float32) + np.float32(0.0)  # as the tree sees them; -0.0 is 0.0
        # Contradictions: identical vectors with several labels.
        group = _row_groups(x32)
        pairs = np.unique(group * len(self.states_) + y) // len(self.states_)
        labels_per_group = np.bincount(pairs, minlength=int(group.max()) + 1)
        bad_groups = np.flatnonzero(labels_per_group > 1)
        if len(bad_groups):
            offending = [mine[i] for i in np.flatnonzero(np.isin(group, bad_groups))]
            out.append(_at(offending[0], hfa, "WL133",
                           f"state `{state}`: {len(bad_groups)} feature "
                           f"vector{'s' if len(bad_groups) != 1 else ''} "
                           f"{'have' if len(bad_groups) != 1 else 'has'} contradictory next "
                           f"states ({_n(offending, 'example')}, ticks "
                           f"{_list(sorted({e.tick for e in offending}))})",
                           "the tree gives these vectors a mixed leaf; unlearn the wrong "
                           "examples (by id or tick range) if they were mistakes"))
        low, high = x32.min(axis=0), x32.max(axis=0)
        constant = [self.columns_[j] for j in np.flatnonzero(low == high)]
        if constant:
            out.append(Diagnostic(
                "WL134", f"state `{state}`: feature{'s' if len(constant) > 1 else ''} "
                + ", ".join(f"`{c}`" for c in constant)
                + f" {'are' if len(constant) > 1 else 'is'} constant over its "
                f"{_n(mine, 'example')}", hfa.path, decl.span,
                hint="they cannot separate anything; demonstrate where they differ or trim them"))
        column_group = _row_groups(x32.T)
        seen: dict[int, list[str]] = defaultdict(list)
        for j, g in enumerate(column_group):
            seen[int(g)].append(self.columns_[j])
        duplicated = [cols for cols in seen.values() if len(cols) > 1]
        if duplicated:
            groups = "; ".join(" = ".join(f"`{c}`" for c in cols) for cols in duplicated)
            out.append(Diagnostic(
                "WL135", f"state `{state}`: identical features over its examples: {groups}",
                hfa.path, decl.span,
                hint="which of them a split tests then depends on random_state"))
        return out


# ---- helpers ------------------------------------------------------------------------------------


def _matrix(examples: list[Example], hfa: m.HfaDef, keys: tuple[str, ...]
            ) -> tuple[np.ndarray, list[Diagnostic]]:
    """X (float64, one row per example, columns in order) and the errors of the examples."""
    errors: list[Diagnostic] = []
    keyset = set(keys)
    states = hfa.states
    ok_rows: list[int] = []
    rows: list[list[float]] = []
    for i, example in enumerate(examples):
        bad = False
        if example.hfa != hfa.qualified:
            errors.append(_at(example, hfa, "L101", f"example {example.id} (tick {example.tick}) "
                              f"is for hfa `{example.hfa}`, not `{hfa.qualified}`",
                              "train each HFA from its own examples"))
            bad = True
        for role, name in (("state", example.source), ("next state", example.target)):
            if name not in states:  # (a dict lookup each: cheap)
                hint = did_you_mean(name, states) or ("states: " + ", ".join(states))
                errors.append(_at(example, hfa, "L102", f"example {example.id} (tick "
                                  f"{example.tick}) names {role} `{name}`, not a state of "
                                  f"`{hfa.qualified}`", hint))
                bad = True
        features = example.features
        if features.keys() != keyset:
            missing = [k for k in keys if k not in features]
            extra = sorted(k for k in features if k not in keyset)
            parts = []
            if missing:
                parts.append("lacks " + ", ".join(f"`{k}`" for k in missing))
            if extra:
                parts.append("has unknown " + ", ".join(f"`{k}`" for k in extra))
            hint = did_you_mean(extra[0], keys) if extra else None
            errors.append(_at(example, hfa, "L103", f"example {example.id} (tick "
                              f"{example.tick}) {' and '.join(parts)} feature column"
                              f"{'s' if len(missing) + len(extra) > 1 else ''}",
                              hint or "columns: " + ", ".join(f"`{k}`" for k in keys)))
            continue
        row = [features[k] for k in keys]
        for k, value in zip(keys, row):
            if type(value) not in _PLAIN and not isinstance(value, (numbers.Real, np.bool_)):
                errors.append(_at(example, hfa, "L103", f"example {example.id} (tick "
                                  f"{example.tick}): feature `{k}` is {value!r}, not a number",
                                  "feature values are numbers (booleans read 0 or 1)"))
                bad = True
                break
        if bad:
            continue
        ok_rows.append(i)
        rows.append(row)
    X = np.array(rows, dtype=np.float64).reshape(len(rows), len(keys))
    finite = np.isfinite(X) & (np.abs(np.where(np.isfinite(X), X, 0.0)) <= FLOAT32_MAX)
    for r, c in zip(*np.nonzero(~finite)):
        example = examples[ok_rows[r]]
        value = X[r, c]
        what = ("NaN" if np.isnan(value) else "infinite" if np.isinf(value)
                else f"{value!r}, beyond float32 (scikit-learn would see infinity)")
        errors.append(_at(example, hfa, "L104", f"example {example.id} (tick {example.tick}): "
                          f"feature `{keys[c]}` is {what}",
                          "scikit-learn would learn a missing-value route; fix the feature or "
                          "unlearn the example"))
    full = np.zeros((len(examples), len(keys)))
    if rows:
        full[ok_rows] = X
    return full, errors


def _row_groups(a: np.ndarray) -> np.ndarray:
    """For each row of a 2-D float32 array, the index of its group of identical rows."""
    rows = np.ascontiguousarray(a)
    if rows.shape[1] == 0:
        return np.zeros(rows.shape[0], dtype=np.int64)
    keys = rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).reshape(-1)
    _, inverse = np.unique(keys, return_inverse=True)
    return inverse.reshape(-1).astype(np.int64)


def _at(example: Example, hfa: m.HfaDef, code: str, message: str,
        hint: str | None) -> Diagnostic:
    """A diagnostic at an example: its trace file and line, else the state it starts from."""
    if example.trace:
        line = example.line or 0
        return Diagnostic(code, message, example.trace, Span(line, 1 if line else 0, line,
                                                             1 if line else 0), hint)
    state = hfa.states.get(example.source)
    return Diagnostic(code, message, hfa.path, state.span if state else hfa.span, hint)


def _n(items: Sequence[object], word: str) -> str:
    return f"{len(items)} {word}{'s' if len(items) != 1 else ''}"


def _list(values: Sequence[int]) -> str:
    shown = ", ".join(str(v) for v in values[:_SHOWN])
    more = len(values) - _SHOWN
    return shown + (f" and {more} more" if more > 0 else "")


def corrections(examples: Iterable[Example]) -> int:
    return sum(1 for e in examples if e.kind is ExampleKind.CORRECTION)


__all__ = ["CRITERIA", "StateTrees", "TrainingError", "corrections"]
