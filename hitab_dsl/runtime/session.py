"""The paper's training workflow as a Python API, for notebooks and scripted demonstrators.

::

    session = TrainingSession(lib, "Seek", TinyWorld(...), arguments={"X": "Deposit"})
    session.step("Left")          # training mode: the demonstrator picks the behavior
    session.step()                # ... or keeps the current one (None)
    session.testing()             # learn the transition functions, let them run
    session.step()                # the learned trees decide
    session.step("Ahead")         # a correction: recorded, back to training mode
    session.testing()             # relearn only the states the correction touched
    session.unlearn(ticks=(40, 60))
    session.save("out/seek_trained.hfa")     # never replaces a file it did not write,
    session.write_trace("out/seek.jsonl")     # unless overwrite=True

Training mode (section 3 of the paper): the agent performs exactly the behaviors the
demonstrator directs; each change records the switch ⟨S_t, f_t, S_t+1⟩, and what else is
recorded is the session's recording rule (``recording=``, :mod:`hitab_dsl.learning.recording`):
``"paper"``, the default ⟨S_t+1, f_t, S_t+1⟩ unless S_t+1 runs once; ``"stays"`` (the
default), ``stay`` examples while the demonstrator keeps a state. Testing mode:
``testing()`` learns a tree per state (:class:`~hitab_dsl.learning.fit.StateTrees`) and the
agent runs them. A choice given in testing mode is a correction: it overrides the trees for
that tick, is recorded as ``correction`` examples, and switches back to training mode; the next
``testing()`` relearns only the states whose examples changed.

The world runs through the :class:`~hitab_dsl.runtime.interpreter.ReferenceInterpreter` with
the trained HFA on top. The learned trees reach the interpreter as the arrays the saved file
would give: each fitted tree is exported to the language's tree nodes
(:func:`~hitab_dsl.learning.export.tree_to_ast`) and flattened with
:func:`~hitab_dsl.learning.trees.from_ast`, then installed in the interpreter's compiled HFA —
so testing mode behaves exactly as the saved .hfa file will, without writing or parsing a
file on every ``testing()``. As in the saved file, a learned tree replaces the hand-written
rules of its state; states that get no examples keep their rules or earlier learned tree. The demonstrator drives agent ``agent``; the other agents of the world (if
any) run the HFA as it stands (its rules and current trees).
"""

from __future__ import annotations

import dataclasses
import enum
import errno
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Iterable, Mapping

from hitab_dsl.atomic import WriteError
from hitab_dsl.diagnostics import Diagnostic, HitabError, did_you_mean
from hitab_dsl.learning import export, traces
from hitab_dsl.learning.traces import MAX_TRACE_BYTES
from hitab_dsl.reading import read_capped
from hitab_dsl.learning.examples import Example
from hitab_dsl.learning.fit import StateTrees
from hitab_dsl.learning.ranges import column_ranges
from hitab_dsl.learning.recorder import Recorder
from hitab_dsl.learning.recording import RecordingRule, as_rule
from hitab_dsl.learning.trees import TreeArrays, from_ast
from hitab_dsl.model import model as m
from hitab_dsl.runtime.interpreter import (
    ARGMAX,
    Demonstration,
    Program,
    ReferenceInterpreter,
    StepRecord,
    rules_decide,
)
from hitab_dsl.runtime.protocol import World


class Mode(str, enum.Enum):
    TRAINING = "training"
    TESTING = "testing"


@dataclasses.dataclass(frozen=True)
class Decision:
    """What the HFA as the session runs it chooses from one state on one feature vector
    (:meth:`TrainingSession.decide`): ``next`` is the state chosen (a learned leaf's most
    likely state, ties to the one declared first, as S9's argmax), ``distribution`` the
    leaf's next-state probabilities by state name (only states with some), and ``by`` what
    decided: ``"rule"`` (a hand-written rule held), ``"tree"`` (the learned tree), or
    ``"stay"`` (neither: the state keeps itself)."""

    next: str
    distribution: dict[str, float]
    by: str


