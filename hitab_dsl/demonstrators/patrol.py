"""Scripted demonstrators for the patrol robot's HFAs (paper section 4), in the patrol world.

Each drives a :class:`~hitab_dsl.runtime.session.TrainingSession` on robot 0 of a small
:class:`~hitab_dsl.worlds.patrol.PatrolWorld` the way a person with a robot, a green target and
a remote would: it sets up a situation (puts the robot down, holds the intruder somewhere,
turns the robot by hand), watches the features the next tick will see
(``session.observe()``), picks a behavior at switch points, makes one slip that it notices a
tick later and takes back (:func:`~hitab_dsl.demonstrators.forage.take_back`), then switches
to testing mode and corrects what the learned HFA gets wrong.

The teacher's intention is a plain function of the state and the features
(``servo_teacher``, ``scatter_teacher``, ...), so tests can measure how well a learned HFA
agrees with it on feature vectors the demonstration never showed. The thresholds are the
hand-coded ones of ``library/patrol/robot.hfa`` (X(C) within 0.2 is "centred", Attack
captures at Size > 0.6, ...). A trained state runs its learned tree alone (saving moves an
``any`` block's rules into the untrained states), so every state is shown every choice.

Training goes bottom-up, as in the paper: Servo, Scatter and RunAway use only basic behaviors
and the trivial HFAs; Disperse runs Scatter, Attack runs Servo, Patrol runs Disperse and Attack.
Each demonstrator takes ``substitute`` (``{"Servo": "ServoTrained"}``), so the demonstration
of a higher HFA runs the trained sub-behaviors (tools/make_trained_patrol.py passes them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from hitab_dsl.demonstrators.forage import SHIPPED_RECORDING, take_back
from hitab_dsl.model import model as m
from hitab_dsl.runtime.session import TrainingSession
from hitab_dsl.worlds.config import DEFAULT_OBSTACLES, BossConfig, IntruderConfig, PatrolConfig
from hitab_dsl.worlds.patrol import SONAR_GROUPS, PatrolWorld

Features = Mapping[str, float]
Teacher = Callable[[str, Features], str]

# The demonstrator's thresholds: those of library/patrol/robot.hfa.
CENTRED = 0.2  # |X(C)| <= 0.2: C is straight ahead
CAPTURE = 0.6  # Attack: C fills more than 60% of the image
MATE_NEAR = 0.15  # Disperse: a teammate blob this big is too close
MATE_GONE = 0.05  # Scatter: done once the teammate blob is this small
MATE_CLOSE = 0.4  # Scatter: back straight off from a teammate blob this big ...
MATE_BACKED = 0.25  # ... until it is this small
REAR_CLEAR = 0.5  # Scatter: room behind to back off
REAR_BLOCKED = 0.4  # RunAway and Disperse's Reverse: something is right behind
VEER_OTHER = 0.6  # Disperse: a veer ends with the other front side at least this clear


REAR = tuple(SONAR_GROUPS).index("Rear")  # the rear sonar's column in PatrolWorld.sonar()

# ---- the teachers: what the demonstrator wants, from the state and the features -------------


def servo_teacher(state: str, f: Features) -> str:
    """Servo(C): turn toward C, drive at it when centred; when C vanishes, turn toward the side
    it was last seen on (which side the state remembers)."""
    x, size = f["blobX"], f["blobSize"]
    if size > 0:
        if x < -CENTRED:
            return "TurnLeft"
        if x > CENTRED:
            return "TurnRight"
        return "AheadLeft" if x <= 0 else "AheadRight"
    if state in ("TurnLeft", "AheadLeft"):
        return "LostLeft"
    if state in ("TurnRight", "AheadRight"):
        return "LostRight"
    return state


def scatter_teacher(state: str, f: Features) -> str:
    """Scatter(C): back straight off a C that looms (if there is room behind), else turn away
    from its side and keep turning that way; done once C is small or gone. Unlike the
    hand-coded rules, the demonstrator goes from backing off straight to turning away, without
    another look (Assess): a switch into Assess would record "stay in Assess" (a default
    example) for exactly the features it must leave Assess on."""
    x, size, rear = f["blobX"], f["blobSize"], f["Rear"]
    if size < MATE_GONE:
        return "Clear"
    away = "AwayFromLeft" if x <= 0 else "AwayFromRight"
    if state == "Assess":
        return "BackOff" if size > MATE_CLOSE and rear > REAR_CLEAR else away
    if state == "BackOff":
        return away if rear <= REAR_CLEAR or size <= MATE_BACKED else "BackOff"
    return state


def disperse_teacher(state: str, f: Features) -> str:
    """Disperse: cruise; veer from the nearer front obstacle until the side it was on reads
    1 m and the other side at least 0.6 m (a 1.35 m gap between a box and a wall gives no
    heading with both at 1 m); reverse when boxed in; scatter from a teammate that looms;
    cruise again once it is done."""
    left, right, rear = f["FrontLeft"], f["FrontRight"], f["Rear"]
    if state == "Cruise":
        if left < 0.5 and right < 0.5:
            return "Reverse"
        if left < 0.7:
            return "VeerRight"
        if right < 0.7:
            return "VeerLeft"
        return "AvoidMate" if f["mate"] > MATE_NEAR else "Cruise"
    if state == "VeerRight":
        return "Cruise" if left >= 1 and right >= VEER_OTHER else state
    if state == "VeerLeft":
        return "Cruise" if right >= 1 and left >= VEER_OTHER else state
    if state == "Reverse":
        return "VeerRight" if rear < REAR_BLOCKED or (left >= 0.8 and right >= 0.8) else state
    if state == "AvoidMate":
        return "Cruise" if f["Done"] > 0.5 else state
    raise ValueError(f"Disperse has no state `{state}`")


def attack_teacher(state: str, f: Features) -> str:
    """Attack(C): servo to C until it fills more than 60% of the image, then done."""
    if state == "Approach":
        return "Captured" if f["blobSize"] > CAPTURE else "Approach"
    return state


def runaway_teacher(state: str, f: Features) -> str:
    """RunAway(C): turn to C, back away from it slowly, stop on an obstacle behind; search
    toward the side C was last seen on when it is out of view."""
    x, size, rear = f["blobX"], f["blobSize"], f["Rear"]
    if size > 0:
        if x < -CENTRED:
            return "FaceLeft"
        if x > CENTRED:
            return "FaceRight"
        if rear < REAR_BLOCKED:
            return "Blocked"
        return "BackAwayLeft" if x <= 0 else "BackAwayRight"
    if state in ("FaceLeft", "BackAwayLeft", "Blocked"):
        return "LostLeft"
    if state in ("FaceRight", "BackAwayRight"):
        return "LostRight"
    return state


def patrol_teacher(state: str, f: Features) -> str:
    """Patrol: disperse until the intruder is in view, attack it until done, go home until
    done, disperse again."""
    if state == "Roam":
        return "Pursue" if f["intruder"] > 0 else "Roam"
    if state == "Pursue":
        return "GoHome" if f["Done"] > 0.5 else "Pursue"
    if state == "GoHome":
        return "Roam" if f["Done"] > 0.5 else "GoHome"
    raise ValueError(f"Patrol has no state `{state}`")


#: HFA -> its teacher, for tests and tools.
TEACHERS: dict[str, Teacher] = {
    "Servo": servo_teacher, "Scatter": scatter_teacher, "Disperse": disperse_teacher,
    "Attack": attack_teacher, "RunAway": runaway_teacher, "Patrol": patrol_teacher,
}


# ---- the panel: one demonstrator at one session ------------------------------------------


@dataclass
class Demonstration:
    session: TrainingSession
    switches: int = 0  # switch choices given in training mode (taken-back slips not counted)
    corrections: int = 0  # choices given in testing mode
    mistakes: int = 0  # slips made, noticed a tick later and unlearned
    substituted: dict[str, str] = field(default_factory=dict)  # sub-HFA -> trained one run


class _Panel:
    """The demonstrator's side of a session: the teacher, one planned slip, the counts."""

    def __init__(self, demo: Demonstration, teacher: Teacher,
                 slip: Callable[[str, str, Features], str | None] | None = None,
                 slip_at: int = 4):
        self.demo = demo
        self.session = demo.session
        self.teacher = teacher
        self.slip = slip  # (state, wanted, features) -> the wrong choice, or None
        self.slip_at = slip_at  # the slip comes at this switch or the first fitting one after

    def wanted(self) -> str:
        return self.teacher(self.session.state, self.session.observe())

    def train(self, ticks: int, stop: Callable[[], bool] = lambda: False) -> None:
        """Training mode for up to ``ticks`` ticks: choose what the teacher wants."""
        session = self.session
        session.training()
        for _ in range(ticks):
            if stop():
                return
            wanted = self.wanted()
            if wanted == session.state:
                session.step()
            else:
                self.switch(wanted)

    def switch(self, wanted: str) -> bool:
        """Training mode, one tick: switch to ``wanted``; False if this was the planned slip
        instead (the wrong switch, seen and taken back: two ticks, nothing left recorded)."""
        session, demo = self.session, self.demo
        state, f = session.state, session.observe()
        demo.switches += 1
        wrong = (self.slip(state, wanted, f)
                 if self.slip and not demo.mistakes and demo.switches >= self.slip_at else None)
        if wrong is not None:
            take_back(session, wrong, state)
            demo.mistakes += 1
            demo.switches -= 1  # the slip's switches were unlearned
            return False
        session.step(wanted)
        return True

    def checklist(self, marks: "list[Mark]", states: "list[str]", *, testing: bool = False) -> None:
        """Training mode: from each of ``states``, every mark on the list where the teacher
        wants another state is shown once (the demonstrator sets the mark up by hand and
        switches). What to *keep* doing at a mark is recorded too: as the default of switching
        into a state there. The order is the demonstrator's plan: a mark still to show from
        the current state if any (one leading on to a state with marks still to show first),
        else the first step of the shortest way to a state that has some.

        ``testing``: the same round in testing mode, every mark from every state (staying
        ones too): the learned HFA chooses, and where ``session.upcoming()`` is not what the
        teacher wants, the demonstrator corrects it."""
        session, hfa = self.session, self.session.hfa
        flags = {s for s, d in hfa.states.items() if d.is_flag_state}
        start = next(s for s, d in hfa.states.items() if d.start)

        def lands(state: str, mark: Mark) -> str:
            wanted = self.teacher(state, mark.features)
            return start if wanted in flags else wanted

        def settles(state: str, mark: Mark) -> bool:
            # Not shown: a switch into a state that would leave it again at once (Reverse to
            # VeerRight with the left side already clear): its default, "keep doing it here",
            # would contradict what that state is taught at the same mark.
            wanted = self.teacher(state, mark.features)
            return wanted in flags or self.teacher(wanted, mark.features) == wanted

        todo = [(s, i) for s in states for i, mark in enumerate(marks)
                if (testing or self.teacher(s, mark.features) != s) and settles(s, mark)
                and (mark.states is None or s in mark.states)]
        if testing:
            session.testing()
        else:
            session.training()
        for _ in range(10 * len(marks) * len(states)):
            if not todo:
                return
            state = session.state
            left = {s for s, _ in todo}
            mine = [i for s, i in todo if s == state]
            if mine:
                i = max(mine, key=lambda i: (lands(state, marks[i]) in left, -mine.index(i)))
            else:
                parent: dict[str, tuple[str, int] | None] = {state: None}
                queue, found = [state], None
                while queue and found is None:
                    s = queue.pop(0)
                    for j, mark in enumerate(marks):
                        if mark.states is not None and s not in mark.states:
                            continue
                        to = lands(s, mark)
                        if to not in parent:
                            parent[to] = (s, j)
                            queue.append(to)
                            if to in left:
                                found = to
                                break
                if found is None:
                    return
                while parent[found][0] != state:
                    found = parent[found][0]
                i = parent[found][1]
            marks[i].put()
            wanted = self.wanted()
            if testing:
                if session.upcoming() == wanted:
                    session.step()
                else:
                    self.demo.corrections += 1
                    session.step(wanted)
                    session.testing()
            elif wanted != state and not self.switch(wanted):  # the slip, taken back: again
                marks[i].put()
                wanted = self.wanted()
                if wanted != state:
                    self.switch(wanted)
            elif wanted == state:
                session.step()  # set up a little off the mark: nothing to show this time
            if (state, i) in todo:
                todo.remove((state, i))

    def quiz(self, marks: "list[Mark]", states: "list[str]", rounds: int = 4) -> None:
        """The checklist in testing mode, round after round, until a round passes without a
        correction (or after ``rounds``)."""
        for _ in range(rounds):
            before = self.demo.corrections
            self.checklist(marks, states, testing=True)
            if self.demo.corrections == before:
                return

    def watch(self, ticks: int, stop: Callable[[], bool] = lambda: False,
              tolerate: Callable[[str, str, str, Features], bool] | None = None) -> None:
        """Testing mode for up to ``ticks`` ticks. The demonstrator sees the learned HFA's
        next choice coming (``session.upcoming()``, for the features the next tick will see)
        and, when it is not what it wants (nor tolerable), corrects it before it happens
        (``session.step(wanted)``, recorded from the state it would have been made in), then
        lets it learn again."""
        session, demo = self.session, self.demo
        flag_states = {s for s, d in session.hfa.states.items() if d.is_flag_state}
        session.testing()
        for _ in range(ticks):
            if stop():
                return
            state = session.state
            if state in flag_states:
                session.step()
                continue
            wanted = self.wanted()
            chosen = session.upcoming()
            if chosen == wanted or (tolerate and tolerate(state, wanted, chosen,
                                                          session.observe())):
                session.step()
                continue
            demo.corrections += 1
            session.step(wanted)  # a correction: recorded, back to training mode
            session.testing()


