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
captures at Size > 0.6, ...), since the trained HFAs keep that file's ``any`` blocks.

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

from hitab_dsl.demonstrators.forage import take_back
from hitab_dsl.model import model as m
from hitab_dsl.runtime.session import TrainingSession
from hitab_dsl.worlds.config import DEFAULT_OBSTACLES, BossConfig, IntruderConfig, PatrolConfig
from hitab_dsl.worlds.patrol import PatrolWorld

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
    """Disperse: cruise; veer from the nearer front obstacle until both front sonars read 1 m;
    reverse when boxed in; scatter from a teammate that looms; cruise again once it is done."""
    left, right, rear = f["FrontLeft"], f["FrontRight"], f["Rear"]
    if state == "Cruise":
        if left < 0.5 and right < 0.5:
            return "Reverse"
        if left < 0.7:
            return "VeerRight"
        if right < 0.7:
            return "VeerLeft"
        return "AvoidMate" if f["mate"] > MATE_NEAR else "Cruise"
    if state in ("VeerRight", "VeerLeft"):
        return "Cruise" if left >= 1 and right >= 1 else state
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
        session, demo = self.session, self.demo
        session.training()
        for _ in range(ticks):
            if stop():
                return
            f = session.observe()
            state = session.state
            wanted = self.teacher(state, f)
            if wanted == state:
                session.step()
                continue
            demo.switches += 1
            wrong = (self.slip(state, wanted, f)
                     if self.slip and not demo.mistakes and demo.switches >= self.slip_at
                     else None)
            if wrong is not None:
                take_back(session, wrong, state)
                demo.mistakes += 1
                demo.switches -= 1  # the slip's switches were unlearned
                continue
            session.step(wanted)

    def watch(self, ticks: int, stop: Callable[[], bool] = lambda: False,
              tolerate: Callable[[str, str, str, Features], bool] | None = None) -> None:
        """Testing mode for up to ``ticks`` ticks. The demonstrator sees the learned tree's
        next choice coming (for the features the next tick will see) and, when it is not what
        it wants (nor tolerable), corrects it before it happens, then lets it learn again.
        States without a tree, and flag states, run as the HFA says."""
        session, demo = self.session, self.demo
        keys = [c.key for c in session.hfa.columns]
        flag_states = {s for s, d in session.hfa.states.items() if d.is_flag_state}
        session.testing()
        for _ in range(ticks):
            if stop():
                return
            state = session.state
            if state in flag_states or state not in session.trees_:
                session.step()
                continue
            f = session.observe()
            wanted = self.teacher(state, f)
            x = np.array([[f[k] for k in keys]], dtype=np.float32)
            proba = session.trees_[state].predict_proba(x)[0]
            chosen = session.estimator.classes_of(state)[int(np.argmax(proba))]
            if chosen == wanted or (tolerate and tolerate(state, wanted, chosen, f)):
                session.step()
                continue
            demo.corrections += 1
            session.step(wanted)  # a correction: recorded, back to training mode
            session.testing()


def _session(library: m.Library, hfa: str, world: PatrolWorld, *, seed: int,
             arguments: Mapping[str, str] | None = None,
             substitute: Mapping[str, str] | None = None) -> Demonstration:
    """A session on robot 0; ``substitute`` (``{"Servo": "ServoTrained"}``) runs trained
    sub-behaviors in place of the hand-coded ones."""
    substitute = dict(substitute or {})
    session = TrainingSession(library, hfa, world, arguments=arguments, seed=seed,
                              substitute=substitute)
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


def demonstrate_servo(library: m.Library, *, seed: int = 0, scenes: int = 7,
                      watched: int = 3,
        substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach Servo(Intruder). Each scene: the robot is put down with the green target hidden
    behind it (it searches), then the demonstrator holds the target up 1.5-3 m away, somewhere
    in view, and walks sideways with it, so it drifts across the image and sometimes out of
    it; the scene ends when the robot is close (Size > 0.4) or after 150 ticks. The slip:
    turning right for a target on the left."""
    world = room(1, seed=seed, name="train-servo")
    demo = _session(library, "Servo", world, seed=seed, arguments={"C": "Intruder"},
                    substitute=substitute)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])

    def slip(state: str, wanted: str, f: Features) -> str | None:
        return "TurnRight" if wanted == "TurnLeft" else None

    panel = _Panel(demo, servo_teacher, slip)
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

        run = panel.train if scene < scenes else panel.watch
        run(15, hidden)
        run(150, close)
    return demo


# ---- Scatter(C) ----------------------------------------------------------------------------


def demonstrate_scatter(library: m.Library, *, seed: int = 0, scenes: int = 14,
                        watched: int = 4,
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

        if scene < scenes:
            panel.train(200, held)
        else:
            panel.watch(200, held)
    return demo


# ---- RunAway(C) ----------------------------------------------------------------------------


def demonstrate_runaway(library: m.Library, *, seed: int = 0, scenes: int = 6,
                        watched: int = 3,
        substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach RunAway(Boss). The boss walks in at once and stands by the east door (the world
    has no way to put him elsewhere, so the demonstrator moves the robot instead). Each scene
    puts the robot down 1.2-3.5 m west of the boss, facing anywhere; halfway through, the
    demonstrator turns the robot by hand a little at a time, so the boss slides out of view on
    one side. Some scenes start near the west wall, so backing away meets it. The slip:
    backing away from a boss that is off to the left, instead of turning to him."""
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

        if scene < scenes:
            panel.train(160, hand)
        else:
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


def demonstrate_disperse(library: m.Library, *, seed: int = 0, ticks: int = 800,
                         watched: int = 1200,
        substitute: Mapping[str, str] | None = None) -> Demonstration:
    """Teach Disperse in the furnished room with two other robots (they run Disperse as it
    stands). The robot cruises; the demonstrator veers it from walls and boxes, reverses it
    when boxed in and sets it to Scatter(Teammate) when a teammate looms. Then testing mode
    for ``watched`` ticks, with corrections. The slip: veering toward the obstacle."""
    world = room(3, seed=seed, name="train-disperse")
    demo = _session(library, "Disperse", world, seed=seed, substitute=substitute)

    def slip(state: str, wanted: str, f: Features) -> str | None:
        return "VeerLeft" if wanted == "VeerRight" else None

    panel = _Panel(demo, disperse_teacher, slip)
    panel.train(ticks)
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
    # Not AttackTrained: its learned capture threshold (Size > 0.6025) sits just above the
    # world's capture size (0.6), so now and then the world takes the intruder and Attack never
    # says done (library/README.md, patrol training).
    ("Patrol", "patrol", demonstrate_patrol, 17, {"Disperse": "DisperseTrained"}),
)
