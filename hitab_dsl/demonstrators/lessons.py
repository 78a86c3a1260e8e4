"""Lessons: each shipped behavior taught the same plain way, so demonstrations can be measured.

A :class:`Lesson` is what a demonstrator needs to teach one HFA: a world and a session on it
(:meth:`Lesson.session`), the teacher's intention as a function of the state and the features
(:attr:`Lesson.teacher`, the functions of :mod:`hitab_dsl.demonstrators.forage`,
:mod:`~hitab_dsl.demonstrators.patrol`, :mod:`~hitab_dsl.demonstrators.forage_controllers` and
:mod:`~hitab_dsl.demonstrators.patrol_controller`), and the demonstrator's hand
(:attr:`Lesson.hand`): what it does to the world before each tick to make situations happen —
it holds the target up and walks it sideways, takes the box away, puts the robot down in front
of the boss. Nothing else: no checklist of marks, no scripted plan of which state to show what.

:func:`teach` runs a lesson the way a person at the panel would, and the way
``benchmarks/learning_curves.py`` measures it: training mode, choosing what the teacher wants,
until the session holds ``switches`` switch examples; then testing mode, the demonstrator
watching what the learned HFA is about to do (``session.upcoming()``) and correcting it when it
is not what the teacher wants (nor tolerable), at most ``corrections`` times. :func:`situations`
are held-out ticks of the teacher's own runs (the state it is in, the features, what it wants),
which :func:`agreement` compares a learned HFA with.

:data:`LESSONS` maps each HFA the shipped demonstrators teach to its lesson.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from hitab_dsl.demonstrators import forage as fd
from hitab_dsl.demonstrators import forage_controllers as fc
from hitab_dsl.demonstrators import patrol as pd
from hitab_dsl.demonstrators import patrol_controller as pc
from hitab_dsl.demonstrators.forage import take_back
from hitab_dsl.learning.examples import ExampleKind
from hitab_dsl.learning.ranges import column_ranges
from hitab_dsl.learning.recording import RecordingRule
from hitab_dsl.model import model as m
from hitab_dsl.runtime.controller_session import ControllerTrainingSession
from hitab_dsl.runtime.session import Mode, TrainingSession
from hitab_dsl.worlds.config import BossConfig
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

Features = Mapping[str, float]
Teacher = Callable[[str, Features], str]
Hand = Callable[[], None]


@dataclass(frozen=True)
class Lesson:
    """How to teach one HFA (see the module docstring).

    ``build(library, seed, session_options)`` makes the world and the session on it;
    ``hand(session, rng)`` gives the callable the demonstrator's hand runs before every tick;
    ``wanted(session)`` is what the teacher wants now (by default ``teacher(state,
    observe())``; Forage's also reads a flag that is not a feature column); ``tolerate(state,
    wanted, chosen, features)`` says whether a learned choice that is not the teacher's is let
    pass in testing mode; ``watch`` is the testing-mode ticks of one lesson's corrections."""

    name: str
    hfa: str
    task: str  # "forage" | "patrol": the library it belongs to
    teacher: Teacher
    build: Callable[[m.Library, int, dict[str, Any]], TrainingSession]
    hand: Callable[[TrainingSession, np.random.Generator], Hand] = lambda s, r: (lambda: None)
    wanted_now: Callable[[TrainingSession], str] | None = None
    tolerate: Callable[[str, str, str, Features], bool] | None = None
    watch: int = 1500
    max_ticks: int = 60_000

    def session(self, library: m.Library, seed: int, **options: Any) -> TrainingSession:
        return self.build(library, seed, dict(options))

    def wanted(self, session: TrainingSession) -> str:
        if self.wanted_now is not None:
            return self.wanted_now(session)
        return self.teacher(session.state, session.observe())

    def hand_for(self, session: TrainingSession, seed: int) -> Hand:
        """The hand, with its own generator (never the world's or the session's)."""
        rng = np.random.default_rng(np.random.SeedSequence([seed, 7919]))
        return self.hand(session, rng)


# ---- running a lesson --------------------------------------------------------------------------


@dataclass
class Taught:
    """What :func:`teach` did: the session (its examples and trees) and the counts."""

    session: TrainingSession
    switches: int = 0  # switch examples in training mode
    corrections: int = 0
    mistakes: int = 0  # slips taken back
    ticks_training: int = 0
    reached: bool = True  # the training phase reached ``switches`` within max_ticks
    checkpoints: dict[int, int] = field(default_factory=dict)  # switches -> tick reached


