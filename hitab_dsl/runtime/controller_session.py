"""Training a controller's HFA from demonstration, with its subordinates running beneath it.

The paper trains a swarm one level at a time (section 3): with the agents' behaviors already in
the library, the demonstrator takes one controller of a small hierarchy and picks, tick by tick,
which of its behaviors it performs — a behavior that directs every subordinate at once (H2).
Examples are recorded against the controller's own features, the statistics over its
subordinates (H1), exactly as an agent's are against its sensors; then the controller's
transitions are learned, one tree per state, and every controller of that kind can run them.

::

    session = ControllerTrainingSession(lib, "ForageL1.ControlForage", "TrainL1", world)
    session.step("Gather")           # training mode: the demonstrator picks the state
    session.observe()                # the controller's features, as the next tick sees them
    session.testing()                # learn; let the trees decide
    session.save(new_name="ControlForageTrained")  # beside the original, in its controller

Everything else is :class:`~hitab_dsl.runtime.session.TrainingSession`: modes, corrections,
``unlearn``, traces (the example's ``agent`` is the controller's index within its level) and
saving. The layout runs in a :class:`~hitab_dsl.runtime.hierarchy.HierarchyInterpreter`; the
demonstrated controller is unit ``controller`` of layout level ``level``, whose units all run
the HFA being trained (the layout's ``runs`` for that level is overridden). ``stand_ins`` lets
already trained behaviors run wherever their originals would start, below the demonstrated
controller too — trained agents under a Level 1 controller, trained Level 1 controllers under
the Level N one (:class:`~hitab_dsl.runtime.interpreter.Program`); it is not saved.
``substitute`` (of :class:`TrainingSession`) rebinds the trained HFA's own states, and is.

``others_run`` puts the demonstrated controller among other groups that already work: the other
controllers of its level run that HFA (e.g. the hand-coded ``ForageL1.ControlForage`` while the
same HFA is being trained) instead of the one being trained, each its own copy as the library
defines it, so what the session learns never reaches them
(:class:`~hitab_dsl.runtime.hierarchy.HierarchyInterpreter`'s ``unit_runs``). It needs a level
with more than one controller. The trace header does not record it (it records the HFA, the
library and the seed, not the layout), so say so in the trace's notes.
"""

from __future__ import annotations

from typing import Any, Mapping

from hitab_dsl.model import model as m
from hitab_dsl.runtime.hierarchy import (
    HierarchyInterpreter,
    HierarchyStep,
    checked_runs,
    controllers_per_level,
)
from hitab_dsl.runtime.interpreter import Program, RuntimeFault
from hitab_dsl.runtime.protocol import World
from hitab_dsl.runtime.session import TrainingSession


class ControllerTrainingSession(TrainingSession):
    """Train controller HFA ``hfa`` as unit ``controller`` of level ``level`` of ``layout``
    (see the module docstring). ``level`` may be left out when one level of the layout has
    the HFA's controller kind; otherwise the topmost such level is taken."""

    def __init__(self, library: m.Library, hfa: str, layout: str, world: World, *,
                 level: int | None = None, controller: int = 0,
                 stand_ins: Mapping[str, str] | None = None, others_run: str | None = None,
                 **options: Any):
        self.layout_name = layout
        self.level = level
        self.stand_ins = dict(stand_ins or {})
        self.others_run = others_run
        super().__init__(library, hfa, world, agent=controller, **options)

    def _make_program(self) -> Program:
        return Program(self.library, substitute=self.stand_ins)

    def _make_interpreter(self, leaves: str) -> HierarchyInterpreter:
        hfa, lib = self.hfa, self.library
        if hfa.scope is None:
            raise ValueError(f"`{hfa.qualified}` is an agent HFA; train it with TrainingSession")
        if hfa.params:
            raise ValueError(f"`{hfa.qualified}` takes parameters; a controller level runs an "
                             "HFA without, so train the HFA that directs it")
        if self.layout_name not in lib.layouts:
            from hitab_dsl.diagnostics import did_you_mean

            hint = did_you_mean(self.layout_name, lib.layouts)
            raise ValueError(f"no layout `{self.layout_name}`" + (f"; {hint}" if hint else ""))
        layout = lib.layouts[self.layout_name]
        levels = [lv.level for lv in layout.levels[:-1] if lv.kind == hfa.scope]
        if not levels:
            raise ValueError(f"layout `{layout.name}` has no level of controller `{hfa.scope}`")
        if self.level is None:
            self.level = max(levels)
        elif self.level not in levels:
            raise ValueError(f"level {self.level} of layout `{layout.name}` is not a "
                             f"`{hfa.scope}` level (those are {', '.join(map(str, levels))})")
        units = controllers_per_level(layout)[self.level]
        if not 0 <= self.agent < units:
            raise ValueError(f"The 'controller' parameter of ControllerTrainingSession must be "
                             f"a controller of level {self.level}, in [0, {units - 1}]. Got "
                             f"{self.agent!r} instead.")
        unit_runs = {}
        if self.others_run is not None:
            if units < 2:
                raise ValueError(f"The 'others_run' parameter of ControllerTrainingSession needs "
                                 f"other controllers, and level {self.level} of layout "
                                 f"`{layout.name}` has one; use a layout with several groups "
                                 "(e.g. TrainL1Crowd)")
            try:
                checked_runs(lib, layout, self.level, self.others_run)
            except RuntimeFault as fault:
                raise ValueError(f"The 'others_run' parameter of ControllerTrainingSession must "
                                 f"be an HFA that level {self.level} can run: {fault}") from None
            unit_runs = {(self.level, i): self.others_run for i in range(units)
                         if i != self.agent}
        return HierarchyInterpreter(self.program, layout.name, self.world, seed=self.seed,
                                    leaves=leaves, runs={self.level: hfa.qualified},
                                    unit_runs=unit_runs)

    @property
    def state(self) -> str:
        """The trained HFA's current state in the demonstrated controller."""
        instance = self.interpreter.unit(self.level, self.agent).instance
        assert instance is not None
        return instance.state

    def observe(self) -> dict[str, float]:
        return self.interpreter.observe(self.level, self.agent)

    def upcoming(self) -> str:
        return self.interpreter.upcoming(self.level, self.agent)

    def _tick(self, chosen: str | None) -> HierarchyStep:
        choices = {(self.level, self.agent): chosen} if chosen is not None else None
        return self.interpreter.step(choices)

    def _features_in(self, record: HierarchyStep) -> tuple[float, ...]:
        for controller in record.controllers:
            if controller.level == self.level and controller.index == self.agent:
                return controller.features
        raise AssertionError("the demonstrated controller is missing from the step record")

    def __repr__(self) -> str:
        return (f"<ControllerTrainingSession {self.hfa.qualified} (level {self.level}, "
                f"controller {self.agent} of {self.layout_name}) {self.mode.value} tick "
                f"{self.tick}, {len(self.examples)} examples, state {self.state}>")


__all__ = ["ControllerTrainingSession"]
