"""The live demonstrator panel: train an HFA in a notebook by watching and pressing buttons.

::

    from hitab_dsl.notebook import Demonstrator
    panel = Demonstrator(lib, "Goto", world=TinyWorld(TinyConfig(size=40.0)),
                         arguments={"X": "Deposit"})
    panel            # the last line of a cell shows it

    # a controller, one level up: the demonstrated controller's group is ringed
    Demonstrator(lib, "ForageL1.ControlForage", world=ForageWorld(...), layout="TrainL1")

The panel shows the world as it runs (agents coloured by state, the trained agent or the
demonstrated controller's group ringed), one button per state of the HFA (keys 1-9, 0 while
the mouse is over the world or the diagram; the current state lit, a choice waiting for the
next tick in blue), play/pause (space), step (``.``), the speed in ticks per frame, the
training/testing switch (``t``), correct (``c``: back to training from testing), unlearn the
last example (``u``) and a range of ticks, the examples per state and kind with the warnings
of ``hitab traces check``, the HFA's diagram with the current state lit, redrawn as it learns,
a log of everything done and the tick it took effect on, and saving into a folder
(:mod:`hitab_dsl.notebook.saving`).

The world runs in an asyncio task on the kernel's event loop, so buttons and keys work while it
runs (widget events do not arrive while a cell is busy). Each frame runs ``speed`` ticks, then
draws; what is recorded depends only on ticks (:mod:`hitab_dsl.notebook.live`), never on how
fast the browser draws. The panel starts paused.

Every control is also a method (:meth:`Demonstrator.click`, :meth:`~Demonstrator.press_key`,
:meth:`~Demonstrator.click_testing`, ...) that triggers the very widget callback a person
triggers, so scripts (:class:`~hitab_dsl.notebook.scripted.PanelTeacher`) and tests drive the
same code paths headlessly; :meth:`Demonstrator.drive` runs such a script tick by tick.
"""

from __future__ import annotations

import asyncio
import html
from pathlib import Path
from typing import Any, Callable, Mapping

from hitab_dsl.learning.traces import suggestion_lines
from hitab_dsl.model import model as m
from hitab_dsl.notebook.diagram import LiveDiagram
from hitab_dsl.notebook.live import SPEEDS, LiveDemonstration
from hitab_dsl.notebook.scene import Palette, Scene, scene_of
from hitab_dsl.runtime.controller_session import ControllerTrainingSession
from hitab_dsl.runtime.interpreter import ARGMAX
from hitab_dsl.runtime.session import Mode, TrainingSession

INSTALL_HINT = ("the demonstrator panel needs the notebook extra: pip install -e '.[notebook]' "
                "(bash tools/bootstrap.sh setup installs it)")
STATE_KEYS = "1234567890"
CONTROL_KEYS = {" ": "play/pause", ".": "step", "t": "training/testing", "c": "correct",
                "u": "unlearn last"}
LOG_LINES = 8
WARNING_LINES = 6


def default_folder(session: TrainingSession) -> Path:
    """Where a panel saves unless told: ``out/panels/<HFA>`` of the repository (the folder
    holding ``library/``, :func:`hitab_dsl.notebook.where.repository`), else of the working
    directory. Nothing is created until a save."""
    from hitab_dsl.notebook.where import repository

    try:
        base = repository() / "out"
    except FileNotFoundError:
        base = Path("out")
    return base / "panels" / session.hfa.qualified.replace(".", "_")


def _widgets():
    try:
        import ipycanvas
        import ipyevents
        import ipywidgets
    except ImportError as missing:
        raise ImportError(f"{missing}; {INSTALL_HINT}") from None
    return ipywidgets, ipycanvas, ipyevents


