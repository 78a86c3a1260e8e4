"""Learning per-state trees (hitab_dsl.learning.fit) and writing them back as .hfa text
(hitab_dsl.learning.export); the recording rule (hitab_dsl.learning.recorder).

The central contract (DESIGN.md section 4): a tree saved to a file and loaded back predicts
exactly what the fitted scikit-learn classifier predicts — checked on thousands of vectors per
tree, including values exactly at, and one float32/float64 step around, every threshold.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from sklearn.base import clone

from hitab_dsl.cli.main import main
from hitab_dsl.diagnostics import HitabError
from hitab_dsl.language import ast
from hitab_dsl.language.parser import parse_text
from hitab_dsl.learning.examples import Example, ExampleKind
from hitab_dsl.learning.export import (
    column_calls,
    hfa_decl,
    save_trained_hfa,
    trained_hfa,
    tree_to_ast,
)
from hitab_dsl.learning.fit import StateTrees, TrainingError
from hitab_dsl.learning.recorder import Recorder, record
from hitab_dsl.learning.trees import from_ast
from hitab_dsl.model import load_library

LIB = """\
// A small library for the training tests.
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

agent Forager;

// Seek: the demonstrator teaches it.
hfa Seek(X: target) {
    // the columns
    features bearing = DirectionTo(X), distance = DistanceTo(X), RandomDraw, ICanSeeABox, DistanceTo(NearestVisibleBox);

    start state Ahead: Forward;  // go
    state Left: RotateLeft;
    state Right: RotateRight;
    state Grab: GrabBox;
    state Finish: ReleaseBoxAndFinish;
    state Wait: Forward;
    state Unused: Forward;

    // hand-written rules stay
    from Wait {
        ICanSeeABox -> Ahead;
    }
}

hfa Turn {
    features RandomDraw, ICanSeeABox;

    start state A: RotateLeft;
    state B: RotateRight;

    from B learned {
        provenance {
            examples 2;
            random_state 0;
        }
        if RandomDraw <= 0.5 {
            -> A samples 1;
        } else {
            -> B samples 1;
        }
    }
}

hfa Flip {
    start state On: Forward;
    state Off: RotateLeft;
}

