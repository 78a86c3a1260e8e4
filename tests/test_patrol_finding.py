"""The paper's finding of section 4, measured in the patrol world (library/patrol).

"Coordinated Homogeneity": four robots each running the hand-coded Patrol on their own
(layout FourIndependentRobots) fail: "other agents would not join in unless they too had
discovered the intruder", and "if an agent captured an intruder ... other agents presently
attacking the intruder would not realize it had been captured, and would continue searching for
the now missing intruder indefinitely". Under one controller running CollectivePatrolAndDefer
(layout FourRobotsUnderController) "this effectively solved the difficulties": everyone
attacks when anyone sees the intruder, everyone goes home once anyone captured it, and everyone
defers to the boss (RunAway(Boss)) while someone saw him in the last 10 s.

Each scenario runs the same seeds under both layouts (the world's draws do not depend on the
robots, so the intruder appears at the same tick and place) and asserts on measured numbers.
The intruder scenario is measured by hitab_dsl.notebook.studies.intruder_run, the function
notebook 05 shows the finding with.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.model import load_library
from hitab_dsl.notebook import studies
from hitab_dsl.notebook.studies import running
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import Program
from hitab_dsl.worlds.config import load_world_config
from hitab_dsl.worlds.patrol import PatrolWorld

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = ROOT / "library" / "patrol"
WORLDS = LIBRARY / "worlds"
SEEDS = (0, 1, 2, 3)
INDEPENDENT, CONTROLLED = "FourIndependentRobots", "FourRobotsUnderController"
TICKS = 600  # 60 s: the intruder comes at 3-6 s; capture and the trip home fit easily


@lru_cache(maxsize=1)
def program() -> Program:
    return Program(load_library(LIBRARY))


@lru_cache(maxsize=None)
def intruder_run(layout: str, seed: int) -> studies.IntruderRun:
    """The measured run (hitab_dsl.notebook.studies, also what notebook 05 shows)."""
    return studies.intruder_run(program(), layout, seed, ticks=TICKS,
                                config=WORLDS / "patrol.toml")


def test_independent_robots_fail_as_the_paper_says():
    runs = [intruder_run(INDEPENDENT, seed) for seed in SEEDS]
    assert all(r.captured is not None for r in runs)  # someone does catch it
    # Only robots that saw the intruder join; on average fewer than all four do.
    assert all(r.joined == r.saw for r in runs)
    assert np.mean([r.joined for r in runs]) < 4
    assert any(r.joined < 4 for r in runs)
    # Robots that were attacking when another captured it keep searching to the end of the run.
    assert any(r.searching_after > 0 for r in runs)
    assert all(r.searching_after >= (r.joined - 1) * (TICKS - r.captured - 1) for r in runs)
    # Only the capturer goes home.
    assert all(r.home == 1 for r in runs)


def test_the_controller_solves_it():
    runs = [intruder_run(CONTROLLED, seed) for seed in SEEDS]
    assert all(r.captured is not None for r in runs)
    assert all(r.joined == 4 for r in runs)  # everyone attacks ...
    assert any(r.saw < 4 for r in runs)  # ... including robots that never saw it
    assert all(r.searching_after == 0 for r in runs)  # nobody looks for a captured intruder
    assert all(r.home == 4 and r.resumed for r in runs)  # all go home, then patrol again


def test_capture_happens_a_few_tens_of_centimetres_away():
    for layout in (INDEPENDENT, CONTROLLED):
        for seed in SEEDS:
            assert 0.05 <= intruder_run(layout, seed).capture_gap <= 0.45


# ---- the boss -----------------------------------------------------------------------------


@dataclass(frozen=True)
class BossRun:
    entered: int
    left: int | None
    first_seen: int
    last_seen: int
    defer: tuple[int, int]  # first and last tick the controller was in Defer
    all_run_away: bool  # every robot ran RunAway(Boss) on every Defer tick after the first
    disperse_after: bool  # and Disperse once the controller was back to Patrolling
    backed_away: float  # mean change of distance to the standing boss while backing away (m)


@lru_cache(maxsize=None)
def boss_run(seed: int) -> BossRun:
    config = load_world_config(WORLDS / "boss.toml")
    world = PatrolWorld(config, seed=seed)
    run = HierarchyInterpreter(program(), CONTROLLED, world, seed=seed)
    seen_ticks, defer_ticks = [], []
    all_run_away = disperse_after = True
    moves = []
    for _ in range(500):
        seen = world.blob("Boss")[1].max() > 0
        boss_before = world.boss_position.copy()
        before = np.linalg.norm(world.position - boss_before, axis=1)
        step = run.step()
        if seen:
            seen_ticks.append(step.tick)
        deferring = step.controllers[0].states[0] == "Defer"
        doing = [running(run, robot) for robot in range(4)]
        if deferring:
            if defer_ticks:
                all_run_away &= all(d == "RunAway(Boss)" for d in doing)
            defer_ticks.append(step.tick)
        elif defer_ticks:
            disperse_after &= all(d == "Disperse" for d in doing)
        if world.boss_present and np.allclose(world.boss_position, boss_before):
            after = np.linalg.norm(world.position - world.boss_position, axis=1)
            for robot, record in enumerate(step.agents.agents):
                if record.states[0].startswith("BackAway"):
                    moves.append(after[robot] - before[robot])
    [(entered, left)] = world.boss_visits
    return BossRun(entered, left, seen_ticks[0], seen_ticks[-1],
                   (defer_ticks[0], defer_ticks[-1]), all_run_away, disperse_after,
                   float(np.mean(moves)) if moves else 0.0)


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_everyone_defers_to_the_boss_within_the_window_then_patrols_again(seed):
    r = boss_run(seed)
    assert r.left is not None  # he came and went within the run
    # Defer starts on the tick someone first sees him, after he came in ...
    assert r.entered <= r.first_seen == r.defer[0] < r.left
    # ... every robot runs RunAway(Boss) while it lasts ...
    assert r.all_run_away
    # ... and it ends once nobody has seen him for 10 s (100 ticks): after he left.
    assert r.defer[1] == r.last_seen + 99 and r.defer[1] > r.left
    assert r.disperse_after
    # Robots facing him back away from him.
    assert r.backed_away > 0
