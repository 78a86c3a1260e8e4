"""The Level 1 controller demonstrated among other groups, against the one demonstrated alone.

Demonstrates ForageL1.ControlForage twice, each in its own temporary copy of library/forage
(the shipped library is not touched) and saved there as ControlForageTrained: as controller 0
of layout TrainL1Crowd (the three other groups running the hand-coded ControlForage:
``others_run``; what the shipped one is) and alone in TrainL1 (shipped until 2026-12-17). Then
runs exp1's Groups10x5 four ways on the batched engine: everything hand-coded (exp1's
groups-hand treatment); the agents' trained HFAs under the hand-coded ControlForage; and every
trained HFA standing in, with the TrainL1 ControlForageTrained and with the crowd-trained one.
Prints the demonstrations' counts, then per checkpoint the boxes collected (mean, median) and
how many controllers sit in Gather with no agent of theirs attached to a box (what the TrainL1
one gets stuck in, docs/experiments.md, Experiment 1).

    .venv/bin/python benchmarks/crowd_l1.py                          # 10 runs, 20,000 ticks
    .venv/bin/python benchmarks/crowd_l1.py --runs 10 --steps 100000 --demo-seed 2
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from hitab_dsl.demonstrators.forage_controllers import (  # noqa: E402
    demonstrate_control_forage_l1,
    demonstrate_control_forage_l1_crowd,
)
from hitab_dsl.engine.check import trained_stand_ins  # noqa: E402
from hitab_dsl.engine.simulation import Simulation  # noqa: E402
from hitab_dsl.learning.examples import ExampleKind  # noqa: E402
from hitab_dsl.model import load_library  # noqa: E402
from hitab_dsl.worlds.config import load_world_config  # noqa: E402

SHIPPED = ROOT / "library" / "forage"
CONFIG = SHIPPED / "worlds" / "exp1.toml"
GROUP = 5  # agents per Level 1 controller in Groups10x5


def demonstrate(folder: Path, seed: int,
                demonstrator=demonstrate_control_forage_l1_crowd) -> None:
    library = load_library(folder)
    start = time.perf_counter()
    demo = demonstrator(library, seed=seed)
    session = demo.session
    kinds = {k.value: sum(e.kind is k for e in session.examples) for k in ExampleKind}
    lost = sum(e.source == "Gather" and e.target == "Foraging" for e in session.examples)
    print(f"demonstration (seed {seed}): {session.tick} ticks "
          f"({time.perf_counter() - start:.0f} s), switches {demo.switches}, "
          f"mistakes {demo.mistakes}, corrections {demo.corrections}, examples {kinds}, "
          f"Gather -> Foraging examples {lost}", flush=True)
    session.save(new_name="ControlForageTrained", overwrite=True)


def stuck_in_gather(sim: Simulation) -> int:
    """Controllers whose top state is Gather while none of their agents holds a box. Reads the
    batched engine's controller arrays: recording every tick's records would be far slower."""
    engine = sim._batched
    assert engine is not None
    plan, runs, agents = engine.plan, engine.runs, engine.agents_per_run
    units, base = plan.levels[0].units, int(engine.levels[0][3])
    attached = engine.world.attached.reshape(runs, agents)
    count = 0
    for run in range(runs):
        for i in range(units):
            u = base + run * units + i
            node = int(engine.c_node[u, 0])
            state = plan.state_names[plan.tables[0][node, 0] + int(engine.c_state[u, 0])]
            if state == "Gather" and (attached[run, i * GROUP:(i + 1) * GROUP] < 0).all():
                count += 1
    return count


def measure(label: str, folder: Path, stand_ins: str, runs: int, steps: int, seed: int,
            checkpoints: list[int]) -> None:
    """``stand_ins``: "all" (every trained HFA), "agents" (the agents' only: the Level 1
    controller hand-coded) or "none" (exp1's hand-coded treatment)."""
    library = load_library(folder)
    substitute = trained_stand_ins(library)
    if stand_ins == "agents":
        substitute = {k: v for k, v in substitute.items() if not k.startswith("ForageL1.")}
    elif stand_ins == "none":
        substitute = {}
    sim = Simulation(library, load_world_config(CONFIG), layout="Groups10x5", seed=seed,
                     runs=runs, substitute=substitute or None, engine="batched")
    start = time.perf_counter()
    for checkpoint in checkpoints:
        sim.run(checkpoint - sim.tick)
        collected = sim.metric()[:, -1]
        print(f"{label:<36} tick {checkpoint:>7,}: collected mean {collected.mean():6.1f} "
              f"median {statistics.median(collected.tolist()):6.1f} "
              f"sd {np.std(collected, ddof=1):5.1f}; in Gather with nobody attached "
              f"{stuck_in_gather(sim):3d} of {runs * 10}  "
              f"({time.perf_counter() - start:.0f} s)", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=2011, help="master seed of the runs")
    parser.add_argument("--demo-seed", type=int, default=2)
    args = parser.parse_args(argv)
    checkpoints = sorted({c for c in (5_000, 10_000, 20_000, 50_000) if c < args.steps}
                         | {args.steps})
    with tempfile.TemporaryDirectory() as tmp:
        folder, alone = Path(tmp) / "crowd" / "forage", Path(tmp) / "alone" / "forage"
        for copy, demonstrator in ((folder, demonstrate_control_forage_l1_crowd),
                                   (alone, demonstrate_control_forage_l1)):
            shutil.copytree(SHIPPED, copy)
            demonstrate(copy, args.demo_seed, demonstrator)
        for label, where, stand_ins in (
                ("all hand-coded (exp1 groups-hand)", SHIPPED, "none"),
                ("trained agents, hand-coded L1", SHIPPED, "agents"),
                ("ControlForageTrained from TrainL1", alone, "all"),
                ("crowd-trained ControlForageTrained", folder, "all")):
            measure(label, where, stand_ins, args.runs, args.steps, args.seed, checkpoints)
    return 0


if __name__ == "__main__":
    sys.exit(main())