controller Squad over Forager {
    feature AnySee = any(ICanSeeABox);

    hfa Lead {
        features AnySee;

        start state Roam: direct Forward;
        state Home: direct RotateLeft;
    }
}
"""

KEYS = ("bearing", "distance", "RandomDraw", "ICanSeeABox", "DistanceTo(NearestVisibleBox)")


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


def ex(i: int, source: str, target: str, values, *, hfa: str = "Seek", tick: int | None = None,
       kind: ExampleKind = ExampleKind.SWITCH, keys=KEYS, trace=None, line=None) -> Example:
    return Example(i, i if tick is None else tick, 0, hfa, {"X": "Deposit"}, source, target,
                   dict(zip(keys, [float(v) for v in values])), kind, trace, line)


def teacher(rng: np.random.Generator, n: int, sources=("Ahead", "Left", "Right")) -> list[Example]:
    """A noisy servo demonstrator: many examples, deep trees, thresholds everywhere."""
    out = []
    for i in range(n):
        bearing = rng.uniform(-3.2, 3.2)
        distance = rng.uniform(0, 60)
        draw = rng.random()
        see = float(rng.random() < 0.5)
        source = sources[i % len(sources)]
        if distance < 2:
            target = "Grab"
        elif bearing > 0.3:
            target = "Left"
        elif bearing < -0.3:
            target = "Right"
        else:
            target = "Ahead"
        if rng.random() < 0.08:  # noise: deep trees, and mixed leaves where features tie
            target = ("Ahead", "Left", "Right", "Wait")[int(rng.integers(4))]
        out.append(ex(i, source, target, (bearing, distance, draw, see, 10.0)))
    return out


# ---- the recording rule -------------------------------------------------------------------


def test_switch_records_switch_and_default() -> None:
    f = {"a": 1.0}
    assert record("Ahead", "Left", f, once=False) == [
        ("Ahead", "Left", ExampleKind.SWITCH), ("Left", "Left", ExampleKind.DEFAULT)]


def test_no_default_after_a_once_behavior() -> None:
    assert record("Ahead", "Grab", {}, once=True) == [("Ahead", "Grab", ExampleKind.SWITCH)]


def test_no_change_no_example() -> None:
    assert record("Ahead", "Ahead", {"a": 1.0}, once=False) == []
    assert record("Grab", "Grab", {}, once=True) == []


def test_corrections() -> None:
    assert record("Ahead", "Left", {}, once=False, correction=True) == [
        ("Ahead", "Left", ExampleKind.CORRECTION), ("Left", "Left", ExampleKind.DEFAULT)]
    # "No, stay here" in testing mode is recorded too: one stay example.
    assert record("Left", "Left", {}, once=False, correction=True) == [
        ("Left", "Left", ExampleKind.CORRECTION)]


def test_recorder_numbers_examples_and_copies_features() -> None:
    recorder = Recorder("Seek", agent=2, bindings={"X": "Deposit"}, next_id=10)
    features = {"bearing": 0.5}
    made = recorder.observe(7, "Ahead", "Left", features, once=False)
    features["bearing"] = 9.0
    assert [(e.id, e.tick, e.agent, e.source, e.target, e.kind) for e in made] == [
        (10, 7, 2, "Ahead", "Left", ExampleKind.SWITCH),
        (11, 7, 2, "Left", "Left", ExampleKind.DEFAULT)]
    assert made[0].features == {"bearing": 0.5} and made[0].bindings == {"X": "Deposit"}
    assert recorder.observe(8, "Left", "Left", features, once=False) == []
    assert recorder.next_id == 12


# ---- fitting ------------------------------------------------------------------------------


def test_estimator_contract(library) -> None:
    est = StateTrees(random_state=3, max_depth=4)
    assert est.get_params() == {"random_state": 3, "criterion": "gini", "min_samples_leaf": 1,
                                "max_depth": 4}
    assert not hasattr(est, "trees_")
    assert est.fit(teacher(np.random.default_rng(0), 90), library.hfa("Seek")) is est
    copy = clone(est)
    assert copy.get_params() == est.get_params() and not hasattr(copy, "trees_")
    assert all(t.max_depth == 4 and t.random_state == 3 for t in est.trees_.values())
    assert list(est.trees_) == ["Ahead", "Left", "Right"]  # declaration order
    assert est.columns_ == KEYS


@pytest.mark.parametrize("params,name", [
    ({"random_state": None}, "random_state"), ({"random_state": -1}, "random_state"),
    ({"criterion": "mse"}, "criterion"), ({"min_samples_leaf": 0}, "min_samples_leaf"),
    ({"max_depth": 0}, "max_depth"), ({"max_depth": 2.5}, "max_depth"),
])
def test_parameters_are_checked_at_fit(library, params, name) -> None:
    est = StateTrees(**params)  # __init__ stores, never checks
    with pytest.raises(ValueError, match=rf"The '{name}' parameter of StateTrees must be .* Got"):
        est.fit(teacher(np.random.default_rng(0), 9), library.hfa("Seek"))


def test_classes_are_in_declaration_order_so_ties_match_the_walker(library) -> None:
    hfa = library.hfa("Seek")
    # Two examples, same features, Right and Left: a 50/50 leaf. Left is declared first.
    examples = [ex(0, "Ahead", "Right", (0, 5, 0.5, 0, 10)),
                ex(1, "Ahead", "Left", (0, 5, 0.5, 0, 10)),
                ex(2, "Ahead", "Ahead", (2, 5, 0.5, 0, 10))]
    est = StateTrees().fit(examples, hfa)
    assert est.classes_of("Ahead") == ("Ahead", "Left", "Right")
    clf = est.trees_["Ahead"]
    x = np.array([[0, 5, 0.5, 0, 10]])
    assert est.states_[int(clf.predict(x)[0])] == "Left"
    arrays = from_ast(tree_to_ast(clf, est.classes_of("Ahead"),
                                  column_calls(hfa, hfa_decl(library, hfa))), hfa)
    assert list(hfa.states)[int(arrays.predict(x)[0])] == "Left"
    assert "WL133" in {d.code for d in est.diagnostics_}


def test_one_leaf_and_empty_states(library) -> None:
    hfa = library.hfa("Seek")
    examples = [ex(0, "Ahead", "Left", (1, 5, 0.1, 0, 10)),
                ex(1, "Left", "Left", (1, 5, 0.1, 0, 10)),
                ex(2, "Left", "Left", (0.5, 9, 0.7, 1, 10))]
    est = StateTrees().fit(examples, hfa)
    assert est.single_leaf_ == ("Ahead", "Left")
    assert est.trees_["Left"].tree_.node_count == 1
    codes = {(d.code, m.group(1)) for d in est.diagnostics_
             for m in [re.search(r"state `(\w+)`", d.message)] if m}
    assert ("WL132", "Ahead") in codes and ("WL132", "Left") in codes
    # Right and Grab have no examples; only states the agent can be in are reported:
    # Left was a target (it has examples), Unused and Right never appear - not reported.
    assert "Right" in est.empty_ and "Right" not in est.trees_
    assert not any(d.code == "WL131" for d in est.diagnostics_)
    # A state entered but never left is reported: it stays in itself.
    est = StateTrees().fit(examples + [ex(3, "Left", "Right", (9, 9, 0.9, 1, 10))], hfa)
    empty = [d for d in est.diagnostics_ if d.code == "WL131"]
    assert len(empty) == 1 and "`Right`" in empty[0].message
    assert "stays in itself" in empty[0].message
    assert empty[0].path == hfa.path and empty[0].span == hfa.states["Right"].span


def test_contradictions_are_warned_with_count_and_ticks(library) -> None:
    hfa = library.hfa("Seek")
    same = (0.1, 5, 0.5, 0, 10)
    examples = [ex(0, "Ahead", "Left", same, tick=4, trace="demo.jsonl", line=2),
                ex(1, "Ahead", "Right", same, tick=9, trace="demo.jsonl", line=3),
                ex(2, "Ahead", "Ahead", (3, 5, 0.5, 0, 10), tick=12),
                # Equal as float32 (what the tree sees) though not as float64:
                ex(3, "Ahead", "Left", (0.2, 5, 0.5, 0, 10), tick=20),
                ex(4, "Ahead", "Ahead", (0.2 + 1e-12, 5, 0.5, 0, 10), tick=21)]
    est = StateTrees().fit(examples, hfa)
    [warning] = [d for d in est.diagnostics_ if d.code == "WL133"]
    assert "2 feature vectors" in warning.message and "4 examples" in warning.message
    assert "ticks 4, 9, 20, 21" in warning.message
    assert warning.location() == "demo.jsonl:2:1"
    assert not warning.is_error


@pytest.mark.parametrize("value,what", [(float("nan"), "NaN"), (float("inf"), "infinite"),
                                        (-float("inf"), "infinite"), (1e39, "beyond float32")])
def test_non_finite_features_are_errors(library, value, what) -> None:
    hfa = library.hfa("Seek")
    examples = teacher(np.random.default_rng(0), 30)
    examples[7] = ex(7, "Left", "Ahead", (value, 5, 0.5, 0, 10), trace="t.jsonl", line=9)
    with pytest.raises(TrainingError) as caught:
        StateTrees().fit(examples, hfa)
    [error] = caught.value.diagnostics
    assert error.code == "L104" and what in error.message and "`bearing`" in error.message
    assert error.location() == "t.jsonl:9:1" and error.is_error


def test_bad_examples_are_errors_all_at_once(library) -> None:
    hfa = library.hfa("Seek")
    good = teacher(np.random.default_rng(0), 12)
    examples = good + [
        ex(100, "Ahead", "Lefft", (0, 1, 0, 0, 10)),  # not a state
        ex(101, "Nowhere", "Left", (0, 1, 0, 0, 10)),
        ex(102, "Ahead", "Left", (0, 1, 0, 0, 10), hfa="Turn"),  # another HFA
        Example(103, 103, 0, "Seek", {}, "Ahead", "Left", {"bearing": 1.0}),  # missing columns
        Example(104, 104, 0, "Seek", {}, "Ahead", "Left",
                {**dict(zip(KEYS, [0.0] * 5)), "bearing": "0.5"}),  # a string
    ]
    with pytest.raises(TrainingError) as caught:
        StateTrees().fit(examples, hfa)
    codes = [d.code for d in caught.value.diagnostics]
    assert codes.count("L102") == 2 and "L101" in codes and codes.count("L103") == 2
    assert any("did you mean `Left`" in (d.hint or "") for d in caught.value.diagnostics)


def test_no_examples_is_an_error(library) -> None:
    with pytest.raises(TrainingError) as caught:
        StateTrees().fit([], library.hfa("Seek"))
    assert caught.value.diagnostics[0].code == "L105"


def test_constant_and_duplicated_features_warn(library) -> None:
    hfa = library.hfa("Seek")
    rng = np.random.default_rng(1)
    examples = []
    for i in range(20):
        b = rng.uniform(-1, 1)
        examples.append(ex(i, "Ahead", "Left" if b > 0 else "Ahead", (b, b, 0.5, 0, 10)))
    est = StateTrees().fit(examples, hfa)
    codes = {d.code: d.message for d in est.diagnostics_}
    assert "`RandomDraw`" in codes["WL134"] and "`DistanceTo(NearestVisibleBox)`" in codes["WL134"]
    assert "`bearing` = `distance`" in codes["WL135"]


def test_rule_states_are_retrained_and_flag_states_are_not_learned(library, lib_dir) -> None:
    hfa = library.hfa("Seek")
    examples = teacher(np.random.default_rng(0), 30) + [
        ex(50, "Wait", "Left", (0, 5, 0.5, 0, 10)), ex(51, "Wait", "Wait", (0, 5, 0.5, 0, 10)),
        ex(52, "Wait", "Left", (0, 5, 0.5, 0, 11)), ex(53, "Finish", "Left", (0, 5, 0.5, 0, 10))]
    est = StateTrees().fit(examples, hfa)
    assert "Wait" in est.trees_ and "Finish" not in est.trees_
    codes = {d.code: d for d in est.diagnostics_}
    assert "replaces them" in codes["WL136"].message and "`Wait`" in codes["WL136"].message
    assert "WL137" in codes
    # In the file, the learned block takes the place of Wait's rules.
    saved = save_trained_hfa(library, "Seek", est, lib_dir / "o.hfa")
    assert "ICanSeeABox -> Ahead" not in saved.text and "from Wait learned {" in saved.text
    assert saved.text.index("state Unused") if "state Unused" in saved.text else True
    reloaded = load_library(lib_dir).hfa("SeekTrained")
    assert "Wait" in reloaded.learned and "Wait" not in reloaded.rules


def test_refit_relearns_only_the_given_states(library) -> None:
    hfa = library.hfa("Seek")
    examples = teacher(np.random.default_rng(0), 300)
    est = StateTrees().fit(examples, hfa)
    before = dict(est.trees_)
    fewer = [e for e in examples if not (e.source == "Left" and e.tick < 150)]
    est.refit(fewer, ["Left"])
    assert est.trees_["Ahead"] is before["Ahead"] and est.trees_["Right"] is before["Right"]
    assert est.trees_["Left"] is not before["Left"]
    # The relearned tree is the one a fresh fit on the same examples gives.
    fresh = StateTrees().fit(fewer, hfa)
    calls = column_calls(hfa, hfa_decl(library, hfa))
    for state in ("Ahead", "Left", "Right"):
        assert tree_to_ast(est.trees_[state], est.classes_of(state), calls) == \
            tree_to_ast(fresh.trees_[state], fresh.classes_of(state), calls)
    assert len(est.examples_["Left"]) == len(fresh.examples_["Left"])
    # Unlearning every example of a state removes its tree.
    est.refit([e for e in fewer if e.source != "Right"], ["Right"])
    assert "Right" not in est.trees_ and est.trees_["Ahead"] is before["Ahead"]
    with pytest.raises(ValueError, match="must name states"):
        est.refit(fewer, ["Nope"])


def test_a_failed_refit_changes_nothing(library) -> None:
    hfa = library.hfa("Seek")
    examples = teacher(np.random.default_rng(0), 60)
    est = StateTrees().fit(examples, hfa)
    before = dict(est.trees_)
    bad = examples + [ex(99, "Left", "Ahead", (float("nan"), 1, 0, 0, 10))]
    with pytest.raises(TrainingError):
        est.refit(bad, ["Left"])
    assert est.trees_ == before


# ---- export and the round trip ------------------------------------------------------------


def _edge_vectors(clf, n_features: int, rng: np.random.Generator, n: int = 6000) -> np.ndarray:
    """Random vectors, plus for every threshold: the threshold itself, one float64 step and one
    float32 step either side of it, and float32(threshold) (a different number: thresholds
    are float64 midpoints of float32 values)."""
    t = clf.tree_
    low = np.array([-3.5, -1.0, -0.1, -0.5, 5.0])[:n_features]
    high = np.array([3.5, 65.0, 1.1, 1.5, 15.0])[:n_features]
    X = rng.uniform(low, high, size=(n, n_features))
    rows = []
    for node in range(t.node_count):
        if t.children_left[node] == -1:
            continue
        f, thr = int(t.feature[node]), float(t.threshold[node])
        t32 = np.float32(thr)
        for value in (thr, np.nextafter(thr, np.inf), np.nextafter(thr, -np.inf), float(t32),
                      float(np.nextafter(t32, np.float32(np.inf))),
                      float(np.nextafter(t32, np.float32(-np.inf)))):
            base = rng.uniform(low, high, size=(4, n_features))
            base[:, f] = value
            rows.append(base)
    return np.vstack([X, *rows])


def _check_round_trip(est: StateTrees, saved_hfa, original_keys, rng) -> int:
    checked = 0
    states = list(saved_hfa.states)
    order = [original_keys.index(c.key) for c in saved_hfa.columns]
    for state, clf in est.trees_.items():
        arrays = from_ast(saved_hfa.learned[state].root, saved_hfa)
        X = _edge_vectors(clf, len(original_keys), rng)
        assert len(X) >= 5000
        expected = clf.predict_proba(X)
        got = arrays.proba(X[:, order])
        columns = [states.index(c) for c in est.classes_of(state)]
        assert np.array_equal(got[:, columns], expected), state  # identical floats
        assert np.all(np.delete(got, columns, axis=1) == 0.0)
        predicted = [est.states_[int(c)] for c in clf.predict(X)]
        walked = [states[int(i)] for i in arrays.predict(X[:, order])]
        assert walked == predicted, state
        # Leaves by leaves too: the very same leaf ids as scikit-learn's apply().
        assert np.array_equal(arrays.leaves_of(X[:, order]), clf.apply(X.astype(np.float32)))
        checked += len(X)
    return checked


def test_saved_trees_predict_exactly_what_sklearn_predicts(library, lib_dir: Path) -> None:
    hfa = library.hfa("Seek")
    est = StateTrees(random_state=7).fit(teacher(np.random.default_rng(5), 3000), hfa)
    assert all(t.tree_.node_count > 50 for t in est.trees_.values())
    out = lib_dir / "seek_trained.hfa"
    saved = save_trained_hfa(library, "Seek", est, out, traces=["sha256:" + "0" * 64])
    reloaded = load_library(lib_dir)
    assert reloaded.errors == []
    assert not [d for d in reloaded.diagnostics if d.path.endswith("seek_trained.hfa")
                and d.code not in ("W222",)], saved.diagnostics
    checked = _check_round_trip(est, reloaded.hfa("SeekTrained"), list(KEYS),
                                np.random.default_rng(11))
    assert checked >= 3 * 5000


def test_round_trip_with_max_depth_and_min_samples_leaf(library, lib_dir: Path) -> None:
    hfa = library.hfa("Seek")
    est = StateTrees(random_state=1, max_depth=6, min_samples_leaf=5, criterion="entropy")
    est.fit(teacher(np.random.default_rng(2), 1500), hfa)
    saved = save_trained_hfa(library, "Seek", est, lib_dir / "t.hfa", new_name="SeekDeep")
    text = saved.text
    assert "max_depth 6;" in text and "min_samples_leaf 5;" in text
    assert 'criterion "entropy";' in text
    reloaded = load_library(lib_dir)
    assert reloaded.errors == []
    _check_round_trip(est, reloaded.hfa("SeekDeep"), list(KEYS), np.random.default_rng(3))


def test_thresholds_and_leaves_as_text(library) -> None:
    hfa = library.hfa("Seek")
    est = StateTrees(max_depth=5).fit(teacher(np.random.default_rng(5), 600), hfa)
    calls = column_calls(hfa, hfa_decl(library, hfa))
    root = tree_to_ast(est.trees_["Ahead"], est.classes_of("Ahead"), calls)
    t = est.trees_["Ahead"].tree_
    splits, leaves, stack = [], [], [root]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.Split):
            splits.append(node)
            stack.extend((node.right, node.left))
        else:
            leaves.append(node)
    assert len(splits) + len(leaves) == t.node_count
    for split in splits:
        assert split.threshold.text == repr(split.threshold.value)
        assert float(split.threshold.text) == split.threshold.value
    assert sum(leaf.samples for leaf in leaves) == t.n_node_samples[0]
    for leaf in leaves:
        assert all(p.probability.value > 0 for p in leaf.distribution)
        assert leaf.single == (len(leaf.distribution) == 1)
    assert any(not leaf.single for leaf in leaves)  # the noise makes mixed leaves


def test_provenance(library, lib_dir: Path) -> None:
    hfa = library.hfa("Seek")
    examples = teacher(np.random.default_rng(5), 90)
    examples[0] = Example(0, 0, 0, "Seek", {"X": "Deposit"}, "Ahead", "Left",
                          examples[0].features, ExampleKind.CORRECTION)
    est = StateTrees(random_state=5).fit(examples, hfa)
    saved = save_trained_hfa(library, "Seek", est, lib_dir / "o.hfa",
                             traces=["sha256:aa", "sha256:bb"])
    reloaded = load_library(lib_dir)
    assert reloaded.errors == [] and not [d for d in reloaded.warnings if d.code == "W242"]
    provenance = reloaded.hfa("SeekTrained").learned["Ahead"].provenance
    import sklearn
    assert provenance["traces"] == ["sha256:aa", "sha256:bb"]
    assert provenance["examples"] == [30.0] and provenance["corrections"] == [1.0]
    assert provenance["random_state"] == [5.0] and provenance["sklearn"] == [sklearn.__version__]
    assert provenance["classes"] == list(est.classes_of("Ahead"))
    assert "criterion" not in provenance and "max_depth" not in provenance
    assert saved.learned == ("Ahead", "Left", "Right")


def test_trimming_states_and_features(library, lib_dir: Path) -> None:
    hfa = library.hfa("Seek")
    examples = teacher(np.random.default_rng(5), 900)  # targets Ahead/Left/Right/Grab/Wait
    est = StateTrees().fit(examples, hfa)
    saved = save_trained_hfa(library, "Seek", est, lib_dir / "o.hfa")
    # Finish and Unused: never a target, no transition leads there.
    assert saved.dropped_states == ("Finish", "Unused")
    assert saved.states == ("Ahead", "Left", "Right", "Grab", "Wait")
    # The constant column is never tested; ICanSeeABox stays for Wait's hand-written rule.
    assert saved.dropped_columns == ("DistanceTo(NearestVisibleBox)",)
    text = saved.text
    assert "features bearing = DirectionTo(X), distance = DistanceTo(X), RandomDraw, " \
           "ICanSeeABox;" in text  # aliases kept
    assert "from Wait {\n        ICanSeeABox -> Ahead;\n    }" in text
    assert "state Finish" not in text and "state Unused" not in text
    assert 'import "lib.hfa";' in text and text.count("format 1;") == 1
    # Without trimming everything stays.
    untrimmed = trained_hfa(library, "Seek", est, name="X", trim=False)
    assert untrimmed.dropped_states == () and untrimmed.dropped_columns == ()


def test_an_earlier_learned_tree_is_kept(library, lib_dir: Path) -> None:
    hfa = library.hfa("Turn")
    keys = ("RandomDraw", "ICanSeeABox")
    examples = [Example(i, i, 0, "Turn", {}, "A", "B" if i % 2 else "A",
                        {"RandomDraw": i / 10, "ICanSeeABox": 0.0}) for i in range(10)]
    est = StateTrees().fit(examples, hfa)
    assert list(est.trees_) == ["A"]
    saved = save_trained_hfa(library, "Turn", est, lib_dir / "turn.hfa")
    reloaded = load_library(lib_dir)
    assert reloaded.errors == []
    trained = reloaded.hfa("TurnTrained")
    assert set(trained.learned) == {"A", "B"}
    assert trained.learned["B"].root == library.hfa("Turn").learned["B"].root
    assert saved.dropped_columns == ("ICanSeeABox",) and keys


def test_written_file_validates_and_renders(library, lib_dir: Path, tmp_path: Path, capsys) -> None:
    est = StateTrees().fit(teacher(np.random.default_rng(5), 300), library.hfa("Seek"))
    save_trained_hfa(library, "Seek", est, lib_dir / "seek_trained.hfa")
    assert main(["validate", str(lib_dir)]) == 0
    out = tmp_path / "seek.svg"
    assert main(["render", str(lib_dir), "--hfa", "SeekTrained", "-o", str(out)]) == 0
    assert out.exists() and out.stat().st_size > 0
    # Elsewhere than the library: the import goes back to it.
    other = tmp_path / "elsewhere" / "deep" / "seek.hfa"
    with pytest.raises(FileNotFoundError):  # a folder that does not exist is not made up
        save_trained_hfa(library, "Seek", est, other)
    other.parent.mkdir(parents=True)
    saved = save_trained_hfa(library, "Seek", est, other)
    assert 'import "../../lib/lib.hfa";' in saved.text
    assert load_library(other).errors == []


def test_saving_is_deterministic(library, lib_dir: Path) -> None:
    texts = []
    for _ in range(2):
        lib = load_library(lib_dir / "lib.hfa")
        est = StateTrees(random_state=2).fit(teacher(np.random.default_rng(5), 500),
                                             lib.hfa("Seek"))
        texts.append(trained_hfa(lib, "Seek", est, name="S").decl)
    assert texts[0] == texts[1]


def test_name_clashes_and_controllers(library, lib_dir: Path) -> None:
    est = StateTrees().fit(teacher(np.random.default_rng(5), 60), library.hfa("Seek"))
    with pytest.raises(HitabError) as caught:
        save_trained_hfa(library, "Seek", est, lib_dir / "x.hfa", new_name="Turn")
    assert caught.value.diagnostics[0].code == "L111"
    with pytest.raises(HitabError):
        save_trained_hfa(library, "Seek", est, lib_dir / "x.hfa", new_name="if")
    assert not (lib_dir / "x.hfa").exists()
    # Overwriting the file of an earlier training under the same name is fine.
    save_trained_hfa(library, "Seek", est, lib_dir / "x.hfa")
    again = load_library(lib_dir)
    save_trained_hfa(again, "Seek", est, lib_dir / "x.hfa")
    lead = library.hfa("Squad.Lead")
    est_lead = StateTrees().fit([Example(0, 0, 0, "Squad.Lead", {}, "Roam", "Home",
                                         {"AnySee": 1.0})], lead)
    with pytest.raises(HitabError) as caught:
        save_trained_hfa(library, "Squad.Lead", est_lead, lib_dir / "lead.hfa")
    assert caught.value.diagnostics[0].code == "L110"
    with pytest.raises(ValueError):
        save_trained_hfa(library, "Seek", est, lib_dir / "y.hfa", replace=True)


def test_replace_rewrites_the_declaration_in_place(library, lib_dir: Path) -> None:
    est = StateTrees().fit(teacher(np.random.default_rng(5), 300), library.hfa("Seek"))
    saved = save_trained_hfa(library, "Seek", est, replace=True)
    text = (lib_dir / "lib.hfa").read_text(encoding="utf-8")
    assert saved.path == Path(library.hfa("Seek").path) and saved.text == text
    # The rest of the (canonical) file is byte for byte what it was, comments included.
    before, after = LIB.split("// Seek: the demonstrator")[0], LIB.split("hfa Turn {")[1]
    assert text.startswith(before) and text.endswith(after)
    assert "// the columns" in text and "start state Ahead: Forward;  // go" in text
    assert "// hand-written rules stay" in text and "from Ahead learned {" in text
    reloaded = load_library(lib_dir)
    assert reloaded.errors == []
    _check_round_trip(est, reloaded.hfa("Seek"), list(KEYS), np.random.default_rng(0))
    # A controller's HFA can be saved in place.
    lead = reloaded.hfa("Squad.Lead")
    examples = [Example(i, i, 0, "Squad.Lead", {}, "Roam", "Home" if i % 3 else "Roam",
                        {"AnySee": float(i % 3 != 0)}) for i in range(9)]
    save_trained_hfa(reloaded, "Squad.Lead", StateTrees().fit(examples, lead), replace=True)
    final = load_library(lib_dir)
    assert final.errors == [] and "Roam" in final.hfa("Squad.Lead").learned


def test_nothing_is_written_when_the_text_would_not_load(library, lib_dir: Path,
                                                         monkeypatch) -> None:
    from hitab_dsl.learning import export

    est = StateTrees().fit(teacher(np.random.default_rng(5), 60), library.hfa("Seek"))
    real = export.format_ast
    monkeypatch.setattr(export, "format_ast", lambda f: real(f).replace("state Left", "state 1x"))
    with pytest.raises(HitabError):
        save_trained_hfa(library, "Seek", est, lib_dir / "bad.hfa")
    assert sorted(p.name for p in lib_dir.iterdir()) == ["lib.hfa"]


def test_fitted_ast_reparses_identically(library) -> None:
    hfa = library.hfa("Seek")
    est = StateTrees().fit(teacher(np.random.default_rng(8), 800), hfa)
    built = trained_hfa(library, "Seek", est, name="Copy")
    from hitab_dsl.language.fmt import format_ast
    text = format_ast(ast.FileAst((built.decl,)))
    parsed = parse_text(text)
    assert parsed.ok and parsed.ast is not None
    assert parsed.ast.items[0] == built.decl  # equality ignores spans: same numbers, same tree


def test_library_files_untouched_by_new_file_saves(library, lib_dir: Path, tmp_path) -> None:
    copy = tmp_path / "copy.hfa"
    shutil.copy(lib_dir / "lib.hfa", copy)
    est = StateTrees().fit(teacher(np.random.default_rng(5), 60), library.hfa("Seek"))
    save_trained_hfa(library, "Seek", est, lib_dir / "o.hfa")
    assert (lib_dir / "lib.hfa").read_bytes() == copy.read_bytes()


def test_an_hfa_without_features_learns_frequencies(library, lib_dir: Path) -> None:
    hfa = library.hfa("Flip")
    examples = [Example(i, i, 0, "Flip", {}, "On", "Off" if i % 4 == 0 else "On", {})
                for i in range(8)]
    est = StateTrees().fit(examples, hfa)
    assert est.trees_["On"].tree_.node_count == 1
    assert not [d for d in est.diagnostics_ if d.code in ("WL133", "WL134", "WL135")]
    save_trained_hfa(library, "Flip", est, lib_dir / "flip.hfa")
    reloaded = load_library(lib_dir)
    assert reloaded.errors == []
    arrays = from_ast(reloaded.hfa("FlipTrained").learned["On"].root, reloaded.hfa("FlipTrained"))
    assert arrays.value[arrays.leaf_of(np.zeros(0))].tolist() == [0.75, 0.25]
