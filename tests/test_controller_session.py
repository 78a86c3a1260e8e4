"""Training a controller's HFA from demonstration (runtime/controller_session.py), and the
hierarchy hooks it stands on: a demonstrator's choice for one controller, looking at a
controller's features without advancing its windows, overriding what a level runs, and
trained behaviors standing in for the ones they were trained from (Program substitutes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.learning.examples import ExampleKind
from hitab_dsl.model import load_library
from hitab_dsl.runtime.controller_session import ControllerTrainingSession
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import Program, RuntimeFault
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

TEAM = """
world forage;
target Deposit;
target NearestVisibleBox;
behavior Forward;
behavior RotateLeft;
feature ICanSeeABox: boolean;
feature DirectionTo(X: target): angle;
agent Forager;

hfa Roam {
    start state Go: Forward;
}

hfa Spin {
    start state Go: RotateLeft;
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
    feature SawLately = any(ICanSeeABox) within 3;
    target Finder = closest(ICanSeeABox);

    // Hand-written, for comparison; `Drill` is what the demonstrator trains (no rules).
    hfa Lead {
        features SomeoneSees, SawLately;
        start state Spread: direct Roam;
        state Gather: direct Goto(Finder);
        from Spread { SomeoneSees -> Gather; }
        from Gather { not SawLately -> Spread; }
    }

    hfa Drill {
        features SomeoneSees, SawLately;
        start state Spread: direct Roam;
        state Gather: direct Goto(Finder);
    }

    hfa Aim(X: target) {
        start state Go: direct Goto(X);
    }
}

layout Team {
    roots 1;
    agents 3;
    controllers 1;
    level 1: Squad runs Lead over 3;
    level 0: Forager runs Roam;
}

