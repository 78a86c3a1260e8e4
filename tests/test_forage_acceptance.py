"""The trained forage library against the hand-coded one where it counts: the 50-agent world
of experiment 1 (library/forage/worlds/exp1.toml), every agent running the HFA.

Acceptance: trained Forage (ForageTrained, running WanderTrained and ReturnWithBoxTrained,
which runs GotoTrained; all trained in the tiny world by tools/make_trained_library.py)
collects at least 80% of what hand-coded Forage collects on a short seeded run; both get the
same seeds. The runs go through the batched engine (tests/test_engine.py checks it gives the
reference interpreter's records), all seeds of one HFA in one batch.
``benchmarks/forage_trained.py`` measures the same over more seeds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.engine import BatchedEngine
from hitab_dsl.model import load_library
from hitab_dsl.worlds.config import load_config
from hitab_dsl.worlds.forage import ForageRuns

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "library" / "forage" / "worlds" / "exp1.toml"
SEEDS = (0, 1, 2, 3, 4, 5)
TICKS = 6000


def collected(library, hfa: str, seeds, ticks: int) -> list[int]:
    """Boxes ``hfa`` collects in ``ticks`` ticks of exp1 for each seed, world and run seeded
    from it (as benchmarks/forage_trained.py seeds them)."""
    pairs = [np.random.SeedSequence(seed).spawn(2) for seed in seeds]
    world = ForageRuns(load_config(CONFIG), [w for w, _ in pairs])
    engine = BatchedEngine(library, world, hfa=hfa, seeds=[r for _, r in pairs])
    engine.run(ticks)
    return [int(c) for c in world.collected]


@pytest.mark.slow
def test_trained_forage_collects_at_least_80_percent_of_hand_coded() -> None:
    library = load_library(ROOT / "library" / "forage")
    hand = collected(library, "Forage", SEEDS, TICKS)
    trained = collected(library, "ForageTrained", SEEDS, TICKS)
    # The run is long enough for the hand-coded swarm to collect a meaningful number.
    assert sum(hand) >= 4 * len(SEEDS), hand
    assert sum(trained) >= 0.8 * sum(hand), f"trained {trained} against hand-coded {hand}"
