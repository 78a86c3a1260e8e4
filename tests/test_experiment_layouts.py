"""The paper's (config, layout) pairs run in the pymunk forage world, and the world's
controller feature NeedsHelp (hitab_dsl/worlds/forage.py, hitab_dsl/runtime/hierarchy.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.model import load_libraries
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import RuntimeFault
from hitab_dsl.runtime.protocol import UnknownPrimitive
from hitab_dsl.worlds.config import load_config
from hitab_dsl.worlds.forage import ForageWorld

ROOT = Path(__file__).resolve().parents[1]
WORLDS = ROOT / "library" / "forage" / "worlds"


@pytest.fixture(scope="module")
def library():
    (lib,) = load_libraries([str(ROOT / "library" / "forage")])
    assert lib.ok, lib.errors
    return lib


def world(name: str, seed: int = 0) -> ForageWorld:
    return ForageWorld(load_config(WORLDS / f"{name}.toml"), seed=seed)


def check_run(library, config: str, layout: str, steps: int, controllers: int) -> None:
    w = world(config)
    hierarchy = HierarchyInterpreter(library, layout, w, seed=0)
    kinds = {level.level: level.kind for level in library.layouts[layout].levels}
    states = {level: {s for hfa in library.controllers[kind].hfas.values() for s in hfa.states}
              for level, kind in kinds.items() if kind in library.controllers}
    for _ in range(steps):
        step = hierarchy.step()
        assert len(step.controllers) == controllers
        assert len(step.agents.agents) == w.agent_count
        for record in step.controllers:
            assert record.states, record
            assert set(record.states) <= states[record.level], record
    assert w.tick == steps


PAIRS = [
    ("exp1", "Swarm50", 300, 0),
    ("exp1", "Groups10x5", 300, 10),
    ("exp2", "Groups10x5", 300, 10),
    ("exp2", "TwoLevel2x5x5", 300, 12),
    ("exp3", "Swarm625", 30, 0),
    ("exp3", "FourLevel625", 30, 156),
    ("exp3", "ThreeLevel5Roots625", 30, 155),  # the authors' structure (docs/fidelity.md A14)
]


@pytest.mark.parametrize(("config", "layout", "steps", "controllers"), PAIRS)
def test_experiment_layout_runs(library, config, layout, steps, controllers):
    check_run(library, config, layout, steps, controllers)


def test_level_n_converging_on_a_big_box(library):
    w = world("exp2")
    hierarchy = HierarchyInterpreter(library, "TwoLevel2x5x5", w, seed=0)
    grab_box(w, agent=0, box=8)
    step = hierarchy.step()  # ForageLN 0 sees SomeoneNeedsHelp and enters Converge
    assert step.controllers[0].states[0] == "Converge"
    # H3 over controllers: every Level-1 controller below is sent toward the agent holding
    # the big box, found by descending argmax(AttachedBoxSize) to agent 0.
    for child in hierarchy.levels[1][:5]:
        assert child.instance.bindings["X"].value == "agent:0"
    # ... and, on the same tick (H5), they direct their agents: the whole subtree heads there.
    for agent in range(25):
        assert hierarchy.agents.agents[agent].bindings["X"].value == "agent:0"
    assert all("X" not in hierarchy.agents.agents[a].bindings for a in range(25, 50))


def grab_box(w: ForageWorld, agent: int, box: int, where: float = 0.5) -> None:
    """Put ``box`` at (where, where) of the arena and ``agent`` at its edge, grabbing it."""
    w.place_box(box, (w.config.arena * where, w.config.arena * where))
    edge = w.box_position[box] + np.array([w.box_radius[box] + 0.5 * w.config.grab, 0.0])
    w.place_agents([agent], [edge])
    w.act("GrabBox", (), np.array([agent]))
    assert w.attached[agent] == box


def test_needs_help_is_a_box_bigger_than_the_group():
    w = world("exp2")  # boxes 0-7 of size 5, 8-9 of size 25
    assert list(w.box_size) == [5] * 8 + [25] * 2
    group = np.arange(5)
    assert w.controller_feature("NeedsHelp", (), group) == 0.0  # nobody holds anything

    grab_box(w, agent=0, box=8)  # a size-25 box
    assert w.controller_feature("NeedsHelp", (), group) == 1.0  # 25 > 5
    assert w.controller_feature("NeedsHelp", (), np.arange(24)) == 1.0  # 25 > 24
    assert w.controller_feature("NeedsHelp", (), np.arange(25)) == 0.0  # 25 agents suffice
    assert w.controller_feature("NeedsHelp", (), np.arange(5, 10)) == 0.0  # not one of mine

    w.act("ReleaseBox", (), np.array([0]))
    grab_box(w, agent=0, box=0, where=0.25)  # a size-5 box
    assert w.controller_feature("NeedsHelp", (), group) == 0.0  # 5 agents suffice
    assert w.controller_feature("NeedsHelp", (), np.arange(4)) == 1.0  # 5 > 4


def test_share_at_held_box_counts_the_group_gathered_at_one_held_box():
    w = world("exp1")
    group = np.arange(5)
    assert w.controller_feature("ShareAtHeldBox", (), group) == 0.0  # nobody holds anything
    grab_box(w, agent=0, box=0, where=0.25)
    far = np.array([w.config.arena * 0.9, w.config.arena * 0.9])
    w.place_agents([1, 2, 3, 4], [far] * 4)
    assert w.controller_feature("ShareAtHeldBox", (), group) == pytest.approx(0.2)  # the holder
    # Two more within sight of the held box (10 units from its edge), one just beyond.
    edge = w.box_position[0] + np.array([0.0, w.box_radius[0]])
    w.place_agents([1, 2, 3], [edge + (0, 9.5), edge + (0, 5.0), edge + (0, 10.5)])
    assert w.controller_feature("ShareAtHeldBox", (), group) == pytest.approx(0.6)
    # Seeing *another* box does not count: agent 4 next to box 1, which nobody holds.
    w.place_box(1, far)
    w.place_agents([4], [far + (0, w.box_radius[1] + 1.0)])
    assert w.feature("ICanSeeABox", (), np.array([4]))[0] == 1.0
    assert w.controller_feature("ShareAtHeldBox", (), group) == pytest.approx(0.6)
    # Once agent 4 holds box 1 too, the best-gathered held box still decides.
    w.act("GrabBox", (), np.array([4]))
    assert w.attached[4] == 1
    assert w.controller_feature("ShareAtHeldBox", (), group) == pytest.approx(0.6)
    assert w.controller_feature("ShareAtHeldBox", (), np.arange(5, 10)) == 0.0  # not mine


def test_an_unknown_controller_feature_is_an_unknown_primitive():
    with pytest.raises(UnknownPrimitive, match="controller feature `NeedHelp`.*`NeedsHelp`"):
        world("exp1").controller_feature("NeedHelp", (), np.arange(5))
