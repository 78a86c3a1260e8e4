"""The live demonstrator panel (hitab_dsl.notebook), driven headlessly through its callbacks.

The central claim: what the panel records is exactly what a Python TrainingSession records for
the same choices at the same ticks. A scripted demonstrator works the panel's buttons and keys
(PanelTeacher) and the trace is compared byte for byte with the trace that the package's own
scripted loop (demonstrators.drive.drive) records on a plain session with the same teacher —
once ticking the panel from a cell, once from its asyncio task at several frame sizes.
"""

from __future__ import annotations

import asyncio
import html
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.demonstrators.drive import drive
from hitab_dsl.model import load_library
from hitab_dsl.notebook.live import LiveDemonstration
from hitab_dsl.notebook.panel import Demonstrator
from hitab_dsl.notebook.saving import SaveRefused, save_training
from hitab_dsl.notebook.scene import Palette, scene_of
from hitab_dsl.notebook.scripted import PanelTeacher, goto_lesson
from hitab_dsl.runtime.session import Mode, TrainingSession
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

ROOT = Path(__file__).resolve().parents[1]
FORAGE = ROOT / "library" / "forage"


@pytest.fixture(scope="module")
def lib():
    return load_library(FORAGE)


def goto_world(seed: int = 0) -> TinyWorld:
    return TinyWorld(TinyConfig(agents=1, seed=seed, boxes=0, size=40.0))


@pytest.fixture(scope="module")
def expected(lib, tmp_path_factory) -> bytes:
    return scripted_session_trace(lib, tmp_path_factory.mktemp("reference"))


def scripted_session_trace(lib, tmp_path: Path, seed: int = 0) -> bytes:
    """The reference: demonstrators.drive.drive on a plain TrainingSession."""
    session = TrainingSession(lib, "Goto", goto_world(seed), arguments={"X": "Deposit"},
                              seed=seed, recording=PAPER_RULE)
    lesson = goto_lesson(session)
    drive(session, lesson.wanted, slip_now=lesson.slip_now, slip=lesson.slip,
          training_done=lesson.training_done, testing_done=lesson.testing_done,
          max_ticks=20_000)
    path = tmp_path / "session.jsonl"
    session.write_trace(path)
    return path.read_bytes()


# The panel's mechanics are checked under the paper's rule, whose examples (a switch and its
# default, nothing while a state is kept) are easy to count, and whose trees need corrections;
# test_the_default_rule_and_what_to_demonstrate_next checks the default rule.
PAPER_RULE = "paper"


def new_panel(lib, seed: int = 0, **options) -> Demonstrator:
    return Demonstrator(lib, "Goto", world=goto_world(seed), arguments={"X": "Deposit"},
                        seed=seed, **options)


def test_the_panel_records_what_the_session_records_byte_for_byte(lib, tmp_path, expected):
    panel = new_panel(lib, recording=PAPER_RULE)
    teacher = PanelTeacher(goto_lesson(panel.session))
    panel.drive(teacher)
    path = tmp_path / "panel.jsonl"
    panel.session.write_trace(path)
    assert path.read_bytes() == expected
    # The script really used every kind of control: keys and clicks, a slip taken back,
    # corrections in testing mode.
    kinds = [e.kind.value for e in panel.session.examples]
    assert {"switch", "default", "correction"} <= set(kinds)
    sources = {entry.source for entry in panel.core.log if entry.what == "switch"}
    assert sources == {"button", "key"}
    assert teacher.mistakes == 1 and teacher.corrections >= 1
    assert any(entry.what == "unlearn" for entry in panel.core.log)


@pytest.mark.parametrize("speed", [1, 7])
def test_the_asyncio_loop_records_the_same_whatever_the_frame_size(lib, tmp_path, speed,
                                                                  expected):
    panel = new_panel(lib, fps=1000.0, recording=PAPER_RULE)
    panel.core.set_speed(speed)
    teacher = PanelTeacher(goto_lesson(panel.session))
    panel.before_tick.append(teacher)

    async def main() -> None:
        task = panel.start()
        assert task is not None  # a running loop: the panel starts its task
        panel.click_play()
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 120
        while not teacher.done and loop.time() < deadline:
            await asyncio.sleep(0.002)
        panel.stop()

    asyncio.run(main())
    assert teacher.done
    assert panel.core.paused
    path = tmp_path / "panel.jsonl"
    panel.session.write_trace(path)
    assert path.read_bytes() == expected
    assert panel.frames > 1  # it drew while running


