"""Issue 3's acceptance test: the forage library's Goto(X) and Wander learned in the tiny world
from a scripted demonstrator with at most 30 switch examples each."""

from __future__ import annotations

import itertools
import shutil
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.demonstrators.forage import (
    bearing_grid,
    demonstrate_goto,
    demonstrate_wander,
    goto_teacher,
)
from hitab_dsl.learning.examples import ExampleKind
from hitab_dsl.learning.trees import from_ast
from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import ARGMAX, ReferenceInterpreter
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("lib") / "forage"
    shutil.copytree(ROOT / "library" / "forage", folder, ignore=shutil.ignore_patterns("traces"))
    library = load_library(folder)
    goto = demonstrate_goto(library, seed=3)
    wander = demonstrate_wander(library, seed=5)
    # Replacing the copies of the shipped trained files on purpose: a session says so.
    goto.session.save(folder / "goto_trained.hfa", new_name="GotoTrained", overwrite=True)
    wander.session.save(folder / "wander_trained.hfa", new_name="WanderTrained", overwrite=True)
    reloaded = load_library(folder)
    assert reloaded.ok, [f"{d.location()} {d.message}" for d in reloaded.errors]
    return goto, wander, reloaded


def _switches(demo) -> int:
    return sum(e.kind is ExampleKind.SWITCH for e in demo.session.examples)


def test_few_examples_and_a_mistake_taken_back(trained) -> None:
    goto, wander, _ = trained
    assert 0 < _switches(goto) <= 30 and 0 < _switches(wander) <= 30
    assert goto.mistakes == 1
    # The taken-back mistake left no example behind: every Ahead->Turn switch has the right side.
    for example in goto.session.examples:
        if example.kind is ExampleKind.SWITCH and example.source == "Ahead":
            assert example.target == goto_teacher("Ahead", example.features["bearing"])


def test_learned_goto_agrees_with_the_teacher_on_held_out_vectors(trained) -> None:
    _, _, library = trained
    hfa = library.hfa("GotoTrained")
    assert hfa.learned, "no learned transitions were saved"
    states = list(hfa.states)
    agree = total = 0
    for state in states:
        tree = hfa.learned.get(state)
        arrays = from_ast(tree.root, hfa) if tree is not None else None
        for bearing in bearing_grid(2000, seed=11):
            x = np.zeros(len(hfa.columns))
            x[next(c.index for c in hfa.columns if c.key == "bearing")] = bearing
            learned = states[int(np.argmax(arrays.value[arrays.leaf_of(x)]))] if arrays else state
            agree += learned == goto_teacher(state, bearing)
            total += 1
    assert agree / total >= 0.95, f"agreement {agree / total:.3f}"


def test_learned_goto_reaches_its_target(trained) -> None:
    _, _, library = trained
    for seed in (21, 22, 23):
        world = TinyWorld(TinyConfig(agents=1, seed=seed, boxes=0, size=40.0))
        run = ReferenceInterpreter(library, "GotoTrained", world, arguments={"X": "Deposit"},
                                   seed=seed, leaves=ARGMAX)
        deposit = np.array(world.points["Deposit"])
        closest = np.inf
        for _ in range(600):
            run.step()
            closest = min(closest, float(np.linalg.norm(world.position[0] - deposit)))
        assert closest < 1.0, f"seed {seed}: got no closer than {closest:.2f}"


def test_learned_wander_wanders(trained) -> None:
    _, _, library = trained
    world = TinyWorld(TinyConfig(agents=1, seed=31, boxes=0, size=200.0))
    world.position[0] = (100.0, 100.0)
    run = ReferenceInterpreter(library, "WanderTrained", world, seed=31)
    states = []
    headings = []
    path = 0.0
    last = world.position[0].copy()
    for _ in range(3000):
        states.append(run.step().agents[0].states[0])
        headings.append(float(world.heading[0]))
        path += float(np.linalg.norm(world.position[0] - last))
        last = world.position[0].copy()
    spinning = sum(s != "Cruise" for s in states) / len(states)
    # Runs are long and turns not too short (corrections taught both lengths: a run ends on
    # about 1 tick in 500, a turn on about 1 in 20); they happen both ways, and over a run the
    # agent heads every which way.
    assert 0.0 < spinning < 0.2, spinning
    turns = [len(list(g)) for s, g in itertools.groupby(states) if s != "Cruise"]
    assert len(turns) >= 2 and np.mean(turns) >= 8, turns
    assert {"SpinLeft", "SpinRight"} <= set(states)
    quadrants = {int((h + np.pi) // (np.pi / 2)) % 4 for h in headings}
    assert len(quadrants) >= 3, quadrants
    assert path > 300.0


def test_tiny_world_take_box_and_keep_out() -> None:
    world = TinyWorld(TinyConfig(agents=1, seed=4, boxes=5, size=30.0, keep_out=7.0))
    deposit = np.array(world.points["Deposit"])
    assert np.all(np.linalg.norm(world.boxes - deposit, axis=1) >= 7.0)
    world.boxes[0] = world.position[0]
    world.act("GrabBox", (), np.array([0]))
    assert world.holder[0] == 0
    world.take_box(0, (3.0, 4.0))  # someone else takes it: the agent lets go
    assert world.holder[0] == -1 and tuple(world.boxes[0]) == (3.0, 4.0)
    assert world.feature("IAmAttachedToABox", (), np.array([0]))[0] == 0.0
    world.take_box(1)  # a fresh random point, clear of the deposit
    assert np.linalg.norm(world.boxes[1] - deposit) >= 7.0 and world.collected == 0
    # keep_out 0 (the default) draws the same boxes as before it existed
    rng = np.random.default_rng(np.random.SeedSequence(4))
    rng.uniform(0, 50.0, size=(1, 2)), rng.uniform(-np.pi, np.pi, size=1)  # agent, heading
    assert np.array_equal(TinyWorld(TinyConfig(seed=4, boxes=5)).boxes,
                          rng.uniform(0, 50.0, size=(5, 2)))
