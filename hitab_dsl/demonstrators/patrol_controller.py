"""Scripted demonstrators for the patrol controller (paper section 4, Figure 3 subfigures 9, 10).

The team controller is trained over the four robots of ``FourRobotsUnderController`` in the
patrol world, bottom-up as the paper does: first ``CollectivePatrol`` (everyone attacks when
anyone sees the intruder, everyone goes home once anyone captured it, everyone disperses again
once all are home), then ``CollectivePatrolAndDefer`` (patrol until someone has seen the boss in
the last 10 s, then everyone runs away from the boss until nobody has), with the trained
CollectivePatrol running in its Patrolling state when the library has it. Each demonstrator
drives a :class:`~hitab_dsl.runtime.controller_session.ControllerTrainingSession` the way a
person would: it watches the controller's features, switches at the moments it means, makes one
slip and takes it back, then lets the learned controller run and corrects it if it goes wrong.
The teachers are plain functions, so tests can compare them with what was learned.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Mapping

from hitab_dsl.demonstrators.drive import Demonstrated, drive, trained_stand_ins
from hitab_dsl.demonstrators.forage import SHIPPED_RECORDING
from hitab_dsl.model import model as m
from hitab_dsl.runtime.controller_session import ControllerTrainingSession
from hitab_dsl.worlds.config import BossConfig, IntruderConfig, PatrolConfig
from hitab_dsl.worlds.patrol import PatrolWorld

LAYOUT = "FourRobotsUnderController"


def collective_patrol_teacher(state: str, sees: bool, anyone_done: bool, all_done: bool) -> str:
    """What the demonstrator wants PatrolController.CollectivePatrol to do next."""
    if state == "Roam":
        return "Pursue" if sees else "Roam"
    if state == "Pursue":
        return "GoHome" if anyone_done else "Pursue"
    if state == "GoHome":
        return "Roam" if all_done else "GoHome"
    raise ValueError(f"PatrolController.CollectivePatrol has no state `{state}`")


def collective_patrol_and_defer_teacher(state: str, boss_seen_recently: bool) -> str:
    """What the demonstrator wants PatrolController.CollectivePatrolAndDefer to do next."""
    if state == "Patrolling":
        return "Defer" if boss_seen_recently else "Patrolling"
    if state == "Defer":
        return "Patrolling" if not boss_seen_recently else "Defer"
    raise ValueError(f"PatrolController.CollectivePatrolAndDefer has no state `{state}`")


def intruder_world(seed: int, intruders: int = 4) -> PatrolWorld:
    """The default room with ``intruders`` coming one after another and no boss."""
    config = PatrolConfig(name="train-collective-patrol", seed=seed,
                          intruder=IntruderConfig(count=intruders, first=(50, 100),
                                                  gap=(100, 200)))
    return PatrolWorld(config, seed=seed)


def boss_world(seed: int) -> PatrolWorld:
    """The default room with two intruders and a boss who walks in once, early."""
    config = PatrolConfig(name="train-defer", seed=seed,
                          intruder=IntruderConfig(count=2, first=(50, 100), gap=(100, 200)),
                          boss=replace(BossConfig(), enter=(250, 300)))
    return PatrolWorld(config, seed=seed)


def demonstrate_collective_patrol(library: m.Library, *, seed: int = 0, captures: int = 2,
                                  tested_captures: int = 2,
                                  max_ticks: int = 12_000) -> Demonstrated:
    """Teach CollectivePatrol: two intruders shown in training mode (with one slip: going home
    before the capture, taken back), two more with the learned controller in charge."""
    world = intruder_world(seed, captures + tested_captures)
    session = ControllerTrainingSession(library, "PatrolController.CollectivePatrol", LAYOUT,
                                        world, seed=seed, stand_ins=trained_robots(library),
                                        recording=SHIPPED_RECORDING)

    def wanted(state: str) -> str:
        f = session.observe()
        return collective_patrol_teacher(state, f["AnyoneSeesIntruder"] > 0.5,
                                         f["AnyoneDone"] > 0.5, f["AllDone"] > 0.5)

    def slip_now() -> bool:
        return session.state == "Pursue"

    def done_training() -> bool:
        return world.captured >= captures and session.state == "Roam"

    def done_testing() -> bool:
        return world.captured >= captures + tested_captures and session.state == "Roam"

    return drive(session, wanted, slip_now=slip_now, slip=("GoHome", "Pursue"),
                 training_done=done_training, testing_done=done_testing, max_ticks=max_ticks)


def demonstrate_collective_patrol_and_defer(library: m.Library, *, seed: int = 0,
                                            tested_ticks: int = 600, max_ticks: int = 3_000,
                                            substitute: Mapping[str, str] | None = None
                                            ) -> Demonstrated:
    """Teach CollectivePatrolAndDefer over the boss's visit in training mode (one slip:
    resuming the patrol while the boss was still seen lately, taken back), then let the
    learned controller patrol for ``tested_ticks`` more (it must not defer to nobody).
    ``substitute`` (``{"CollectivePatrol": "CollectivePatrolTrained"}``, trained bottom-up)
    rebinds its Patrolling state, and is saved with it."""
    world = boss_world(seed)
    session = ControllerTrainingSession(library, "PatrolController.CollectivePatrolAndDefer",
                                        LAYOUT, world, seed=seed, substitute=substitute,
                                        stand_ins=trained_robots(library),
                                        recording=SHIPPED_RECORDING)
    visits = {"left": False, "until": max_ticks}

    def wanted(state: str) -> str:
        f = session.observe()
        return collective_patrol_and_defer_teacher(state, f["BossSeenRecently"] > 0.5)

    def slip_now() -> bool:
        return session.state == "Defer"

    def done_training() -> bool:
        # The boss has come and gone and the team is patrolling again.
        if session.state == "Defer":
            visits["left"] = True
        if visits["left"] and session.state == "Patrolling":
            visits["until"] = min(max_ticks, session.tick + tested_ticks)
            return True
        return False

    def done_testing() -> bool:
        return session.tick >= visits["until"]

    return drive(session, wanted, slip_now=slip_now, slip=("Patrolling", "Defer"),
                 training_done=done_training, testing_done=done_testing, max_ticks=max_ticks)


def trained_robots(library: m.Library) -> dict[str, str]:
    """The robots run their trained behaviors where the library has them (trained bottom-up):
    what the controller directs (Disperse, Attack, RunAway) and, through those, the rest."""
    return trained_stand_ins(library, ("Disperse", "Attack", "RunAway"))


__all__ = ["collective_patrol_and_defer_teacher", "trained_robots",
           "collective_patrol_teacher", "demonstrate_collective_patrol",
           "demonstrate_collective_patrol_and_defer"]
