"""Scripted demonstrators for the forage library's agent HFAs, in the tiny world.

Each drives a :class:`~hitab_dsl.runtime.session.TrainingSession` the way a person at the
demonstrator panel would: it watches the live feature values, picks a behavior at switch
points, gives few examples, makes an occasional mistake, notices it on the next tick and takes
it back (``unlearn`` by tick), then lets the learned HFA run and corrects what it is about to
do wrong. The teacher's intention is written down as a plain function (``goto_teacher``,
``wander_teacher``, ...), so tests can measure how well the learned HFA agrees with what the
demonstrator meant, on feature vectors it never showed.

A lone agent among nearby boxes never meets what a swarm does to it (its box taken by others,
hauled away, gone out of sight); the demonstrator's hand makes it happen
(:func:`lose_the_box`, :meth:`~hitab_dsl.worlds.tiny.TinyWorld.take_box`), so the learned
behaviors give up, close in again and search again as the hand-coded ones do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from hitab_dsl.learning.recording import PAPER
from hitab_dsl.model import model as m
from hitab_dsl.runtime.session import TrainingSession
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

# The scripted demonstrators record by the paper's rule, whatever a session's default: the
# shipped traces and trained libraries they make are the paper's reproduction (the experiments
# of library/forage/experiments run them), and regenerate byte for byte. What another rule
# saves is measured on the same teachers by hitab_dsl.demonstrators.lessons and
# benchmarks/learning_curves.py (docs/training.md, "Measured").
SHIPPED_RECORDING = PAPER

# The demonstrator's idea of Goto(X): turn when the target is more than TURN_AT off the nose,
# stop turning once it is within FACE_AT (hysteresis, so the agent does not wobble).
TURN_AT = 0.3
FACE_AT = 0.05


def take_back(session: TrainingSession, wrong: str, back: str) -> None:
    """A demonstrator's slip: choose ``wrong``, see it one tick later, return to ``back`` and
    unlearn the examples of both ticks (the second switch was only needed by the mistake)."""
    tick = session.tick
    session.step(wrong)
    session.unlearn(ticks=(tick, tick + 1))
    session.step(back)
    session.unlearn(ticks=(tick + 1, tick + 2))


def goto_teacher(state: str, bearing: float) -> str:
    """What the demonstrator wants Goto(X) to do next, from ``state`` at ``bearing``."""
    if state == "Ahead":
        if bearing > TURN_AT:
            return "TurnLeft"
        if bearing < -TURN_AT:
            return "TurnRight"
        return "Ahead"
    if state == "TurnLeft":
        return "Ahead" if bearing <= FACE_AT else "TurnLeft"
    if state == "TurnRight":
        return "Ahead" if bearing >= -FACE_AT else "TurnRight"
    raise ValueError(f"Goto has no state `{state}`")


@dataclass(frozen=True)
class Demonstration:
    session: TrainingSession
    switches: int  # switch examples given (corrections and taken-back mistakes not counted)
    mistakes: int  # mistakes made, noticed and unlearned
    corrections: int = 0  # corrections given in testing mode


def demonstrate_goto(library: m.Library, *, seed: int = 0, target: str = "Deposit",
                     max_switches: int = 30, mistake_at: int | None = 7,
                     max_ticks: int = 20_000) -> Demonstration:
    """Teach Goto(X) with at most ``max_switches`` switches; the ``mistake_at``-th switch is
    first made the wrong way round (left for right), then taken back and done right."""
    world = TinyWorld(TinyConfig(agents=1, seed=seed, boxes=0, size=40.0))
    session = TrainingSession(library, "Goto", world, arguments={"X": target}, seed=seed,
                              recording=SHIPPED_RECORDING)
    switches = mistakes = 0
    while switches < max_switches and session.tick < max_ticks:
        bearing = session.interpreter.observe(0)["bearing"]
        wanted = goto_teacher(session.state, bearing)
        if wanted == session.state:
            session.step()
            continue
        switches += 1
        if switches == mistake_at and session.state == "Ahead":
            take_back(session, "TurnRight" if wanted == "TurnLeft" else "TurnLeft", "Ahead")
            mistakes += 1
            continue
        session.step(wanted)
    return Demonstration(session, switches, mistakes)


# The demonstrator's idea of Wander, read off the world's per-tick die (RandomDraw): a straight
# run ends when the die shows under RUN_ENDS (a turn left under half of it, right above), so a
# run lasts 1 / RUN_ENDS = 500 ticks on average; a turn ends when the die shows TURN_ENDS or
# more, so it lasts 1 / (1 - TURN_ENDS) = 20 ticks on average, long enough to head somewhere
# new (2 rad at the pymunk world's 0.1 rad per tick).
RUN_ENDS = 0.002
TURN_ENDS = 0.95


def wander_teacher(state: str, draw: float) -> str:
    """What the demonstrator wants Wander to do next, from ``state``, when the die shows
    ``draw``: long runs, turns of a random side and a random, not too short, length."""
    if state == "Cruise":
        if draw < RUN_ENDS / 2:
            return "SpinLeft"
        return "SpinRight" if draw < RUN_ENDS else "Cruise"
    if state in ("SpinLeft", "SpinRight"):
        return "Cruise" if draw >= TURN_ENDS else state
    raise ValueError(f"Wander has no state `{state}`")


def demonstrate_wander(library: m.Library, *, seed: int = 0, shown: int = 8,
                       watched: int = 12, max_ticks: int = 60_000) -> Demonstration:
    """Teach Wander: ``shown`` turns in training mode, then testing mode, correcting, until
    ``watched`` turns in a row go without a correction.

    The recording rule only records a switch and the default the new state takes, so training
    mode alone teaches a turn to stop on the first die that is not small (the turns' defaults
    all come from the small dice that started them) and a run to end on any die that is not
    large: short turns and short runs. The length of a turn and of a run is taught by
    corrections: watching the learned Wander, the demonstrator sees it about to stop a turn
    (or a run) the die did not call for and says "keep turning" (or "keep going"), a correction
    that names the state it is in."""
    world = TinyWorld(TinyConfig(agents=1, seed=seed, boxes=0, size=60.0))
    session = TrainingSession(library, "Wander", world, seed=seed, recording=SHIPPED_RECORDING)

    def wanted(state: str) -> str:
        return wander_teacher(state, session.observe()["RandomDraw"])

    switches = corrections = turns = 0
    while turns < shown and session.tick < max_ticks:
        choice = wanted(session.state)
        if choice != session.state:
            switches += 1
            turns += choice != "Cruise"
            session.step(choice)
        else:
            session.step()
    session.testing()
    clean = 0  # turns started since the last correction
    while clean < watched and session.tick < max_ticks:
        state, choice = session.state, wanted(session.state)
        if session.upcoming() != choice:
            session.step(choice)  # a correction: back to training mode
            session.testing()
            corrections += 1
            clean = 0
        else:
            clean += state == "Cruise" and choice != "Cruise"
            session.step()
    return Demonstration(session, switches, 0, corrections)


def bearing_grid(count: int, seed: int = 1) -> np.ndarray:
    """Held-out bearings: uniform on [-pi, pi] from a generator the demonstration never used."""
    return np.random.default_rng(np.random.SeedSequence(seed)).uniform(-math.pi, math.pi, count)


# ---- ReturnWithBox and Forage ------------------------------------------------------------
# The demonstrator of the two composite HFAs only picks their top-level state; the sub-HFAs
# (Goto(NearestVisibleBox), Goto(Deposit), Wander, ReturnWithBox) run as the library defines
# them, or the trained ones given as ``substitute`` (``{"Goto": "GotoTrained"}``), as in the
# paper: trained behaviors join the library and become states of the next HFA.

GRAB_AT = 4.0  # the demonstrator grabs once the box is this close (grab range is 5)
HOME_AT = 2.9  # ... and lets go this close to the deposit: just inside its radius 3 (a release
# outside it delivers nothing in the tiny world and leaves the box a puller short in the pymunk
# world, where the box stays held one tick after it arrives within 3)
# Boxes are put down this far from the deposit at least (deposit radius 3 + GRAB_AT), so no box
# is grabbed at home (the pymunk world keeps them 9 away).
KEEP_OUT = 7.0
# An agent that has seen no box for this many ticks is helped: a box is put down in its sight.
LONG_UNSEEN = 100


def return_with_box_teacher(state: str, can_see: bool, attached: bool, to_box: float,
                            home: float) -> str:
    """What the demonstrator wants ReturnWithBox to do next (forager.hfa's rules, in words:
    close in on the box, grab it, haul it home, let go there; give up with no box in sight)."""
    if state == "Approach":
        if attached:
            return "Haul"
        if not can_see:
            return "GiveUp"
        return "Grab" if to_box < GRAB_AT else "Approach"
    if state == "Grab":
        return "Haul" if attached else "Approach"
    if state == "Haul":
        if home < HOME_AT:
            return "Release"
        return "Haul" if attached else "Approach"
    if state in ("Release", "GiveUp"):  # flag states: back to Approach by themselves
        return state
    raise ValueError(f"ReturnWithBox has no state `{state}`")


def return_with_box_tolerates(state: str, wanted: str, chosen: str, to_box: float,
                              home: float) -> bool:
    """Whether the demonstrator, watching the learned HFA choose ``chosen`` in ``state`` where
    it would itself have chosen ``wanted``, lets it pass: a grab a little early or late, a
    release a little late, are not worth a correction (a grab within 4.5 of the box works in
    both worlds, whose grab range is 5; a release within the deposit radius 3 delivers)."""
    if chosen == wanted:
        return True
    if state == "Approach" and {chosen, wanted} == {"Approach", "Grab"}:
        return 3.0 <= to_box < 4.5
    if state == "Haul" and (wanted, chosen) == ("Release", "Haul"):
        return home >= 1.5
    return False


# ---- the demonstrator's hand in the tiny world -------------------------------------------
# In the tiny world nobody else takes a box, and with boxes close together one is always in
# sight; the situations that matter in a swarm (another agent grabs the box or hauls it away,
# the box goes out of sight) the demonstrator makes happen with TinyWorld.take_box.

def visible_boxes(world: TinyWorld, agent: int = 0) -> np.ndarray:
    """The boxes ``agent`` sees (within sight of it), as the demonstrator sees them."""
    d = np.linalg.norm(world.boxes - world.position[agent], axis=1)
    return np.flatnonzero(d <= world.config.sight)


def out_of_sight_ahead(world: TinyWorld, agent: int = 0,
                       margin: float = 0.25) -> tuple[float, float] | None:
    """Where to put a box so that ``agent`` loses sight of it but finds it again by going on
    straight ahead: ``margin`` beyond sight along its heading (None if that is off the plane)."""
    c = world.config
    h = world.heading[agent]
    point = world.position[agent] + (c.sight + margin) * np.array([math.cos(h), math.sin(h)])
    if np.all((point >= 1.0) & (point <= c.size - 1.0)):
        return float(point[0]), float(point[1])
    return None


def lose_the_box(world: TinyWorld, state: str, rng: np.random.Generator,
                 agent: int = 0) -> bool:
    """The demonstrator's hand: make ``agent`` lose its box in ``state``, if now is a moment
    for it; True if it did. Approach: the only box in sight, still 5-9 away, is moved out of
    sight straight ahead (the agent gives up, goes on and sees it again). Grab, Haul: the box
    held is taken by someone else and put down out of reach (:func:`in_sight`; back to
    Approach)."""
    if state == "Approach":
        seen = visible_boxes(world, agent)
        if len(seen) != 1 or np.any(world.holder == agent):
            return False
        d = float(np.linalg.norm(world.boxes[seen[0]] - world.position[agent]))
        point = out_of_sight_ahead(world, agent)
        if not 5.0 <= d <= 9.0 or point is None:
            return False
        world.take_box(int(seen[0]), point)
        return True
    held = np.flatnonzero(world.holder == agent)
    if state in ("Grab", "Haul") and len(held):
        world.take_box(int(held[0]), in_sight(world, rng, agent))
        return True
    return False


def in_sight(world: TinyWorld, rng: np.random.Generator,
             agent: int = 0) -> tuple[float, float]:
    """Where someone who takes ``agent``'s box puts it down: a random point 6-9 units away,
    still in sight but out of reach (drawn from the demonstrator's own generator ``rng``)."""
    c = world.config
    for _ in range(100):
        angle, distance = rng.uniform(-math.pi, math.pi), rng.uniform(6.0, 9.0)
        point = world.position[agent] + distance * np.array([math.cos(angle), math.sin(angle)])
        if np.all((point >= 0.0) & (point <= c.size)):
            return float(point[0]), float(point[1])
    return toward_the_middle(world, agent)


def toward_the_middle(world: TinyWorld, agent: int = 0,
                      distance: float = 8.0) -> tuple[float, float]:
    """A point ``distance`` from ``agent`` toward the middle of the plane (in sight of it)."""
    c = world.config
    way = np.array([c.size / 2, c.size / 2]) - world.position[agent]
    norm = float(np.linalg.norm(way))
    way = way / norm if norm > 1e-9 else np.array([1.0, 0.0])
    point = np.clip(world.position[agent] + distance * way, 0.0, c.size)
    return float(point[0]), float(point[1])


def bring_a_box(world: TinyWorld, agent: int = 0) -> None:
    """The demonstrator's hand for an agent that has seen no box for long (stuck at a wall,
    going on straight ahead): the nearest free box is put down in sight of it."""
    free = np.flatnonzero(world.holder == -1)
    if len(free):
        d = np.linalg.norm(world.boxes[free] - world.position[agent], axis=1)
        world.take_box(int(free[np.argmin(d)]), toward_the_middle(world, agent))


def demonstrate_return_with_box(library: m.Library, *, seed: int = 0, shown: int = 2,
                                watched: int = 3, mistake_at: int | None = 4,
                                lessons: tuple[str, ...] = ("Approach", "Grab", "Haul"),
                                max_ticks: int = 40_000,
                                substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach ReturnWithBox in a small world where a box is nearly always in sight, moving and
    turning 0.1 per tick as in the pymunk world (so the release distance is learned finely).

    Training mode first: the demonstrator fetches ``shown`` boxes and, once each, makes the
    agent lose its box in each state of ``lessons`` (:func:`lose_the_box`): the box goes out of
    sight during an approach (GiveUp, until it is in sight again), it is taken just after the
    grab and while hauling (back to Approach). Its ``mistake_at``-th switch, if it is a grab, is
    first made as a haul (heading home empty-handed), noticed one tick later, taken back and
    done right. Then testing mode: the learned HFA fetches boxes, with the same losses, while
    the demonstrator watches what it is about to do (``upcoming``) and corrects it before it
    happens whenever that is not what the demonstrator wants (a release far from home cannot be
    undone in the world); it learns again after each correction, until ``watched`` boxes in a
    row are delivered without one, with every lesson passed again. Training mode never shows
    Approach being kept (no switch leads into it but a lost box), so corrections teach it when
    not to grab yet."""
    world = TinyWorld(TinyConfig(agents=1, seed=seed, boxes=4, size=20.0, speed=0.1, turn=0.1,
                                 keep_out=KEEP_OUT))
    session = TrainingSession(library, "ReturnWithBox", world, seed=seed, substitute=substitute,
                              recording=SHIPPED_RECORDING)
    flag_states = {s for s, d in session.hfa.states.items() if d.is_flag_state}

    def wanted_now() -> str:
        f = session.observe()
        return return_with_box_teacher(session.state, f["ICanSeeABox"] > 0.5,
                                       f["IAmAttachedToABox"] > 0.5, f["toBox"], f["home"])

    hand = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])

    unseen = [0]  # ticks since the agent last saw a box

    def lesson_now(pending: list[str]) -> None:
        if pending and session.state == pending[0] and lose_the_box(world, pending[0], hand):
            pending.pop(0)
        unseen[0] = 0 if len(visible_boxes(world)) else unseen[0] + 1
        if unseen[0] > LONG_UNSEEN:
            bring_a_box(world)

    switches = mistakes = corrections = 0
    pending = list(lessons)
    while (world.collected < shown or pending) and session.tick < max_ticks:
        lesson_now(pending)
        wanted = wanted_now()
        if wanted == session.state:
            session.step()
            continue
        switches += 1
        if switches == mistake_at and session.state == "Approach" and wanted == "Grab":
            take_back(session, "Haul", "Approach")  # wrong: the box is not held yet
            mistakes += 1
            continue
        session.step(wanted)

    clean_from = world.collected  # deliveries since the last correction start here
    pending = list(lessons)
    session.testing()
    while ((world.collected - clean_from < watched or pending)
           and session.tick < max_ticks):
        lesson_now(pending)
        state = session.state
        if state in flag_states:
            session.step()
            continue
        f = session.observe()
        wanted, chosen = wanted_now(), session.upcoming()
        if return_with_box_tolerates(state, wanted, chosen, f["toBox"], f["home"]):
            session.step()
            continue
        corrections += 1
        session.step(wanted)  # a correction: back to training mode
        session.testing()
        clean_from = world.collected
    return Demonstration(session, switches, mistakes, corrections)


def forage_teacher(state: str, can_see: bool, done: bool, failed: bool) -> str:
    """What the demonstrator wants Forage to do next: wander until a box is in sight, then
    fetch it until ReturnWithBox is done or has failed, or the box is out of sight (what
    ReturnWithBox's failed means), then wander again."""
    if state == "Search":
        return "Fetch" if can_see else "Search"
    if state == "Fetch":
        return "Search" if done or failed or not can_see else "Fetch"
    raise ValueError(f"Forage has no state `{state}`")


def demonstrate_forage(library: m.Library, *, seed: int = 0, shown: int = 3, lost: int = 2,
                       watched: int = 3, max_ticks: int = 60_000,
                       substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach Forage in a world large enough that boxes must be searched for.

    Training mode: the demonstrator delivers ``shown`` boxes and, ``lost`` times, moves the box
    being fetched out of sight during the approach (:func:`lose_the_box`): then it goes back to
    searching. Its first switch is first made too early (fetching with no box in sight), seen
    on the next tick and taken back. The demonstrator sees ReturnWithBox's flags as they reach
    Forage (``failed`` is not one of Forage's feature columns, so the learned HFA has to tell
    the same from ICanSeeABox and Done). Then testing mode, with a box lost again, correcting
    what the learned HFA is about to do when the demonstrator would not, until ``watched``
    boxes in a row are delivered without a correction."""
    world = TinyWorld(TinyConfig(agents=1, seed=seed, boxes=3, size=40.0, keep_out=KEEP_OUT))
    session = TrainingSession(library, "Forage", world, seed=seed, substitute=substitute,
                              recording=SHIPPED_RECORDING)

    def wanted_now() -> str:
        f = session.observe()
        failed = "failed" in session.interpreter.agents[0].child_flags
        return forage_teacher(session.state, f["ICanSeeABox"] > 0.5, f["Done"] > 0.5, failed)

    hand = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])

    def in_approach() -> bool:
        return session.interpreter.stack(0)[:2] == ("Fetch", "Approach")

    switches = mistakes = corrections = losses = 0
    while (world.collected < shown or losses < lost) and session.tick < max_ticks:
        if losses < lost and in_approach() and lose_the_box(world, "Approach", hand):
            losses += 1
        wanted = wanted_now()
        if not mistakes and session.state == wanted == "Search" and session.tick >= 5:
            take_back(session, "Fetch", "Search")  # wrong: no box in sight yet
            mistakes += 1
            continue
        if wanted != session.state:
            switches += 1
            session.step(wanted)
        else:
            session.step()

    clean_from, losses = world.collected, 0
    session.testing()
    while (world.collected - clean_from < watched or losses < 1) and session.tick < max_ticks:
        if losses < 1 and in_approach() and lose_the_box(world, "Approach", hand):
            losses += 1
        wanted = wanted_now()
        if session.upcoming() != wanted:
            corrections += 1
            session.step(wanted)  # a correction: back to training mode
            session.testing()
            clean_from = world.collected
        else:
            session.step()
    return Demonstration(session, switches, mistakes, corrections)
