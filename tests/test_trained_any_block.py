"""A trained state's transitions are its learned tree alone: the `any` block (tried first from
every state, S3) would otherwise overrule what was learned. Saving moves the block's rules into
the states not trained, and a session in testing mode runs exactly what the file will say."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.diagnostics import HitabError
from hitab_dsl.learning.examples import Example, ExampleKind
from hitab_dsl.learning.export import save_trained_hfa
from hitab_dsl.learning.fit import StateTrees
from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import ARGMAX, ReferenceInterpreter
from hitab_dsl.runtime.session import TrainingSession
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

LIB = """\
world forage;
target Deposit;
target NearestVisibleBox;
behavior Forward;
behavior RotateLeft;
behavior RotateRight;
feature RandomDraw: continuous [0, 1];
agent Forager;

hfa Pick {
    features RandomDraw;

    start state Go: Forward;
    state Left: RotateLeft;
    state Right: RotateRight;

    // Hand-written: a very small draw sends every state to Right.
    any {
        RandomDraw < 0.05 -> Right;
    }

    from Go {
        RandomDraw > 0.9 -> Left;
    }
}
"""


@pytest.fixture()
def lib_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "lib"
    folder.mkdir()
    (folder / "pick.hfa").write_text(LIB)
    return folder


def _examples() -> list[Example]:
    """Go and Left are taught (Go -> Left below 0.5, Left -> Go above 0.5); Right is not."""
    out = []
    for i, draw in enumerate(np.linspace(0.0, 1.0, 21)):
        draw = float(draw)
        out.append(Example(2 * i, i, 0, "Pick", {}, "Go", "Left" if draw < 0.5 else "Go",
                           {"RandomDraw": draw}, ExampleKind.SWITCH))
        out.append(Example(2 * i + 1, i, 0, "Pick", {}, "Left", "Go" if draw > 0.5 else "Left",
                           {"RandomDraw": draw}, ExampleKind.SWITCH))
    return out


def test_saving_moves_the_any_rules_into_the_states_not_trained(lib_dir: Path) -> None:
    library = load_library(lib_dir)
    go_only = [e for e in _examples() if e.source == "Go"]
    trees = StateTrees(random_state=0).fit(go_only, library.hfa("Pick"))
    saved = save_trained_hfa(library, "Pick", trees, lib_dir / "pick_trained.hfa")
    text = saved.text
    assert "any {" not in text and "from Go learned" in text
    left = text[text.index("from Left {"):].split("}")[0]
    assert "RandomDraw < 0.05 -> Right;" in left  # the untrained Left keeps the any rule
    trained = load_library(lib_dir).hfa("PickTrained")
    assert trained.any_rules == [] and set(trained.rules) == {"Left", "Right"}
    # A draw of 0.01 sent Go to Right by the any block; now Go's tree alone decides (Left),
    # and from the untrained Left the any rule still sends it on to Right.
    world = TinyWorld(TinyConfig(agents=1, seed=0, boxes=0))
    run = ReferenceInterpreter(load_library(lib_dir), "PickTrained", world, leaves=ARGMAX)
    world._draw[:] = 0.01
    assert run.step().agents[0].states == ("Left",)
    world._draw[:] = 0.01
    assert run.step().agents[0].states == ("Right",)


def test_a_state_nothing_leads_to_once_the_any_block_is_gone_is_trimmed(lib_dir) -> None:
    library = load_library(lib_dir)
    trees = StateTrees(random_state=0).fit(_examples(), library.hfa("Pick"))
    saved = save_trained_hfa(library, "Pick", trees, lib_dir / "pick_trained.hfa")
    assert "any {" not in saved.text and saved.dropped_states == ("Right",)


def test_testing_mode_runs_what_the_saved_file_will(lib_dir: Path) -> None:
    library = load_library(lib_dir)
    world = TinyWorld(TinyConfig(agents=1, seed=0, boxes=0))
    session = TrainingSession(library, "Pick", world)
    session.estimator.fit(_examples(), library.hfa("Pick"))
    session._install()
    session.mode = session.mode.TESTING
    world._draw[:] = 0.01
    assert session.upcoming() == "Left"  # not Right: Go is trained, the any block is not its
    session.step()
    assert session.state == "Left"


def test_an_earlier_learned_state_left_untrained_cannot_take_the_any_rules(lib_dir) -> None:
    # A hand-edited Pick: Go's transitions learned earlier, the any block still there.
    library = load_library(lib_dir)
    go_only = [e for e in _examples() if e.source == "Go"]
    saved = save_trained_hfa(library, "Pick", StateTrees(random_state=0).fit(
        go_only, library.hfa("Pick")), lib_dir / "pick_trained.hfa")
    learned_go = saved.text[saved.text.index("    from Go learned"):]
    learned_go = learned_go[:learned_go.index("\n    }\n") + 7]
    (lib_dir / "pick_trained.hfa").unlink()
    (lib_dir / "pick.hfa").write_text(LIB.replace(
        "    from Go {\n        RandomDraw > 0.9 -> Left;\n    }\n", learned_go))
    library = load_library(lib_dir)
    assert library.ok, [d.message for d in library.errors]
    assert library.hfa("Pick").any_rules and "Go" in library.hfa("Pick").learned
    only_left = [e for e in _examples() if e.source == "Left"]
    trees = StateTrees(random_state=0).fit(only_left, library.hfa("Pick"))
    with pytest.raises(HitabError) as error:
        save_trained_hfa(library, "Pick", trees, lib_dir / "pick_trained.hfa")
    diagnostic = error.value.diagnostics[0]
    assert diagnostic.code == "L118" and "`Go`" in diagnostic.message
    assert "train `Go` too" in diagnostic.hint
    assert not (lib_dir / "pick_trained.hfa").exists()  # nothing written