def _switches(session: TrainingSession) -> int:
    return sum(1 for e in session.examples if e.kind is ExampleKind.SWITCH)


class _SwitchCount:
    """Switch examples of a session, counted as they come (a long demonstration recorded with
    every decision holds tens of thousands of examples)."""

    def __init__(self, session: TrainingSession):
        self.session = session
        self.seen = 0
        self.count = 0

    def __call__(self) -> int:
        examples = self.session.examples
        if len(examples) < self.seen:  # unlearned: count again
            self.seen = self.count = 0
        for e in examples[self.seen:]:
            self.count += e.kind is ExampleKind.SWITCH
        self.seen = len(examples)
        return self.count


def teach(lesson: Lesson, library: m.Library, *, seed: int = 0, switches: int = 30,
          corrections: int = 5, watch: int | None = None,
          recording: RecordingRule | str | None = None,
          slip: Callable[[str, str, Features], str | None] | None = None,
          slip_at: int = 4, checkpoints: Sequence[int] = (),
          on_checkpoint: Callable[[int, TrainingSession], None] | None = None,
          **options: Any) -> Taught:
    """Teach ``lesson``: training mode until ``switches`` switch examples, then testing mode for
    up to ``watch`` ticks (the lesson's by default) with at most ``corrections`` corrections,
    relearning after each (``corrections=0``: training mode only, then learn). ``slip(state,
    wanted, features)``: the demonstrator's one slip, at the first switch from ``slip_at`` on
    where it gives a wrong state, seen a tick later and taken back. ``checkpoints``: switch
    counts at which ``on_checkpoint(count, session)`` is called (the benchmark measures there).
    ``options`` go to the session (``recording`` among them)."""
    if recording is not None:
        options["recording"] = recording
    session = lesson.session(library, seed, **options)
    hand = lesson.hand_for(session, seed)
    taught = Taught(session)
    marks = sorted(set(checkpoints))
    flags = {s for s, d in session.hfa.states.items() if d.is_flag_state}
    counted = _SwitchCount(session)
    while session.tick < lesson.max_ticks:
        count = counted()
        while marks and count >= marks[0]:
            taught.checkpoints[marks[0]] = session.tick
            if on_checkpoint is not None:
                on_checkpoint(marks.pop(0), session)
            else:
                marks.pop(0)
        if count >= switches:
            break
        hand()
        wanted = lesson.wanted(session)
        state = session.state
        if wanted == state or state in flags:
            session.step()
            continue
        if slip is not None and not taught.mistakes and count + 1 >= slip_at:
            wrong = slip(state, wanted, session.observe())
            if wrong is not None and wrong != wanted:
                take_back(session, wrong, state)
                taught.mistakes += 1
                continue
        session.step(wanted)
    taught.switches = _switches(session)
    taught.reached = taught.switches >= switches
    taught.ticks_training = session.tick
    if not session.examples:
        return taught
    session.learn()
    if corrections <= 0:
        return taught
    session.testing()
    for _ in range(lesson.watch if watch is None else watch):
        if taught.corrections >= corrections:
            break
        hand()
        state = session.state
        if state in flags:
            session.step()
            continue
        wanted, chosen = lesson.wanted(session), session.upcoming()
        if chosen == wanted or (lesson.tolerate is not None and
                                lesson.tolerate(state, wanted, chosen, session.observe())):
            session.step()
            continue
        taught.corrections += 1
        session.step(wanted)  # a correction: recorded, back to training mode
        session.testing()
    session.learn()
    if session.mode is not Mode.TESTING:
        session.testing()
    return taught


# ---- measuring -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Situations:
    """Held-out ticks of the teacher's own runs: per tick, the state the teacher was in, the
    feature vector (HFA column order) and the state the teacher wanted next."""

    states: tuple[str, ...]
    X: np.ndarray
    wanted: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.states)


