"""The committed trained HFAs of the forage library (tools/make_trained_library.py) are what
`hitab train` makes from the committed traces, and the library stays clean with them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.model import load_library

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"
TRAINED = {"goto": "Goto", "wander": "Wander", "return_with_box": "ReturnWithBox",
           "forage": "Forage"}
# In dependency order (tools/make_trained_library.py): the trained sub-behaviors each runs.
ORDER = ["goto", "wander", "return_with_box", "forage"]
USES = {"return_with_box": {"Goto": "GotoTrained"},
        "forage": {"Wander": "WanderTrained", "ReturnWithBox": "ReturnWithBoxTrained"}}


def _examples(stem: str) -> list[dict]:
    lines = (LIBRARY / "traces" / f"{stem}.jsonl").read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines[1:]]


@pytest.mark.parametrize("stem", sorted(TRAINED))
def test_retraining_gives_the_committed_file(stem: str, tmp_path: Path) -> None:
    # A copy of the library without this trained file and those made after it, so the output
    # imports the same files by the same relative paths and no name clashes with the committed
    # trained HFA; the trained sub-behaviors it runs (--use) are there.
    folder = tmp_path / "forage"
    later = [f"{s}_trained.hfa" for s in ORDER[ORDER.index(stem):]]
    shutil.copytree(LIBRARY, folder, ignore=shutil.ignore_patterns(*later))
    out = folder / f"{stem}_trained.hfa"
    uses = [a for old, new in USES.get(stem, {}).items() for a in ("--use", f"{old}={new}")]
    code = main(["train", str(folder), "--hfa", TRAINED[stem],
                 "--traces", str(folder / "traces" / f"{stem}.jsonl"),
                 "-o", str(out), "--name", f"{TRAINED[stem]}Trained", *uses])
    assert code == 0
    assert out.read_bytes() == (LIBRARY / f"{stem}_trained.hfa").read_bytes()


CONTROLLERS = {"control_forage_l1": "ForageL1.ControlForage",
               "control_forage_ln": "ForageLN.ControlForage"}


@pytest.mark.parametrize("stem", sorted(CONTROLLERS))
def test_retraining_a_controller_gives_the_committed_file(stem: str, tmp_path: Path) -> None:
    # Saved beside the original in its controller block: retraining on a copy replaces the
    # earlier trained declaration of that name, and the file comes out byte for byte the same.
    folder = tmp_path / "forage"
    shutil.copytree(LIBRARY, folder)
    hfa = CONTROLLERS[stem]
    code = main(["train", str(folder), "--hfa", hfa,
                 "--traces", str(folder / "traces" / f"{stem}.jsonl"),
                 "--name", f"{hfa.split('.')[-1]}Trained"])
    assert code == 0
    assert (folder / "controllers.hfa").read_bytes() == (LIBRARY / "controllers.hfa").read_bytes()
    trained = load_library(folder).hfa(f"{hfa}Trained")
    assert trained.learned, "no learned transitions"


@pytest.mark.parametrize("stem", sorted({**TRAINED, **CONTROLLERS}))
def test_committed_traces_check_and_are_not_stale(stem: str) -> None:
    # The trained files sit beside forager.hfa; the trace header hashes only the HFA's
    # dependency closure, so they do not make the traces stale.
    assert main(["traces", "check", "--library", str(LIBRARY),
                 str(LIBRARY / "traces" / f"{stem}.jsonl")]) == 0


@pytest.mark.parametrize("stem", ["goto", "wander"])
def test_few_switches(stem: str) -> None:
    switches = sum(e["kind"] == "switch" for e in _examples(stem))
    assert 0 < switches <= 30


def test_trained_library_validates_cleanly() -> None:
    library = load_library(LIBRARY)
    assert not library.diagnostics, [f"{d.location()} {d.message}" for d in library.diagnostics]
    for stem, hfa in TRAINED.items():
        assert library.hfa(f"{hfa}Trained").learned
    assert main(["validate", str(ROOT / "library")]) == 0
    assert main(["fmt", "--check", str(ROOT / "library")]) == 0


def test_trained_hfas_run_trained_sub_behaviors() -> None:
    library = load_library(LIBRARY)
    runs = {name: {s.behavior for s in library.hfa(name).states.values()
                   if s.behavior_kind == "hfa"}
            for name in ("ReturnWithBoxTrained", "ForageTrained")}
    assert runs == {"ReturnWithBoxTrained": {"GotoTrained"},
                    "ForageTrained": {"WanderTrained", "ReturnWithBoxTrained"}}


# ---- what the demonstrations had to show (a swarm takes boxes and hides them) --------------


def _tiny_run(hfa: str, seed: int, **config):
    from hitab_dsl.runtime.interpreter import ARGMAX, ReferenceInterpreter
    from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

    world = TinyWorld(TinyConfig(agents=1, seed=seed, **config))
    return world, ReferenceInterpreter(load_library(LIBRARY), hfa, world, seed=seed,
                                       leaves=ARGMAX)


def test_trained_return_with_box_gives_up_and_recovers_a_lost_box() -> None:
    world, run = _tiny_run("ReturnWithBoxTrained", 3, boxes=1, size=40.0, speed=0.1, turn=0.1)
    world.boxes[0] = world.position[0] + 20.0 * (world.position[0] < 20) - 10.0  # out of sight
    assert "failed" in run.step().agents[0].flags  # no box in sight: GiveUp
    world.boxes[0] = world.position[0] + 6.0 * np.array([np.cos(world.heading[0]),
                                                         np.sin(world.heading[0])])
    for _ in range(200):  # a box in sight: approach it and grab it
        run.step()
        if world.holder[0] == 0:
            break
    run.step()
    assert world.holder[0] == 0 and run.stack(0)[0] == "Haul"
    world.take_box(0, tuple(world.position[0] + 7.0))  # someone else takes it, still in sight
    run.step()
    assert run.stack(0)[0] == "Approach"


def test_trained_forage_leaves_fetch_when_the_box_is_gone() -> None:
    world, run = _tiny_run("ForageTrained", 5, boxes=1, size=60.0)
    world.boxes[0] = world.position[0]
    run.step()
    run.step()
    assert run.stack(0)[0] == "Fetch"
    world.take_box(0, (59.0, 59.0) if world.position[0].sum() < 60 else (1.0, 1.0))
    run.step()
    run.step()
    assert run.stack(0)[0] == "Search"  # and it stays searching while it sees no box
    assert all(run.step().agents[0].states[0] == "Search" for _ in range(50))


def test_the_goto_demonstration_regenerates_its_committed_trace(tmp_path: Path) -> None:
    """The scripted demonstrators record by the paper's rule whatever a session's default
    (the shipped traces are the paper's reproduction, named by hash in the trained files): a
    demonstration writes its committed trace again, header included, byte for byte."""
    from hitab_dsl.demonstrators.forage import SHIPPED_RECORDING, demonstrate_goto
    from hitab_dsl.learning.recording import DEFAULT_RECORDING, PAPER

    assert SHIPPED_RECORDING == PAPER and DEFAULT_RECORDING != PAPER
    demo = demonstrate_goto(load_library(LIBRARY), seed=3)  # tools/make_trained_library.py
    assert demo.session.recording == PAPER
    demo.session.write_trace(tmp_path / "goto.jsonl")
    committed = LIBRARY / "traces" / "goto.jsonl"
    assert (tmp_path / "goto.jsonl").read_bytes() == committed.read_bytes()