@dataclass(frozen=True)
class Mark:
    """A situation on the demonstrator's checklist: ``put()`` sets it up by hand around the
    robot as it stands; ``features`` are the values it means to show (for the plan);
    ``states``: shown from these states only (None: from every state)."""
    name: str
    features: dict[str, float]
    put: Callable[[], None]
    states: tuple[str, ...] | None = None


def _session(library: m.Library, hfa: str, world: PatrolWorld, *, seed: int,
             arguments: Mapping[str, str] | None = None,
             substitute: Mapping[str, str] | None = None) -> Demonstration:
    """A session on robot 0; ``substitute`` (``{"Servo": "ServoTrained"}``) runs trained
    sub-behaviors in place of the hand-coded ones."""
    substitute = dict(substitute or {})
    session = TrainingSession(library, hfa, world, arguments=arguments, seed=seed,
                              substitute=substitute, recording=SHIPPED_RECORDING)
    return Demonstration(session, substituted=substitute)


# ---- scenes: small rooms and the demonstrator's hands ------------------------------------


def room(robots: int = 1, *, seed: int = 0, obstacles: bool = False,
         boss: BossConfig | None = None, name: str = "train") -> PatrolWorld:
    """A 6 x 6 m room (the default furniture if ``obstacles``), no intruder until one is
    placed; robots at seeded free places."""
    return PatrolWorld(PatrolConfig(name=name, robots=robots, seed=seed,
                                    obstacles=DEFAULT_OBSTACLES if obstacles else (),
                                    intruder=IntruderConfig(count=0), boss=boss))


