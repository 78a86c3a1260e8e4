"""Boxes collected by the paper's hierarchies of section 5.1, hand-coded and trained.

Runs each layout of library/forage/layouts.hfa on its experiment's world for a short, seeded
run with the reference interpreter, once with the hand-coded HFAs and once with every trained
HFA standing in for its original (agents, Level 1 and Level N controllers), and prints the boxes
collected per seed, the medians and the ratios to the swarm. The full experiments (100 runs x
100,000 steps) are the later batched engine's job; this is a quick look at the same comparison.

    .venv/bin/python benchmarks/forage_layouts.py                       # exp1 and exp2, 3 seeds
    .venv/bin/python benchmarks/forage_layouts.py --steps 3000 --seeds 0 1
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
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter  # noqa: E402
from hitab_dsl.runtime.interpreter import Program  # noqa: E402
from hitab_dsl.worlds.config import load_config  # noqa: E402
from hitab_dsl.worlds.forage import ForageWorld  # noqa: E402

LIBRARY = ROOT / "library" / "forage"
TREATMENTS = {"exp1": ("Swarm50", "Groups10x5"), "exp2": ("Swarm50", "Groups10x5",
                                                           "TwoLevel2x5x5")}
TRAINED = {"Forage": "ForageTrained", "Goto": "GotoTrained",
           "ReturnWithBox": "ReturnWithBoxTrained", "Wander": "WanderTrained",
           "ForageL1.ControlForage": "ForageL1.ControlForageTrained",
           "ForageLN.ControlForage": "ForageLN.ControlForageTrained"}


def collected(program: Program, experiment: str, layout: str, seed: int, steps: int) -> int:
    world_seed, run_seed = np.random.SeedSequence(seed).spawn(2)
    world = ForageWorld(load_config(LIBRARY / "worlds" / f"{experiment}.toml"), seed=world_seed)
    run = HierarchyInterpreter(program, layout, world, seed=run_seed)
    for _ in range(steps):
        run.step()
    return world.collected


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--experiments", nargs="+", default=sorted(TREATMENTS))
    args = parser.parse_args(argv)
    library = load_library(LIBRARY)
    for experiment in args.experiments:
        for label, substitute in (("hand-coded", {}), ("trained", TRAINED)):
            medians = {}
            for layout in TREATMENTS[experiment]:
                start = time.perf_counter()
                counts = [collected(Program(library, substitute=substitute), experiment,
                                    layout, seed, args.steps) for seed in args.seeds]
                medians[layout] = statistics.median(counts)
                print(f"{experiment} {label:10s} {layout:14s} boxes {counts} median "
                      f"{medians[layout]:g} ({time.perf_counter() - start:.0f} s)", flush=True)
            print(f"{experiment} {label:10s} median ratio to the swarm: "
                  f"{ratios_to_swarm(medians, TREATMENTS[experiment][0])}", flush=True)
    return 0


def ratios_to_swarm(medians: dict[str, float], swarm: str) -> str:
    """``Groups10x5 2.00, ...``; a swarm that collected nothing gives no ratio, and says so."""
    base = medians[swarm]
    if not base:
        return (f"none: the swarm ({swarm}) collected 0 boxes (medians: "
                + ", ".join(f"{k} {v:g}" for k, v in medians.items()) + ")")
    return ", ".join(f"{k} {v / base:.2f}" for k, v in medians.items())


if __name__ == "__main__":
    sys.exit(main())
