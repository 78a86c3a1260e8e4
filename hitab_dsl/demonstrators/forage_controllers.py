"""Scripted demonstrators for the forage library's controllers, in the pymunk foraging world.

The paper trains a swarm one level at a time (section 3): first the agents' behaviors, then a
Level 1 controller heading five agents, then a Level N controller heading five Level 1
controllers that already run their trained HFA. Each demonstrator here drives a
:class:`~hitab_dsl.runtime.controller_session.ControllerTrainingSession` in a small hierarchy
of ``library/forage/training.hfa`` the way a person at the panel would: it watches the
controller's features (statistics over its subordinates), picks a behavior at switch points,
makes one slip early on and takes it back, then lets the learned controller run and corrects it
when it goes wrong. The teacher's intention is a plain function, so tests can measure how well
the learned controller agrees with it on feature vectors it never showed.
"""

from __future__ import annotations

from hitab_dsl.demonstrators.drive import Demonstrated, drive, trained_stand_ins
from hitab_dsl.demonstrators.forage import SHIPPED_RECORDING
from hitab_dsl.model import model as m
from hitab_dsl.runtime.controller_session import ControllerTrainingSession
from hitab_dsl.worlds.config import BoxKind, ForageConfig
from hitab_dsl.worlds.forage import ForageWorld

# The demonstrator sends the group to haul once every agent sees the held box (a box needs
# as many agents as its size; the demonstration boxes need the whole group).
HAUL_AT = 1.0
# A slip: the first time the gathering is under way (this share sees a box) the demonstrator
# sends the group to haul too early, sees it on the next tick and takes it back.
SLIP_AT = 0.4


def control_forage_l1_teacher(state: str, attached: bool, finished: bool, share: float) -> str:
    """What the demonstrator wants ForageL1.ControlForage to do next: forage until an agent
    holds a box, gather everybody at it, haul it home once all see it, release when one agent
    finished (or the box is gone), then forage again."""
    if state == "Foraging":
        return "Gather" if attached else "Foraging"
    if state == "Gather":
        if not attached:
            return "Foraging"
        return "Haul" if share >= HAUL_AT else "Gather"
    if state == "Haul":
        return "Release" if finished or not attached else "Haul"
    if state == "Release":
        return "Foraging"
    raise ValueError(f"ForageL1.ControlForage has no state `{state}`")


def control_forage_ln_teacher(state: str, needs_help: bool, finished: bool, share: float) -> str:
    """What the demonstrator wants ForageLN.ControlForage to do next: let every group forage on
    its own until one needs help with a box too big for it, send all groups to the biggest
    attached agent, haul once all agents see a box, and go back to independent foraging when
    the box is delivered or let go."""
    if state == "Independent":
        return "Converge" if needs_help else "Independent"
    if state == "Converge":
        if not needs_help:
            return "Independent"
        return "Haul" if share >= HAUL_AT else "Converge"
    if state == "Haul":
        return "Independent" if finished or not needs_help else "Haul"
    raise ValueError(f"ForageLN.ControlForage has no state `{state}`")


def l1_world(seed: int) -> ForageWorld:
    """Five agents and two size-5 boxes in an 80 x 80 arena: as sparse as the experiments, so a
    group rarely holds two boxes at once, and small enough that boxes are found quickly."""
    return ForageWorld(ForageConfig(name="train-l1", arena=80.0, agents=5,
                                    boxes=(BoxKind(5, 2),), seed=seed))


def l1_crowd_world(seed: int) -> ForageWorld:
    """Twenty agents (four groups) and four size-5 boxes in a 126.5 x 126.5 arena: as dense
    as experiment 1's world (50 agents and ten boxes in 200 x 200, 800 square units an agent),
    so groups compete for boxes as they do there."""
    return ForageWorld(ForageConfig(name="train-l1-crowd", arena=126.5, agents=20,
                                    boxes=(BoxKind(5, 4),), seed=seed))


def ln_world(seed: int) -> ForageWorld:
    """25 agents in five groups, one size-25 box (needs all groups) and two size-5 boxes
    (one group each) in a 100 x 100 arena: boxes as far apart as in the experiments."""
    return ForageWorld(ForageConfig(name="train-ln", arena=100.0, agents=25,
                                    boxes=(BoxKind(25, 1), BoxKind(5, 2)), seed=seed))


