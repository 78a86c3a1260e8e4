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

import numpy as np

from hitab_dsl.model import model as m
from hitab_dsl.runtime.session import TrainingSession
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

# The demonstrator's idea of Goto(X): turn when the target is more than TURN_AT off the nose,
# stop turning once it is within FACE_AT (hysteresis, so the agent does not wobble).
TURN_AT = 0.3
FACE_AT = 0.05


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
            wrong = "TurnRight" if wanted == "TurnLeft" else "TurnLeft"
            tick = session.tick
            session.step(wrong)
            # One tick later the demonstrator sees the agent turning the wrong way: take the
            # examples of that tick back, then show what was meant.
            session.unlearn(ticks=(tick, tick + 1))
            mistakes += 1
            session.step("Ahead")  # back where it was: a switch only the mistake needed
            session.unlearn(ticks=(tick + 1, tick + 2))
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