def situations(lesson: Lesson, library: m.Library, *, seeds: Iterable[int],
               ticks: int) -> Situations:
    """Run the teacher alone (training mode, choosing what it wants, the hand at work) for
    ``ticks`` ticks from each of ``seeds`` and keep every tick it was not in a flag state."""
    states: list[str] = []
    rows: list[list[float]] = []
    wanted: list[str] = []
    for seed in seeds:
        session = lesson.session(library, seed, recording="paper")
        hand = lesson.hand_for(session, seed)
        keys = [c.key for c in session.hfa.columns]
        flags = {s for s, d in session.hfa.states.items() if d.is_flag_state}
        for _ in range(ticks):
            hand()
            state = session.state
            want = lesson.wanted(session)
            if state not in flags:
                f = session.observe()
                states.append(state)
                rows.append([float(f[k]) for k in keys])
                wanted.append(want)
            session.step(None if want == state or state in flags else want)
            session.examples.clear()  # nothing is learned from the teacher's own runs
    return Situations(tuple(states), np.array(rows, dtype=np.float64).reshape(len(rows), -1),
                      tuple(wanted))


def uniform(lesson: Lesson, hfa: m.HfaDef, *, count: int, seed: int) -> Situations:
    """``count`` feature vectors per state (flag states left out), uniform over the columns'
    declared ranges (booleans 0 or 1, categoricals any index), labelled by the teacher."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 104729]))
    ranges = list(column_ranges(hfa).values())
    states: list[str] = []
    rows: list[np.ndarray] = []
    wanted: list[str] = []
    for name, state in hfa.states.items():
        if state.is_flag_state:
            continue
        X = np.zeros((count, len(ranges)))
        for j, r in enumerate(ranges):
            if r.discrete:
                X[:, j] = rng.integers(0, int(r.high or 0) + 1, count)
            else:
                low = r.low if r.low is not None else 0.0
                high = r.high if r.high is not None else low + 1.0
                X[:, j] = rng.uniform(low, high, count)
        keys = [r.key for r in ranges]
        for row in X:
            states.append(name)
            rows.append(row)
            wanted.append(lesson.teacher(name, dict(zip(keys, row))))
    return Situations(tuple(states), np.array(rows).reshape(len(rows), len(ranges)),
                      tuple(wanted))


def agreement(session: TrainingSession, held_out: Situations,
              switches_only: bool = False) -> float:
    """The share of ``held_out`` where the HFA as the session runs it (:meth:`decide`) chooses
    what the teacher wanted; ``switches_only``: only where the teacher wanted to switch."""
    agree = total = 0
    order = np.array(held_out.states)
    wanted = np.array(held_out.wanted)
    for state in dict.fromkeys(held_out.states):
        rows = np.flatnonzero((order == state) & ((wanted != state) if switches_only else True))
        if not len(rows):
            continue
        chosen = np.array(session.decide_many(state, held_out.X[rows]))
        agree += int(np.sum(chosen == wanted[rows]))
        total += len(rows)
    return agree / total if total else float("nan")


# ---- the forage agents, in the tiny world ------------------------------------------------------


def _goto_teacher(state: str, f: Features) -> str:
    return fd.goto_teacher(state, f["bearing"])


def _wander_teacher(state: str, f: Features) -> str:
    return fd.wander_teacher(state, f["RandomDraw"])


def _return_with_box_teacher(state: str, f: Features) -> str:
    return fd.return_with_box_teacher(state, f["ICanSeeABox"] > 0.5, f["IAmAttachedToABox"] > 0.5,
                                      f["toBox"], f["home"])


def _forage_teacher(state: str, f: Features) -> str:
    # ReturnWithBox's failed is not a column; it is raised with no box in sight.
    return fd.forage_teacher(state, f["ICanSeeABox"] > 0.5, f["Done"] > 0.5, False)


def _forage_wanted(session: TrainingSession) -> str:
    f = session.observe()
    failed = "failed" in session.interpreter.agents[0].child_flags
    return fd.forage_teacher(session.state, f["ICanSeeABox"] > 0.5, f["Done"] > 0.5, failed)


def _rwb_tolerates(state: str, wanted: str, chosen: str, f: Features) -> bool:
    return fd.return_with_box_tolerates(state, wanted, chosen, f["toBox"], f["home"])


def _tiny(config: TinyConfig, hfa: str, arguments: dict | None = None):
    def build(library: m.Library, seed: int, options: dict) -> TrainingSession:
        world = TinyWorld(TinyConfig(**{**config.__dict__, "seed": seed}))
        return TrainingSession(library, hfa, world, arguments=arguments, seed=seed, **options)
    return build


def _goto_hand(session: TrainingSession, rng: np.random.Generator) -> Hand:
    """Every 150 ticks the agent is picked up and put down somewhere else, facing anywhere:
    approaches from every side."""
    world = session.world
    count = [0]

    def hand() -> None:
        count[0] += 1
        if count[0] % 150 == 0:
            world.position[0] = rng.uniform(2.0, world.config.size - 2.0, 2)
            world.heading[0] = rng.uniform(-math.pi, math.pi)
    return hand


def _box_hand(session: TrainingSession, rng: np.random.Generator, *, haul: bool) -> Hand:
    """A swarm's doings by hand (:func:`~hitab_dsl.demonstrators.forage.lose_the_box`): in
    about one visit in three of Approach (and, for ReturnWithBox, of Grab and Haul) the box is
    lost — moved out of sight ahead, or taken by someone else and put down in sight; an agent
    that has seen no box for long gets one put down in sight."""
    world = session.world
    plan = {"state": None, "lose": False, "unseen": 0, "after": 0}
    lessons = ("Approach", "Grab", "Haul") if haul else ("Approach",)

    def where() -> str:
        if haul:
            return session.state
        stack = session.interpreter.stack(0)
        return stack[1] if len(stack) > 1 and stack[0] == "Fetch" else ""

    def hand() -> None:
        state = where()
        if state != plan["state"]:
            plan["state"] = state
            plan["lose"] = state in lessons and rng.random() < 1 / 3
            plan["after"] = int(rng.integers(0, 30))  # hauling a while before it is taken
        plan["after"] -= 1
        if plan["lose"] and plan["after"] < 0 and fd.lose_the_box(world, state, rng):
            plan["lose"] = False
        plan["unseen"] = 0 if len(fd.visible_boxes(world)) else plan["unseen"] + 1
        if plan["unseen"] > fd.LONG_UNSEEN:
            fd.bring_a_box(world)
            plan["unseen"] = 0
    return hand


GOTO = Lesson("Goto", "Goto", "forage", _goto_teacher,
              _tiny(TinyConfig(agents=1, boxes=0, size=40.0), "Goto", {"X": "Deposit"}),
              _goto_hand, watch=600)
WANDER = Lesson("Wander", "Wander", "forage", _wander_teacher,
                _tiny(TinyConfig(agents=1, boxes=0, size=60.0), "Wander"), watch=4000,
                max_ticks=120_000)
RETURN_WITH_BOX = Lesson(
    "ReturnWithBox", "ReturnWithBox", "forage", _return_with_box_teacher,
    _tiny(TinyConfig(agents=1, boxes=4, size=20.0, speed=0.1, turn=0.1, keep_out=fd.KEEP_OUT),
          "ReturnWithBox"),
    lambda s, r: _box_hand(s, r, haul=True), tolerate=_rwb_tolerates, watch=1500)
FORAGE = Lesson(
    "Forage", "Forage", "forage", _forage_teacher,
    _tiny(TinyConfig(agents=1, boxes=3, size=40.0, keep_out=fd.KEEP_OUT), "Forage"),
    lambda s, r: _box_hand(s, r, haul=False), wanted_now=_forage_wanted, watch=2500)


# ---- the forage controllers, in the pymunk world ---------------------------------------------


def _l1_teacher(state: str, f: Features) -> str:
    return fc.control_forage_l1_teacher(state, f["SomeoneIsAttachedToABox"] > 0.5,
                                        f["SomeoneIsFinished"] > 0.5, f["ShareAtHeldBox"])


def _ln_teacher(state: str, f: Features) -> str:
    return fc.control_forage_ln_teacher(state, f["SomeoneNeedsHelp"] > 0.5,
                                        f["SomeoneIsFinished"] > 0.5, f["ShareAtHeldBox"])


def _controller(hfa: str, layout: str, world: Callable[[int], Any]):
    def build(library: m.Library, seed: int, options: dict) -> TrainingSession:
        return ControllerTrainingSession(library, hfa, layout, world(seed), seed=seed,
                                         **options)
    return build


CONTROL_FORAGE_L1 = Lesson("ControlForageL1", "ForageL1.ControlForage", "forage", _l1_teacher,
                           _controller("ForageL1.ControlForage", "TrainL1", fc.l1_world),
                           watch=3000, max_ticks=80_000)
CONTROL_FORAGE_LN = Lesson("ControlForageLN", "ForageLN.ControlForage", "forage", _ln_teacher,
                           _controller("ForageLN.ControlForage", "TrainLN", fc.ln_world),
                           watch=3000, max_ticks=80_000)


# ---- the patrol robots, in small rooms ---------------------------------------------------------


def _robot(hfa: str, robots: int, arguments: dict | None = None,
           boss: BossConfig | None = None):
    def build(library: m.Library, seed: int, options: dict) -> TrainingSession:
        world = pd.room(robots, seed=seed, boss=boss, name=f"train-{hfa.lower()}")
        return TrainingSession(library, hfa, world, arguments=arguments, seed=seed, **options)
    return build


class _Scenes:
    """A hand that plays scenes one after another: ``start()`` sets one up and returns the
    per-tick callable of the scene, which returns True when the scene is over."""

    def __init__(self, start: Callable[[], Callable[[], bool]]):
        self.start = start
        self.scene: Callable[[], bool] | None = None

    def __call__(self) -> None:
        if self.scene is None or self.scene():
            self.scene = self.start()


def _servo_hand(session: TrainingSession, rng: np.random.Generator) -> Hand:
    """Servo's scenes (:func:`~hitab_dsl.demonstrators.patrol.demonstrate_servo`): the robot
    put down with the target hidden behind it (it searches), then the target held up 1.5-3 m
    away, on the left and on the right by turns, and walked sideways, drifting across the image
    and sometimes out of it; in half the scenes it is whisked away while the robot turns. A scene ends once the robot is close or
    after 150 ticks."""
    world = session.world
    count = [0]

    def start() -> Callable[[], bool]:
        count[0] += 1
        pd._put_robot(world, rng)
        behind = pd._ahead(world, 0, 1.5, math.pi)
        world.place_intruder(behind if pd._inside(world, behind, 0.3) else (0.4, 0.4))
        side = 1.0 if count[0] % 2 else -1.0  # held up on the left, then on the right, ...
        distance, bearing = rng.uniform(1.5, 3.0), side * rng.uniform(0.05, 0.5)
        walk = rng.choice([-1.0, 1.0]) * rng.uniform(0.004, 0.012)
        snatch = count[0] % 4 in (2, 3)
        scene: dict[str, Any] = {"tick": 0, "held": None, "snatched": False}

        def hold_up() -> None:
            # Where the robot looks now: it has turned while it searched.
            place = pd._ahead(world, 0, distance, bearing)
            if not pd._inside(world, place):
                place = np.array([1.0, 1.0]) if world.position[0][0] > 3 else np.array([5.0, 5.0])
            scene["held"] = place
            scene["sideways"] = np.array([-math.sin(world.heading[0]),
                                          math.cos(world.heading[0])])

        def tick() -> bool:
            scene["tick"] += 1
            t = scene["tick"]
            if t > 165:
                return True
            if scene["held"] is None:
                if t < 15 and not world.blob("Intruder")[1][0] > 0:
                    return False  # hidden: the robot searches
                hold_up()
            if snatch and not scene["snatched"] and t > 20 and session.state.startswith("Turn"):
                gone = pd._ahead(world, 0, 1.5, math.pi)
                scene["held"] = gone if pd._inside(world, gone, 0.3) else np.array([0.4, 0.4])
                scene["snatched"] = True
                world.place_intruder(scene["held"])
                return False
            if not scene["snatched"]:
                nxt = scene["held"] + walk * scene["sideways"]
                if pd._inside(world, nxt):
                    scene["held"] = nxt
                world.place_intruder(scene["held"])
            return bool(world.blob("Intruder")[1][0] > 0.4)
        return tick
    return _Scenes(start)


def _scatter_hand(session: TrainingSession, rng: np.random.Generator) -> Hand:
    """Scatter's scenes (:func:`~hitab_dsl.demonstrators.patrol.demonstrate_scatter`): robot 0
    put down 0.6-1.5 m from a teammate the demonstrator holds still, in view on either side;
    every third scene with its back near the west wall. A scene ends when Scatter is done or
    after 200 ticks."""
    world = session.world
    count = [0]

    def start() -> Callable[[], bool]:
        scene = count[0]
        count[0] += 1
        heading = rng.uniform(-math.pi, math.pi)
        if scene % 3 == 2:
            heading = rng.uniform(-0.3, 0.3)
            me = np.array([0.5 + rng.uniform(0.05, 0.25), rng.uniform(1.5, 4.5)])
        else:
            me = rng.uniform(2.0, 4.0, 2)
        distance = rng.uniform(0.6, 0.85) if scene % 2 else rng.uniform(0.9, 1.5)
        bearing = (1 if scene // 2 % 2 else -1) * rng.uniform(0.03, 0.3)
        angle = heading + bearing
        mate = np.clip(me + distance * np.array([math.cos(angle), math.sin(angle)]), 0.4,
                       world.config.width - 0.4)
        world.place_robots([0, 1], [me, mate], [heading, angle])
        ticks = [0]

        def tick() -> bool:
            ticks[0] += 1
            world.place_robots([1], [mate])
            record = session.last_record
            done = record is not None and ticks[0] > 1 and \
                record.agents[0].levels[0].state == "Clear"
            return done or ticks[0] > 200
        return tick
    return _Scenes(start)


def _runaway_hand(session: TrainingSession, rng: np.random.Generator) -> Hand:
    """RunAway's scenes (:func:`~hitab_dsl.demonstrators.patrol.demonstrate_runaway`): the boss
    stands by the east door; the robot is put down 1.2-3.5 m west of him, turned away from him
    to one side or the other, some scenes near the west wall, and after a while the
    demonstrator turns it by hand a little at a time, so the boss slides out of view on one
    side (each side in turn). 160 ticks a scene."""
    world = session.world
    count = [0]

    def start() -> Callable[[], bool]:
        scene = count[0]
        count[0] += 1
        if world.boss_position[0] > 4.3 + 1e-9:  # he is still walking in
            return lambda: world.boss_position[0] <= 4.3 + 1e-9
        me = np.array([rng.uniform(0.8, 1.3) if scene % 3 == 1 else rng.uniform(1.5, 3.0),
                       rng.uniform(2.0, 4.0)])
        toward = math.atan2(*(world.boss_position - me)[::-1])
        side = 1.0 if scene % 4 < 2 else -1.0  # the boss off to the right, then to the left
        world.place_robots([0], [me], [toward + side * rng.uniform(0.0, 2.0)])
        ticks = [0]
        nudge = [(1.0 if scene % 2 else -1.0) * 0.12]
        nudge_from = [70 + int(rng.integers(0, 30))]
        facing = scene % 2 == 0

        def tick() -> bool:
            ticks[0] += 1
            state = session.state
            if facing and state.startswith("Face") and ticks[0] < nudge_from[0]:
                nudge[0] = -0.2 if state == "FaceLeft" else 0.2
                nudge_from[0] = ticks[0]
            if nudge_from[0] <= ticks[0] < nudge_from[0] + 6:
                world.place_robots([0], [world.position[0]], [world.heading[0] + nudge[0]])
            return ticks[0] >= 160
        return tick
    return _Scenes(start)


def _attack_hand(session: TrainingSession, rng: np.random.Generator) -> Hand:
    """Attack's scenes: the robot put down in the room, the target held 1.2-3 m in front of it
    until it is captured."""
    world = session.world

    def hand() -> None:
        if not world.intruder_present:
            _hold_in_front(world, rng)
    return hand


def _hold_in_front(world, rng: np.random.Generator) -> None:
    """Put the robot down in the room away from the home base pillar and hold the target
    1.2-3 m in front of it, in plain view."""
    for _ in range(200):
        me = rng.uniform(1.0, 5.0, 2)
        if np.linalg.norm(me - world.home) < world.config.home_radius + 0.8:
            continue
        world.place_robots([0], [me], [rng.uniform(-math.pi, math.pi)])
        for _ in range(20):
            place = pd._ahead(world, 0, rng.uniform(1.2, 3.0), rng.uniform(-0.6, 0.6))
            if pd._inside(world, place) and pd._clear_line(world, 0, place):
                world.place_intruder(place)
                return
    raise RuntimeError("no place to hold the target in front of the robot")


def _disperse_hand(session: TrainingSession, rng: np.random.Generator) -> Hand:
    """Disperse roams with two teammates in the walled room; every 300 ticks the demonstrator
    walks a teammate up in front of the robot (0.5-1 m ahead), the way another robot would
    come near."""
    world = session.world
    count = [0]

    def hand() -> None:
        count[0] += 1
        if count[0] % 300 == 150:
            there = pd._ahead(world, 0, rng.uniform(0.5, 1.0), rng.uniform(-0.3, 0.3))
            if pd._inside(world, there, 0.35):
                world.place_robots([1], [there])
    return hand


def _patrol_hand(session: TrainingSession, rng: np.random.Generator) -> Hand:
    """Patrol: the robot roams; 150-300 ticks after it is back to roaming the demonstrator
    walks in with the target and holds it in front of it."""
    world = session.world
    plan = {"due": int(rng.integers(150, 300)), "last": session.state}

    def hand() -> None:
        if session.state == "Roam" and plan["last"] != "Roam":
            plan["due"] = session.tick + int(rng.integers(150, 300))
        plan["last"] = session.state
        if session.state == "Roam" and not world.intruder_present and session.tick >= plan["due"]:
            for _ in range(20):
                place = pd._ahead(world, 0, rng.uniform(1.2, 3.0), rng.uniform(-0.6, 0.6))
                if pd._inside(world, place) and pd._clear_line(world, 0, place):
                    world.place_intruder(place)
                    return
    return hand


SERVO = Lesson("Servo", "Servo", "patrol", pd.servo_teacher,
               _robot("Servo", 1, {"C": "Intruder"}), _servo_hand, watch=1000)
SCATTER = Lesson("Scatter", "Scatter", "patrol", pd.scatter_teacher,
                 _robot("Scatter", 2, {"C": "Teammate"}), _scatter_hand, watch=800)
RUNAWAY = Lesson("RunAway", "RunAway", "patrol", pd.runaway_teacher,
                 _robot("RunAway", 1, {"C": "Boss"}, BossConfig(enter=(0, 0), stay=1_000_000)),
                 _runaway_hand, watch=1000)
ATTACK = Lesson("Attack", "Attack", "patrol", pd.attack_teacher,
                _robot("Attack", 1, {"C": "Intruder"}), _attack_hand, watch=800)
DISPERSE = Lesson("Disperse", "Disperse", "patrol", pd.disperse_teacher,
                  _robot("Disperse", 3), _disperse_hand, watch=1500)
PATROL = Lesson("Patrol", "Patrol", "patrol", pd.patrol_teacher, _robot("Patrol", 1),
                _patrol_hand, watch=2000)


# ---- the patrol controller, over the four robots ---------------------------------------------


def _collective_patrol_teacher(state: str, f: Features) -> str:
    return pc.collective_patrol_teacher(state, f["AnyoneSeesIntruder"] > 0.5,
                                        f["AnyoneDone"] > 0.5, f["AllDone"] > 0.5)


def _defer_teacher(state: str, f: Features) -> str:
    return pc.collective_patrol_and_defer_teacher(state, f["BossSeenRecently"] > 0.5)


def _boss_again(session: TrainingSession, rng: np.random.Generator) -> Hand:
    """The boss comes back: 150-400 ticks after he has left, the demonstrator calls him in
    again."""
    world = session.world

    def hand() -> None:
        if world.boss_gone:
            world.call_boss(int(rng.integers(150, 400)))
    return hand


COLLECTIVE_PATROL = Lesson(
    "CollectivePatrol", "PatrolController.CollectivePatrol", "patrol",
    _collective_patrol_teacher,
    _controller("PatrolController.CollectivePatrol", pc.LAYOUT,
                lambda seed: pc.intruder_world(seed, 60)), watch=1500, max_ticks=40_000)
COLLECTIVE_PATROL_AND_DEFER = Lesson(
    "CollectivePatrolAndDefer", "PatrolController.CollectivePatrolAndDefer", "patrol",
    _defer_teacher,
    _controller("PatrolController.CollectivePatrolAndDefer", pc.LAYOUT, pc.boss_world),
    _boss_again, watch=1500, max_ticks=40_000)


#: Every HFA the shipped demonstrators teach -> its lesson, in the order they are trained.
LESSONS: dict[str, Lesson] = {lesson.name: lesson for lesson in (
    GOTO, WANDER, RETURN_WITH_BOX, FORAGE, CONTROL_FORAGE_L1, CONTROL_FORAGE_LN,
    SERVO, SCATTER, RUNAWAY, ATTACK, DISPERSE, PATROL, COLLECTIVE_PATROL,
    COLLECTIVE_PATROL_AND_DEFER)}


__all__ = ["LESSONS", "Lesson", "Situations", "Taught", "agreement", "situations", "teach",
           "uniform"]