def test_a_choice_waits_for_the_next_tick_and_the_last_one_wins(lib):
    panel = new_panel(lib, recording=PAPER_RULE)
    assert panel.core.paused and panel.session.tick == 0
    assert Path(panel.folder.value) == ROOT / "out" / "panels" / "Goto"  # the default folder
    panel.click("TurnLeft")
    panel.press_key(panel.key_of("TurnRight"))  # changed my mind before the tick
    assert panel.session.examples == [] and panel.core.pending == ("TurnRight", "key")
    assert panel.state_buttons["TurnRight"].button_style == "info"
    panel.click_step()
    assert panel.session.state == "TurnRight"
    assert [(e.tick, e.source, e.target, e.kind.value) for e in panel.session.examples] == [
        (0, "Ahead", "TurnRight", "switch"), (0, "TurnRight", "TurnRight", "default")]
    assert panel.state_buttons["TurnRight"].button_style == "warning"
    assert "tick 0: switch TurnRight (2 examples) (key)" in panel.log_view.value
    panel.press_key(".")  # step by key: nothing chosen, nothing recorded
    assert panel.session.tick == 2 and len(panel.session.examples) == 2
    panel.press_key(" ")
    assert not panel.core.paused
    panel.press_key(" ")
    assert panel.core.paused


def test_modes_correct_and_unlearn(lib):
    panel = new_panel(lib)
    panel.click_testing()  # nothing to learn yet: refused, stays in training mode
    assert panel.session.mode is Mode.TRAINING and panel.mode.value == "training"
    assert "cannot test yet" in panel.status.value
    for state in ("TurnLeft", "Ahead", "TurnRight", "Ahead"):
        panel.click(state)
        panel.click_step()
        panel.click_step()
    assert len(panel.session.examples) == 8
    panel.press_key("t")
    assert panel.session.mode is Mode.TESTING and panel.mode.value == "testing"
    assert panel.session.fitted
    panel.click_correct()  # take over without choosing
    assert panel.session.mode is Mode.TRAINING and panel.mode.value == "training"
    panel.click_testing()
    panel.click("TurnLeft")  # a choice in testing mode is a correction ...
    panel.click_step()
    # TurnLeft has shown a stay already: the correction is recorded alone (recording.py).
    assert panel.session.examples[-1].kind.value == "correction"
    assert panel.session.mode is Mode.TRAINING  # ... and ends testing
    assert panel.mode.value == "training"
    last_tick = panel.session.examples[-1].tick
    panel.press_key("u")  # unlearn the last tick's examples
    assert all(e.tick != last_tick for e in panel.session.examples)
    assert len(panel.session.examples) == 8
    panel.unlearn_range(0, 3)
    assert all(e.tick >= 3 for e in panel.session.examples)
    assert "unlearn" in panel.log_view.value


def test_the_diagram_shows_the_current_state_and_the_learned_conditions_rounded(lib):
    panel = new_panel(lib)
    before = panel.diagram.value
    assert "<svg" in before
    for state in ("TurnLeft", "Ahead", "TurnRight", "Ahead", "TurnLeft"):
        panel.click(state)
        panel.click_step()
        panel.click_step()
    panel.click_testing()
    svg = panel.diagram.value
    assert "blue: learned" in svg and "bearing" in svg  # redrawn from the session's new trees
    texts = [html.unescape(t) for t in re.findall(r"<text[^>]*>([^<]*)</text>", svg)]
    numbers = re.findall(r"-?\d+\.\d+", " ".join(t for t in texts if "bearing" in t))
    assert numbers and all(len(n.lstrip("-").replace(".", "").lstrip("0")) <= 3
                           for n in numbers), numbers  # 3 significant digits
    assert "#ffd54f" in svg  # the current state lit
    renders = panel.live_diagram.renders
    panel.refresh()
    panel.refresh()
    assert panel.live_diagram.renders == renders  # cached while nothing changed


def test_counts_and_warnings_follow_the_examples(lib):
    panel = new_panel(lib, recording=PAPER_RULE)
    panel.click("TurnLeft")
    panel.click_step()
    assert "2 examples" in panel.counts.value
    assert "WT2" in panel.warnings.value  # thin states reported, as hitab traces check does
    report = panel.core.report()
    assert report.state("Ahead").counts["switch"] == 1
    assert report.state("TurnLeft").counts["default"] == 1


