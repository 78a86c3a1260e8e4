"""The patrol controller trained from demonstration (paper section 4, subfigures 9 and 10):
CollectivePatrol, then CollectivePatrolAndDefer over the trained CollectivePatrol, each with a
handful of examples, a slip taken back and corrections given in testing mode; both saved beside
the hand-coded HFAs in the controller block, reloaded, and run in the patrol world."""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.demonstrators.patrol_controller import (
    LAYOUT,
    boss_world,
    collective_patrol_and_defer_teacher,
    collective_patrol_teacher,
    demonstrate_collective_patrol,
    demonstrate_collective_patrol_and_defer,
    intruder_world,
)
from hitab_dsl.learning.examples import ExampleKind
from hitab_dsl.model import load_library
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import ARGMAX, most_likely_next

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("lib") / "patrol"
    # With the trained robots (the demonstrators run them); the committed trained controllers
    # in controller.hfa are replaced by the ones saved here.
    shutil.copytree(ROOT / "library" / "patrol", folder, ignore=shutil.ignore_patterns("traces"))
    library = load_library(folder)
    patrol = demonstrate_collective_patrol(library, seed=1)
    patrol.session.save(new_name="CollectivePatrolTrained")
    library = load_library(folder)
    assert library.ok, [f"{d.location()} {d.message}" for d in library.errors]
    defer = demonstrate_collective_patrol_and_defer(
        library, seed=1, substitute={"CollectivePatrol": "CollectivePatrolTrained"})
    defer.session.save(new_name="CollectivePatrolAndDeferTrained")
    reloaded = load_library(folder)
    assert reloaded.ok, [f"{d.location()} {d.message}" for d in reloaded.errors]
    return patrol, defer, reloaded


def _count(demo, kind: ExampleKind) -> int:
    return sum(e.kind is kind for e in demo.session.examples)


def test_few_examples_one_slip_taken_back(trained) -> None:
    patrol, defer, _ = trained
    for demo in (patrol, defer):
        assert demo.mistakes == 1
        assert 0 < _count(demo, ExampleKind.SWITCH) <= 10
    # The slip (going home before anyone captured the intruder) left no example behind.
    for example in patrol.session.examples:
        if example.kind is ExampleKind.SWITCH and example.target == "GoHome":
            assert example.features["AnyoneDone"] == 1.0
    assert patrol.session.world.captured >= 4  # two in training mode, two with the trees in charge


def test_learned_collective_patrol_agrees_with_the_teacher(trained) -> None:
    """On every situation a hand-coded run shows (a new seed), the learned transitions pick
    what the teacher would."""
    _, _, library = trained
    hfa = library.hfa("PatrolController.CollectivePatrolTrained")
    assert hfa.learned, "no learned transitions were saved"
    world = intruder_world(seed=7)
    run = HierarchyInterpreter(library, LAYOUT, world, seed=7, runs={1: "CollectivePatrol"})
    keys = [c.key for c in hfa.columns]
    seen = set()
    for _ in range(1500):
        f = run.observe(1, 0)
        seen.add(tuple(f[k] for k in ("AnyoneSeesIntruder", "AnyoneDone", "AllDone")))
        run.step()
    assert len(seen) >= 3
    agree = total = 0
    for state, (sees, anyone, everyone) in itertools.product(hfa.states, seen):
        values = {"AnyoneSeesIntruder": sees, "AnyoneDone": anyone, "AllDone": everyone}
        x = np.array([values[k] for k in keys])
        agree += most_likely_next(hfa, state, x) == collective_patrol_teacher(state, sees > 0.5,
                                                                     anyone > 0.5, everyone > 0.5)
        total += 1
    assert agree / total >= 0.9, f"agreement {agree}/{total}"


def test_trained_collective_patrol_captures_and_brings_everyone_home(trained) -> None:
    _, _, library = trained
    for seed in (14, 15):
        world = intruder_world(seed, intruders=2)
        run = HierarchyInterpreter(library, LAYOUT, world, seed=seed, leaves=ARGMAX,
                                   runs={1: "CollectivePatrolTrained"})
        pursuing = set()
        for _ in range(4000):
            step = run.step()
            if step.controllers[0].states == ("Pursue",):
                pursuing |= {a.agent for a in step.agents.agents if a.states[0] == "Approach"}
            if world.captured == 2 and step.controllers[0].states == ("Roam",):
                break
        assert world.captured == 2, f"seed {seed}: captured {world.captured}"
        assert pursuing == {0, 1, 2, 3}  # every robot joined the attack, not only the finder


def test_learned_defer_runs_away_from_the_boss_and_resumes(trained) -> None:
    _, _, library = trained
    hfa = library.hfa("PatrolController.CollectivePatrolAndDeferTrained")
    # Trained bottom-up: its Patrolling state runs the trained CollectivePatrol.
    assert hfa.states["Patrolling"].behavior == "PatrolController.CollectivePatrolTrained"
    for state, seen in itertools.product(hfa.states, (0.0, 1.0)):
        assert most_likely_next(hfa, state, np.array([seen])) == \
            collective_patrol_and_defer_teacher(state, seen > 0.5)
    world = boss_world(seed=21)
    run = HierarchyInterpreter(library, LAYOUT, world, seed=21, leaves=ARGMAX,
                               runs={1: "CollectivePatrolAndDeferTrained"})
    states = [run.step().controllers[0].states[0] for _ in range(1200)]
    assert "Defer" in states
    deferred = states.index("Defer")
    assert "Patrolling" in states[deferred:], "never resumed the patrol"
