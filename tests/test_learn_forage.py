"""Issue 3's acceptance test: the forage library's Goto(X) and Wander learned in the tiny world
from a scripted demonstrator with at most 30 switch examples each."""

from __future__ import annotations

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
    goto.session.save(folder / "goto_trained.hfa", new_name="GotoTrained")
    wander.session.save(folder / "wander_trained.hfa", new_name="WanderTrained")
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
    # Turns are rare and short (the demonstration only ever showed the moments it switched),
    # but they happen, both ways, and over a run the agent heads every which way.
    assert 0.0 < spinning < 0.6, spinning
    assert {"SpinLeft", "SpinRight"} <= set(states)
    quadrants = {int((h + np.pi) // (np.pi / 2)) % 4 for h in headings}
    assert len(quadrants) >= 3, quadrants
    assert path > 300.0
