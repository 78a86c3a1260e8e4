"""The demonstrator panel without its widgets: every button and key of the panel is a method
here, so the panel can be driven — by a person, a script or a test — without a browser.

A :class:`LiveDemonstration` wraps a training session
(:class:`~hitab_dsl.runtime.session.TrainingSession`, or a
:class:`~hitab_dsl.runtime.controller_session.ControllerTrainingSession` for a controller) and
adds what a live panel needs on top of it:

- **ticks, not wall time.** :meth:`advance` runs exactly one tick of the session. A state
  chosen with :meth:`choose` (a button or a key) waits for the next tick and is handed to
  ``session.step`` then; choosing again before that tick replaces the choice. However fast or
  slow the browser draws, the examples depend only on which choices reach which ticks, and a
  choice made at tick *t* is recorded exactly as ``session.step(state)`` at tick *t* records
  it: a panel's trace is byte for byte the trace of a Python session given the same choices at
  the same ticks (tested).
- **modes.** :meth:`testing` learns and lets the trees run; a state chosen in testing mode is a
  correction (recorded as ``correction`` examples, back to training mode, as the session
  does); :meth:`correct` takes over without choosing (back to training mode, the agent keeps
  its state until a state is chosen).
- **unlearning.** :meth:`unlearn_last` removes the examples of the last tick that recorded any
  (a switch and, under the paper rule, its default); :meth:`unlearn_ticks` a range of ticks.
- **what the examples teach, live.** :meth:`report` is what ``hitab traces check`` reports
  (per-state counts by kind, contradictions and near-contradictions, thin states, low
  leave-one-out accuracy, and what to demonstrate next; ``session.report()``), recomputed when
  the examples change.
- **a log** of every action with the tick it took effect on, and a status :attr:`message`.
- **saving** into a folder (:func:`hitab_dsl.notebook.saving.save_training`).

Nothing here draws, and nothing here imports a widget library.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from hitab_dsl.diagnostics import HitabError, did_you_mean
from hitab_dsl.learning.examples import Example
from hitab_dsl.learning.traces import Report
from hitab_dsl.notebook.saving import Saved, SaveRefused, save_training
from hitab_dsl.runtime.controller_session import ControllerTrainingSession
from hitab_dsl.runtime.session import Mode, TrainingSession

#: Speeds the panel offers: ticks run per drawn frame.
SPEEDS = (1, 2, 5, 10, 20, 50)


@dataclass(frozen=True)
class Logged:
    """One entry of the panel's log: what happened, on which tick, from where."""

    tick: int  # the tick it took effect on (a choice: the tick whose step recorded it)
    what: str  # "switch", "correction", "testing", "training", "correct", "unlearn",
    # "save", "error", "play", "pause", "step"
    detail: str
    source: str = ""  # "button", "key", "script", "" (the panel itself)

    def __str__(self) -> str:
        via = f" ({self.source})" if self.source else ""
        return f"tick {self.tick}: {self.what} {self.detail}{via}".rstrip()


def agent_label(instance: Any) -> str:
    """What an agent shows in the world: the state of the HFA it runs at its top, written
    ``Hfa.State`` (a directed basic behavior reads as its name)."""
    if instance is None:
        return "?"
    name = instance.code.hfa.name
    if name.startswith("direct:"):
        return name.removeprefix("direct:").split("(")[0]
    return f"{name}.{instance.state}"