def _ahead(world: PatrolWorld, robot: int, distance: float, bearing: float) -> np.ndarray:
    """The point ``distance`` m from the robot's camera at ``bearing`` (radians, left > 0)."""
    angle = world.heading[robot] + bearing
    return world.cameras()[robot] + distance * np.array([math.cos(angle), math.sin(angle)])


def _inside(world: PatrolWorld, point: np.ndarray, margin: float = 0.4) -> bool:
    c = world.config
    return bool(margin <= point[0] <= c.width - margin and margin <= point[1] <= c.height - margin
                and all(o.gap_to(tuple(point), margin) >= 0 for o in c.obstacles)
                and np.linalg.norm(point - world.home) >= c.home_radius + margin + 0.25)


def _put_robot(world: PatrolWorld, rng: np.random.Generator, robot: int = 0,
               lo: float = 1.5, hi: float = 4.5) -> None:
    """Put the robot down somewhere in the middle of the room, facing anywhere."""
    world.place_robots([robot], [rng.uniform(lo, hi, 2)], [rng.uniform(-math.pi, math.pi)])


# ---- Servo(C) ------------------------------------------------------------------------------


def _hold_at(world: PatrolWorld, rng: np.random.Generator, x: float,
             distance: tuple[float, float] = (1.0, 3.8)) -> None:
    """The demonstrator holds the green target where the robot's image shows it at ``x``
    (a little off, by hand), 1-3.8 m away; if there is no room there, the robot is put down
    elsewhere first (facing the same way)."""
    for _ in range(50):
        aim = x + rng.uniform(-0.015, 0.015)
        place = _ahead(world, 0, rng.uniform(*distance), -aim * world.fov / 2)
        if _inside(world, place) and _clear_line(world, 0, place):
            world.place_intruder(place)
            return
        world.place_robots([0], [rng.uniform(1.0, 5.0, 2)], [world.heading[0]])
    raise RuntimeError("no place to hold the target")