def ln_crowd_world(seed: int) -> ForageWorld:
    """50 agents (two hierarchies of five groups), two size-25 boxes and four size-5 ones in a
    200 x 200 arena: experiment 2's density (800 square units an agent) with fewer small boxes,
    so the two hierarchies meet at the big ones."""
    return ForageWorld(ForageConfig(name="train-ln-crowd", arena=200.0, agents=50,
                                    boxes=(BoxKind(25, 2), BoxKind(5, 4)), seed=seed))


def demonstrate_control_forage_l1(library: m.Library, *, seed: int = 0, hauls: int = 3,
                                  tested_hauls: int = 2,
                                  max_ticks: int = 20_000) -> Demonstrated:
    """Teach ForageL1.ControlForage with five agents running the trained Forage."""
    world = l1_world(seed)
    session = ControllerTrainingSession(library, "ForageL1.ControlForage", "TrainL1", world,
                                        seed=seed, stand_ins=_trained_agents(library),
                                        recording=SHIPPED_RECORDING)
    return drive(session, **control_forage_l1_lesson(session, hauls, tested_hauls),
                 max_ticks=max_ticks)


def demonstrate_control_forage_l1_crowd(library: m.Library, *, seed: int = 0, hauls: int = 3,
                                        tested_hauls: int = 2, lost: int = 1,
                                        max_ticks: int = 30_000) -> Demonstrated:
    """Teach ForageL1.ControlForage as controller 0 of ``TrainL1Crowd``, the other three
    groups running the hand-coded ControlForage: the same teacher and lesson as
    :func:`demonstrate_control_forage_l1`, except that training also waits until the
    demonstrator has sent the group back to foraging from ``Gather`` ``lost`` times (a box
    lost while gathering; the teacher already wants that), so the Gather tree has examples
    of it."""
    world = l1_crowd_world(seed)
    session = ControllerTrainingSession(library, "ForageL1.ControlForage", "TrainL1Crowd",
                                        world, seed=seed, stand_ins=_trained_agents(library),
                                        others_run="ForageL1.ControlForage",
                                        recording=SHIPPED_RECORDING)
    lesson = control_forage_l1_lesson(session, hauls, tested_hauls)
    _until_given_up(session, lesson, ("Gather", "Foraging"), lost)
    return drive(session, **lesson, max_ticks=max_ticks)


def control_forage_l1_lesson(session: ControllerTrainingSession, hauls: int = 3,
                             tested_hauls: int = 2) -> dict:
    """What :func:`demonstrate_control_forage_l1` teaches, as :func:`drive`'s keywords
    (``wanted``, ``slip_now``, ``slip``, ``training_done``, ``testing_done``) over
    ``session``: training until the group has hauled ``hauls`` times, testing for
    ``tested_hauls`` more (a panel's scripted demonstrator takes the same)."""

    def wanted(state: str) -> str:
        f = session.observe()
        return control_forage_l1_teacher(state, f["SomeoneIsAttachedToABox"] > 0.5,
                                         f["SomeoneIsFinished"] > 0.5, f["ShareAtHeldBox"])

    def slip_now() -> bool:
        return (session.state == "Gather"
                and SLIP_AT <= session.observe()["ShareAtHeldBox"] < HAUL_AT)

    return _lesson(session, wanted, slip_now, ("Haul", "Gather"), hauls, tested_hauls)


def demonstrate_control_forage_ln(library: m.Library, *, seed: int = 0, hauls: int = 2,
                                  tested_hauls: int = 2,
                                  max_ticks: int = 30_000) -> Demonstrated:
    """Teach ForageLN.ControlForage over five Level 1 controllers that run their trained
    ControlForage (ControlForageTrained, when the library has it)."""
    world = ln_world(seed)
    stand_ins = {**_trained_agents(library),
                 **trained_stand_ins(library, ("ForageL1.ControlForage",))}
    session = ControllerTrainingSession(library, "ForageLN.ControlForage", "TrainLN", world,
                                        seed=seed, stand_ins=stand_ins,
                                        recording=SHIPPED_RECORDING)

    return _drive(session, world, _ln_wanted(session), _ln_slip_now(session),
                  ("Haul", "Converge"), hauls, tested_hauls, max_ticks)


