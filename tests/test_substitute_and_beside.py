"""Saving trained HFAs: states rebound to trained sub-behaviors (`substitute`, `--use`,
L113-L116), and trained controller HFAs saved beside the original in their controller block
(L117)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.demonstrators.forage import demonstrate_return_with_box
from hitab_dsl.diagnostics import HitabError
from hitab_dsl.learning.examples import Example
from hitab_dsl.learning.export import check_substitute, save_trained_hfa
from hitab_dsl.learning.fit import StateTrees
from hitab_dsl.learning.traces import make_header, write_trace
from hitab_dsl.model import load_library

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"


@pytest.fixture
def forage(tmp_path: Path) -> Path:
    """A copy of the forage library with GotoTrained and WanderTrained only."""
    folder = tmp_path / "forage"
    shutil.copytree(LIBRARY, folder, ignore=shutil.ignore_patterns(
        "return_with_box_trained.hfa", "forage_trained.hfa"))
    return folder


def run(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def train_rwb(forage: Path, *uses: str) -> list[str]:
    return ["train", str(forage), "--hfa", "ReturnWithBox", "--traces",
            str(forage / "traces" / "return_with_box.jsonl"), "-o",
            str(forage / "rwb_trained.hfa"), *(a for u in uses for a in ("--use", u))]


# ---- substitution -------------------------------------------------------------------------


def test_use_rebinds_the_states_and_imports_the_substitute(forage: Path, capsys) -> None:
    code, _, err = run(capsys, *train_rwb(forage, "Goto=GotoTrained"))
    assert code == 0, err
    text = (forage / "rwb_trained.hfa").read_text(encoding="utf-8")
    assert 'import "forager.hfa";\nimport "goto_trained.hfa";\n' in text
    assert "state Approach: GotoTrained(NearestVisibleBox);" in text
    assert "state Haul: GotoTrained(Deposit);" in text
    assert "States running `Goto` run `GotoTrained`" in text
    library = load_library(forage)
    assert library.ok and not [d for d in library.diagnostics if "rwb" in d.path]
    trained = library.hfa("ReturnWithBoxTrained")
    assert trained.states["Haul"].behavior == "GotoTrained"
    # The same inputs, the same bytes.
    first = (forage / "rwb_trained.hfa").read_bytes()
    assert run(capsys, *train_rwb(forage, "Goto=GotoTrained"))[0] == 0
    assert (forage / "rwb_trained.hfa").read_bytes() == first


@pytest.mark.parametrize("use, code, words", [
    ("Nope=GotoTrained", "L113", "no state of `ReturnWithBox` runs an HFA `Nope`"),
    ("Goto=GotoTrianed", "L114", "did you mean `GotoTrained`?"),
    ("Goto=Wander", "L115", "takes (no parameters)"),
    ("Goto=ReturnWithBox", "L114", "the same HFA or the HFA itself"),
])
def test_bad_substitutions_are_diagnostics(forage: Path, capsys, use, code, words) -> None:
    status, _, err = run(capsys, *train_rwb(forage, use))
    assert status == 1 and f"error[{code}]" in err and words in err, err
    assert "Traceback" not in err and not (forage / "rwb_trained.hfa").exists()
    assert "forager.hfa:" in err  # a place in the library


def test_a_substitute_must_raise_the_flags_the_parent_reads(forage: Path) -> None:
    library = load_library(forage)
    [d] = check_substitute(library, "Forage", {"ReturnWithBox": "Wander"})
    assert d.code == "L116" and "`done`" in d.message and "`failed`" in d.message
    assert d.span.line == library.hfa("Forage").states["Fetch"].span.line
    # A substitute raising them passes; so does one for a flag nobody reads.
    assert check_substitute(library, "Forage", {"ReturnWithBox": "ReturnWithBox"})[0].code \
        == "L114"
    assert check_substitute(library, "Forage", {"Wander": "WanderTrained"}) == []


@pytest.mark.parametrize("use", ["Goto", "=GotoTrained", "Goto="])
def test_malformed_use_is_a_usage_error(forage: Path, capsys, use) -> None:
    status, _, err = run(capsys, *train_rwb(forage, use))
    assert status == 2 and "OLD=NEW" in err


def test_a_session_demonstrates_with_the_substitute_running(forage: Path) -> None:
    library = load_library(forage)
    demo = demonstrate_return_with_box(library, seed=7, substitute={"Goto": "GotoTrained"})
    session = demo.session
    stacks = {tuple(level.hfa for level in r.levels)
              for r in [session.last_record.agents[0]]}
    assert session._compiled.hfa.states["Haul"].behavior == "GotoTrained"
    assert all(len(s) >= 1 for s in stacks)
    assert session.trace_header().notes == "demonstrated running Goto=GotoTrained"
    assert {e.hfa for e in session.examples} == {"ReturnWithBox"}  # the original's trace
    saved = session.save(forage / "rwb_trained.hfa")
    assert saved.substitute == (("Goto", "GotoTrained"),)
    assert "GotoTrained(Deposit)" in saved.text
    with pytest.raises(HitabError) as error:
        type(session)(library, "ReturnWithBox", session.world, substitute={"Goto": "Nope"})
    assert error.value.diagnostics[0].code == "L114"


# ---- controller HFAs saved beside the original --------------------------------------------


CONTROL = "ForageL1.ControlForage"


def controller_trees(library, n: int = 60, seed: int = 0) -> StateTrees:
    rng = np.random.default_rng(seed)
    examples = []
    for i in range(n):
        attached, finished, share = float(rng.random() < 0.5), float(rng.random() < 0.2), \
            float(rng.random())
        source = ("Foraging", "Gather", "Haul")[i % 3]
        if source == "Foraging":
            target = "Gather" if attached else "Foraging"
        elif source == "Gather":
            target = "Haul" if share >= 0.8 else "Gather"
        else:
            target = "Release" if finished else "Haul"
        examples.append(Example(i, i, 0, CONTROL, {}, source, target,
                                {"SomeoneIsAttachedToABox": attached,
                                 "SomeoneIsFinished": finished, "ShareAtHeldBox": share}))
    return StateTrees(random_state=0).fit(examples, library.hfa(CONTROL))


def test_a_controller_hfa_is_saved_beside_the_original(forage: Path) -> None:
    library = load_library(forage)
    before = (forage / "controllers.hfa").read_text(encoding="utf-8")
    saved = save_trained_hfa(library, CONTROL, controller_trees(library), None,
                             new_name="ControlForageTrained")
    assert saved.path == forage / "controllers.hfa"
    text = (forage / "controllers.hfa").read_text(encoding="utf-8")
    # Right after the original, inside ForageL1; ForageLN untouched; comments kept.
    l1 = text[text.index("controller ForageL1"):text.index("controller ForageLN")]
    assert l1.index("hfa ControlForage {") < l1.index("hfa ControlForageTrained {") \
        < l1.index("hfa ReturnWithBox {")
    ln = before[before.index("controller ForageLN"):]
    assert text[text.index("controller ForageLN"):] == ln  # ForageLN untouched
    for line in before.splitlines():
        if line.strip().startswith("//"):
            assert line.strip() in text, line
    reloaded = load_library(forage)
    assert reloaded.errors == [] and "ControlForageTrained" in reloaded.controllers["ForageL1"].hfas
    assert reloaded.hfa("ForageL1.ControlForageTrained").learned
    # Again: the earlier declaration is replaced, byte for byte the same file.
    again = save_trained_hfa(reloaded, CONTROL, controller_trees(reloaded), None,
                             new_name="ControlForageTrained")
    assert again.text == text
    assert (forage / "controllers.hfa").read_text(encoding="utf-8") == text
    assert l1.count("hfa ControlForageTrained {") == 1  # replaced, not added again


@pytest.mark.parametrize("name, words", [
    ("ControlForage", "the HFA being trained"),
    ("ReturnWithBox", "controller `ForageL1`'s HFA `ReturnWithBox`"),
    ("Wander", "the HFA `Wander`"),
    ("ShareAtHeldBox", "feature `ShareAtHeldBox`"),
    ("forward", "the behavior `Forward`"),
    ("Groups10x5", "layout `Groups10x5`"),
])
def test_a_clashing_beside_name_is_refused(forage: Path, name, words) -> None:
    library = load_library(forage)
    before = (forage / "controllers.hfa").read_bytes()
    with pytest.raises(HitabError) as error:
        save_trained_hfa(library, CONTROL, controller_trees(library), None, new_name=name)
    [d] = error.value.diagnostics
    assert d.code == "L117" and words in d.message, d.message
    assert (forage / "controllers.hfa").read_bytes() == before


def test_hitab_train_saves_a_controller_hfa_beside_the_original(forage: Path, tmp_path: Path,
                                                                capsys) -> None:
    library = load_library(forage)
    trees = controller_trees(library)
    trace = tmp_path / "control.jsonl"
    examples = sorted((e for state in ("Foraging", "Gather", "Haul")
                       for e in trees.examples_[state]), key=lambda e: e.id)
    write_trace(trace, make_header(library, CONTROL), examples)
    args = ["train", str(forage), "--hfa", CONTROL, "--traces", str(trace),
            "--name", "ControlForageTrained"]
    code, _, err = run(capsys, *args)
    assert code == 0, err
    assert "controllers.hfa" in err
    first = (forage / "controllers.hfa").read_bytes()
    assert run(capsys, *args)[0] == 0
    assert (forage / "controllers.hfa").read_bytes() == first
    assert main(["validate", str(forage)]) == 0
    # With -o it is still refused: a controller cannot be reopened in another file.
    code, _, err = run(capsys, *args, "-o", str(forage / "c.hfa"))
    assert code == 1 and "error[L110]" in err