layout Teams {
    roots 2;
    agents 6;
    controllers 2;
    level 1: Squad runs Lead over 3;
    level 0: Forager runs Roam;
}
"""


@pytest.fixture()
def team(tmp_path: Path):
    path = tmp_path / "team.hfa"
    path.write_text(TEAM)
    library = load_library(path)
    assert library.ok, [f"{d.location()} {d.message}" for d in library.errors]
    return library


def _world() -> TinyWorld:
    world = TinyWorld(TinyConfig(agents=3, boxes=1, size=100.0, seed=0))
    world.position[:] = [(10, 10), (30, 10), (50, 10)]
    world.heading[:] = 0.0
    world.boxes[0] = (200.0, 200.0)  # out of everyone's sight (the plane is clipped at 100)
    return world


def teacher(state: str, sees: bool, lately: bool) -> str:
    if state == "Spread":
        return "Gather" if sees else "Spread"
    return "Spread" if not lately else "Gather"


def _demonstrate(session: ControllerTrainingSession, world: TinyWorld, ticks: int,
                 box_at: dict[int, tuple[float, float]]) -> int:
    """Drive ``ticks`` ticks, moving the box as ``box_at`` says; returns the switches given."""
    switches = 0
    for _ in range(ticks):
        if session.tick in box_at:
            world.boxes[0] = box_at[session.tick]
        f = session.observe()
        wanted = teacher(session.state, f["SomeoneSees"] > 0.5, f["SawLately"] > 0.5)
        if wanted != session.state:
            switches += 1
            session.step(wanted)
        else:
            session.step()
    return switches


SCRIPT = {2: (12.0, 14.0), 8: (200.0, 200.0), 20: (52.0, 13.0), 26: (200.0, 200.0)}


@pytest.mark.parametrize("recording", ["paper", None])  # None: the default, stays
def test_a_demonstrated_controller_learns_the_teachers_switches(team, recording) -> None:
    world = _world()
    session = ControllerTrainingSession(team, "Squad.Drill", "Team", world, seed=0,
                                        recording=recording)
    assert session.level == 1 and session.state == "Spread"
    switches = _demonstrate(session, world, 40, SCRIPT)
    assert switches == 4  # two sightings: Spread -> Gather, and back once the window empties
    kinds = [e.kind for e in session.examples]
    assert kinds.count(ExampleKind.SWITCH) == 4
    if recording == "paper":  # a default per switch, at the switch's features
        assert kinds.count(ExampleKind.DEFAULT) == 4 and ExampleKind.STAY not in kinds
    else:  # what the demonstrator showed while keeping a state
        assert ExampleKind.DEFAULT not in kinds and kinds.count(ExampleKind.STAY) >= 4
    # Examples hold the controller's own features (statistics over its agents), by key.
    gather = [e for e in session.examples if e.kind is ExampleKind.SWITCH and e.target == "Gather"]
    assert all(e.features["SomeoneSees"] == 1.0 for e in gather)
    # The demonstrated controller directed its agents: they were sent to the finder (Goto).
    session.testing()
    # A new situation: the learned controller gathers when an agent sees a box and spreads
    # again three ticks after nobody does, as the teacher would.
    world.boxes[0] = (32.0, 14.0)
    states = [session.step() and session.state for _ in range(3)]
    assert states[-1] == "Gather"
    assert {a.states[0] for a in session.last_record.agents.agents} <= {"Ahead", "Turn"}
    world.boxes[0] = (200.0, 200.0)
    later = [session.step() and session.state for _ in range(6)]
    assert later[-1] == "Spread"


def test_a_correction_in_testing_mode_is_recorded_and_relearned(team) -> None:
    world = _world()
    session = ControllerTrainingSession(team, "Squad.Drill", "Team", world, seed=0)
    _demonstrate(session, world, 40, SCRIPT)
    session.testing()
    session.step("Gather")  # the demonstrator overrides the trees for one tick
    assert session.mode.value == "training"
    assert [e.kind for e in session.examples].count(ExampleKind.CORRECTION) >= 1
    session.testing()
    assert session.fitted


def test_observing_a_controller_does_not_advance_its_windows(team) -> None:
    def run(look: bool) -> list[tuple[str, ...]]:
        world = _world()
        hierarchy = HierarchyInterpreter(team, "Team", world, seed=0)
        states = []
        for tick in range(30):
            if tick in SCRIPT:
                world.boxes[0] = SCRIPT[tick]
            if look:
                for _ in range(3):
                    hierarchy.observe(1, 0)
            states.append(hierarchy.step().controllers[0].states)
        return states

    assert run(look=True) == run(look=False)
    world = _world()
    hierarchy = HierarchyInterpreter(team, "Team", world, seed=0)
    world.boxes[0] = (12.0, 14.0)
    assert hierarchy.observe(1, 0) == {"SomeoneSees": 1.0, "SawLately": 1.0}


def test_a_demonstrators_choice_must_be_a_state(team) -> None:
    hierarchy = HierarchyInterpreter(team, "Team", _world(), seed=0)
    with pytest.raises(RuntimeFault, match="not a state of `Squad.Lead`"):
        hierarchy.step({(1, 0): "Gathr"})
    assert hierarchy.step({(1, 0): "Gather"}).controllers[0].states == ("Gather",)


def test_a_level_can_be_made_to_run_another_hfa(team) -> None:
    hierarchy = HierarchyInterpreter(team, "Team", _world(), seed=0, runs={1: "Drill"})
    assert hierarchy.unit(1, 0).instance.code.hfa.qualified == "Squad.Drill"
    with pytest.raises(RuntimeFault, match="no HFA `Dril`.*Drill"):
        HierarchyInterpreter(team, "Team", _world(), runs={1: "Dril"})
    with pytest.raises(RuntimeFault, match="takes parameters"):
        HierarchyInterpreter(team, "Team", _world(), runs={1: "Aim"})
    with pytest.raises(RuntimeFault, match="no controller level 2"):
        HierarchyInterpreter(team, "Team", _world(), runs={2: "Drill"})
    with pytest.raises(RuntimeFault, match="no controller 1"):
        HierarchyInterpreter(team, "Team", _world()).unit(1, 1)


def test_a_substitute_runs_wherever_the_original_would_start(team) -> None:
    world = _world()
    hierarchy = HierarchyInterpreter(Program(team, substitute={"Roam": "Spin"}), "Team", world)
    before = world.heading.copy()
    record = hierarchy.step()  # the level's Roam (H4) and the directed Roam (H2) are both Spin
    assert all(a.behavior == "RotateLeft" for a in record.agents.agents)
    assert not np.allclose(world.heading, before)
    with pytest.raises(RuntimeFault, match="parameters differ"):
        Program(team, substitute={"Roam": "Goto"})
    with pytest.raises(RuntimeFault, match="different controllers"):
        Program(team, substitute={"Roam": "Squad.Drill"})
    with pytest.raises(RuntimeFault, match="cannot substitute"):
        Program(team, substitute={"Roam": "Nowhere"})


def test_controller_sessions_refuse_what_they_cannot_train(team) -> None:
    with pytest.raises(ValueError, match="agent HFA; train it with TrainingSession"):
        ControllerTrainingSession(team, "Goto", "Team", _world())
    with pytest.raises(ValueError, match="takes parameters"):
        ControllerTrainingSession(team, "Squad.Aim", "Team", _world())
    with pytest.raises(ValueError, match="no layout `Teem`.*Team"):
        ControllerTrainingSession(team, "Squad.Drill", "Teem", _world())
    with pytest.raises(ValueError, match="level 0 of layout `Team` is not a `Squad` level"):
        ControllerTrainingSession(team, "Squad.Drill", "Team", _world(), level=0)
    with pytest.raises(ValueError, match="'controller' parameter"):
        ControllerTrainingSession(team, "Squad.Drill", "Team", _world(), controller=3)


def test_upcoming_tells_the_next_decision_without_making_it(team) -> None:
    world = _world()
    session = ControllerTrainingSession(team, "Squad.Drill", "Team", world, seed=0)
    _demonstrate(session, world, 40, SCRIPT)
    session.testing()
    world.boxes[0] = (32.0, 14.0)
    for _ in range(8):
        told = [session.upcoming() for _ in range(3)]  # asking twice changes nothing
        assert len(set(told)) == 1
        session.step()
        assert session.state == told[0]
    hierarchy = HierarchyInterpreter(team, "Team", _world(), seed=0)
    assert hierarchy.upcoming(1, 0) == "Spread"


def _teams_world() -> TinyWorld:
    world = TinyWorld(TinyConfig(agents=6, boxes=1, size=100.0, seed=0))
    world.position[:] = [(10, 10), (30, 10), (50, 10), (10, 60), (30, 60), (50, 60)]
    world.heading[:] = 0.0
    world.boxes[0] = (200.0, 200.0)  # out of everyone's sight: Lead's rules keep Spread
    return world


@pytest.mark.parametrize("others_run", ["Squad.Lead", None])
def test_the_other_controllers_can_run_another_hfa_that_learning_never_reaches(
        team, others_run) -> None:
    """Lead is demonstrated as controller 0 of Teams, always gathering though nobody sees a
    box, which its hand-written rules never do. With ``others_run`` the other controller keeps
    running Lead as the library defines it once the session has learned; without, every
    controller of the level runs what was learned (the paper's way) and gathers too."""
    session = ControllerTrainingSession(team, "Squad.Lead", "Teams", _teams_world(), seed=0,
                                        others_run=others_run)
    session.step("Gather")
    for _ in range(4):
        session.step()  # the demonstrator keeps Gather (examples: stays)
    session.testing()
    for _ in range(3):
        record = session.step()
    states = {c.index: c.states for c in record.controllers}
    assert states[0] == ("Gather",)
    assert states[1] == (("Spread",) if others_run else ("Gather",))
    other = session.interpreter.unit(1, 1).instance.code
    assert (other is not session._compiled) == bool(others_run)
    # The demonstrated controller's examples only: the other one is never recorded.
    assert {e.agent for e in session.examples} == {0}


def test_others_run_refuses_what_it_cannot_run(team) -> None:
    with pytest.raises(ValueError, match="needs other controllers.*has one"):
        ControllerTrainingSession(team, "Squad.Drill", "Team", _world(), others_run="Lead")
    with pytest.raises(ValueError, match="'others_run'.*no HFA `Lede`.*Lead"):
        ControllerTrainingSession(team, "Squad.Drill", "Teams", _teams_world(),
                                  others_run="Lede")
    with pytest.raises(ValueError, match="'others_run'.*takes parameters"):
        ControllerTrainingSession(team, "Squad.Drill", "Teams", _teams_world(),
                                  others_run="Aim")
    with pytest.raises(ValueError, match=r"'controller' parameter.*\[0, 1\]. Got 2"):
        ControllerTrainingSession(team, "Squad.Drill", "Teams", _teams_world(), controller=2,
                                  others_run="Lead")
    # The interpreter's per-unit override checks the unit as well as the HFA.
    with pytest.raises(RuntimeFault, match="level 1 has 2 controllers; no controller 2"):
        HierarchyInterpreter(team, "Teams", _teams_world(), unit_runs={(1, 2): "Drill"})
    with pytest.raises(RuntimeFault, match="no controller level 3"):
        HierarchyInterpreter(team, "Teams", _teams_world(), unit_runs={(3, 0): "Drill"})
    hierarchy = HierarchyInterpreter(team, "Teams", _teams_world(), unit_runs={(1, 1): "Drill"})
    assert [hierarchy.unit(1, i).instance.code.hfa.qualified for i in (0, 1)] == \
        ["Squad.Lead", "Squad.Drill"]