def test_the_world_scene_marks_the_trained_agent_and_colours_by_state(lib):
    world = TinyWorld(TinyConfig(agents=3, seed=1, boxes=2, size=30.0))
    panel = Demonstrator(lib, "Goto", world=world, arguments={"X": "Deposit"}, agent=1)
    panel.click("TurnLeft")
    panel.click_step()
    scene = scene_of(world, panel.core.labels(), panel.core.marked(), panel.palette)
    assert panel.scene.agents.labels == scene.agents.labels  # what the panel drew last
    np.testing.assert_array_equal(panel.scene.agents.position, scene.agents.position)
    # The others run Goto as it stands (its rules); the trained agent does what it was told.
    others = [panel.session.interpreter.agents[a].state for a in (0, 2)]
    assert scene.agents.labels == (others[0], "TurnLeft", others[1])
    assert list(scene.agents.marked) == [False, True, False]
    colors = dict(zip(scene.agents.labels, scene.agents.colors))
    assert colors["TurnLeft"] == panel.palette.color("TurnLeft")
    assert len(set(panel.palette.colors.values())) == 3  # one colour per state of Goto
    assert [d.kind for d in scene.discs].count("box") == 2
    assert any(d.kind == "sight" for d in scene.discs)  # what the trained agent sees
    assert set(scene.legend) == set(scene.agents.labels)
    np.testing.assert_allclose(scene.agents.position, world.position)


def test_a_controller_panel_rings_the_demonstrated_group(lib):
    from hitab_dsl.worlds.config import BoxKind, ForageConfig
    from hitab_dsl.worlds.forage import ForageWorld

    world = ForageWorld(ForageConfig(name="t", arena=60.0, agents=5, boxes=(BoxKind(5, 1),),
                                     seed=0))
    panel = Demonstrator(lib, "ForageL1.ControlForage", world=world, layout="TrainL1")
    assert panel.core.is_controller
    assert panel.core.marked() == [0, 1, 2, 3, 4]
    panel.click("Gather")
    panel.click_step()
    assert panel.session.examples[0].target == "Gather"
    labels = panel.core.labels()
    # Gather directs Rejoin(ClosestAttachedAgent): every agent of the group runs it now.
    assert labels == [labels[0]] * 5 and labels[0].startswith("Rejoin.")
    assert "controller 0 of level 1 in TrainL1" in panel.header.value


def test_saving_writes_a_library_copy_and_never_over_what_it_did_not_write(lib, tmp_path):
    panel = new_panel(lib)
    panel.drive(PanelTeacher(goto_lesson(panel.session)))
    folder = tmp_path / "my-goto"
    saved = panel.click_save(folder)
    assert saved is not None, panel.core.message
    assert saved.name == "GotoTrained2"  # GotoTrained is the shipped one
    copy = load_library(saved.library)
    assert copy.ok and copy.hfa("GotoTrained2").learned
    header = json.loads(saved.trace.read_text().splitlines()[0])
    assert header["hfa"] == "Goto"
    # Provenance names the trace file written beside it.
    from hitab_dsl.learning.export import trace_hash
    assert trace_hash(saved.trace.read_bytes()) in saved.hfa_file.read_text()
    # Saving again replaces its own files, under the same name.
    panel.click("TurnLeft")
    panel.click_step()
    again = panel.click_save(folder)
    assert again is not None and again.name == "GotoTrained2"
    assert again.examples == saved.examples + 1  # the correction (TurnLeft has stays: no default)
    # A file it did not write is never replaced ...
    saved.trace.write_text("mine\n")
    assert panel.click_save(folder) is None
    assert "was not written by an earlier save" in panel.status.value
    assert saved.trace.read_text() == "mine\n"
    # ... unless asked.
    assert panel.click_save(folder, overwrite=True) is not None
    # The library itself is never written.
    with pytest.raises(SaveRefused, match="inside the library folder"):
        save_training(panel.session, FORAGE / "out")
    assert not (FORAGE / "out").exists()


