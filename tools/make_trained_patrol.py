"""Regenerate the patrol library's trained robot HFAs from scripted demonstrations.

Runs the demonstrators of :mod:`hitab_dsl.demonstrators.patrol` with fixed seeds in small
patrol-world scenes, bottom-up (Servo, Scatter, RunAway; then Attack running ServoTrained and
Disperse running ScatterTrained; then Patrol running DisperseTrained and AttackTrained),
writes each session's trace to ``library/patrol/traces/<stem>.jsonl``, then trains
``library/patrol/<stem>_trained.hfa`` from it with the ``hitab train`` command line
(``--name <Hfa>Trained``, ``--use`` for the trained sub-behaviors). After the robots, the patrol
controller (:mod:`hitab_dsl.demonstrators.patrol_controller`, over the trained robots):
CollectivePatrol, then CollectivePatrolAndDefer running the trained CollectivePatrol, each
saved as ``<Name>Trained`` beside the original in ``controller.hfa``. The command lines are
those of tools/make_trained_library.py (the forage library's). Deterministic: running it
again gives the same files.

    .venv/bin/python tools/make_trained_patrol.py
"""

from __future__ import annotations

import sys
from pathlib import Path

from make_trained_library import regenerate  # this folder, on sys.path as a script

from hitab_dsl.demonstrators.patrol import DEMONSTRATIONS
from hitab_dsl.demonstrators.patrol_controller import (
    demonstrate_collective_patrol,
    demonstrate_collective_patrol_and_defer,
)

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "patrol"
#: The controller demonstrations, (HFA, trace stem, demonstrator, seed, substitutes), in order:
#: each runs on the library as trained so far (the trained robots, the trained controllers).
CONTROLLERS = [
    ("PatrolController.CollectivePatrol", "control_patrol", demonstrate_collective_patrol, 1,
     {}),
    ("PatrolController.CollectivePatrolAndDefer", "control_patrol_and_defer",
     demonstrate_collective_patrol_and_defer, 1,
     {"CollectivePatrol": "CollectivePatrolTrained"}),
]


def main() -> int:
    return regenerate(LIBRARY, DEMONSTRATIONS, CONTROLLERS)


if __name__ == "__main__":
    sys.exit(main())