class LiveDemonstration:
    """The panel's state and callbacks over ``session`` (see the module docstring).

    ``min_examples`` is the thin-state threshold of the live report (``hitab traces check
    --min-examples``); ``loo_limit`` caps the leave-one-out check per state so the report stays
    quick as examples pile up (a state with more examples reports counts without it)."""

    def __init__(self, session: TrainingSession, *, min_examples: int = 3,
                 loo_limit: int = 40) -> None:
        self.session = session
        self.min_examples = min_examples
        self.loo_limit = loo_limit
        self.paused = True
        self.speed = 1
        self.pending: tuple[str, str] | None = None  # (state, source), for the next tick
        self.log: list[Logged] = []
        self.message = "paused: press play (space) or step (.)"
        self.last_saved: Saved | None = None
        self.on_tick: list[Callable[[Any], None]] = []  # called after every tick, with its record
        self._report: tuple[tuple[int, ...], Report] | None = None

    # ---- what the panel shows ------------------------------------------------------------

    @property
    def hfa(self):
        return self.session.hfa

    @property
    def states(self) -> list[str]:
        return list(self.session.hfa.states)

    @property
    def mode(self) -> Mode:
        return self.session.mode

    @property
    def state(self) -> str:
        return self.session.state

    @property
    def tick(self) -> int:
        return self.session.tick

    @property
    def is_controller(self) -> bool:
        return isinstance(self.session, ControllerTrainingSession)

    def labels(self) -> list[str]:
        """Each world agent's label (:func:`agent_label`; for an agent HFA, its state)."""
        session = self.session
        if self.is_controller:
            return [agent_label(i) for i in session.interpreter.agents.agents]
        return [instance.state for instance in session.interpreter.agents]

    def marked(self) -> list[int]:
        """The agents the demonstrator is training: the agent, or every agent below the
        demonstrated controller."""
        session = self.session
        if not self.is_controller:
            return [session.agent]
        levels = session.interpreter.levels
        depth = next(d for d, units in enumerate(levels) if units[0].level == session.level)
        members = list(levels[depth][session.agent].subordinates)
        for below in levels[depth + 1:]:
            members = [a for unit in members for a in below[unit].subordinates]
        return members

    def report(self) -> Report:
        """What the examples teach (``hitab traces check``), recomputed when they change."""
        key = tuple(e.id for e in self.session.examples)
        if self._report is None or self._report[0] != key:
            report = self.session.report(min_examples=self.min_examples,
                                         loo_limit=self.loo_limit)
            self._report = (key, report)
        return self._report[1]

    def note(self, what: str, detail: str, source: str = "", tick: int | None = None) -> None:
        """Add an entry to the log (tick: now, unless given) and show it as the message."""
        entry = Logged(self.tick if tick is None else tick, what, detail, source)
        self.log.append(entry)
        self.message = str(entry)

    # ---- the world -----------------------------------------------------------------------

    def advance(self) -> Any:
        """Run one tick; a pending choice is handed to the session on it. Returns the step
        record."""
        pending, self.pending = self.pending, None
        correction = pending is not None and self.session.mode is Mode.TESTING
        before = len(self.session.examples)
        record = self.session.step(pending[0] if pending else None)
        if pending is not None:
            state, source = pending
            made = len(self.session.examples) - before
            what = "correction" if correction else "switch"
            detail = f"{state} ({made} example{'s' if made != 1 else ''})" if made else \
                f"{state} (already in it: nothing recorded)"
            self.note(what, detail, source, tick=record.tick)
        for listener in list(self.on_tick):
            listener(record)
        return record

    def play(self, source: str = "button") -> None:
        self.paused = False
        self.message = f"running from tick {self.tick} at {self.speed} tick(s) per frame"

    def pause(self, source: str = "button") -> None:
        self.paused = True
        self.message = f"paused at tick {self.tick}"

    def toggle_play(self, source: str = "button") -> None:
        (self.play if self.paused else self.pause)(source)

    def step(self, source: str = "button") -> Any:
        """One tick now, running or paused (the Step button)."""
        return self.advance()

    def set_speed(self, ticks_per_frame: int) -> None:
        if not isinstance(ticks_per_frame, int) or ticks_per_frame < 1:
            raise ValueError(f"The 'ticks_per_frame' parameter of set_speed must be an int >= 1. "
                             f"Got {ticks_per_frame!r} instead.")
        self.speed = ticks_per_frame

    # ---- the demonstrator's choices ------------------------------------------------------

    def choose(self, state: str, source: str = "button") -> None:
        """``state`` for the next tick (a state button or its key)."""
        if state not in self.session.hfa.states:
            hint = did_you_mean(state, self.session.hfa.states)
            raise ValueError(f"`{state}` is not a state of `{self.session.hfa.qualified}`"
                             + (f"; {hint}" if hint else ""))
        replaced = self.pending[0] if self.pending else None
        self.pending = (state, source)
        self.message = (f"{state} at tick {self.tick}" + (f" (instead of {replaced})"
                                                         if replaced else ""))

    def testing(self, source: str = "button") -> bool:
        """Learn and let the trees run. False (and a message) when nothing can be learned."""
        try:
            self.session.testing()
        except HitabError as error:
            self.note("error", f"cannot test yet: {error}", source)
            return False
        self.note("testing", f"learned {len(self.session.trees_)} state(s) from "
                  f"{len(self.session.examples)} examples", source)
        return True

    def training(self, source: str = "button") -> None:
        self.session.training()
        self.note("training", "you choose the behavior", source)

    def toggle_mode(self, source: str = "button") -> bool:
        if self.session.mode is Mode.TESTING:
            self.training(source)
            return True
        return self.testing(source)

    def correct(self, source: str = "button") -> None:
        """Take over from the learned behavior: back to training mode, keeping the state."""
        if self.session.mode is Mode.TESTING:
            self.session.training()
            self.note("correct", f"back to training mode in {self.state}", source)
        else:
            self.message = "already in training mode: choose a state to correct"

    # ---- unlearning ----------------------------------------------------------------------

    def unlearn_last(self, source: str = "button") -> list[Example]:
        """Remove the examples of the last tick that recorded any (a switch and its default)."""
        if not self.session.examples:
            self.message = "no examples to unlearn"
            return []
        last = max(e.tick for e in self.session.examples)
        return self.unlearn_ticks(last, last + 1, source)

    def unlearn_ticks(self, start: int, stop: int, source: str = "button") -> list[Example]:
        """Remove the examples recorded on ticks ``start`` to ``stop`` (excluded)."""
        try:
            removed = self.session.unlearn(ticks=(int(start), int(stop)))
        except (ValueError, HitabError) as error:
            self.note("error", str(error), source)
            return []
        span = f"tick {start}" if stop == start + 1 else f"ticks {start}-{stop - 1}"
        self.note("unlearn", f"{len(removed)} example(s) of {span}", source)
        return removed

    # ---- saving --------------------------------------------------------------------------

    def save(self, folder: str | Path, *, name: str | None = None, overwrite: bool = False,
             source: str = "button") -> Saved | None:
        """Save into ``folder`` (:func:`~hitab_dsl.notebook.saving.save_training`); None, with
        the reason in the log and the message, when it was refused."""
        if not str(folder).strip():
            self.note("error", "name a folder to save into", source)
            return None
        try:
            saved = save_training(self.session, folder, name=name, overwrite=overwrite)
        except (SaveRefused, HitabError, OSError) as error:
            self.note("error", f"not saved: {error}", source)
            return None
        self.last_saved = saved
        self.note("save", str(saved), source)
        return saved


__all__ = ["LiveDemonstration", "Logged", "SPEEDS", "agent_label"]