class TrainingSession:
    """Train one HFA from demonstration in a live world (see the module docstring).

    ``seed`` seeds the run (sampled leaves, docs/semantics.md S10); ``random_state`` and the
    other tree parameters go to :class:`~hitab_dsl.learning.fit.StateTrees`. ``leaves`` is how
    learned trees choose in testing mode: ``"argmax"`` (the default: the most likely state, so a
    test run is repeatable) or ``"sample"``. ``recording`` is the recording rule
    (:class:`~hitab_dsl.learning.recording.RecordingRule` or its text: ``"paper"``,
    ``"stays"``, ``"stays(moved=0.05, cap=8)"``; default
    :data:`~hitab_dsl.learning.recording.DEFAULT_RECORDING`); the trace header records it.
    """

    def __init__(self, library: m.Library, hfa: str, world: World, *,
                 arguments: Mapping[str, str | float | bool] | None = None, agent: int = 0,
                 seed: int = 0, random_state: int = 0, leaves: str = ARGMAX,
                 criterion: str = "gini", min_samples_leaf: int = 1,
                 max_depth: int | None = None, substitute: Mapping[str, str] | None = None,
                 recording: RecordingRule | str | None = None):
        self.library = library
        self.recording = as_rule(recording)
        if self.recording.rule == "custom":
            raise ValueError("The 'recording' parameter of TrainingSession must be a rule a "
                             "session records by ('paper' or 'stays'); 'custom' names traces "
                             "written by other programs.")
        self.hfa = library.hfa(hfa)
        self.world = world
        self.arguments = dict(arguments or {})
        self.agent = agent
        self.seed = seed
        self.program = self._make_program()
        self._compiled = self.program.compiled(self.hfa.qualified)
        # ``substitute`` (``{"Goto": "GotoTrained"}``): the states running an HFA run another
        # while demonstrating; examples and traces stay those of this HFA, and save() rebinds
        # the trained HFA's states the same way (export.check_substitute, L113-L116). Rebound
        # before the interpreter starts, so the start state already runs the substitute.
        self.substitute = dict(substitute or {})
        if self.substitute:
            self._compiled.hfa = self._substituted(library)
        self._running = self._compiled.hfa
        self.interpreter = self._make_interpreter(leaves)
        self.estimator = StateTrees(random_state=random_state, criterion=criterion,
                                    min_samples_leaf=min_samples_leaf, max_depth=max_depth)
        self.mode = Mode.TRAINING
        self.examples: list[Example] = []
        self.last_record: StepRecord | None = None
        self._keys = tuple(c.key for c in self.hfa.columns)
        self._recorder = Recorder(self.hfa.qualified, agent, self.arguments,
                                  rule=self.recording, ranges=column_ranges(self.hfa, library))
        self._library_trees = dict(self._compiled.trees)  # learned blocks already in the file
        self._columns = export.column_calls(self.hfa, export.hfa_decl(library, self.hfa))
        self._arrays: dict[str, tuple[object, TreeArrays]] = {}
        self._dirty: set[str] = set()  # states whose examples changed since the last (re)fit
        self._written: tuple[tuple[int, ...], str] | None = None  # (example ids, file hash)
        self._created: set[Path] = set()  # files this session wrote: saving again replaces them

    def _make_program(self) -> Program:
        return Program(self.library)

    def _make_interpreter(self, leaves: str) -> Any:
        if not 0 <= self.agent < self.world.agent_count:
            raise ValueError(f"The 'agent' parameter of TrainingSession must be an agent of the "
                             f"world, in [0, {self.world.agent_count - 1}]. Got {self.agent!r} "
                             "instead.")
        return ReferenceInterpreter(self.program, self.hfa.qualified, self.world,
                                    arguments=self.arguments, seed=self.seed, leaves=leaves)

    # ---- modes ---------------------------------------------------------------------------

    def training(self) -> "TrainingSession":
        """Training mode: the demonstrator chooses; the trees do not run for the agent."""
        self.mode = Mode.TRAINING
        return self

    def testing(self) -> "TrainingSession":
        """Learn (only the states whose examples changed, after the first time) and let the
        learned transitions run. Raises TrainingError when the examples cannot be learned."""
        self._bring_up_to_date()
        self.mode = Mode.TESTING
        return self

    @property
    def fitted(self) -> bool:
        return hasattr(self.estimator, "trees_")

    def learn(self) -> "TrainingSession":
        """Learn what is pending, as ``testing()`` does, without changing the mode (what a
        panel does before it draws or saves the HFA). Raises TrainingError as ``testing()``."""
        self._bring_up_to_date()
        return self

    @property
    def running_hfa(self) -> m.HfaDef:
        """The HFA as the session runs it now: substitutes in place, and the states that have a
        learned tree without their hand-written rules (as the saved file will have them)."""
        return self._compiled.hfa

    def learned_trees(self) -> dict[str, Any]:
        """State -> its learned tree as language nodes (``hitab_dsl.language.ast``), exactly as
        the saved file will write it; empty before the first learning."""
        if not self.fitted:
            return {}
        return {state: export.tree_to_ast(classifier, self.estimator.classes_of(state),
                                          self._columns)
                for state, classifier in self.estimator.trees_.items()}

    # ---- the learned decision, by name -----------------------------------------------------

    def decide(self, state: str, features: Mapping[str, float | bool | str],
               flags: Iterable[str] = ()) -> Decision:
        """What the HFA, as the session runs it now (its rules and the trees learned so far;
        :attr:`running_hfa`), chooses from ``state`` seeing ``features`` — any state, any
        values, without stepping the world. ``features`` maps every column key to a number
        (a boolean may be given as True/False, a categorical as its value's name); ``flags``
        are those the state's behavior raised on the previous tick (for ``raised(...)`` rules).
        Raises ValueError for an unknown state or column, a missing column, or a value that is
        not a number. Call :meth:`learn` first to include examples not yet learned."""
        hfa = self.hfa
        if state not in hfa.states:
            hint = did_you_mean(state, hfa.states)
            raise ValueError(f"`{state}` is not a state of `{hfa.qualified}`"
                             + (f"; {hint}" if hint else ""))
        x = self._vector(features)
        running = self._compiled.hfa
        by_rule = rules_decide(running, state, x, frozenset(flags))
        if by_rule is not None:
            return Decision(by_rule, {by_rule: 1.0}, "rule")
        tree = self._compiled.trees.get(state)
        if tree is None:
            return Decision(state, {state: 1.0}, "stay")
        row = tree.value[tree.leaf_of(x)]
        order = self._compiled.order
        return Decision(order[int(row.argmax())],
                        {order[i]: float(p) for i, p in enumerate(row) if p > 0}, "tree")

    def decide_many(self, state: str, X: Any) -> list[str]:
        """:meth:`decide`'s ``next`` for many feature vectors at once: ``X`` has one row per
        vector and one column per feature column, in the HFA's column order."""
        import numpy as np

        X = np.asarray(X, dtype=np.float64).reshape(-1, len(self._keys))
        if state not in self.hfa.states:
            raise ValueError(f"`{state}` is not a state of `{self.hfa.qualified}`")
        running = self._compiled.hfa
        order = self._compiled.order
        if running.any_rules or running.rules.get(state):
            return [self.decide(state, dict(zip(self._keys, row))).next for row in X]
        tree = self._compiled.trees.get(state)
        if tree is None:
            return [state] * len(X)
        return [order[i] for i in tree.predict(X)]

    def _vector(self, features: Mapping[str, float | bool | str]) -> Any:
        import numpy as np

        columns = {c.key: c for c in self.hfa.columns}
        unknown = [k for k in features if k not in columns]
        if unknown:
            hint = did_you_mean(unknown[0], columns)
            raise ValueError(f"`{unknown[0]}` is not a feature column of `{self.hfa.qualified}`"
                             + (f"; {hint}" if hint else "; columns: " + ", ".join(columns)))
        missing = [k for k in columns if k not in features]
        if missing:
            raise ValueError(f"no value for feature column"
                             f"{'s' if len(missing) > 1 else ''} "
                             + ", ".join(f"`{k}`" for k in missing))
        x = np.zeros(len(columns))
        for i, (key, column) in enumerate(columns.items()):
            value = features[key]
            if isinstance(value, str) and column.kind == "categorical" and \
                    value in column.values:
                value = column.values.index(value)
            if isinstance(value, str) or not isinstance(value, (int, float, np.number, bool)):
                raise ValueError(f"feature `{key}` is {value!r}, not a number (booleans read 0 "
                                 "or 1, categoricals their value's name or index)")
            x[i] = float(value)
        return x

    # ---- one tick ------------------------------------------------------------------------

    def step(self, choose: str | None = None) -> StepRecord:
        """Run one tick. Training mode: ``choose`` is the trained HFA's state for this tick
        (None keeps the current one). Testing mode: the learned transitions decide, unless
        ``choose`` is given: then it is a correction (see the module docstring)."""
        hfa = self.hfa
        if choose is not None and choose not in hfa.states:
            hint = did_you_mean(choose, hfa.states)
            raise ValueError(f"`{choose}` is not a state of `{hfa.qualified}`"
                             + (f"; {hint}" if hint else ""))
        previous = self.state
        correction = self.mode is Mode.TESTING and choose is not None
        if self.mode is Mode.TRAINING:
            chosen = previous if choose is None else choose
            record = self._tick(chosen)
        elif choose is None:
            self.last_record = record = self._tick(None)
            return record
        else:
            chosen = choose
            record = self._tick(chosen)
            self.mode = Mode.TRAINING  # the paper: a correction switches back to training
        self.last_record = record
        features = dict(zip(self._keys, self._features_in(record)))
        state = hfa.states[chosen]
        new = self._recorder.observe(record.tick, previous, chosen, features,
                                     once=state.once or state.is_flag_state,
                                     correction=correction)
        self.examples.extend(new)
        self._dirty.update(e.source for e in new)
        return record

    def run(self, ticks: int, choose: str | None = None) -> list[StepRecord]:
        """``ticks`` steps; ``choose`` (if any) is given on the first one only."""
        return [self.step(choose if i == 0 else None) for i in range(ticks)]

    @property
    def state(self) -> str:
        """The trained HFA's current state for the demonstrated agent."""
        return self.interpreter.agents[self.agent].state

    def observe(self) -> dict[str, float]:
        """The trained HFA's feature vector as the next tick will see it, by column key."""
        return self.interpreter.observe(self.agent)

    def upcoming(self) -> str:
        """What the trained HFA is about to do: the state its transitions (rules, or the learned
        trees in testing mode) would choose on the next tick. A demonstrator who sees a wrong
        choice coming corrects it with ``step(right_state)``."""
        return self.interpreter.upcoming(self.agent)

    # What the controller session (runtime/controller_session.py) replaces: how one tick runs
    # with the demonstrator's choice, and where the trained HFA's features are in its record.
    def _tick(self, chosen: str | None) -> Any:
        return self.interpreter.step(Demonstration({self.agent: chosen}) if chosen is not None
                                     else None)

    def _features_in(self, record: Any) -> tuple[float, ...]:
        return record.agents[self.agent].levels[0].features

    @property
    def tick(self) -> int:
        return self.interpreter.tick

    # ---- learning ------------------------------------------------------------------------

    def fit(self) -> "TrainingSession":
        """Learn every state afresh from all examples (``testing()`` relearns incrementally)."""
        self.estimator.fit(self.examples, self.hfa)
        self._dirty.clear()
        self._install()
        return self

    @property
    def trees_(self) -> dict[str, Any]:
        """State -> fitted ``DecisionTreeClassifier`` (after ``fit``/``testing``)."""
        return self.estimator.trees_

    @property
    def diagnostics(self) -> list[Diagnostic]:
        """The warnings of the last learning (``WL1xx``)."""
        return list(getattr(self.estimator, "diagnostics_", []))

    def unlearn(self, ids: Iterable[int] | None = None,
                ticks: tuple[int, int] | None = None) -> list[Example]:
        """Remove examples by id and/or by tick range ``(start, stop)`` (stop excluded) and,
        once trees exist, relearn only the states they came from. Returns what was removed."""
        if ids is None and ticks is None:
            raise ValueError("unlearn() needs ids=... or ticks=(start, stop)")
        wanted = set(ids or ())
        start, stop = ticks if ticks is not None else (0, -1)
        if ticks is not None and start > stop:
            raise ValueError(f"The 'ticks' parameter of unlearn must be (start, stop) with "
                             f"start <= stop. Got {ticks!r} instead.")
        removed = [e for e in self.examples if e.id in wanted or start <= e.tick < stop]
        unknown = wanted - {e.id for e in self.examples}
        if unknown:
            raise ValueError(f"no examples with ids {sorted(unknown)}")
        gone = {e.id for e in removed}
        self.examples = [e for e in self.examples if e.id not in gone]
        affected = {e.source for e in removed}
        if self.fitted and affected:
            self.estimator.refit(self.examples, affected)
            self._dirty -= affected
            self._install()
        else:
            self._dirty |= affected
        return removed

    def _bring_up_to_date(self) -> None:
        if not self.fitted:
            self.fit()
        elif self._dirty:
            self.estimator.refit(self.examples, self._dirty)
            self._dirty.clear()
            self._install()

    def _install(self) -> None:
        """Give the interpreter the learned trees, as the saved file would give them."""
        arrays: dict[str, TreeArrays] = {}
        for state, classifier in self.estimator.trees_.items():
            cached = self._arrays.get(state)
            if cached is None or cached[0] is not classifier:
                root = export.tree_to_ast(classifier, self.estimator.classes_of(state),
                                          self._columns)
                cached = (classifier, from_ast(root, self.hfa))
                self._arrays[state] = cached
            arrays[state] = cached[1]
        for state in list(self._arrays):
            if state not in self.estimator.trees_:
                del self._arrays[state]
        self._compiled.trees = {**self._library_trees, **arrays}
        # A learned tree replaces the state's hand-written rules, as in the saved file (S3 tries
        # rules first): the interpreter runs a copy of the HFA without them. The `any` block's
        # rules apply to the states not trained only (export.trained_hfa moves them there).
        any_rules = self.hfa.any_rules if arrays else []
        rules = {s: [*any_rules, *self.hfa.rules.get(s, [])] for s in self.hfa.states
                 if s not in arrays}
        self._compiled.hfa = dataclasses.replace(
            self._running, any_rules=[] if arrays else list(self.hfa.any_rules),
            rules={s: r for s, r in rules.items() if r})

    def _substituted(self, library: m.Library) -> m.HfaDef:
        """The HFA as the session runs it: its states rebound by ``self.substitute``. Checked
        against the flags its feature columns and ``any`` rules read (its states' rules are what
        training replaces); errors raise HitabError."""
        reads = export.flags_read(library, self.hfa, self.hfa.columns,
                                  [r.condition for r in self.hfa.any_rules])
        problems = export.check_substitute(library, self.hfa, self.substitute, reads=reads)
        if problems:
            raise HitabError(problems)
        states = {}
        for name, state in self.hfa.states.items():
            plain = state.behavior.split(".")[-1]
            if state.behavior_kind == "hfa" and plain in self.substitute:
                state = dataclasses.replace(
                    state, behavior=library.hfa(self.substitute[plain]).qualified)
            states[name] = state
        return dataclasses.replace(self.hfa, states=states)

    # ---- saving --------------------------------------------------------------------------

    def save(self, path: str | Path | None = None, *, overwrite: bool = False,
             **kwargs: Any) -> export.TrainedHfa:
        """Learn what is pending, then write the trained HFA
        (:func:`~hitab_dsl.learning.export.save_trained_hfa`; ``new_name``, ``trim``,
        ``replace`` pass through). Provenance names the trace file written by
        :meth:`write_trace` when the examples have not changed since, else the session.

        A file at ``path`` that this session did not write is not replaced unless
        ``overwrite=True`` (:class:`~hitab_dsl.atomic.WriteError` naming it): saving a
        session twice to one path is fine, clobbering a shipped file is not."""
        if path is not None:
            self._may_write(path, overwrite, "save")
        self._bring_up_to_date()
        kwargs.setdefault("traces", [self.trace_id()])
        if self.substitute:
            kwargs.setdefault("substitute", self.substitute)
        saved = export.save_trained_hfa(self.library, self.hfa.qualified, self.estimator, path,
                                        **kwargs)
        if saved.path is not None:
            self._created.add(Path(saved.path).resolve())
        return saved

    def _may_write(self, path: str | Path, overwrite: bool, method: str) -> None:
        target = Path(path)
        if overwrite or not os.path.lexists(target) or target.resolve() in self._created:
            return
        raise WriteError(target, "the file exists and this session did not write it; it was "
                         "left as it is", f"pass overwrite=True to {method}() to replace it, "
                         "or choose another path", errno.EEXIST)

    def trace_header(self, notes: str | None = None) -> traces.TraceHeader:
        if notes is None and self.substitute:
            notes = "demonstrated running " + ", ".join(
                f"{old}={new}" for old, new in self.substitute.items())
        return traces.make_header(self.library, self.hfa, seed=self.seed,
                                  world=getattr(self.world, "name", None), notes=notes,
                                  recording=self.recording)

    def write_trace(self, path: str | Path, notes: str | None = None, *,
                    overwrite: bool = False) -> None:
        """Write the current examples as a JSON Lines trace (atomically). Like :meth:`save`,
        a file this session did not write is replaced only with ``overwrite=True``."""
        self._may_write(path, overwrite, "write_trace")
        traces.write_trace(path, self.trace_header(notes), self.examples)
        self._created.add(Path(path).resolve())
        digest = export.trace_hash(read_capped(path, MAX_TRACE_BYTES))
        self._written = (tuple(e.id for e in self.examples), digest)

    def trace_id(self) -> str:
        """How provenance names these examples: the hash of the trace file they were last
        written to, if unchanged since; else ``session:sha256:...`` of their JSON lines."""
        ids = tuple(e.id for e in self.examples)
        if self._written is not None and self._written[0] == ids:
            return self._written[1]
        text = "".join(json.dumps(traces.example_to_json(e), sort_keys=True, allow_nan=False)
                       + "\n" for e in self.examples)
        return "session:sha256:" + hashlib.sha256(text.encode("utf-8")).hexdigest()

    def report(self, *, min_examples: int = 3, loo_limit: int | None = traces.LOO_LIMIT,
               near: float = traces.NEAR,
               min_accuracy: float = traces.MIN_ACCURACY) -> traces.Report:
        """What the examples so far teach, state by state: what ``hitab traces check`` reports
        for a trace of them (counts, contradictions and near-contradictions, leave-one-out
        accuracy, thin states, and the suggestions of what to demonstrate next;
        :func:`~hitab_dsl.learning.traces.analyse`)."""
        return traces.analyse(self.examples, self.hfa, min_examples=min_examples,
                              loo_limit=loo_limit, near=near, min_accuracy=min_accuracy)

    def features_now(self) -> dict[str, float]:
        """The trained HFA's feature vector as of the last tick (empty before the first)."""
        if self.last_record is None:
            return {}
        return dict(zip(self._keys, self._features_in(self.last_record)))

    def __repr__(self) -> str:
        return (f"<TrainingSession {self.hfa.qualified} {self.mode.value} tick {self.tick}, "
                f"{len(self.examples)} examples, state {self.state}>")


__all__ = ["Decision", "Mode", "TrainingSession"]
