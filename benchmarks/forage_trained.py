"""Trained Forage against hand-coded Forage in the 50-agent pymunk world (exp1).

Every agent runs the HFA (layout Swarm50-like); both HFAs get the same seeds. Prints the boxes
collected per seed, the medians and their ratio trained / hand-coded, and the totals' ratio
(the acceptance test, tests/test_forage_acceptance.py, asks for at least 0.8 of the total over
seeds 0 and 1, 6000 ticks).

    .venv/bin/python benchmarks/forage_trained.py                 # seeds 0-4, 6000 ticks
    .venv/bin/python benchmarks/forage_trained.py --seeds 0 1 --steps 3000
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from hitab_dsl.model import load_library  # noqa: E402
from hitab_dsl.runtime.interpreter import ReferenceInterpreter  # noqa: E402
from hitab_dsl.worlds.config import load_config  # noqa: E402
from hitab_dsl.worlds.forage import ForageWorld  # noqa: E402

CONFIG = ROOT / "library" / "forage" / "worlds" / "exp1.toml"


def collected(library, hfa: str, seed: int, steps: int) -> int:
    """Boxes ``hfa`` collects in ``steps`` ticks of exp1, world and run seeded from ``seed``."""
    world_seed, run_seed = np.random.SeedSequence(seed).spawn(2)
    world = ForageWorld(load_config(CONFIG), seed=world_seed)
    run = ReferenceInterpreter(library, hfa, world, seed=run_seed)
    for _ in range(steps):
        run.step()
    return world.collected


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--steps", type=int, default=6000)
    args = parser.parse_args(argv)
    library = load_library(ROOT / "library" / "forage")
    results = {"Forage": [], "ForageTrained": []}
    for seed in args.seeds:
        row = []
        for hfa in results:
            start = time.perf_counter()
            n = collected(library, hfa, seed, args.steps)
            results[hfa].append(n)
            row.append(f"{hfa} {n:3d} ({time.perf_counter() - start:.1f} s)")
        print(f"seed {seed}: " + ", ".join(row), flush=True)
    hand = statistics.median(results["Forage"])
    trained = statistics.median(results["ForageTrained"])
    print(f"median over {len(args.seeds)} seeds, {args.steps} ticks: hand-coded {hand}, "
          f"trained {trained}, ratio {trained / hand if hand else float('nan'):.2f}")
    total_hand, total_trained = sum(results["Forage"]), sum(results["ForageTrained"])
    print(f"total: hand-coded {total_hand}, trained {total_trained}, ratio "
          f"{total_trained / total_hand if total_hand else float('nan'):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
