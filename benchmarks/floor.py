"""The engine's overhead over the world's own cost, measured on the same runs in one process.

    .venv/bin/python benchmarks/floor.py                  # the three cases, about 4 minutes
    .venv/bin/python benchmarks/floor.py --only exp3-four --ticks 500 --warm 2000

A run-tick costs the world's own work plus the engine's. The world's own work is what any
program simulating this world would have to do, however its agents decided:

- ``geometry``: every agent's nearest box within sight and grab (the world's grid);
- ``features``: the feature values the agents' current states read this tick, each (agent,
  feature) pair once: the pairs the engine computed this tick (its stamps), computed again
  through the world's own feature function on the same world state (just before the world
  acts), timed, and not counted in the whole tick;
- ``controller features``: what the controllers' aggregates read from the world (the units'
  box counts) and the agent features they read (``feature_pairs``);
- ``act``: the behaviors' effect (turns, speeds, grabs);
- ``advance``: the step: velocities, pymunk, box bookkeeping (arrivals, collection, refills).

Everything is CPU time of the process (``time.process_time``: the figures stay put when
other work shares the machine). The whole tick is the engine's ``step`` (less the feature
timing above). The ratio whole / world is how much the engine adds; the target is at most 1.5 for
exp3. The features are timed through the world's general feature function, slot by slot; the
engine's pass written out for the plan computes them inline, perhaps faster, so the script
also prints the ratio with the features counted as free: the engine's true overhead lies
between the two. Cases: exp1 Groups10x5 (a batch of 100 runs, as an experiment's task holds 50-100),
exp3 FourLevel625 and Swarm625 (a batch of 25, as exp3's tasks), each after ``--warm`` ticks
(boxes spread over many states and holders, as most of a 100,000-step run is). Nothing here
asserts a time: the figures go into benchmarks/README.md.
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

from hitab_dsl.engine.check import trained_stand_ins  # noqa: E402
from hitab_dsl.engine.simulation import Simulation  # noqa: E402
from hitab_dsl.model import load_library  # noqa: E402
from hitab_dsl.worlds import forage_kernels  # noqa: E402
from hitab_dsl.worlds.config import load_config  # noqa: E402

WORLDS = ROOT / "library" / "forage" / "worlds"
#: name -> (world file, layout, runs in the batch)
CASES = {
    "exp1-groups": ("exp1.toml", "Groups10x5", 100),
    "exp3-four": ("exp3.toml", "FourLevel625", 25),
    "exp3-swarm": ("exp3.toml", "Swarm625", 25),
}
WORLD_PARTS = ("geometry", "features", "controller features", "act", "advance")


class Clock:
    """Seconds spent in each of the world's parts, by wrapping the world instance's methods
    (the engine calls them through the instance) and the world kernels' module functions."""

    def __init__(self, engine) -> None:
        self.engine = engine
        self.world = world = engine.world
        self.seconds = dict.fromkeys(WORLD_PARTS, 0.0)
        self.measuring = 0.0  # the feature timing's own calls, not part of the whole tick
        self.pairs = 0  # (agent, feature) pairs computed for the agents' own states
        self._wrap_kernel("geometry", "geometry")
        self._wrap_kernel("unit_values", "controller features")
        self._wrap_kernel("act", "act")
        self._wrap_method("feature_pairs", "controller features")
        self._wrap_method("advance", "advance")
        acting = world.act_all

        def act_all(behavior, arguments):
            self._features()  # the world as the agents read it this tick
            acting(behavior, arguments)
        world.act_all = act_all
        self._out = np.zeros_like(engine.features)

    def _wrap_kernel(self, name: str, part: str) -> None:
        function = getattr(forage_kernels, name)

        def timed(*args):
            start = time.process_time()
            result = function(*args)
            self.seconds[part] += time.process_time() - start
            return result
        # The world module calls them as k.<name>: patch the module object it holds.
        setattr(sys.modules["hitab_dsl.worlds.forage"].k, name, timed)
        self._restore = getattr(self, "_restore", []) + [(name, function)]

    def _wrap_method(self, name: str, part: str) -> None:
        method = getattr(self.world, name)

        def timed(*args):
            start = time.process_time()
            result = method(*args)
            self.seconds[part] += time.process_time() - start
            return result
        setattr(self.world, name, timed)

    def _features(self) -> None:
        """The (agent, slot) pairs computed this tick for the agents' own states (stamped with
        this tick, less the slots every agent computes for the controllers, timed there),
        computed again by the world's feature function."""
        engine = self.engine
        begin = time.process_time()
        stamped = engine.stamp == engine.tick
        if len(engine._controller_slots):
            stamped[:, engine._controller_slots] = False
        # Slot by slot (each feature's pairs together, as code written for one feature would
        # compute them): the general feature function's branch on the feature is then
        # predictable, and what is timed is the features' arithmetic, not its dispatch.
        slots, rows = np.nonzero(stamped.T)
        rows, slots = rows.astype(np.int64), slots.astype(np.int64)
        self.pairs += len(rows)
        world = self.world
        spec = world._slot_spec(engine.plan.slots)
        start = time.process_time()
        world.compute(*spec, rows, slots, world._named, world._target_kind, engine.params,
                      self._out, True)
        self.seconds["features"] += time.process_time() - start
        self.measuring += time.process_time() - begin

    def restore(self) -> None:
        for name, function in self._restore:
            setattr(sys.modules["hitab_dsl.worlds.forage"].k, name, function)