def test_a_saved_controller_lands_beside_its_original_in_the_copy(lib, tmp_path):
    from hitab_dsl.worlds.config import BoxKind, ForageConfig
    from hitab_dsl.worlds.forage import ForageWorld

    world = ForageWorld(ForageConfig(name="t", arena=60.0, agents=5, boxes=(BoxKind(5, 1),),
                                     seed=0))
    core = LiveDemonstration(__import__("hitab_dsl.runtime.controller_session", fromlist=["x"])
                             .ControllerTrainingSession(lib, "ForageL1.ControlForage",
                                                        "TrainL1", world))
    for state in ("Gather", "Haul", "Release", "Foraging"):
        core.choose(state)
        core.advance()
    saved = core.save(tmp_path / "l1")
    assert saved is not None, core.message
    assert saved.name == "ForageL1.ControlForageTrained2"
    copy = load_library(saved.library)
    assert copy.ok and copy.hfa("ForageL1.ControlForageTrained2").learned
    assert saved.hfa_file.name == "controllers.hfa"
    original = (FORAGE / "controllers.hfa").read_text()
    assert "ControlForageTrained2" not in original  # the shipped file is untouched


def test_importing_the_package_loads_no_widget_library():
    code = ("import sys, hitab_dsl, hitab_dsl.notebook, hitab_dsl.notebook.live, "
            "hitab_dsl.notebook.saving, hitab_dsl.notebook.scene\n"
            "bad = [m for m in ('ipywidgets', 'ipycanvas', 'ipyevents', 'jupyterlab') "
            "if m in sys.modules]\nprint(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_a_fault_while_running_pauses_the_panel_and_says_why(lib):
    class Breaking(TinyWorld):
        def advance(self) -> None:
            if self.tick == 3:
                raise RuntimeError("the robot fell over")
            super().advance()

    panel = Demonstrator(lib, "Goto", world=Breaking(TinyConfig(agents=1, boxes=0, size=40.0)),
                         arguments={"X": "Deposit"}, fps=500.0)

    async def main() -> None:
        panel.start()
        panel.click_play()
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 30
        while not panel.core.paused and loop.time() < deadline:
            await asyncio.sleep(0.005)
        assert panel._task is not None and not panel._task.done()  # the loop lives on
        panel.stop()

    asyncio.run(main())
    assert panel.core.paused
    assert "the run stopped: RuntimeError: the robot fell over" in panel.status.value
    panel.click_step()  # a button's callback reports the same way, never a lost traceback
    assert "RuntimeError: the robot fell over" in panel.status.value
    panel.click_save("")  # and bad input to a field is a message
    assert "name a folder to save into" in panel.status.value


def test_contradictions_show_as_warnings_in_a_world_the_panel_cannot_draw(lib, tmp_path):
    from hitab_dsl.model import load_library as load
    from hitab_dsl.runtime.scripted import ScriptedWorld

    path = tmp_path / "seek.hfa"
    path.write_text("behavior Forward;\nbehavior RotateLeft;\nfeature Near: boolean;\n"
                    "hfa Seek {\n    features near = Near;\n    start state Go: Forward;\n"
                    "    state Turn: RotateLeft;\n}\n", encoding="utf-8")
    seek = load(path)
    assert seek.ok, seek.errors
    panel = Demonstrator(seek, "Seek", world=ScriptedWorld([{"Near": 1}]), recording=PAPER_RULE)
    assert "cannot draw a ScriptedWorld" in panel.scene.title  # said, and training goes on
    for state in ("Turn", "Go", "Turn", "Go"):  # the same features, each way: contradictions
        panel.click(state)
        panel.click_step()
    assert "WT202" in panel.warnings.value and "identical features" in panel.warnings.value


def test_the_default_rule_and_what_to_demonstrate_next(lib):
    """A panel records by the session's default rule (stays) and shows, as the examples come,
    the report of `hitab traces check` with its suggestions of what to demonstrate next."""
    panel = new_panel(lib)
    assert panel.session.recording.rule == "stays"
    panel.click("TurnLeft")
    panel.click_step()
    assert "what to demonstrate next" in panel.warnings.value
    before = panel.warnings.value
    for _ in range(40):  # keeping TurnLeft while the bearing sweeps: stay examples
        panel.click_step()
    kinds = {e.kind.value for e in panel.session.examples}
    assert kinds == {"switch", "stay"}
    report = panel.core.report()
    assert report.state("TurnLeft").counts["stay"] >= 2
    assert "<th>stay</th>" in panel.counts.value
    assert panel.warnings.value != before  # recomputed live
    ideas = [s for s in report.suggestions if s.state == "TurnLeft"]
    assert any(s.kind == "never-leaves" for s in ideas)  # TurnLeft was never left yet
    assert "TurnLeft" in panel.warnings.value.split("what to demonstrate next")[1]
