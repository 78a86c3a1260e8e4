"""A scripted demonstrator that works the panel's buttons and keys, for headless runs.

:class:`PanelTeacher` is :func:`hitab_dsl.demonstrators.drive.drive` — watch the features,
switch when the situation calls for it, slip once and take it back, then let the learned
behavior run and correct it when it is about to go wrong — written as "what to press before the
next tick": it clicks the panel's state buttons (every other switch by its key instead), the
Testing button and the unlearn controls, exactly as a person at the panel would. Given the same
teacher functions, a panel driven by it records byte for byte the trace that ``drive`` records
on a plain training session (tested), which is what makes a live panel's examples trustworthy.

Use it with :meth:`Demonstrator.drive <hitab_dsl.notebook.panel.Demonstrator.drive>` (one tick
after another, in the cell) or register it with ``Demonstrator.before_tick`` and press play
(the asyncio loop calls it before every tick).

:func:`goto_lesson`, :func:`forage_lesson` and :func:`control_forage_l1_lesson` build the
teacher functions for Goto(X), Forage and the Level 1 ControlForage from the forage library's
scripted demonstrators (:mod:`hitab_dsl.demonstrators`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from hitab_dsl.demonstrators.forage import goto_teacher
from hitab_dsl.runtime.session import TrainingSession


@dataclass
class Lesson:
    """What the teacher wants, as functions of the session it teaches (as
    :func:`~hitab_dsl.demonstrators.drive.drive` takes them)."""

    wanted: Callable[[str], str]  # state -> the state the teacher wants next
    training_done: Callable[[], bool]
    testing_done: Callable[[], bool]
    slip_now: Callable[[], bool] = lambda: False
    slip: tuple[str, str] | None = None  # (wrong, back): the slip made and taken back
    # The demonstrator's hand, before every tick: what it does to the world to show a
    # situation (a box taken away, say); None: nothing.
    hand: Callable[[], None] | None = None

    @classmethod
    def of(cls, keywords: dict, hand: Callable[[], None] | None = None) -> "Lesson":
        """A lesson from :func:`~hitab_dsl.demonstrators.drive.drive`'s keywords."""
        return cls(keywords["wanted"], keywords["training_done"], keywords["testing_done"],
                   keywords.get("slip_now", lambda: False), keywords.get("slip"), hand)


def goto_lesson(session: TrainingSession, *, switches: int = 16, tested_ticks: int = 300,
                slip_at: int = 5) -> Lesson:
    """Goto(X): turn toward the target past 0.3 rad off the nose, stop within 0.05; the
    first left turn due once ``slip_at - 1`` switches were made is first made the wrong way
    round (right) and taken back;
    training ends after ``switches`` switches, testing after ``tested_ticks`` ticks."""
    count = {"switches": 0, "start": None}

    def wanted(state: str) -> str:
        choice = goto_teacher(state, session.observe()["bearing"])
        if choice != state:
            count["switches"] += 1
        return choice

    def slip_now() -> bool:  # a left turn is due: the slip turns right instead
        return (session.state == "Ahead" and count["switches"] >= slip_at - 1
                and goto_teacher("Ahead", session.observe()["bearing"]) == "TurnLeft")

    def training_done() -> bool:
        return count["switches"] >= switches

    def testing_done() -> bool:
        if count["start"] is None:
            count["start"] = session.tick
        return session.tick - count["start"] >= tested_ticks

    wrong = ("TurnRight", "Ahead")
    return Lesson(wanted, training_done, testing_done, slip_now, wrong)


