"""Scripted demonstrators for the forage library's agent HFAs, in the tiny world.

Each drives a :class:`~hitab_dsl.runtime.session.TrainingSession` the way a person at the
demonstrator panel would: it watches the live feature values, picks a behavior at switch
points, gives few examples, makes an occasional mistake, notices it on the next tick and takes
it back (``unlearn`` by tick), then corrects. The teacher's intention is written down as a
plain function (``goto_teacher``), so tests can measure how well the learned HFA agrees with
what the demonstrator meant, on feature vectors it never showed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from hitab_dsl.model import model as m
from hitab_dsl.runtime.session import TrainingSession
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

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


def demonstrate_goto(library: m.Library, *, seed: int = 0, target: str = "Deposit",
                     max_switches: int = 30, mistake_at: int | None = 7,
                     max_ticks: int = 20_000) -> Demonstration:
    """Teach Goto(X) with at most ``max_switches`` switches; the ``mistake_at``-th switch is
    first made the wrong way round (left for right), then taken back and done right."""
    world = TinyWorld(TinyConfig(agents=1, seed=seed, boxes=0, size=40.0))
    session = TrainingSession(library, "Goto", world, arguments={"X": target}, seed=seed)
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


def wander_teacher(state: str, draw: float, rng: np.random.Generator) -> str:
    """What the demonstrator wants Wander to do: long runs, short turns of a random side.
    ``draw`` is the world's per-tick random number (the die the demonstrator watches)."""
    if state == "Cruise":
        if draw < 0.01:
            return "SpinLeft" if rng.random() < 0.5 else "SpinRight"
        return "Cruise"
    return "Cruise" if draw < 0.15 else state


def demonstrate_wander(library: m.Library, *, seed: int = 0, max_switches: int = 30,
                       max_ticks: int = 20_000) -> Demonstration:
    world = TinyWorld(TinyConfig(agents=1, seed=seed, boxes=0, size=60.0))
    session = TrainingSession(library, "Wander", world, seed=seed)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    switches = 0
    while switches < max_switches and session.tick < max_ticks:
        draw = session.interpreter.observe(0)["RandomDraw"]
        wanted = wander_teacher(session.state, draw, rng)
        if wanted != session.state:
            switches += 1
            session.step(wanted)
        else:
            session.step()
    return Demonstration(session, switches, 0)


def bearing_grid(count: int, seed: int = 1) -> np.ndarray:
    """Held-out bearings: uniform on [-pi, pi] from a generator the demonstration never used."""
    return np.random.default_rng(np.random.SeedSequence(seed)).uniform(-math.pi, math.pi, count)


# ---- ReturnWithBox and Forage ------------------------------------------------------------
# The demonstrator of the two composite HFAs only picks their top-level state; the sub-HFAs
# (Goto(NearestVisibleBox), Goto(Deposit), Wander, ReturnWithBox) run as the library defines
# them, or the trained ones given as ``substitute`` (``{"Goto": "GotoTrained"}``), as in the
# paper: trained behaviors join the library and become states of the next HFA.

