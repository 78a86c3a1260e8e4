"""Corrections against an external Moore machine: does agreement with the teacher rise as the
demonstrator corrects? (benchmarks/learning_curves.py --corrections; issue 23, section 5.)

The teacher is a 4-state Moore machine over three features (x, y continuous in [0, 1], z
boolean) whose transitions are and/or conditions. A :class:`TrainingSession` learns it under
the default recording rule (``stays``): 30 switches demonstrated in training mode, then testing
mode, with the teacher correcting each wrong decision it sees (testing mode resumes at once
after each), up to 20 corrections. Agreement is measured after each correction on uniformly
drawn (state, features) pairs and along the teacher's own runs from other seeds.

Two worlds feed the features: ``random`` draws them afresh every tick; ``walk`` moves them a
little each tick (a random walk; z flips now and then), as features do in a real world, where a
correction happens right where the teacher's conditions change. The table also counts the
``default`` examples recorded after corrections that contradict the teacher (the teacher leaves
the corrected state at those very features).
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

import numpy as np

MACHINE = """\
behavior Act0;
behavior Act1;
behavior Act2;
behavior Act3;
feature X: continuous [0, 1];
feature Y: continuous [0, 1];
feature Z: boolean;

hfa Machine {
    features x = X, y = Y, z = Z;
    start state A: Act0;
    state B: Act1;
    state C: Act2;
    state D: Act3;
}
"""
STATES = "ABCD"
CHECKPOINTS = (0, 4, 12, 20)


def teacher(state: str, x: float, y: float, z: bool) -> str:
    if state == "A":
        if x > 0.6 and z:
            return "B"
        if y < 0.25 or x < 0.1:
            return "C"
    elif state == "B":
        if y > 0.7 or (x < 0.3 and not z):
            return "D"
    elif state == "C":
        if x > 0.5 and y > 0.5:
            return "A"
        if z and y < 0.2:
            return "D"
    elif state == "D" and x < 0.4 and z:
        return "A"
    return state


class RandomWorld:
    """Features drawn afresh every tick."""

    name = "random"

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)
        self.v = {"X": self.rng.random(), "Y": self.rng.random(),
                  "Z": float(self.rng.random() < 0.5)}

    @property
    def agent_count(self) -> int:
        return 1

    def feature(self, name, arguments, agents):
        return np.full(len(agents), self.v[name])

    def act(self, behavior, arguments, agents) -> None:
        pass

    def advance(self) -> None:
        self.v = {"X": self.rng.random(), "Y": self.rng.random(),
                  "Z": float(self.rng.random() < 0.5)}


class WalkWorld(RandomWorld):
    """Features that move a little each tick (reflected at 0 and 1); z flips one tick in 20."""

    name = "walk"

    def advance(self) -> None:
        for key in ("X", "Y"):
            value = self.v[key] + self.rng.normal(0, 0.03)
            self.v[key] = float(-value if value < 0 else (2 - value if value > 1 else value))
        if self.rng.random() < 0.05:
            self.v["Z"] = 1.0 - self.v["Z"]


def _want(session) -> str:
    f = session.observe()
    return teacher(session.state, f["x"], f["y"], f["z"] > 0.5)


def _uniform(session, count: int = 4000) -> float:
    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(count):
        state = STATES[rng.integers(4)]
        x, y, z = rng.random(), rng.random(), float(rng.random() < 0.5)
        hits += session.decide(state, {"x": x, "y": y, "z": z}).next == \
            teacher(state, x, y, z > 0.5)
    return hits / count


def _runs(session, world_kind, seed: int, ticks: int = 3000) -> float:
    world, state, hits = world_kind(seed + 1000), "A", 0
    for _ in range(ticks):
        f = {"x": world.v["X"], "y": world.v["Y"], "z": world.v["Z"]}
        want = teacher(state, f["x"], f["y"], f["z"] > 0.5)
        hits += session.decide(state, f).next == want
        state = want
        world.advance()
    return hits / ticks


def study(world_kind, seed: int, corrections: int = 20) -> dict:
    from hitab_dsl.learning.examples import ExampleKind
    from hitab_dsl.model import load_library
    from hitab_dsl.runtime.session import TrainingSession

    folder = Path(tempfile.mkdtemp(prefix="hitab-moore-"))
    (folder / "machine.hfa").write_text(MACHINE, encoding="utf-8")
    library = load_library(folder / "machine.hfa")
    session = TrainingSession(library, "Machine", world_kind(seed), seed=seed)
    switches = 0
    while switches < 30:
        want = _want(session)
        switches += want != session.state
        session.step(want if want != session.state else None)
    session.testing()
    curve = {0: (_uniform(session), _runs(session, world_kind, seed))}
    made, ticks = 0, 0
    while made < corrections and ticks < 200_000:
        ticks += 1
        want = _want(session)
        if session.upcoming() != want:
            session.step(want)
            session.testing()
            made += 1
            if made in CHECKPOINTS:
                curve[made] = (_uniform(session), _runs(session, world_kind, seed))
        else:
            session.step()
    defaults = [e for e in session.examples if e.kind is ExampleKind.DEFAULT]
    wrong = sum(teacher(e.source, e.features["x"], e.features["y"], e.features["z"] > 0.5)
                != e.target for e in defaults)
    return {"curve": curve, "defaults": len(defaults), "wrong": wrong}


def table(seeds: int = 6) -> str:
    lines = ["| world | corrections | uniform agreement (median) | along the teacher's runs "
             "(median) | per seed, uniform |", "|---|---|---|---|---|"]
    notes = []
    for world_kind in (RandomWorld, WalkWorld):
        results = [study(world_kind, seed) for seed in range(1, seeds + 1)]
        for k in CHECKPOINTS:
            got = [r["curve"][k] for r in results if k in r["curve"]]
            lines.append(f"| {world_kind.name} | {k} | "
                         f"{statistics.median(g[0] for g in got):.3f} | "
                         f"{statistics.median(g[1] for g in got):.3f} | "
                         + ", ".join(f"{g[0]:.2f}" for g in got) + " |")
        notes.append(f"{world_kind.name}: defaults after corrections "
                     f"{sum(r['defaults'] for r in results)}, contradicting the teacher "
                     f"{sum(r['wrong'] for r in results)}")
    return "\n".join(lines + [""] + notes)


__all__ = ["RandomWorld", "WalkWorld", "study", "table", "teacher"]
