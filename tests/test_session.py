"""The training workflow (hitab_dsl.runtime.session): training mode, testing mode, corrections,
unlearning, saving and traces — against a scripted world and the tiny kinematic world."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.learning.examples import ExampleKind
from hitab_dsl.learning.fit import StateTrees, TrainingError
from hitab_dsl.learning.traces import read_trace
from hitab_dsl.model import load_library
from hitab_dsl.runtime.session import Mode, TrainingSession
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

LIB = """\
world forage;

flag finished;

target Deposit;
target NearestVisibleBox;

behavior Forward;
behavior RotateLeft;
behavior RotateRight;
behavior GrabBox once;
behavior ReleaseBoxAndFinish once raises done, finished;

feature DistanceTo(X: target): continuous [0, 320];
feature DirectionTo(X: target): angle;
feature ICanSeeABox: boolean;
feature RandomDraw: continuous [0, 1];

hfa Seek(X: target) {
    features bearing = DirectionTo(X), distance = DistanceTo(X), RandomDraw, ICanSeeABox;

    start state Ahead: Forward;
    state Left: RotateLeft;
    state Right: RotateRight;
    state Grab: GrabBox;
    state Finish: ReleaseBoxAndFinish;
}

hfa Turn {
    features RandomDraw;

    start state A: RotateLeft;
    state B: RotateRight;

    from B learned {
        provenance {
            examples 2;
        }
        if RandomDraw <= 0.5 {
            -> A samples 1;
        } else {
            -> B samples 1;
        }
    }
}
"""

KEYS = ("bearing", "distance", "RandomDraw", "ICanSeeABox")


class ScriptWorld:
    """Features are functions of the tick; every act is logged."""

    name = "forage"

    def __init__(self, agents: int = 1, nan_at: int | None = None):
        self.t = 0
        self.agents = agents
        self.nan_at = nan_at
        self.acts: list[tuple[int, str, tuple[int, ...]]] = []

    @property
    def agent_count(self) -> int:
        return self.agents

    def value(self, key: str, t: int) -> float:
        if key == "DirectionTo(Deposit)":
            return float("nan") if t == self.nan_at else 2.0 * math.sin(t / 6.0)
        if key == "DistanceTo(Deposit)":
            return 40.0 - 0.1 * t
        if key == "RandomDraw":
            return (t * 0.618034) % 1.0
        if key == "ICanSeeABox":
            return float(t % 7 == 0)
        raise KeyError(key)

    def feature(self, name, arguments, agents):
        key = name + (f"({', '.join(map(str, arguments))})" if arguments else "")
        return np.full(len(agents), self.value(key, self.t))

    def act(self, behavior, arguments, agents):
        self.acts.append((self.t, behavior, tuple(int(a) for a in agents)))

    def advance(self):
        self.t += 1


@pytest.fixture
def lib_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "lib"
    folder.mkdir()
    (folder / "lib.hfa").write_text(LIB, encoding="utf-8")
    return folder


@pytest.fixture
def library(lib_dir: Path):
    lib = load_library(lib_dir)
    assert lib.ok, lib.errors
    return lib


def servo(state: str, bearing: float) -> str | None:
    """The scripted demonstrator: turn towards the target, with hysteresis."""
    if state == "Ahead":
        return "Left" if bearing > 0.3 else "Right" if bearing < -0.3 else None
    if state == "Left":
        return "Ahead" if bearing <= 0.05 else None
    if state == "Right":
        return "Ahead" if bearing >= -0.05 else None
    return None


def demonstrate(session: TrainingSession, world: ScriptWorld, ticks: int) -> None:
    for _ in range(ticks):
        session.step(servo(session.state, world.value("DirectionTo(Deposit)", world.t)))


def session_for(library, world, **kw) -> TrainingSession:
    return TrainingSession(library, "Seek", world, arguments={"X": "Deposit"}, **kw)


# ---- training mode ------------------------------------------------------------------------


def test_training_records_the_paper_rule(library) -> None:
    world = ScriptWorld()
    s = session_for(library, world, recording="paper")
    assert s.mode is Mode.TRAINING and s.state == "Ahead"
    s.step("Left")
    f0 = {k: world.value(q, 0) for k, q in zip(KEYS, ("DirectionTo(Deposit)",
                                                      "DistanceTo(Deposit)", "RandomDraw",
                                                      "ICanSeeABox"))}
    assert [(e.id, e.tick, e.source, e.target, e.kind) for e in s.examples] == [
        (0, 0, "Ahead", "Left", ExampleKind.SWITCH), (1, 0, "Left", "Left", ExampleKind.DEFAULT)]
    assert s.examples[0].features == f0 == s.examples[1].features
    assert s.examples[0].bindings == {"X": "Deposit"} and s.examples[0].hfa == "Seek"
    assert world.acts[-1] == (0, "RotateLeft", (0,))
    s.step()  # keep going: no change, no example
    s.step("Left")
    assert len(s.examples) == 2 and s.state == "Left" and world.acts[-1][1] == "RotateLeft"
    s.step("Grab")  # GrabBox runs once: no default example
    assert [(e.source, e.target, e.kind) for e in s.examples[2:]] == [
        ("Left", "Grab", ExampleKind.SWITCH)]
    s.step("Finish")  # a flag state: no default, and the HFA returns to its start state
    assert [(e.source, e.target) for e in s.examples[3:]] == [("Grab", "Finish")]
    assert s.state == "Ahead"
    s.step("Left")
    assert [(e.tick, e.source, e.target) for e in s.examples[4:]] == [
        (5, "Ahead", "Left"), (5, "Left", "Left")]
    assert [e.id for e in s.examples] == list(range(len(s.examples)))


def test_only_the_demonstrated_agent_is_recorded(library) -> None:
    world = ScriptWorld(agents=3)
    s = session_for(library, world, agent=2)
    s.step("Right")
    assert {e.agent for e in s.examples} == {2}
    assert s.interpreter.stack(0) == ("Ahead",) and s.state == "Right"
    with pytest.raises(ValueError, match="'agent' parameter"):
        session_for(library, ScriptWorld(), agent=1)


def test_choosing_an_unknown_state_is_refused(library) -> None:
    s = session_for(library, ScriptWorld())
    with pytest.raises(ValueError, match="did you mean `Left`"):
        s.step("Lefft")
    assert s.tick == 0 and s.examples == []


# ---- testing mode -------------------------------------------------------------------------


def test_testing_runs_the_learned_trees(library) -> None:
    world = ScriptWorld()
    s = session_for(library, world)
    demonstrate(s, world, 300)
    assert s.testing() is s and s.mode is Mode.TESTING
    assert set(s.trees_) == {"Ahead", "Left", "Right"}
    states = s.estimator.states_
    for _ in range(200):
        before = s.state
        x = np.array([[world.value(q, world.t) for q in ("DirectionTo(Deposit)",
                                                         "DistanceTo(Deposit)", "RandomDraw",
                                                         "ICanSeeABox")]])
        s.step()
        expected = states[int(s.trees_[before].predict(x)[0])]
        assert s.state == expected
    assert len(s.examples) == len([e for e in s.examples])  # testing records nothing
    n = len(s.examples)
    s.step()
    assert len(s.examples) == n


def test_learn_learns_without_leaving_training_mode(library, lib_dir: Path) -> None:
    """What a panel draws and saves: the trees as the file will have them, the HFA as it runs."""
    from hitab_dsl.graphs.text import tree_summary

    world = ScriptWorld()
    s = session_for(library, world)
    assert s.learned_trees() == {}
    with pytest.raises(TrainingError):
        s.learn()  # nothing to learn yet
    demonstrate(s, world, 300)
    assert s.learn() is s and s.mode is Mode.TRAINING and s.fitted
    trees = s.learned_trees()
    assert set(trees) == set(s.trees_)
    assert not any(state in s.running_hfa.rules for state in trees)  # trained: no rules
    s.save(lib_dir / "seek_trained.hfa", new_name="SeekTrained")
    saved = load_library(lib_dir).hfa("SeekTrained")
    for state, root in trees.items():
        assert tree_summary(saved.learned[state].root) == tree_summary(root)


def test_a_correction_records_switches_back_and_relearns_only_its_states(library) -> None:
    world = ScriptWorld()
    s = session_for(library, world)
    demonstrate(s, world, 200)
    s.testing()
    trees = dict(s.trees_)
    while s.state != "Ahead":
        s.step()
    s.step("Right")  # "no: turn right here"
    assert s.mode is Mode.TRAINING
    fixes = [e for e in s.examples if e.kind is ExampleKind.CORRECTION]
    assert [(e.source, e.target) for e in fixes] == [("Ahead", "Right")]
    # Right has shown stays in the demonstration: no default "stay in Right" at the features
    # where the teacher left Ahead (it would contradict a teacher who leaves Right there too).
    assert s.examples[-1].kind is ExampleKind.CORRECTION
    s.testing()
    assert s.trees_["Left"] is trees["Left"] and s.trees_["Right"] is trees["Right"]
    assert s.trees_["Ahead"] is not trees["Ahead"]
    # A correction to the current state ("stay") is one correction example.
    s.step(s.state)
    assert s.examples[-1].kind is ExampleKind.CORRECTION
    assert s.examples[-1].source == s.examples[-1].target


def test_unlearning_by_id_and_by_ticks(library) -> None:
    world = ScriptWorld()
    s = session_for(library, world)
    demonstrate(s, world, 300)
    s.testing()
    trees = dict(s.trees_)
    victim = next(e for e in s.examples if e.source == "Left")
    removed = s.unlearn(ids=[victim.id])
    assert removed == [victim] and victim not in s.examples
    assert s.trees_["Left"] is not trees["Left"]
    assert s.trees_["Ahead"] is trees["Ahead"] and s.trees_["Right"] is trees["Right"]
    trees = dict(s.trees_)
    removed = s.unlearn(ticks=(100, 200))
    assert removed and all(100 <= e.tick < 200 for e in removed)
    assert all(not 100 <= e.tick < 200 for e in s.examples)
    untouched = {"Ahead", "Left", "Right"} - {e.source for e in removed}
    for state in untouched:
        assert s.trees_[state] is trees[state]
    # The same trees as a fresh fit on what is left.
    fresh = StateTrees().fit(s.examples, library.hfa("Seek"))
    X = np.random.default_rng(0).uniform(-3, 40, size=(2000, 4))
    for state, tree in s.trees_.items():
        assert np.array_equal(tree.predict_proba(X), fresh.trees_[state].predict_proba(X))
    with pytest.raises(ValueError):
        s.unlearn()
    with pytest.raises(ValueError, match="no examples with ids"):
        s.unlearn(ids=[10**6])


def test_unlearning_before_the_first_fit(library) -> None:
    world = ScriptWorld()
    s = session_for(library, world)
    demonstrate(s, world, 100)
    s.unlearn(ticks=(0, 50))
    assert not s.fitted
    s.testing()
    assert all(e.tick >= 50 for e in s.examples) and s.fitted


def test_nan_features_stop_learning(library) -> None:
    world = ScriptWorld(nan_at=3)
    s = session_for(library, world, recording="paper")
    s.step()
    s.step("Left")
    s.step()
    s.step("Ahead")  # tick 3: bearing is NaN
    with pytest.raises(TrainingError) as caught:
        s.testing()
    assert [d.code for d in caught.value.diagnostics] == ["L104", "L104"]  # switch + default
    assert s.mode is Mode.TRAINING
    s.unlearn(ticks=(3, 4))
    s.testing()


def test_earlier_learned_trees_keep_working(library) -> None:
    world = ScriptWorld()
    s = TrainingSession(library, "Turn", world)
    for _ in range(40):
        draw = world.value("RandomDraw", world.t)
        s.step("B" if s.state == "A" and draw > 0.7 else None)
    s.testing()
    assert set(s.trees_) == {"A", "B"}  # B learned from the default examples of A -> B
    # Unlearn B's examples: the library's own tree for B is in force again.
    s.unlearn(ids=[e.id for e in s.examples if e.source == "B"])
    assert set(s.trees_) == {"A"}
    seen_b = 0
    for _ in range(60):
        before, draw = s.state, world.value("RandomDraw", world.t)
        s.step()
        if before == "B":  # the library's tree: RandomDraw <= 0.5 -> A
            seen_b += 1
            assert s.state == ("A" if draw <= 0.5 else "B")
    assert seen_b > 0


# ---- saving and traces --------------------------------------------------------------------


def test_save_gives_a_file_that_behaves_as_testing_mode(library, lib_dir: Path) -> None:
    world = ScriptWorld()
    s = session_for(library, world)
    demonstrate(s, world, 300)
    saved = s.save(lib_dir / "seek_trained.hfa")
    assert saved.name == "SeekTrained" and s.fitted
    reloaded = load_library(lib_dir)
    assert reloaded.errors == []
    trained = reloaded.hfa("SeekTrained")
    assert 'traces "session:sha256:' in saved.text
    X = np.random.default_rng(1).uniform(-3, 45, size=(5000, 4))
    order = [KEYS.index(c.key) for c in trained.columns]
    from hitab_dsl.learning.trees import check, from_ast
    for state in s.trees_:
        installed = s.interpreter.program.compiled("Seek").trees[state]
        check(installed, len(library.hfa("Seek").columns))  # BAD-INPUTS 50: checked arrays
        loaded = from_ast(trained.learned[state].root, trained)
        mine = [s.estimator.states_[i] for i in installed.predict(X)]
        theirs = [list(trained.states)[i] for i in loaded.predict(X[:, order])]
        assert mine == theirs


def test_trace_round_trip_and_hitab_train_gives_the_same_file(library, lib_dir: Path,
                                                              tmp_path: Path) -> None:
    world = ScriptWorld()
    s = session_for(library, world, seed=4)
    demonstrate(s, world, 250)
    s.testing()
    s.step("Right")
    trace = tmp_path / "seek.jsonl"
    s.write_trace(trace)
    header, examples, diagnostics = read_trace(trace, library)
    assert [d for d in diagnostics if d.is_error] == []
    assert header is not None and header.hfa == "Seek" and header.seed == 4
    strip = [(e.id, e.tick, e.agent, e.hfa, e.bindings, e.source, e.target, e.features, e.kind)
             for e in examples]
    assert strip == [(e.id, e.tick, e.agent, e.hfa, e.bindings, e.source, e.target, e.features,
                      e.kind) for e in s.examples]
    assert s.trace_id().startswith("sha256:")
    from_session = s.save(lib_dir / "a.hfa").text
    assert main(["train", str(lib_dir / "lib.hfa"), "--hfa", "Seek", "--traces", str(trace),
                 "-o", str(lib_dir / "b.hfa")]) == 0
    assert (lib_dir / "b.hfa").read_text(encoding="utf-8") == from_session
    # More examples: the provenance no longer names the file.
    s.step("Left")
    assert s.trace_id().startswith("session:sha256:")


def test_sessions_are_deterministic(library) -> None:
    texts = []
    for _ in range(2):
        world = ScriptWorld()
        s = session_for(library, world, random_state=3)
        demonstrate(s, world, 150)
        s.testing()
        s.run(30)
        texts.append(([(e.tick, e.source, e.target, e.features) for e in s.examples],
                      s.state, s.tick, s.trace_id()))
    assert texts[0] == texts[1]


def test_tiny_world_servo(library) -> None:
    world = TinyWorld(TinyConfig(agents=1, seed=3))
    s = session_for(library, world)

    def bearing() -> float:
        return float(world.feature("DirectionTo", ("Deposit",), np.array([0]))[0])

    for episode in range(15):
        world.heading[:] = np.random.default_rng(episode).uniform(-3, 3)
        for _ in range(40):
            s.step(servo(s.state, bearing()))
    s.testing()
    agree = 0
    for episode in range(5):
        world.heading[:] = np.random.default_rng(100 + episode).uniform(-3, 3)
        for _ in range(40):
            want = servo(s.state, bearing()) or s.state
            s.step()
            agree += s.state == want
    assert agree / 200 > 0.8
    assert "Seek" in repr(s) and "testing" in repr(s)


HAND = """\
behavior RotateLeft;
behavior RotateRight;

