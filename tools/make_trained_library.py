"""Regenerate the forage library's trained HFAs from scripted demonstrations.

Runs the four demonstrators of :mod:`hitab_dsl.demonstrators.forage` with fixed seeds in the
tiny world, in dependency order (Goto and Wander; then ReturnWithBox running GotoTrained; then
Forage running WanderTrained and ReturnWithBoxTrained), writes each session's trace to
``library/forage/traces/<hfa>.jsonl``, then trains ``library/forage/<hfa>_trained.hfa`` from
that trace with the ``hitab train`` command line (``--name <Hfa>Trained``, and ``--use`` for
the trained sub-behaviors it runs). Deterministic: running it again gives the same files.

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


def _run(args: list[str]) -> None:
    try:
        code = hitab(args)
    except SystemExit as exit_:  # click in standalone mode
        code = exit_.code
    if code not in (0, None):
        raise SystemExit(f"hitab {' '.join(args)}: exit {code}")


def main() -> int:
    # The trained files are outputs: remove the old ones so the library loads without them
    # (their names would clash with the new ones). The traces do not depend on them.
    for _, stem, _, _, _ in DEMONSTRATIONS:
        (LIBRARY / f"{stem}_trained.hfa").unlink(missing_ok=True)
    (LIBRARY / "traces").mkdir(exist_ok=True)
    for hfa, stem, demonstrate, seed, substitute in DEMONSTRATIONS:
        library = load_library(LIBRARY)  # with the trained HFAs saved so far
        if not library.ok:
            raise SystemExit(f"{LIBRARY}: the library has errors (hitab validate)")
        kwargs = {"substitute": substitute} if substitute else {}
        demo = demonstrate(library, seed=seed, **kwargs)
        trace = LIBRARY / "traces" / f"{stem}.jsonl"
        demo.session.write_trace(trace)
        kinds = {k: sum(e.kind is k for e in demo.session.examples) for k in ExampleKind}
        print(f"{hfa}: seed {seed}, {demo.session.tick} ticks, "
              + ", ".join(f"{n} {k.value}" for k, n in kinds.items())
              + f", {demo.mistakes} mistake(s) unlearned -> {trace.relative_to(ROOT)}")
        _run(train_args(hfa, stem, substitute, LIBRARY))
    return 0


def train_args(hfa: str, stem: str, substitute: dict[str, str], library: Path) -> list[str]:
    """The `hitab train` command line that makes ``<stem>_trained.hfa`` from its trace."""
    return (["train", str(library), "--hfa", hfa,
             "--traces", str(library / "traces" / f"{stem}.jsonl"),
             "-o", str(library / f"{stem}_trained.hfa"), "--name", f"{hfa}Trained"]
            + [a for old, new in substitute.items() for a in ("--use", f"{old}={new}")])


if __name__ == "__main__":
    sys.exit(main())
