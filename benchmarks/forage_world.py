"""Benchmark: one step of the pymunk foraging world (hitab_dsl/worlds/forage.py).

For the exp1 (50 agents, 10 boxes) and exp3 (625 agents, 31 boxes) configs of
library/forage/worlds/, a world step is: the feature ``DistanceTo(NearestVisibleBox)`` for all
agents (one call over the whole index array), ``act("Forward")`` for all agents, and
``advance()`` (agents move, box velocities written with pymunk.batch, pymunk steps, box
positions read back with pymunk.batch, collections checked). Medians over ``--runs`` runs of
``--steps`` steps each are printed, with the feature and act+advance parts separately, and a
second case where every box is held and pulled by enough agents (so pymunk moves all boxes).

    .venv/bin/python benchmarks/forage_world.py
    .venv/bin/python benchmarks/forage_world.py --steps 5000 --runs 7

Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from hitab_dsl.worlds.config import load_config
from hitab_dsl.worlds.forage import ForageWorld

WORLDS = Path(__file__).resolve().parent.parent / "library" / "forage" / "worlds"


def attach_everywhere(world: ForageWorld) -> None:
    """Hand each box exactly its number of pullers (as far as the agents go round)."""
    agent = 0
    for box, size in enumerate(world.box_size):
        take = np.arange(agent, min(agent + int(size), world.agent_count))
        if not len(take):
            break
        centre, r = world.box_position[box], world.box_radius[box]
        angles = np.linspace(0, 2 * np.pi, len(take), endpoint=False)
        world.place_agents(take, centre + (r + 1) * np.column_stack((np.cos(angles),
                                                                     np.sin(angles))))
        world.act("GrabBox", (), take)
        agent += len(take)


def time_steps(world: ForageWorld, steps: int) -> tuple[float, float, float]:
    """Seconds per step: (whole step, feature part, act+advance part)."""
    everyone = np.arange(world.agent_count)
    feature = act = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        world.feature("DistanceTo", ("NearestVisibleBox",), everyone)
        t1 = time.perf_counter()
        world.act("Forward", (), everyone)
        world.advance()
        t2 = time.perf_counter()
        feature += t1 - t0
        act += t2 - t1
    return (feature + act) / steps, feature / steps, act / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    print(f"{'config':<8} {'case':<10} {'agents':>6} {'boxes':>5} {'step us':>9} "
          f"{'feature us':>10} {'act+adv us':>10} {'agent-steps/s':>14}")
    for name in ("exp1", "exp3"):
        config = load_config(WORLDS / f"{name}.toml")
        for case in ("wander", "pulling"):
            results = []
            for run in range(args.runs):
                world = ForageWorld(config, seed=run)
                if case == "pulling":
                    attach_everywhere(world)
                time_steps(world, 50)  # warm-up
                results.append(time_steps(world, args.steps))
            step, feature, act = (statistics.median(r[i] for r in results) for i in range(3))
            print(f"{name:<8} {case:<10} {config.agents:>6} {len(world.box_size):>5} "
                  f"{step * 1e6:>9.1f} {feature * 1e6:>10.1f} {act * 1e6:>10.1f} "
                  f"{config.agents / step:>14,.0f}")


if __name__ == "__main__":
    main()
