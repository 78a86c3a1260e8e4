"""The forage controllers trained from demonstration, one level at a time (paper section 5):
the Level 1 ControlForage over five agents running their trained behaviors, then the Level N
ControlForage over five Level 1 controllers running the trained Level 1 ControlForage. Each
with a handful of examples, a slip taken back and corrections in testing mode; saved beside
the hand-coded HFAs in their controller blocks, reloaded, compared with the teacher and run."""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.demonstrators.forage_controllers import (
    control_forage_l1_teacher,
    control_forage_ln_teacher,
    demonstrate_control_forage_l1,
    demonstrate_control_forage_l1_crowd,
    demonstrate_control_forage_ln,
    demonstrate_control_forage_ln_crowd,
    l1_world,
    ln_world,
)
from hitab_dsl.learning.examples import ExampleKind
from hitab_dsl.model import load_library
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import ARGMAX, Program, most_likely_next

ROOT = Path(__file__).resolve().parents[1]
AGENTS = {"Forage": "ForageTrained", "Goto": "GotoTrained", "ReturnWithBox": "ReturnWithBoxTrained"}
L1 = "ForageL1.ControlForage"
LN = "ForageLN.ControlForage"


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("lib") / "forage"
    shutil.copytree(ROOT / "library" / "forage", folder, ignore=shutil.ignore_patterns("traces"))
    library = load_library(folder)
    l1 = demonstrate_control_forage_l1(library, seed=2)
    l1.session.save(new_name="ControlForageTrained")
    library = load_library(folder)
    assert library.ok, [f"{d.location()} {d.message}" for d in library.errors]
    ln = demonstrate_control_forage_ln(library, seed=2)
    ln.session.save(new_name="ControlForageTrained")
    reloaded = load_library(folder)
    assert reloaded.ok, [f"{d.location()} {d.message}" for d in reloaded.errors]
    return l1, ln, reloaded


def _count(demo, kind: ExampleKind) -> int:
    return sum(e.kind is kind for e in demo.session.examples)


def test_few_examples_one_slip_taken_back_trained_bottom_up(trained) -> None:
    l1, ln, _ = trained
    for demo in (l1, ln):
        assert demo.mistakes == 1
        assert 0 < _count(demo, ExampleKind.SWITCH) <= 15
    # The slip (hauling before the group had gathered) left no example behind.
    for example in l1.session.examples:
        if example.kind is ExampleKind.SWITCH and example.target == "Haul":
            assert example.features["ShareAtHeldBox"] >= 1.0
    # Demonstrated over trained subordinates: agents under L1, trained L1 controllers under LN.
    assert l1.session.stand_ins == AGENTS
    assert ln.session.stand_ins == {**AGENTS, L1: "ForageL1.ControlForageTrained"}


@pytest.mark.parametrize("level, teacher, keys, world, layout, runs", [
    (L1, control_forage_l1_teacher, ("SomeoneIsAttachedToABox", "SomeoneIsFinished",
                                     "ShareAtHeldBox"), l1_world, "TrainL1", {1: "ControlForage"}),
    (LN, control_forage_ln_teacher, ("SomeoneNeedsHelp", "SomeoneIsFinished", "ShareAtHeldBox"),
     ln_world, "TrainLN", {2: "ControlForage"}),
])
def test_learned_controller_agrees_with_the_teacher(trained, level, teacher, keys, world,
                                                    layout, runs) -> None:
    """On every situation a hand-coded run shows (a new seed), the learned transitions pick
    what the teacher would."""
    _, _, library = trained
    hfa = library.hfa(level.replace("ControlForage", "ControlForageTrained"))
    assert hfa.learned, "no learned transitions were saved"
    w = world(7)
    run = HierarchyInterpreter(library, layout, w, seed=7, runs=runs)
    top = max(runs)
    seen = set()
    for _ in range(2500):
        f = run.observe(top, 0)
        seen.add(tuple(f[k] for k in keys))
        run.step()
    assert len(seen) >= 3
    columns = [c.key for c in hfa.columns]
    agree = total = 0
    for state, values in itertools.product(hfa.states, seen):
        features = dict(zip(keys, values))
        x = np.array([features[k] for k in columns])
        wanted = teacher(state, values[0] > 0.5, values[1] > 0.5, values[2])
        agree += most_likely_next(hfa, state, x) == wanted
        total += 1
    assert agree / total >= 0.9, f"agreement {agree}/{total}"


def _delivered(library, layout: str, world, runs: dict, stand_ins: dict, ticks: int) -> int:
    run = HierarchyInterpreter(Program(library, substitute=stand_ins), layout, world, seed=5,
                               leaves=ARGMAX, runs=runs)
    for _ in range(ticks):
        run.step()
    return world.collected


def test_trained_level1_controller_hauls_boxes_home(trained) -> None:
    _, _, library = trained
    totals = {"ControlForage": 0, "ControlForageTrained": 0}
    for seed in (11, 12):
        for name in totals:
            totals[name] += _delivered(library, "TrainL1", l1_world(seed), {1: name}, AGENTS,
                                       4000)
    assert totals["ControlForage"] >= 2
    assert totals["ControlForageTrained"] >= 0.8 * totals["ControlForage"], totals