class Demonstrator:
    """A live demonstrator panel over a training session (see the module docstring).

    ``layout`` given: ``hfa`` is a controller HFA trained as controller ``controller`` of level
    ``level`` of that layout (:class:`ControllerTrainingSession`; ``stand_ins`` lets trained
    behaviors run below). Otherwise ``hfa`` is an agent HFA run on agent ``agent``
    (:class:`TrainingSession`). ``session`` wraps an existing session instead. ``save_to`` is
    the folder the Save field starts with (default :func:`default_folder`); ``fps`` the frames
    drawn per second while running;
    ``size`` the world's side in pixels. The other keywords go to the session.
    """

    def __init__(self, library: m.Library | None = None, hfa: str | None = None, *,
                 world: Any = None, arguments: Mapping[str, Any] | None = None,
                 layout: str | None = None, level: int | None = None, controller: int = 0,
                 stand_ins: Mapping[str, str] | None = None, agent: int = 0, seed: int = 0,
                 leaves: str = ARGMAX, session: TrainingSession | None = None,
                 save_to: str | Path | None = None, fps: float = 20.0, size: int = 420,
                 min_examples: int = 3, **session_options: Any) -> None:
        if session is None:
            if library is None or hfa is None or world is None:
                raise ValueError("Demonstrator needs library, hfa and world= (or session=)")
            if layout is not None:
                session = ControllerTrainingSession(library, hfa, layout, world, level=level,
                                                    controller=controller, stand_ins=stand_ins,
                                                    seed=seed, leaves=leaves,
                                                    **session_options)
            else:
                session = TrainingSession(library, hfa, world, arguments=arguments, agent=agent,
                                          seed=seed, leaves=leaves, **session_options)
        self.core = LiveDemonstration(session, min_examples=min_examples)
        self.session = session
        if fps <= 0:
            raise ValueError(f"The 'fps' parameter of Demonstrator must be > 0. Got {fps!r} "
                             "instead.")
        self.frame_seconds = 1.0 / fps
        self.palette = Palette([f"{s}" for s in self.core.states]
                               if not self.core.is_controller else [])
        self.live_diagram = LiveDiagram(session)
        self.before_tick: list[Callable[["Demonstrator"], bool]] = []
        self.frames = 0
        self.scene: Scene | None = None
        self._task: asyncio.Task | None = None
        self._syncing = False
        self._shown: dict[str, Any] = {}
        self._build(save_to if save_to is not None else default_folder(session), size)
        self.core.on_tick.append(lambda record: self._sync_mode())  # a correction ends testing
        self.refresh()
        self.start()

    # ---- the widgets ---------------------------------------------------------------------

    def _build(self, save_to: str | Path, size: int) -> None:
        w, ipycanvas, ipyevents = _widgets()
        core = self.core
        self.canvas = ipycanvas.Canvas(width=size, height=size,
                                       layout=w.Layout(width=f"{size}px", height=f"{size}px"))
        self.legend = w.HTML()
        self.diagram = w.HTML(layout=w.Layout(max_width="560px", overflow="auto"))
        self.header = w.HTML()
        self.state_buttons: dict[str, Any] = {}
        self._keys: dict[str, str] = {}
        for index, state in enumerate(core.states):
            key = STATE_KEYS[index] if index < len(STATE_KEYS) else ""
            if key:
                self._keys[key] = state
            button = w.Button(description=f"{key} {state}".strip(),
                              tooltip=f"choose {state} for the next tick"
                              + (f" (key {key})" if key else ""),
                              layout=w.Layout(width="auto"))
            button.add_class("hitab-state")
            button.add_class(f"hitab-state-{state}")
            button.on_click(self._guard(lambda _, s=state: core.choose(s, "button")))
            self.state_buttons[state] = button
        self.play_button = w.Button(description="▶ play", tooltip="play / pause (space)")
        self.play_button.add_class("hitab-play")
        self.play_button.on_click(self._guard(lambda _: core.toggle_play("button")))
        self.step_button = w.Button(description="step", tooltip="one tick (.)")
        self.step_button.add_class("hitab-step")
        self.step_button.on_click(self._guard(lambda _: core.step("button")))
        self.speed = w.Dropdown(options=[(f"{n} tick{'s' if n > 1 else ''}/frame", n)
                                         for n in SPEEDS], value=core.speed,
                                layout=w.Layout(width="130px"))
        self.speed.observe(self._guard(lambda change: core.set_speed(change["new"])), "value")
        self.mode = w.ToggleButtons(options=[("training", Mode.TRAINING.value),
                                             ("testing", Mode.TESTING.value)],
                                    value=core.mode.value,
                                    tooltips=["you choose (t)", "the learned trees choose (t)"])
        self.mode.add_class("hitab-mode")
        self.mode.observe(self._guard(self._on_mode), "value")
        self.correct_button = w.Button(description="correct",
                                       tooltip="take over: back to training mode (c)")
        self.correct_button.add_class("hitab-correct")
        self.correct_button.on_click(self._guard(lambda _: core.correct("button")))
        self.unlearn_last_button = w.Button(description="unlearn last",
                                            tooltip="remove the examples of the last tick "
                                                    "that recorded any (u)")
        self.unlearn_last_button.add_class("hitab-unlearn-last")
        self.unlearn_last_button.on_click(self._guard(lambda _: core.unlearn_last("button")))
        self.unlearn_from = w.BoundedIntText(value=0, min=0, max=10**9, description="ticks",
                                             layout=w.Layout(width="150px"))
        self.unlearn_to = w.BoundedIntText(value=0, min=0, max=10**9, description="to",
                                           layout=w.Layout(width="120px"))
        self.unlearn_button = w.Button(description="unlearn range",
                                       tooltip="remove the examples of these ticks (to excluded)")
        self.unlearn_button.add_class("hitab-unlearn-range")
        self.unlearn_button.on_click(self._guard(lambda _: core.unlearn_ticks(
            self.unlearn_from.value, self.unlearn_to.value, "button")))
        self.counts = w.HTML()
        self.warnings = w.HTML()
        self.folder = w.Text(value=str(save_to), description="save to",
                             layout=w.Layout(width="320px"))
        self.folder.add_class("hitab-folder")
        self.name = w.Text(value="", placeholder=f"default: {core.hfa.name}Trained, or the "
                           "next free name", description="as", layout=w.Layout(width="330px"))
        self.overwrite = w.Checkbox(value=False, description="replace files not written here",
                                    indent=False)
        self.save_button = w.Button(description="save", button_style="success",
                                    tooltip="write the trace and the trained HFA into the folder")
        self.save_button.add_class("hitab-save")
        self.save_button.on_click(self._guard(lambda _: core.save(
            self.folder.value, name=self.name.value.strip() or None,
            overwrite=self.overwrite.value, source="button")))
        self.status = w.HTML()
        self.status.add_class("hitab-status")
        self.log_view = w.HTML()
        self.log_view.add_class("hitab-log")

        world_box = w.VBox([self.canvas, self.legend])
        seen = w.HBox([world_box, self.diagram])
        self.keyboard = ipyevents.Event(source=seen, watched_events=["keydown"],
                                        prevent_default_action=True)
        self.keyboard.on_dom_event(self._guard(self._on_key))
        keys = ", ".join(f"{'space' if k == ' ' else k} {what}" for k, what in
                         CONTROL_KEYS.items())
        help_line = w.HTML(f"<small>Keys, with the mouse over the world or the diagram: "
                           f"1-9, 0 states; {html.escape(keys)}.</small>")
        self.widget = w.VBox([
            self.header, seen,
            w.HBox(list(self.state_buttons.values()), layout=w.Layout(flex_flow="row wrap")),
            w.HBox([self.play_button, self.step_button, self.speed, self.mode,
                    self.correct_button], layout=w.Layout(flex_flow="row wrap")),
            w.HBox([self.unlearn_last_button, self.unlearn_from, self.unlearn_to,
                    self.unlearn_button], layout=w.Layout(flex_flow="row wrap")),
            w.HBox([self.counts, self.warnings]),
            w.HBox([self.folder, self.name, self.overwrite, self.save_button],
                   layout=w.Layout(flex_flow="row wrap")),
            help_line, self.status, self.log_view,
        ])
        self.widget.add_class("hitab-panel")

    def _guard(self, action: Callable[..., Any]) -> Callable[..., Any]:
        """A widget callback: runs ``action``, reports any exception in the panel's status
        (widget callbacks have nowhere else to show it), then redraws."""
        def run(*args: Any) -> None:
            if self._syncing:
                return
            try:
                action(*args)
            except Exception as error:  # shown to the user, never lost
                self.core.pause("")
                self.core.note("error", f"{type(error).__name__}: {error}", "")
            self.refresh()
        return run

    def _on_mode(self, change: Mapping[str, Any]) -> None:
        if change["new"] == Mode.TESTING.value:
            self.core.testing("button")
        else:
            self.core.training("button")

    def _on_key(self, event: Mapping[str, Any]) -> None:
        key = str(event.get("key", ""))
        key = key.lower() if len(key) == 1 else key
        core = self.core
        if key in self._keys:
            core.choose(self._keys[key], "key")
        elif key == " ":
            core.toggle_play("key")
        elif key == ".":
            core.step("key")
        elif key == "t":
            core.toggle_mode("key")
        elif key == "c":
            core.correct("key")
        elif key == "u":
            core.unlearn_last("key")

    # ---- showing ------------------------------------------------------------------------

    def _repr_mimebundle_(self, **kwargs: Any) -> Any:
        return self.widget._repr_mimebundle_(**kwargs)

    def _set(self, widget: Any, name: str, value: Any) -> None:
        """Set a widget trait only when it changes (each change is a message to the browser)."""
        if getattr(widget, name) != value:
            setattr(widget, name, value)

    def _sync_mode(self) -> None:
        """Show the session's mode on the switch (without acting on the change)."""
        self._syncing = True
        try:
            self._set(self.mode, "value", self.core.mode.value)
        finally:
            self._syncing = False

    def refresh(self, world: bool = True) -> None:
        """Bring every part of the panel up to date with the session (and draw the world)."""
        core, session = self.core, self.session
        self._sync_mode()
        what = html.escape(session.hfa.qualified)
        if getattr(session, "arguments", None):
            what += "(" + ", ".join(f"{k}={v}" for k, v in session.arguments.items()) + ")"
        where = (f"controller {session.agent} of level {session.level} in "
                 f"{html.escape(session.layout_name)}" if core.is_controller
                 else f"agent {session.agent}")
        running = "paused" if core.paused else "running"
        self._set(self.header, "value",
                  f"<b>Training {what}</b> ({where}) &mdash; tick <span class='hitab-tick'>"
                  f"{core.tick}</span> &mdash; <b>{core.mode.value}</b> mode, {running} &mdash; "
                  f"state <b class='hitab-current'>{html.escape(core.state)}</b>")
        pending = core.pending[0] if core.pending else None
        for state, button in self.state_buttons.items():
            style = "warning" if state == core.state else ("info" if state == pending else "")
            self._set(button, "button_style", style)
        self._set(self.play_button, "description", "▶ play" if core.paused else "❚❚ pause")
        self._set(self.status, "value", f"<span>{html.escape(core.message)}</span>")
        lines = [html.escape(str(entry)) for entry in core.log[-LOG_LINES:]]
        self._set(self.log_view, "value", "<pre style='margin:0;font-size:11px'>"
                  + "\n".join(lines) + "</pre>")
        self._set(self.diagram, "value", self.live_diagram.html())
        self._refresh_report()
        if world:
            self.draw()

    def _refresh_report(self) -> None:
        report = self.core.report()
        key = (len(self.session.examples), tuple(e.id for e in self.session.examples[-3:]))
        if self._shown.get("report") == key:
            return
        self._shown["report"] = key
        kinds = ("switch", "stay", "default", "correction")
        rows = ["<tr><th>state</th>" + "".join(f"<th>{k}</th>" for k in kinds)
                + "<th>total</th><th>LOO</th></tr>"]
        for s in report.states:
            loo = f"{s.loo_accuracy:.2f}" if s.loo_accuracy is not None else "&ndash;"
            thin = " style='color:#b35900'" if s.few_examples else ""
            rows.append(f"<tr{thin}><td>{html.escape(s.state)}</td>"
                        + "".join(f"<td>{s.counts[k]}</td>" for k in kinds)
                        + f"<td>{s.total}</td><td>{loo}</td></tr>")
        table = ("<table class='hitab-counts' style='font-size:12px'>" + "".join(rows)
                 + "</table>")
        self._set(self.counts, "value", f"<b>{report.examples} examples</b>{table}")
        notes = [f"{html.escape(d.code)}: {html.escape(d.message)}" for d in report.diagnostics]
        if len(notes) > WARNING_LINES:
            notes = notes[:WARNING_LINES] + [f"... and {len(notes) - WARNING_LINES} more"]
        ideas = [html.escape(line) for line in suggestion_lines(report)]
        if len(ideas) > WARNING_LINES:
            ideas = ideas[:WARNING_LINES] + [f"... and {len(ideas) - WARNING_LINES} more"]
        self._set(self.warnings, "value",
                  "<div class='hitab-warnings' style='font-size:12px;max-width:460px'>"
                  + ("<b>warnings</b><br>" + "<br>".join(notes) if notes else
                     "no warnings")
                  + ("<br><b>what to demonstrate next</b><br>" + "<br>".join(ideas)
                     if ideas else "") + "</div>")

    def draw(self) -> None:
        """Draw the world now."""
        from hitab_dsl.notebook.canvas import draw_scene

        labels = self.core.labels()
        try:
            scene = scene_of(self.session.world, labels, self.core.marked(), self.palette)
        except TypeError as unknown:  # a world the panel cannot draw: train it all the same
            scene = Scene(1.0, 1.0, f"tick {self.core.tick}: {unknown}")
        self.scene = scene  # what was drawn last
        draw_scene(self.canvas, scene)
        legend = " ".join(f"<span style='color:{c}'>&#9632;</span> {html.escape(label)}"
                          for label, c in scene.legend.items())
        self._set(self.legend, "value", f"<small>{legend}</small>")
        self.frames += 1

    # ---- running ------------------------------------------------------------------------

    def start(self) -> asyncio.Task | None:
        """Start the world's asyncio task on the running event loop (a Jupyter kernel has
        one); without one (plain Python), nothing runs by itself: use :meth:`drive` or
        :meth:`run_async`. Returns the task."""
        if self._task is not None and not self._task.done():
            return self._task
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            return None
        self._task = loop.create_task(self._run())
        return self._task

    async def run_async(self) -> None:
        """The world's loop (what :meth:`start` runs): while playing, each frame calls the
        ``before_tick`` hooks and runs one tick, ``speed`` times, then draws; then it waits
        one frame."""
        while True:
            if not self.core.paused:
                try:
                    for _ in range(self.core.speed):
                        if not self._hooks() or self.core.paused:
                            break
                        self.core.advance()
                except Exception as error:  # stop running, say why, keep the panel alive
                    self.core.pause("")
                    self.core.note("error", f"the run stopped: {type(error).__name__}: "
                                   f"{error}", "")
                self.refresh()
            await asyncio.sleep(self.frame_seconds)

    async def _run(self) -> None:
        await self.run_async()

    def _hooks(self) -> bool:
        """Call the ``before_tick`` hooks; a hook that returns False is done and removed.
        False when a hook paused the panel."""
        for hook in list(self.before_tick):
            if hook(self) is False:
                self.before_tick.remove(hook)
        return not self.core.paused

    def stop(self) -> None:
        """Stop the world's task (the panel stays, paused)."""
        self.core.pause("")
        if self._task is not None:
            self._task.cancel()
            self._task = None

    def drive(self, teacher: Callable[["Demonstrator"], bool], max_ticks: int = 100_000,
              draw_every: int = 0) -> int:
        """Run a scripted demonstrator through this panel, in the cell: before each tick
        ``teacher(panel)`` works the panel's controls, then one tick runs; until it returns
        False or ``max_ticks`` ticks ran. ``draw_every`` > 0 redraws the world that often.
        Returns the ticks run."""
        ran = 0
        self.core.pause("script")
        while ran < max_ticks and teacher(self) is not False:
            self.core.advance()
            ran += 1
            if draw_every and ran % draw_every == 0:
                self.refresh()
        self.refresh()
        return ran

    # ---- the controls, as a script or a test works them -----------------------------------

    def key_of(self, state: str) -> str:
        """The key that chooses ``state``."""
        for key, name in self._keys.items():
            if name == state:
                return key
        raise KeyError(f"state `{state}` has no key")

    def click(self, state: str) -> None:
        """Click the button of ``state``."""
        if state not in self.state_buttons:
            self.core.choose(state, "button")  # raises with close matches
        self.state_buttons[state].click()

    def press_key(self, key: str) -> None:
        """Press ``key`` over the world (what ipyevents reports from the browser)."""
        self._guard(self._on_key)({"type": "keydown", "event": "keydown", "key": key})

    def click_testing(self) -> None:
        self.mode.value = Mode.TESTING.value

    def click_training(self) -> None:
        self.mode.value = Mode.TRAINING.value

    def click_correct(self) -> None:
        self.correct_button.click()

    def click_play(self) -> None:
        self.play_button.click()

    def click_step(self) -> None:
        self.step_button.click()

    def click_unlearn_last(self) -> None:
        self.unlearn_last_button.click()

    def unlearn_range(self, start: int, stop: int) -> None:
        """Fill in the unlearn range and click its button."""
        self.unlearn_from.value, self.unlearn_to.value = int(start), int(stop)
        self.unlearn_button.click()

    def click_save(self, folder: str | Path | None = None, name: str | None = None,
                   overwrite: bool | None = None) -> Any:
        """Fill in the save fields given and click Save; returns what was saved (or None)."""
        if folder is not None:
            self.folder.value = str(folder)
        if name is not None:
            self.name.value = name
        if overwrite is not None:
            self.overwrite.value = overwrite
        before = self.core.last_saved
        self.save_button.click()
        return self.core.last_saved if self.core.last_saved is not before else None

    def __repr__(self) -> str:
        return f"<Demonstrator {self.session!r}>"


__all__ = ["Demonstrator", "INSTALL_HINT", "STATE_KEYS", "default_folder"]