def measure(library, case: str, ticks: int, warm: int, trained: bool) -> dict[str, float]:
    world_file, layout, runs = CASES[case]
    config = load_config(WORLDS / world_file)
    substitute = trained_stand_ins(library) if trained else {}
    sim = Simulation(library, config, layout=layout, seed=1, runs=runs, specialize=True,
                     substitute=substitute)
    engine = sim._batched
    sim.run(warm)
    clock = Clock(engine)
    try:
        start = time.process_time()
        engine.run(ticks)
        whole = time.process_time() - start - clock.measuring
    finally:
        clock.restore()
    per = ticks * runs
    out = {part: seconds / per for part, seconds in clock.seconds.items()}
    out["world"] = sum(out[p] for p in WORLD_PARTS)
    out["whole"] = whole / per
    out["ratio"] = out["whole"] / out["world"]
    # The other bound: the features counted as free (the engine's inline code may compute
    # them faster than the world's general function does).
    out["ratio_no_features"] = out["whole"] / (out["world"] - out["features"])
    out["pairs"] = clock.pairs / per
    out["specialized"] = float(engine.specialized)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=sorted(CASES), default=list(CASES))
    parser.add_argument("--ticks", type=int, default=1000, help="ticks measured per repeat")
    parser.add_argument("--warm", type=int, default=5000, help="ticks before measuring")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--trained", action="store_true", help="the trained behaviors")
    args = parser.parse_args(argv)
    library = load_library(ROOT / "library" / "forage")
    for case in args.only:
        results = [measure(library, case, args.ticks, args.warm, args.trained)
                   for _ in range(args.repeats)]
        med = {key: statistics.median(r[key] for r in results) for key in results[0]}
        parts = ", ".join(f"{p} {med[p] * 1e6:.1f}" for p in WORLD_PARTS)
        ratios = ", ".join(f"{r['ratio']:.2f}" for r in results)
        print(f"{case:12s} ({'trained' if args.trained else 'hand-coded'}, "
              f"{CASES[case][2]} runs, after {args.warm:,} ticks): whole "
              f"{med['whole'] * 1e6:6.1f} us a run-tick, world {med['world'] * 1e6:5.1f} "
              f"({parts}); ratio {med['ratio']:.2f} (ratios of {args.repeats}: "
              f"{ratios}; target 1.5 for exp3); {med['pairs']:.0f} feature pairs a run-tick "
              f"({med['features'] / max(med['pairs'], 1e-12) * 1e9:.1f} ns each); with the "
              f"features free: {med['ratio_no_features']:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
