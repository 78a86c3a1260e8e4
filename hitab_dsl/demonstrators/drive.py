"""The demonstrator's loop shared by the scripted controller demonstrators.

A person at the panel watches the features, switches when the situation calls for it, slips
once and takes it back, then lets the learned behavior run and corrects it whenever it is
about to do what the person does not want. :func:`drive` is that loop; the demonstrators supply what the
teacher wants (a function of the live features), when to slip, and when each phase is over.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from hitab_dsl.demonstrators.forage import take_back
from hitab_dsl.model import model as m
from hitab_dsl.runtime.session import TrainingSession

@dataclass(frozen=True)
class Demonstrated:
    session: TrainingSession  # its world holds what the demonstration achieved
    switches: int  # switch examples given in training mode (taken-back slips not counted)
    mistakes: int  # slips made, noticed and unlearned
    corrections: int  # corrections given in testing mode


def drive(session: TrainingSession, wanted: Callable[[str], str], *,
          slip_now: Callable[[], bool], slip: tuple[str, str],
          training_done: Callable[[], bool], testing_done: Callable[[], bool],
          max_ticks: int) -> Demonstrated:
    """Training mode until ``training_done()`` (one slip, ``slip = (wrong, back)``, the first
    time ``slip_now()``), then testing mode, correcting, until ``testing_done()``; neither
    phase runs past ``max_ticks``. ``wanted(state)`` is the state the teacher wants next, from
    ``state``, given what the session observes now."""
    switches = mistakes = corrections = 0
    while not training_done() and session.tick < max_ticks:
        if not mistakes and slip_now():
            take_back(session, *slip)
            mistakes += 1
            continue
        choice = wanted(session.state)
        if choice != session.state:
            switches += 1
            session.step(choice)
        else:
            session.step()
    session.testing()
    # The teacher watches what the learned behavior is about to do (the panel shows it) and,
    # when it is not what the teacher wants, gives the right state instead: a correction,
    # recorded from the state the mistake would have been made in.
    while not testing_done() and session.tick < max_ticks:
        choice = wanted(session.state)
        if session.upcoming() != choice:
            session.step(choice)  # a correction: recorded, then back to training mode
            session.testing()  # relearn the states it touched and let the trees run again
            corrections += 1
        else:
            session.step()
    return Demonstrated(session, switches, mistakes, corrections)


def trained_stand_ins(library: m.Library, names: tuple[str, ...]) -> dict[str, str]:
    """``{name: name + "Trained"}`` for each of ``names`` (qualified or plain) whose trained
    version the library has: what runs below a level being demonstrated, trained bottom-up."""
    out = {}
    for name in names:
        try:
            library.hfa(f"{name}Trained")
        except KeyError:
            continue
        out[name] = f"{name}Trained"
    return out
