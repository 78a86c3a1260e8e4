"""Regenerate the forage library's trained HFAs from scripted demonstrations.

First the agents' HFAs, then the controllers', one level at a time (paper section 3).

Runs the four demonstrators of :mod:`hitab_dsl.demonstrators.forage` with fixed seeds in the
tiny world, in dependency order (Goto and Wander; then ReturnWithBox running GotoTrained; then
Forage running WanderTrained and ReturnWithBoxTrained), writes each session's trace to
``library/forage/traces/<hfa>.jsonl``, then trains ``library/forage/<hfa>_trained.hfa`` from
that trace with the ``hitab train`` command line (``--name <Hfa>Trained``, and ``--use`` for
the trained sub-behaviors it runs). Then the controllers of
:mod:`hitab_dsl.demonstrators.forage_controllers`, in the pymunk world: the Level 1
ControlForage over agents running their trained HFAs, the Level N one over trained Level 1
controllers, each beside others of its level that run the hand-coded controller; each is saved
beside the original in its controller block of controllers.hfa (``hitab train`` without
``-o``). Deterministic: running it again gives the same files.

    .venv/bin/python tools/make_trained_library.py
"""

from __future__ import annotations

import sys
from pathlib import Path

from hitab_dsl.cli.main import main as hitab
from hitab_dsl.demonstrators.forage import (
    demonstrate_forage,
    demonstrate_goto,
    demonstrate_return_with_box,
    demonstrate_wander,
)
from hitab_dsl.demonstrators.forage_controllers import (
    demonstrate_control_forage_l1_crowd,
    demonstrate_control_forage_ln_crowd,
)
from hitab_dsl.learning.examples import ExampleKind
from hitab_dsl.model import load_library

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"

# (HFA, file stem, demonstrator, seed, substitutes), in dependency order: an HFA is
# demonstrated, and its trained version saved, running the trained sub-behaviors made before it.
# Append new demonstrations at the end (or after what they run).
DEMONSTRATIONS = [
    ("Goto", "goto", demonstrate_goto, 3, {}),
    ("Wander", "wander", demonstrate_wander, 5, {}),
    ("ReturnWithBox", "return_with_box", demonstrate_return_with_box, 7,
     {"Goto": "GotoTrained"}),
    ("Forage", "forage", demonstrate_forage, 11,
     {"Wander": "WanderTrained", "ReturnWithBox": "ReturnWithBoxTrained"}),
]

# (controller HFA, trace stem, demonstrator, seed, substitutes), after the agents, lower levels
# first. The trained HFA is saved as `<Name>Trained` beside the original in its controller.
# Each level is taught in a crowd, beside others of its level running the hand-coded controller
# (layouts TrainL1Crowd, TrainLNCrowd): alone, a group never loses the box it gathers at and a
# hierarchy never the big box it converges on, so a controller taught alone (TrainL1, TrainLN)
# never learns to give up, and in the experiments it stays stuck (docs/experiments.md).
CONTROLLER_DEMONSTRATIONS = [
    ("ForageL1.ControlForage", "control_forage_l1", demonstrate_control_forage_l1_crowd, 2, {}),
    ("ForageLN.ControlForage", "control_forage_ln", demonstrate_control_forage_ln_crowd, 2, {}),
]


def _run(args: list[str]) -> None:
    try:
        code = hitab(args)
    except SystemExit as exit_:  # click in standalone mode
        code = exit_.code
    if code not in (0, None):
        raise SystemExit(f"hitab {' '.join(args)}: exit {code}")


def main() -> int:
    return regenerate(LIBRARY, DEMONSTRATIONS, CONTROLLER_DEMONSTRATIONS)


def regenerate(folder: Path, agents: list, controllers: list) -> int:
    """Demonstrate and train, in order, each agent HFA (saved as ``<stem>_trained.hfa``) and
    then each controller HFA (saved beside its original), every one on the library as trained
    so far; each entry is (HFA, trace stem, demonstrator, seed, substitutes)."""
    # The trained agent files are outputs: remove the old ones so the library loads without
    # them (their names would clash with the new ones). The traces do not depend on them.
    # Trained controller HFAs are replaced in place by the save beside the original.
    for _, stem, _, _, _ in agents:
        (folder / f"{stem}_trained.hfa").unlink(missing_ok=True)
    (folder / "traces").mkdir(exist_ok=True)
    for entry in agents:
        _demonstrate_and_train(folder, *entry, train_args)
    for entry in controllers:
        _demonstrate_and_train(folder, *entry, controller_train_args)
    return 0


def _demonstrate_and_train(folder: Path, hfa: str, stem: str, demonstrate, seed: int,
                           substitute: dict[str, str], command) -> None:
    library = load_library(folder)  # with the trained HFAs saved so far
    if not library.ok:
        raise SystemExit(f"{folder}: the library has errors (hitab validate)")
    kwargs = {"substitute": substitute} if substitute else {}
    demo = demonstrate(library, seed=seed, **kwargs)
    trace = folder / "traces" / f"{stem}.jsonl"
    demo.session.write_trace(trace, overwrite=True)  # regenerating: the trace is an output
    kinds = {k: sum(e.kind is k for e in demo.session.examples) for k in ExampleKind}
    print(f"{hfa}: seed {seed}, {demo.session.tick} ticks, "
          + ", ".join(f"{n} {k.value}" for k, n in kinds.items())
          + f", {demo.mistakes} mistake(s) unlearned -> {trace.relative_to(ROOT)}")
    _run(command(hfa, stem, substitute, folder))


def train_args(hfa: str, stem: str, substitute: dict[str, str], library: Path) -> list[str]:
    """The `hitab train` command line that makes ``<stem>_trained.hfa`` from its trace."""
    return (["train", str(library), "--hfa", hfa,
             "--traces", str(library / "traces" / f"{stem}.jsonl"),
             "-o", str(library / f"{stem}_trained.hfa"), "--name", f"{hfa}Trained"]
            + [a for old, new in substitute.items() for a in ("--use", f"{old}={new}")])


def controller_train_args(hfa: str, stem: str, substitute: dict[str, str],
                          library: Path) -> list[str]:
    """The `hitab train` command line that saves ``<Name>Trained`` beside controller HFA
    ``hfa`` (``Controller.Name``) in its controller block, from its trace."""
    return (["train", str(library), "--hfa", hfa,
             "--traces", str(library / "traces" / f"{stem}.jsonl"),
             "--name", f"{hfa.split('.')[-1]}Trained"]
            + [a for old, new in substitute.items() for a in ("--use", f"{old}={new}")])


if __name__ == "__main__":
    sys.exit(main())
