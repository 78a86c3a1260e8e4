"""The trained forage library against the hand-coded one where it counts: the 50-agent world
of experiment 1 (library/forage/worlds/exp1.toml), every agent running the HFA.

Acceptance: trained Forage (ForageTrained, running WanderTrained and ReturnWithBoxTrained,
which runs GotoTrained; all trained in the tiny world by tools/make_trained_library.py)
collects at least 80% of what hand-coded Forage collects on a short seeded run; both get the
same seeds. ``benchmarks/forage_trained.py`` measures the same over more seeds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import ReferenceInterpreter
from hitab_dsl.worlds.config import load_config
from hitab_dsl.worlds.forage import ForageWorld

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "library" / "forage" / "worlds" / "exp1.toml"
SEEDS = (0, 1)
TICKS = 6000


def collected(library, hfa: str, seed: int, ticks: int) -> int:
    """Boxes ``hfa`` collects in ``ticks`` ticks of exp1, world and run seeded from ``seed``
    (as benchmarks/forage_trained.py seeds them)."""
    world_seed, run_seed = np.random.SeedSequence(seed).spawn(2)
    world = ForageWorld(load_config(CONFIG), seed=world_seed)
    run = ReferenceInterpreter(library, hfa, world, seed=run_seed)
    for _ in range(ticks):
        run.step()
    return world.collected


@pytest.mark.slow
def test_trained_forage_collects_at_least_80_percent_of_hand_coded() -> None:
    library = load_library(ROOT / "library" / "forage")
    hand = [collected(library, "Forage", seed, TICKS) for seed in SEEDS]
    trained = [collected(library, "ForageTrained", seed, TICKS) for seed in SEEDS]
    # The run is long enough for the hand-coded swarm to collect a meaningful number.
    assert sum(hand) >= 8, hand
    assert sum(trained) >= 0.8 * sum(hand), f"trained {trained} against hand-coded {hand}"