def forage_lesson(session: TrainingSession, *, shown: int = 2, tested: int = 2,
                  lost: int = 1, seed: int = 0) -> Lesson:
    """Forage in the tiny world (:func:`hitab_dsl.demonstrators.forage.forage_teacher`):
    wander until a box is in sight, fetch it until ReturnWithBox is done or failed or the box
    is gone; the first switch is made too early (fetching with nothing in sight) and taken
    back; ``lost`` times the demonstrator's hand moves the box out of sight during the
    approach. Training until ``shown`` boxes are delivered, testing for ``tested`` more."""
    import numpy as np

    from hitab_dsl.demonstrators.forage import forage_teacher, lose_the_box

    world = session.world
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    state = {"losses": 0, "start": None}

    def wanted(current: str) -> str:
        f = session.observe()
        failed = "failed" in session.interpreter.agents[session.agent].child_flags
        return forage_teacher(current, f["ICanSeeABox"] > 0.5, f["Done"] > 0.5, failed)

    def slip_now() -> bool:
        return session.tick >= 5 and session.state == "Search" == wanted("Search")

    def hand() -> None:
        approaching = session.interpreter.stack(session.agent)[:2] == ("Fetch", "Approach")
        if state["losses"] < lost and approaching and lose_the_box(world, "Approach", rng,
                                                                    session.agent):
            state["losses"] += 1

    def testing_done() -> bool:
        if state["start"] is None:
            state["start"] = world.collected
        return world.collected - state["start"] >= tested

    return Lesson(wanted, lambda: world.collected >= shown, testing_done, slip_now,
                  ("Fetch", "Search"), hand)


def control_forage_l1_lesson(session: Any, *, hauls: int = 2, tested_hauls: int = 1) -> Lesson:
    """ForageL1.ControlForage one level up, as the package's scripted demonstrator teaches it
    (:func:`hitab_dsl.demonstrators.forage_controllers.control_forage_l1_lesson`)."""
    from hitab_dsl.demonstrators import forage_controllers

    return Lesson.of(forage_controllers.control_forage_l1_lesson(session, hauls, tested_hauls))


class PanelTeacher:
    """Drives a :class:`~hitab_dsl.notebook.panel.Demonstrator` with ``lesson`` (see the
    module docstring): call it before each tick; it returns False once the lesson is over
    (and pauses the panel). ``keys`` makes every other switch a key press instead of a click."""

    def __init__(self, lesson: Lesson, *, max_ticks: int = 20_000, keys: bool = True) -> None:
        self.lesson = lesson
        self.max_ticks = max_ticks
        self.keys = keys
        self.phase = "training"
        self.mistakes = self.switches = self.corrections = 0
        self._slip_tick = 0
        self._relearn = False

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def _choose(self, panel: Any, state: str) -> None:
        if self.keys and (self.switches + self.corrections) % 2:
            panel.press_key(panel.key_of(state))
        else:
            panel.click(state)

    def __call__(self, panel: Any) -> bool:
        lesson, core = self.lesson, panel.core
        session = core.session
        if self.phase != "done" and lesson.hand is not None:
            lesson.hand()
        if self.phase == "slip":  # the tick after the slip: noticed; take it back
            panel.unlearn_range(self._slip_tick, self._slip_tick + 1)
            panel.click(lesson.slip[1])
            self.phase = "slipped"
            return True
        if self.phase == "slipped":
            panel.unlearn_range(self._slip_tick + 1, self._slip_tick + 2)
            self.phase = "training"
        if self.phase == "training":
            if lesson.training_done() or session.tick >= self.max_ticks:
                panel.click_testing()
                self.phase = "testing"
            elif not self.mistakes and lesson.slip is not None and lesson.slip_now():
                self.mistakes += 1
                self._slip_tick = session.tick
                panel.click(lesson.slip[0])
                self.phase = "slip"
                return True
            else:
                choice = lesson.wanted(session.state)
                if choice != session.state:
                    self.switches += 1
                    self._choose(panel, choice)
                return True
        if self.phase == "testing":
            if self._relearn:
                panel.click_testing()
                self._relearn = False
            if lesson.testing_done() or session.tick >= self.max_ticks:
                self.phase = "done"
                panel.core.pause("script")
                return False
            choice = lesson.wanted(session.state)
            if session.upcoming() != choice:
                self.corrections += 1
                self._choose(panel, choice)
                self._relearn = True
            return True
        return False


__all__ = ["Lesson", "PanelTeacher", "control_forage_l1_lesson", "forage_lesson",
           "goto_lesson"]