def demonstrate_control_forage_ln_crowd(library: m.Library, *, seed: int = 0, hauls: int = 2,
                                        tested_hauls: int = 2, lost: int = 1,
                                        max_ticks: int = 40_000) -> Demonstrated:
    """Teach ForageLN.ControlForage as Level 2 controller 0 of ``TrainLNCrowd``, the other
    running the hand-coded ControlForage, over trained Level 1 controllers: the lesson of
    :func:`demonstrate_control_forage_ln`, except that training also waits until the
    demonstrator has sent the hierarchy back to ``Independent`` from ``Converge`` ``lost``
    times (the big box let go or taken while the groups converge on it), so the Converge tree
    has examples of it."""
    world = ln_crowd_world(seed)
    stand_ins = {**_trained_agents(library),
                 **trained_stand_ins(library, ("ForageL1.ControlForage",))}
    session = ControllerTrainingSession(library, "ForageLN.ControlForage", "TrainLNCrowd",
                                        world, seed=seed, stand_ins=stand_ins,
                                        others_run="ForageLN.ControlForage",
                                        recording=SHIPPED_RECORDING)
    lesson = _lesson(session, _ln_wanted(session), _ln_slip_now(session), ("Haul", "Converge"),
                     hauls, tested_hauls)
    _until_given_up(session, lesson, ("Converge", "Independent"), lost)
    return drive(session, **lesson, max_ticks=max_ticks)


def _until_given_up(session: ControllerTrainingSession, lesson: dict, switch: tuple[str, str],
                    times: int) -> None:
    """Make ``lesson``'s training last also until the controller has made ``switch`` (from,
    to: giving up a box that was lost) ``times`` times."""
    seen = {"state": session.state, "count": 0}
    hauled = lesson["training_done"]

    def training_done() -> bool:
        if (seen["state"], session.state) == switch:
            seen["count"] += 1
        seen["state"] = session.state
        return hauled() and seen["count"] >= times

    lesson["training_done"] = training_done


def _ln_wanted(session: ControllerTrainingSession):
    def wanted(state: str) -> str:
        f = session.observe()
        return control_forage_ln_teacher(state, f["SomeoneNeedsHelp"] > 0.5,
                                         f["SomeoneIsFinished"] > 0.5, f["ShareAtHeldBox"])
    return wanted


def _ln_slip_now(session: ControllerTrainingSession):
    def slip_now() -> bool:
        return (session.state == "Converge"
                and SLIP_AT <= session.observe()["ShareAtHeldBox"] < HAUL_AT)
    return slip_now


def _drive(session: ControllerTrainingSession, world: ForageWorld, wanted, slip_now,
           slip: tuple[str, str], hauls: int, tested_hauls: int,
           max_ticks: int) -> Demonstrated:
    return drive(session, **_lesson(session, wanted, slip_now, slip, hauls, tested_hauls),
                 max_ticks=max_ticks)


def _lesson(session: ControllerTrainingSession, wanted, slip_now, slip: tuple[str, str],
            hauls: int, tested_hauls: int) -> dict:
    """Training mode until the demonstrated controller has hauled ``hauls`` times (left its
    Haul state: the box delivered, or gone), then testing mode for ``tested_hauls`` more."""
    seen = {"state": session.state, "hauls": 0}

    def hauled(goal: int) -> bool:
        if seen["state"] == "Haul" and session.state != "Haul":
            seen["hauls"] += 1
        seen["state"] = session.state
        return seen["hauls"] >= goal

    return {"wanted": wanted, "slip_now": slip_now, "slip": slip,
            "training_done": lambda: hauled(hauls),
            "testing_done": lambda: hauled(hauls + tested_hauls)}


def _trained_agents(library: m.Library) -> dict[str, str]:
    """The agents run their trained behaviors where the library has them (trained bottom-up):
    Forage when foraging, and Goto and ReturnWithBox when the controller directs them."""
    return trained_stand_ins(library, ("Forage", "Goto", "ReturnWithBox"))


__all__ = ["control_forage_l1_lesson", "control_forage_l1_teacher", "control_forage_ln_teacher",
           "demonstrate_control_forage_l1", "demonstrate_control_forage_l1_crowd",
           "demonstrate_control_forage_ln", "demonstrate_control_forage_ln_crowd"]