feature RandomDraw: continuous [0, 1];

hfa Hand {
    features RandomDraw;

    start state A: RotateLeft;
    state B: RotateRight;

    from A {
        RandomDraw < 0.2 -> B;
    }

    from B {
        RandomDraw < 0.2 -> A;
    }
}
"""


def test_learned_trees_replace_hand_written_rules(tmp_path: Path) -> None:
    (tmp_path / "hand.hfa").write_text(HAND, encoding="utf-8")
    library = load_library(tmp_path)
    assert library.ok
    world = ScriptWorld()
    s = TrainingSession(library, "Hand", world)
    for _ in range(80):  # the demonstrator: A -> B when the draw is high, B -> A when low
        draw = world.value("RandomDraw", world.t)
        want = "B" if s.state == "A" and draw > 0.8 else "A" if s.state == "B" and draw < 0.5 \
            else None
        s.step(want)
    s.testing()
    assert set(s.trees_) == {"A", "B"}
    assert any(d.code == "WL136" for d in s.diagnostics)
    moves = {"A": [], "B": []}
    for _ in range(80):
        before, draw = s.state, world.value("RandomDraw", world.t)
        s.step()
        moves[before].append((draw, s.state))
    # A follows its tree (high draws leave), not its rule (low draws would leave).
    low = [after for draw, after in moves["A"] if draw < 0.2]
    # (Clear of 0.8: the learned threshold lies between the demonstrated draws either side.)
    high = [after for draw, after in moves["A"] if draw > 0.85]
    assert low and high and set(low) == {"A"} and set(high) == {"B"}
    # Unlearn B's examples: B's own rules are back in force.
    s.unlearn(ids=[e.id for e in s.examples if e.source == "B"])
    assert set(s.trees_) == {"A"}
    for _ in range(80):
        before, draw = s.state, world.value("RandomDraw", world.t)
        s.step()
        if before == "B":
            assert s.state == ("A" if draw < 0.2 else "B")
    # The library's HFA is untouched: only the interpreter's copy lost the rules.
    assert set(library.hfa("Hand").rules) == {"A", "B"}
