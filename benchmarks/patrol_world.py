"""Benchmark: one step of the patrol world (hitab_dsl/worlds/patrol.py), and one tick of the
library on it.

World step: every feature the library reads, for all four robots (the three sonar groups, which
cast 12 pymunk segment queries per robot, and X and Size of the four colours, with a line of
sight query per blob in view), ``act`` for all robots and ``advance()`` (velocities written
with pymunk.batch, two pymunk substeps, positions read back). Then a full tick of each layout
of library/patrol (HierarchyInterpreter: the controller, the robots' automata and the world).
Medians over ``--runs`` runs of ``--steps`` steps each; printed, never asserted.

    .venv/bin/python benchmarks/patrol_world.py
    .venv/bin/python benchmarks/patrol_world.py --steps 2000 --runs 7
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from hitab_dsl.model import load_library
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.worlds.config import load_world_config
from hitab_dsl.worlds.patrol import PatrolWorld

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "library" / "patrol" / "worlds" / "patrol.toml"


def world_step_seconds(steps: int, seed: int) -> tuple[float, float, float]:
    """Seconds per step: (whole step, sensing part, act+advance part)."""
    world = PatrolWorld(load_world_config(CONFIG), seed=seed)
    robots = np.arange(world.agent_count)
    sense = act = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        front = world.feature("FrontLeft", (), robots)
        world.feature("FrontRight", (), robots)
        world.feature("Rear", (), robots)
        for target in ("Teammate", "Intruder", "Boss", "HomeBase"):
            world.feature("X", (target,), robots)
            world.feature("Size", (target,), robots)
        t1 = time.perf_counter()
        world.act("Forwards", (), robots[front >= 0.7])
        world.act("Left", (), robots[front < 0.7])
        world.advance()
        t2 = time.perf_counter()
        sense += t1 - t0
        act += t2 - t1
    return (sense + act) / steps, sense / steps, act / steps


def layout_tick_seconds(layout: str, steps: int, seed: int) -> float:
    world = PatrolWorld(load_world_config(CONFIG), seed=seed)
    run = HierarchyInterpreter(load_library(ROOT / "library" / "patrol"), layout, world,
                               seed=seed)
    start = time.perf_counter()
    run.run(steps)
    return (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    world = [world_step_seconds(args.steps, seed) for seed in range(args.runs)]
    whole, sense, act = (statistics.median(part) * 1e3 for part in zip(*world))
    print(f"patrol world, 4 robots, {args.steps} steps x {args.runs} runs (medians):")
    print(f"  world step      {whole:.3f} ms  (sensing {sense:.3f} ms, act+advance "
          f"{act:.3f} ms)")
    for layout in ("FourIndependentRobots", "FourRobotsUnderController"):
        tick = statistics.median(layout_tick_seconds(layout, args.steps, seed)
                                 for seed in range(args.runs)) * 1e3
        print(f"  {layout:<26} {tick:.3f} ms per tick (interpreter + world)")


if __name__ == "__main__":
    main()