def _hide(world: PatrolWorld) -> None:
    """The target goes behind the robot (or into a corner it does not face)."""
    for bearing in (math.pi, 0.75 * math.pi, -0.75 * math.pi):
        place = _ahead(world, 0, 1.2, bearing)
        if _inside(world, place, 0.3):
            world.place_intruder(place)
            return
    world.place_robots([0], [(3.0, 1.5)], [math.pi / 2])
    world.place_intruder((3.0, 0.5))


#: Where the checklists hold a blob: either side of each edge of the centre band (X = +-0.2)
#: and, within it, either side of the middle (the tree splits half way between them).
SIDES = (-0.23, -0.15, 0.15, 0.23)


def demonstrate_servo(library: m.Library, *, seed: int = 0, scenes: int = 4,
                      watched: int = 3,
        substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach Servo(Intruder). First a checklist (training mode): with the robot doing each of
    its six behaviors, the demonstrator holds the green target just left and just right of
    each edge of the centre band, or hides it, and switches (``SIDES``; 4 places and hidden
    from each of 6 states). Then scenes in testing mode, correcting: the robot is put down
    with the target hidden behind it (it searches), then the target is held up 1.5-3 m away
    and walked sideways, so it drifts across the image and sometimes out of it, or snatched
    away while the robot turns; a scene ends when the robot is close (Size > 0.4) or after
    150 ticks. The slip: turning right for a target on the left."""
    world = room(1, seed=seed, name="train-servo")
    demo = _session(library, "Servo", world, seed=seed, arguments={"C": "Intruder"},
                    substitute=substitute)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])

    def slip(state: str, wanted: str, f: Features) -> str | None:
        return "TurnRight" if wanted == "TurnLeft" else None

    panel = _Panel(demo, servo_teacher, slip)
    distance = [(1.2, 3.0)]
    marks = [Mark(f"X {x:+.2f}", {"blobX": x, "blobSize": 0.1},
                  lambda x=x: _hold_at(world, rng, x, distance[0])) for x in SIDES]
    marks.append(Mark("hidden", {"blobX": 0.0, "blobSize": 0.0}, lambda: _hide(world)))
    _put_robot(world, rng)
    states = list(demo.session.hfa.states)
    panel.checklist(marks, states)
    distance[0] = (1.0, 3.8)  # the same round in testing mode, nearer and farther
    panel.quiz(marks, states)
    for scene in range(scenes + watched):
        _put_robot(world, rng)
        # First the target is hidden behind the robot, so it starts searching ...
        behind = _ahead(world, 0, 1.5, math.pi)
        world.place_intruder(behind if _inside(world, behind, 0.3) else (0.4, 0.4))
        hide = [15]

        def hidden() -> bool:
            hide[0] -= 1
            return hide[0] < 0 or bool(world.blob("Intruder")[1][0] > 0)

        # ... then it is held up in view, 1.5-3 m away, and walked sideways.
        place = _ahead(world, 0, rng.uniform(1.5, 3.0), rng.uniform(-0.5, 0.5))
        if not _inside(world, place):
            place = np.array([1.0, 1.0]) if world.position[0][0] > 3 else np.array([5.0, 5.0])
        walk = rng.choice([-1.0, 1.0]) * rng.uniform(0.004, 0.012)  # m per tick, sideways
        held = [place]

        def hide_again(h: list) -> bool:
            h.append(None)
            return len(h) > 18  # searched for 15 ticks: the scene is over

        snatch = scene % 2 == 0  # this time the target is whisked away while the robot turns

        def close() -> bool:
            if held[0] is place:
                world.place_intruder(place)
                sideways = np.array([-math.sin(world.heading[0]), math.cos(world.heading[0])])
                held.append(sideways)
            if snatch and demo.session.state.startswith("Turn") and len(held) == 2:
                gone = _ahead(world, 0, 1.5, math.pi)
                held[0] = gone if _inside(world, gone, 0.3) else np.array([0.4, 0.4])
                held.append(None)  # snatched once; held still from now on
                world.place_intruder(held[0])
                return False
            if len(held) > 2:
                return bool(world.blob("Intruder")[1][0] > 0.4) or \
                    demo.session.state.startswith("Lost") and hide_again(held)
            nxt = held[0] + walk * held[1]
            if _inside(world, nxt):
                held[0] = nxt
                world.place_intruder(nxt)
            return bool(world.blob("Intruder")[1][0] > 0.4)

        panel.watch(15, hidden)
        panel.watch(150, close)
    return demo


# ---- Scatter(C) ----------------------------------------------------------------------------


def demonstrate_scatter(library: m.Library, *, seed: int = 0, scenes: int = 4,
                        watched: int = 2,
        substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach Scatter(Teammate) with two robots: robot 1 is a parked teammate (the
    demonstrator holds it where it is). Each scene puts robot 0 down 0.65-1.5 m from it, the
    teammate in view on either side; some scenes put robot 0 with its back close to a wall,
    so it cannot back off. A scene ends when Scatter is done (Clear) or after 200 ticks.
    The slip: backing off from a teammate that is not close."""
    world = room(2, seed=seed, name="train-scatter")
    demo = _session(library, "Scatter", world, seed=seed, arguments={"C": "Teammate"},
                    substitute=substitute)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])

    def slip(state: str, wanted: str, f: Features) -> str | None:
        return "BackOff" if state == "Assess" and wanted.startswith("AwayFrom") else None

    panel = _Panel(demo, scatter_teacher, slip, slip_at=3)
    edge = world.fov / 2
    behind = {"wall": (0.38, 0.45), "room": (0.55, 0.7), "far": (1.0, 3.0)}

    def park(x: float, size: float, rear: str) -> None:
        """Robot 0 with ``rear`` room behind (its back to the west wall, facing east, or in
        the middle of the room), the teammate parked where robot 0's image shows it at ``x``
        with about ``size`` (both a little off, by hand)."""
        lo, hi = behind[rear]
        heading = rng.uniform(-0.4, 0.4)
        me = np.array([world.config.robot_radius + rng.uniform(lo, hi), rng.uniform(1.5, 4.5)])
        if rear == "far":
            me[0] = rng.uniform(1.5, 2.5)
        for _ in range(3):
            world.place_robots([0], [me], [heading])
            me[0] += rng.uniform(lo, hi) - float(world.sonar()[0, REAR]) if rear != "far" else 0
        s = size * rng.uniform(0.93, 1.07)
        # a disc of radius r fills s of the image from d = r / sin(sqrt(s) fov / 2)
        d = world.config.robot_radius / math.sin(math.sqrt(s) * edge)
        mate = _ahead(world, 0, d, -(x + rng.uniform(-0.02, 0.02)) * edge)
        world.place_robots([0, 1], [me, mate], [heading, heading])

    marks = [Mark(f"X {x:+.2f}, size {s}, {r}", {"blobX": x, "blobSize": s,
                                                  "Rear": {"wall": 0.42, "room": 0.6}.get(r, 2.0)},
                  lambda x=x, s=s, r=r: park(x, s, r))
             for x, s, r in ((-0.12, 0.36, "far"), (0.12, 0.36, "far"),
                             (-0.1, 0.44, "room"), (0.1, 0.44, "room"),
                             (-0.1, 0.44, "wall"), (0.1, 0.44, "wall"),
                             (-0.1, 0.21, "far"), (0.1, 0.21, "far"),
                             (-0.1, 0.065, "far"), (0.1, 0.04, "far"))]
    states = [s for s, d in demo.session.hfa.states.items() if not d.is_flag_state]
    panel.checklist(marks, states)
    behind.update(room=(0.55, 2.5))  # the same round in testing mode
    panel.quiz(marks, states)
    for scene in range(scenes + watched):
        heading = rng.uniform(-math.pi, math.pi)
        back_to_wall = scene % 3 == 2
        # Robot 0 faces the teammate's side; near a wall it stands with its back to the west
        # wall, facing east.
        if back_to_wall:
            heading = rng.uniform(-0.3, 0.3)
            me = np.array([0.25 + 0.25 + rng.uniform(0.05, 0.25), rng.uniform(1.5, 4.5)])
        else:
            me = rng.uniform(2.0, 4.0, 2)
        distance = rng.uniform(0.6, 0.85) if scene % 2 else rng.uniform(0.9, 1.5)
        bearing = (1 if scene // 2 % 2 else -1) * rng.uniform(0.03, 0.3)  # both sides shown
        angle = heading + bearing
        mate = me + distance * np.array([math.cos(angle), math.sin(angle)])
        mate = np.clip(mate, 0.4, world.config.width - 0.4)
        world.place_robots([0, 1], [me, mate], [heading, angle])
        start = demo.session.tick

        def held() -> bool:
            world.place_robots([1], [mate])
            record = demo.session.last_record
            return bool(record is not None and record.tick >= start
                        and record.agents[0].levels[0].state == "Clear")

        panel.watch(200, held)
    return demo


# ---- RunAway(C) ----------------------------------------------------------------------------


def _face_boss(world: PatrolWorld, rng: np.random.Generator, x: float,
               rear: tuple[float, float]) -> None:
    """Put the robot down with its back to the north or south wall, ``rear`` m of room behind
    it (as its rear sonar reads), turned so that the boss shows at ``x`` in its image (a
    little off, by hand)."""
    boss, edge = world.boss_position, world.fov / 2
    want, aim = rng.uniform(*rear), x + rng.uniform(-0.015, 0.015)
    south = rng.random() < 0.5
    me = np.array([boss[0] + rng.uniform(-1.6, 0.6), 0.0])  # 2.2-3 m from him
    gap = want + world.config.robot_radius
    for _ in range(4):  # walk it to the right distance and turn it to the right bearing
        me[1] = gap if south else world.config.height - gap
        for _ in range(3):
            camera = me + 0.15 * np.array([math.cos(world.heading[0]), math.sin(world.heading[0])])
            toward = math.atan2(*(boss - camera)[::-1])
            world.place_robots([0], [me], [toward + aim * edge])
        gap += want - float(world.sonar()[0, REAR])


def demonstrate_runaway(library: m.Library, *, seed: int = 0, scenes: int = 2,
                        watched: int = 2,
        substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach RunAway(Boss). The boss walks in at once and stands by the east door (the world
    has no way to put him elsewhere, so the demonstrator moves the robot instead). First a
    checklist (training mode): with the robot in each of its seven states, the demonstrator
    puts it down facing the boss with its back to a wall, the boss just outside the centre
    band on either side or inside it, with 0.3 m behind (Blocked when centred) or 0.55 m
    (back away), or turns it away from the boss, and switches (6 places and away from each
    state); then the same round in testing mode with other distances, correcting. Then
    scenes in testing mode: the robot put down 1.2-3.5 m west of the boss, facing anywhere;
    halfway through, the demonstrator turns the robot by hand a little at a time, so the boss
    slides out of view on one side; some scenes start near the west wall, so backing away
    meets it. The slip: backing away from a boss that is off to the left, instead of turning
    to him."""
    boss = BossConfig(enter=(0, 0), stay=1_000_000)
    world = room(1, seed=seed, boss=boss, name="train-runaway")
    demo = _session(library, "RunAway", world, seed=seed, arguments={"C": "Boss"},
                    substitute=substitute)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    while world.boss_position[0] > 4.3 + 1e-9:  # let him walk in
        demo.session.step()

    def slip(state: str, wanted: str, f: Features) -> str | None:
        return "BackAwayLeft" if wanted == "FaceLeft" else None

    panel = _Panel(demo, runaway_teacher, slip)
    # How much room behind: little (Blocked if centred), just enough, or any.
    behind = {"close": (0.27, 0.33), "room": (0.48, 0.6), "side": (0.48, 0.6)}

    def turn_away() -> None:
        world.place_robots([0], [world.position[0]], [world.heading[0] + math.pi])

    marks = [Mark(f"X {x:+.2f}, rear {r}", {"blobX": x, "blobSize": 0.05,
                                             "Rear": 0.3 if r == "close" else 0.55},
                  lambda x=x, r=r: _face_boss(world, rng, x, behind[r]))
             for x, r in ((-0.23, "side"), (-0.1, "close"), (0.1, "close"), (0.23, "side"),
                          (-0.15, "room"), (0.15, "room"))]
    marks.append(Mark("away", {"blobX": 0.0, "blobSize": 0.0, "Rear": 1.0}, turn_away))
    states = list(demo.session.hfa.states)
    panel.checklist(marks, states)
    # The same round in testing mode, farther from the wall, and the boss off to a side
    # with any room behind.
    behind.update(room=(0.45, 2.5), side=(0.27, 2.5))
    panel.quiz(marks, states)
    for scene in range(scenes + watched):
        me = np.array([rng.uniform(0.8, 1.3) if scene % 3 == 1 else rng.uniform(1.5, 3.0),
                       rng.uniform(2.0, 4.0)])
        toward = math.atan2(*(world.boss_position - me)[::-1])
        world.place_robots([0], [me], [toward + rng.uniform(-2.0, 2.0)])
        ticks = [0]
        nudge = [rng.choice([-1.0, 1.0]) * 0.12]  # rad per tick, by hand
        nudge_from = [70 + int(rng.integers(0, 30))]
        facing = scene % 2 == 0  # this time the robot is turned while it turns to the boss

        def hand() -> bool:
            ticks[0] += 1
            state = demo.session.state
            if facing and state.startswith("Face") and ticks[0] < nudge_from[0]:
                # turned by hand the other way, so the boss leaves on the side he is on
                nudge[0] = -0.2 if state == "FaceLeft" else 0.2
                nudge_from[0] = ticks[0]
            if nudge_from[0] <= ticks[0] < nudge_from[0] + 6:
                world.place_robots([0], [world.position[0]], [world.heading[0] + nudge[0]])
            return False

        panel.watch(160, hand)
    return demo


# ---- Attack(C) ----------------------------------------------------------------------------


def _intruder_in_view(world: PatrolWorld, rng: np.random.Generator, robot: int = 0) -> None:
    """The demonstrator holds the target 1.2-3 m in front of the robot (or near the middle
    of the room if that is outside it)."""
    for _ in range(100):
        place = _ahead(world, robot, rng.uniform(1.2, 3.0), rng.uniform(-0.6, 0.6))
        if _inside(world, place) and _clear_line(world, robot, place):
            break
    else:  # nowhere in front: turn the robot round by hand and try again
        world.place_robots([robot], [world.position[robot]], [world.heading[robot] + math.pi])
        return _intruder_in_view(world, rng, robot)
    world.place_intruder(place)


def _clear_line(world: PatrolWorld, robot: int, place: np.ndarray) -> bool:
    """Nothing (the home base pillar included) stands between the robot and ``place``."""
    start, home = world.position[robot], world.home
    along = place - start
    t = float(np.clip(np.dot(home - start, along) / np.dot(along, along), 0.0, 1.0))
    return bool(np.linalg.norm(start + t * along - home) > world.config.home_radius + 0.35)


def demonstrate_attack(library: m.Library, *, seed: int = 0, shown: int = 3,
                       watched: int = 8, max_ticks: int = 6000,
        substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach Attack(Intruder): the robot servos (Servo, or ServoTrained) to a target the
    demonstrator holds in front of it; the demonstrator calls the capture when the target
    fills the image. Training mode never shows Approach being kept (nothing switches into
    it: it is the start state and Captured returns to it), so the first tree calls every
    look a capture; testing mode corrects that, until ``watched`` captures in a row come
    without a correction. The slip: calling a capture far too early."""
    world = room(1, seed=seed, name="train-attack")
    demo = _session(library, "Attack", world, seed=seed, arguments={"C": "Intruder"},
                    substitute=substitute)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    session = demo.session
    panel = _Panel(demo, attack_teacher)
    slipped = False
    while world.captured < shown and session.tick < max_ticks:
        if not world.intruder_present:
            _put_robot(world, rng)
            _intruder_in_view(world, rng)
        if (not slipped and world.captured == 1
                and 0.2 < session.observe()["blobSize"] < 0.4):
            take_back(session, "Captured", "Approach")  # pressed "capture" far too early
            demo.mistakes += 1
            slipped = True
            continue
        panel.train(1)
    clean_from = world.captured
    while world.captured - clean_from < watched and session.tick < max_ticks:
        if not world.intruder_present:
            _put_robot(world, rng)
            _intruder_in_view(world, rng)
        before = demo.corrections
        panel.watch(1)
        if demo.corrections > before:
            clean_from = world.captured
    return demo


# ---- Disperse ------------------------------------------------------------------------------


def demonstrate_disperse(library: m.Library, *, seed: int = 0, watched: int = 0,
        substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach Disperse with two other robots in a walled room. A checklist (training mode):
    the demonstrator carries the robot about until its front sonars read just either side of
    Cruise's 0.7 m and 0.5 m edges (one side, the other, both), of the veers' 1 m and 0.6 m
    edges, of Reverse's 0.8 m, with something right behind or not, and holds a teammate in
    front of it a little bigger or smaller than 0.15 of the image; it lets AvoidMate's
    Scatter finish by walking the teammate away. What to keep doing at a mark is recorded as
    the default of switching in (Cruise on leaving a veer, VeerRight on leaving Reverse, ...).
    Then the same round in testing mode until one passes without a correction, and
    ``watched`` ticks of testing mode in the room, correcting. The slip: veering toward the
    obstacle."""
    world = room(3, seed=seed, name="train-disperse")
    demo = _session(library, "Disperse", world, seed=seed, substitute=substitute)
    session = demo.session

    def slip(state: str, wanted: str, f: Features) -> str | None:
        return "VeerLeft" if wanted == "VeerRight" else None

    panel = _Panel(demo, disperse_teacher, slip)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    c = world.config
    parked = [(0.3, 0.3), (c.width - 0.3, 0.3)]

    def put(left: tuple[float, float], right: tuple[float, float],
            rear: tuple[float, float], mate: tuple[float, float]) -> None:
        """The demonstrator carries the robot about until its sonars read within ``left``,
        ``right`` and ``rear`` (a wall that near, at that angle; a teammate held right behind
        it for a short ``rear``) and a teammate in front looks ``mate`` big (0: none in view);
        the others are parked out of the way."""
        for _ in range(20000):
            me = rng.uniform(0.3, c.width - 0.3, 2)
            heading = rng.uniform(-math.pi, math.pi)
            world.place_robots([0, 1, 2], [me, *parked], [heading, 0.0, 0.0])
            if mate[1] > 0:
                s = rng.uniform(*mate)
                d = c.robot_radius / math.sin(math.sqrt(s) * world.fov / 2)
                there = _ahead(world, 0, d, rng.uniform(-0.35, 0.35))
                if not _inside(world, there, 0.3):
                    continue
                world.place_robots([1], [there])
            if rear[1] < 1:
                behind = me - (2 * c.robot_radius + rng.uniform(*rear)) * np.array(
                    [math.cos(heading), math.sin(heading)])
                if not _inside(world, behind, 0.3):
                    continue
                world.place_robots([2], [behind])
            fl, fr, back = world.sonar()[0]
            size = float(world.blob("Teammate")[1][0])
            if (left[0] <= fl <= left[1] and right[0] <= fr <= right[1]
                    and rear[0] <= back <= rear[1] and mate[0] <= size <= max(mate[1], 0.02)):
                return
        raise RuntimeError(f"no place found for {left}, {right}, {rear}, {mate}")

    def walk_away() -> None:
        """The teammate that made the robot scatter is walked out of view; AvoidMate's
        Scatter runs (training mode: nothing recorded) until it is done."""
        put(clear, clear, room_behind, none)
        mode = session.mode
        session.training()
        for _ in range(20):
            if session.state != "AvoidMate" or session.observe()["Done"] > 0.5:
                break
            session.step()
        if mode is not session.mode:
            session.testing()

    clear, near, room_behind, blocked = (1.2, 5.0), (0.72, 5.0), (0.6, 5.0), (0.28, 0.37)
    none = (0.0, 0.0)
    boxes = [((0.6, 0.68), clear, room_behind, none), (clear, (0.6, 0.68), room_behind, none),
             ((0.72, 0.79), clear, room_behind, none), (clear, (0.72, 0.79), room_behind, none),
             ((0.85, 0.97), clear, room_behind, none), (clear, (0.85, 0.97), room_behind, none),
             ((1.03, 1.3), (0.62, 0.68), room_behind, none),
             ((0.62, 0.68), (1.03, 1.3), room_behind, none),
             ((1.03, 1.3), (0.5, 0.58), room_behind, none),
             ((0.5, 0.58), (1.03, 1.3), room_behind, none),
             ((0.3, 0.48), (0.3, 0.48), room_behind, none),  # boxed in
             ((0.3, 0.48), (0.3, 0.48), blocked, none),  # ... and something right behind
             ((0.52, 0.6), (0.3, 0.48), room_behind, none),
             ((0.3, 0.48), (0.52, 0.6), room_behind, none),
             ((0.82, 0.95), (0.82, 0.95), room_behind, none),  # room ahead again
             (near, near, room_behind, (0.16, 0.22)),  # a teammate near ...
             (clear, clear, room_behind, (0.08, 0.13))]  # ... and not

    def middle(span: tuple[float, float]) -> float:
        return min(sum(span) / 2, 2.0)

    marks = [Mark(f"sonar {l} {r} {b}, mate {mt}",
                  {"FrontLeft": middle(l), "FrontRight": middle(r), "Rear": middle(b),
                   "mate": sum(mt) / 2, "Done": 0.0},
                  lambda l=l, r=r, b=b, mt=mt: put(l, r, b, mt)) for l, r, b, mt in boxes]
    marks.append(Mark("teammate walked away, Scatter done",
                      {"FrontLeft": 2.0, "FrontRight": 2.0, "Rear": 2.0, "mate": 0.0,
                       "Done": 1.0}, walk_away))
    states = ["Cruise", "VeerRight", "VeerLeft", "Reverse", "AvoidMate"]
    panel.checklist(marks, states)
    panel.quiz(marks, states)
    panel.watch(watched)
    return demo



# ---- Patrol --------------------------------------------------------------------------------


def demonstrate_patrol(library: m.Library, *, seed: int = 0, shown: int = 2, watched: int = 2,
                       roam: tuple[int, int] = (150, 300),
                       max_ticks: int = 8000,
        substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach Patrol with one robot in an empty room (walls only: Attack has no obstacle
    avoidance, and nothing stands between a robot and the home base). The robot roams
    (Disperse); after a while the demonstrator walks in with the green target and holds it in
    front of the robot; the robot attacks it, goes home, roams again. ``shown`` rounds in
    training mode, then testing mode until ``watched`` rounds in a row need no correction.
    A default example that the switch into GoHome records (GoHome, seeing Done: stay) is
    overruled by the first correction there. The slip: going home on seeing the intruder."""
    world = room(1, seed=seed, name="train-patrol")
    demo = _session(library, "Patrol", world, seed=seed, substitute=substitute)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    session = demo.session

    def slip(state: str, wanted: str, f: Features) -> str | None:
        return "GoHome" if state == "Roam" and wanted == "Pursue" else None

    panel = _Panel(demo, patrol_teacher, slip, slip_at=3)
    rounds = [0]
    appear = [session.tick + int(rng.integers(*roam))]
    last = [session.state]

    def round_trip() -> bool:
        """Bring the intruder in when due; count rounds (back to Roam from GoHome)."""
        if session.state == "Roam" and last[0] == "GoHome":
            rounds[0] += 1
            appear[0] = session.tick + int(rng.integers(*roam))
        last[0] = session.state
        if session.state == "Roam" and not world.intruder_present \
                and session.tick >= appear[0]:
            _intruder_in_view(world, rng)
        return False

    while rounds[0] < shown and session.tick < max_ticks:
        round_trip()
        panel.train(1)
    clean_from = rounds[0]
    while rounds[0] - clean_from < watched and session.tick < max_ticks:
        round_trip()
        before = demo.corrections
        panel.watch(1)
        if demo.corrections > before:
            clean_from = rounds[0]
    return demo


#: (HFA, file stem, demonstrator, seed, substitutes), bottom-up: what
#: tools/make_trained_patrol.py runs. Each HFA is demonstrated, and saved, running the trained
#: sub-behaviors made before it.
DEMONSTRATIONS = (
    ("Servo", "servo", demonstrate_servo, 3, {}),
    ("Scatter", "scatter", demonstrate_scatter, 5, {}),
    ("RunAway", "runaway", demonstrate_runaway, 7, {}),
    ("Attack", "attack", demonstrate_attack, 11, {"Servo": "ServoTrained"}),
    ("Disperse", "disperse", demonstrate_disperse, 13, {"Scatter": "ScatterTrained"}),
    ("Patrol", "patrol", demonstrate_patrol, 17,
     {"Disperse": "DisperseTrained", "Attack": "AttackTrained"}),
)