GRAB_AT = 4.0  # the demonstrator grabs once the box is this close (grab range is 5)
HOME_AT = 3.0  # ... and lets go this close to the deposit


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
    release a little late, are not worth a correction (a grab within the grab range 5 works, a
    release within the deposit radius 3 delivers)."""
    if chosen == wanted:
        return True
    if state == "Approach" and {chosen, wanted} == {"Approach", "Grab"}:
        return 2.0 <= to_box < 4.8
    if state == "Haul" and (wanted, chosen) == ("Release", "Haul"):
        return home >= 1.5
    return False


def demonstrate_return_with_box(library: m.Library, *, seed: int = 0, shown: int = 2,
                                watched: int = 3, mistake_at: int | None = 4,
                                max_switches: int = 30, max_ticks: int = 20_000,
                                substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach ReturnWithBox in a small world where a box is nearly always in sight.

    Training mode first: the demonstrator fetches ``shown`` boxes; its ``mistake_at``-th switch,
    if it is a grab, is first made as a haul (heading home empty-handed), noticed one tick
    later, taken back and done right. Then testing mode: the learned HFA fetches boxes while the
    demonstrator watches; whenever it does what the demonstrator would not have done, the
    demonstrator corrects it on the next tick (the correction's examples count as switches
    here) and lets it learn again, until ``watched`` boxes in a row are delivered without a
    correction. The demonstrator sees a wrong choice coming (the learned tree's choice for the
    features the next tick will see) and corrects it before it happens: a release far from home
    cannot be undone in the world. Training mode never shows Approach being kept (no switch
    leads into it), so only corrections teach it when not to grab yet. Some box is always in
    sight in this world, so GiveUp is never shown."""
    world = TinyWorld(TinyConfig(agents=1, seed=seed, boxes=4, size=20.0))
    session = TrainingSession(library, "ReturnWithBox", world, seed=seed, substitute=substitute)
    flag_states = {s for s, d in session.hfa.states.items() if d.is_flag_state}

    def wanted_now() -> str:
        f = session.interpreter.observe(0)
        return return_with_box_teacher(session.state, f["ICanSeeABox"] > 0.5,
                                       f["IAmAttachedToABox"] > 0.5, f["toBox"], f["home"])

    switches = mistakes = 0
    while world.collected < shown and session.tick < max_ticks:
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
    session.testing()
    keys = [c.key for c in session.hfa.columns]
    while (world.collected - clean_from < watched and switches < max_switches
           and session.tick < max_ticks):
        state = session.state
        if state in flag_states or state not in session.trees_:
            session.step()
            continue
        f = session.interpreter.observe(0)
        wanted = wanted_now()
        # What the learned tree is about to choose (the demonstrator sees it coming).
        x = np.array([[f[k] for k in keys]], dtype=np.float32)
        proba = session.trees_[state].predict_proba(x)[0]
        chosen = session.estimator.classes_of(state)[int(np.argmax(proba))]
        if return_with_box_tolerates(state, wanted, chosen, f["toBox"], f["home"]):
            session.step()
            continue
        switches += 1
        session.step(wanted)  # a correction: back to training mode
        session.testing()
        clean_from = world.collected
    return Demonstration(session, switches, mistakes)


def forage_teacher(state: str, can_see: bool, done: bool, failed: bool) -> str:
    """What the demonstrator wants Forage to do next: wander until a box is in sight, then
    fetch it until ReturnWithBox is done or has failed, or the box is out of sight (what
    ReturnWithBox's failed means), then wander again."""
    if state == "Search":
        return "Fetch" if can_see else "Search"
    if state == "Fetch":
        return "Search" if done or failed or not can_see else "Fetch"
    raise ValueError(f"Forage has no state `{state}`")


def demonstrate_forage(library: m.Library, *, seed: int = 0, max_switches: int = 16,
                       max_ticks: int = 30_000,
                       substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach Forage in a world large enough that boxes must be searched for. The demonstrator
    sees ReturnWithBox's flags as they reach Forage (``failed`` is not one of Forage's feature
    columns, so the learned HFA has to tell the same from ICanSeeABox and Done)."""
    world = TinyWorld(TinyConfig(agents=1, seed=seed, boxes=3, size=40.0))
    session = TrainingSession(library, "Forage", world, seed=seed, substitute=substitute)
    switches = 0
    while switches < max_switches and session.tick < max_ticks:
        f = session.interpreter.observe(0)
        failed = "failed" in session.interpreter.agents[0].child_flags
        wanted = forage_teacher(session.state, f["ICanSeeABox"] > 0.5, f["Done"] > 0.5, failed)
        if wanted != session.state:
            switches += 1
            session.step(wanted)
        else:
            session.step()
    return Demonstration(session, switches, 0)