def test_trained_level_n_controller_gathers_groups_at_the_big_box(trained) -> None:
    _, _, library = trained
    stand_ins = {**AGENTS, L1: "ForageL1.ControlForageTrained"}
    world = ln_world(13)
    big = int(np.flatnonzero(world.box_size == 25)[0])
    start = world.box_position[big].copy()
    _delivered(library, "TrainLN", world, {2: "ControlForageTrained"}, stand_ins, 4000)
    # The size-25 box needs all 25 agents: it was collected (it respawned elsewhere).
    assert not np.allclose(world.box_position[big], start), "the big box never moved"


def test_among_other_groups_the_demonstration_shows_a_gathering_whose_box_is_lost() -> None:
    """TrainL1Crowd, the other three groups running the hand-coded ControlForage: training
    runs until the teacher has sent the group from Gather back to Foraging once (hauls=0 keeps
    it short), which a lone group in TrainL1 never shows; the learned Gather tree uses it."""
    library = load_library(ROOT / "library" / "forage")
    demo = demonstrate_control_forage_l1_crowd(library, seed=2, hauls=0, tested_hauls=0,
                                               max_ticks=4_000)
    session = demo.session
    assert session.tick < 4_000  # stopped because the case happened, not at the cap
    lost = [e for e in session.examples if e.kind is ExampleKind.SWITCH
            and e.source == "Gather" and e.target == "Foraging"]
    assert lost and all(e.features["SomeoneIsAttachedToABox"] == 0.0 for e in lost)
    decision = session.decide("Gather", {"SomeoneIsAttachedToABox": 0.0,
                                         "SomeoneIsFinished": 0.0, "ShareAtHeldBox": 0.0})
    assert (decision.next, decision.by) == ("Foraging", "tree")
    # Only controller 0 is demonstrated; the others kept the library's hand-coded HFA.
    assert {e.agent for e in session.examples} == {0}
    others = [session.interpreter.unit(1, i).instance.code for i in (1, 2, 3)]
    assert all(code is not session._compiled and not code.trees for code in others)


def test_beside_another_hierarchy_the_demonstration_shows_a_convergence_given_up() -> None:
    """TrainLNCrowd, the other Level 2 controller running the hand-coded ControlForage over
    trained Level 1 controllers: training runs until the teacher has sent the hierarchy from
    Converge back to Independent once (the big box let go or taken), which TrainLN never shows;
    the learned Converge tree uses it. Seed 3 shows it early (hauls=0 keeps it short)."""
    library = load_library(ROOT / "library" / "forage")
    demo = demonstrate_control_forage_ln_crowd(library, seed=3, hauls=0, tested_hauls=0,
                                               max_ticks=3_000)
    session = demo.session
    assert session.tick < 3_000  # stopped because the case happened, not at the cap
    given_up = [e for e in session.examples if e.kind is ExampleKind.SWITCH
                and e.source == "Converge" and e.target == "Independent"]
    assert given_up and all(e.features["SomeoneNeedsHelp"] == 0.0 for e in given_up)
    decision = session.decide("Converge", {"SomeoneNeedsHelp": 0.0, "SomeoneIsFinished": 0.0,
                                           "ShareAtHeldBox": 0.5})
    assert (decision.next, decision.by) == ("Independent", "tree")
    assert session.stand_ins["ForageL1.ControlForage"] == "ForageL1.ControlForageTrained"
    other = session.interpreter.unit(2, 1).instance.code
    assert other is not session._compiled and not other.trees  # the library's hand-coded HFA


def test_the_shipped_trained_controllers_give_up_what_they_lost() -> None:
    """The shipped trained controllers (demonstrated in crowds) leave Gather, and Converge, when
    nobody holds the box any more, and otherwise go on as the teachers do: what the ones
    demonstrated alone (TrainL1, TrainLN) never learned."""
    library = load_library(ROOT / "library" / "forage")
    for name, teacher, state, lost in (
            (L1, control_forage_l1_teacher, "Gather", "Foraging"),
            (LN, control_forage_ln_teacher, "Converge", "Independent")):
        hfa = library.hfa(name + "Trained")
        columns = [c.key for c in hfa.columns]
        first = "SomeoneIsAttachedToABox" if name == L1 else "SomeoneNeedsHelp"
        # Nobody holding a box: no share at one (Level 1); a Level N share may still come from
        # a small box (its example showed 0.0; the tree's cut keeps Haul for shares near 1).
        cases = [(1.0, share) for share in (0.0, 0.4, 1.0)] + [(0.0, 0.0)]
        if name == LN:
            cases.append((0.0, 0.4))
        for held, share in cases:
            values = {first: held, "SomeoneIsFinished": 0.0, "ShareAtHeldBox": share}
            x = np.array([values[c] for c in columns])  # a trimmed feature is left out
            wanted = teacher(state, held > 0.5, False, share)
            assert most_likely_next(hfa, state, x) == wanted, (name, values)
            if held == 0.0:
                assert wanted == lost
