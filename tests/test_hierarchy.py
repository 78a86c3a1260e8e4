"""Controllers over groups of agents from a layout (docs/semantics.md, H1-H5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.model import load_library
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import RuntimeFault
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

ROOT = Path(__file__).resolve().parents[1]

SQUADS = """
world forage;
flag finished;
target Deposit;
target NearestVisibleBox;
behavior Forward;
behavior RotateLeft;
behavior Done raises done;
feature ICanSeeABox: boolean;
feature DistanceTo(X: target): continuous;
feature DirectionTo(X: target): angle;
agent Forager;

hfa Roam {
    start state Go: Forward;
}

hfa Goto(X: target) {
    features bearing = DirectionTo(X);
    start state Ahead: Forward;
    state Turn: RotateLeft;
    from Ahead { bearing > 0.3 or bearing < -0.3 -> Turn; }
    from Turn { bearing < 0.1 and bearing > -0.1 -> Ahead; }
}

controller Squad over Forager {
    feature SomeoneSees = any(ICanSeeABox);
    feature Near = count(DistanceTo(Deposit) < 5);
    feature SawLately = any(ICanSeeABox) within 3;
    target Finder = closest(ICanSeeABox);
    hfa Lead {
        features SomeoneSees, SawLately;
        start state Spread: direct Roam;
        state Gather: direct Goto(Finder);
        from Spread { SomeoneSees -> Gather; }
        from Gather { not SawLately -> Spread; }
    }
}

layout TwoSquads {
    roots 2;
    agents 6;
    level 1: Squad runs Lead over 3;
    level 0: Forager runs Roam;
}
"""


@pytest.fixture()
def squads(tmp_path: Path):
    path = tmp_path / "squads.hfa"
    path.write_text(SQUADS)
    library = load_library(path)
    assert library.ok, [f"{d.location()} {d.message}" for d in library.errors]
    return library


def _world() -> TinyWorld:
    world = TinyWorld(TinyConfig(agents=6, boxes=1, size=100.0, seed=0))
    world.position[:] = [(10, 10), (30, 10), (50, 10), (10, 80), (30, 80), (50, 80)]
    world.heading[:] = 0.0
    world.boxes[0] = (200.0, 200.0)  # out of everyone's sight (the plane is clipped at 100)
    return world


def test_controllers_direct_their_own_group_only(squads) -> None:
    world = _world()
    run = HierarchyInterpreter(squads, "TwoSquads", world, seed=0)
    first = run.step()
    assert [c.states for c in first.controllers] == [("Spread",), ("Spread",)]
    assert all(a.states == ("Go",) for a in first.agents.agents)  # H2/H4: all roam
    world.boxes[0] = (12.0, 14.0)  # now agent 0 (group 0) sees it
    seen = run.step()  # H5: the controller decides on what its agents showed at the last tick
    assert seen.controllers[0].features[0] == 1.0 and seen.controllers[1].features[0] == 0.0
    assert seen.controllers[0].states == ("Gather",)
    assert seen.controllers[1].states == ("Spread",)
    group0 = [seen.agents.agents[i].states[0] for i in range(3)]
    group1 = [seen.agents.agents[i].states[0] for i in range(3, 6)]
    assert set(group0) <= {"Ahead", "Turn"} and group1 == ["Go", "Go", "Go"]


def test_derived_target_points_each_agent_at_the_finder(squads) -> None:
    world = _world()
    run = HierarchyInterpreter(squads, "TwoSquads", world, seed=0)
    run.step()
    world.boxes[0] = (12.0, 14.0)
    run.step()
    for agent in (1, 2):  # H3: the closest other agent that sees a box is agent 0
        root = run.agents.agents[agent]
        assert root.bindings["X"].value == "agent:0"
    assert run.agents.agents[0].bindings["X"].value == "agent:0"  # nobody else: itself
    start = np.linalg.norm(world.position[2] - world.position[0])
    for _ in range(150):
        run.step()
    assert np.linalg.norm(world.position[2] - world.position[0]) < start / 2


def test_window_keeps_a_sighting_for_n_ticks(squads) -> None:
    world = _world()
    run = HierarchyInterpreter(squads, "TwoSquads", world, seed=0)
    run.step()
    world.boxes[0] = (12.0, 14.0)
    run.step()
    world.boxes[0] = (200.0, 200.0)  # gone again
    states = [run.step().controllers[0].states[0] for _ in range(6)]
    # SawLately = any(ICanSeeABox) within 3: still true for the ticks that remember it.
    assert states[0] == "Gather"
    assert "Spread" in states


def test_forage_groups_run_in_the_tiny_world() -> None:
    library = load_library(ROOT / "library" / "forage")
    world = TinyWorld(TinyConfig(agents=50, boxes=10, seed=4))
    run = HierarchyInterpreter(library, "Groups10x5", world, seed=4)
    steps = run.run(300)
    assert len(steps[-1].controllers) == 10
    assert {c.states[0] for s in steps for c in s.controllers} >= {"Foraging"}
    assert all(len(s.agents.agents) == 50 for s in steps)


def test_layout_must_match_the_world(squads) -> None:
    with pytest.raises(RuntimeFault, match="has 6 agents but the world has 5"):
        HierarchyInterpreter(squads, "TwoSquads", TinyWorld(TinyConfig(agents=5)))
    with pytest.raises(RuntimeFault, match="did you mean `TwoSquads`"):
        HierarchyInterpreter(squads, "TwoSquad", TinyWorld(TinyConfig(agents=6)))


def test_forage_groups_run_in_the_pymunk_world() -> None:
    from hitab_dsl.worlds.config import load_config
    from hitab_dsl.worlds.forage import ForageWorld

    world = ForageWorld(load_config(ROOT / "library" / "forage" / "worlds" / "exp1.toml"))
    run = HierarchyInterpreter(load_library(ROOT / "library" / "forage"), "Groups10x5", world)
    steps = run.run(200)
    assert len(steps) == 200 and len(steps[-1].controllers) == 10
    # An agent target names a real position: the world measures distances to it.
    assert world.feature("DistanceTo", ("agent:1",), np.array([1]))[0] == 0.0
