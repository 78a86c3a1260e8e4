"""Benchmark: agent-steps per second of the reference interpreter on a three-level HFA.

The forage library's ``Forage`` (Wander | ReturnWithBox -> Goto(X)) runs in the tiny world with
50 agents for 1,000 ticks; agents that see a box run the three-level stack
Forage -> ReturnWithBox -> Goto. Each run builds a fresh world and interpreter from the same
seeds (building is not timed) and times ``step()`` over all ticks: one agent-step is one agent's
decide-and-pulse of its whole stack plus its share of the world's act and advance.

    .venv/bin/python benchmarks/interpreter.py                  # 50 agents, 1,000 ticks, 5 runs
    .venv/bin/python benchmarks/interpreter.py --agents 200 --ticks 300 --runs 3
    .venv/bin/python benchmarks/interpreter.py --profile        # plus cProfile's top costs

Prints the median, the fastest and the slowest run, agent-steps per second at the median, how
the agent-ticks split by stack depth (so one can see the three-level share), the boxes
collected, and the share of time spent inside the world (feature, act, advance). Figures are
printed, never asserted.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import ReferenceInterpreter
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

LIBRARY = Path(__file__).resolve().parents[1] / "library" / "forage"


class TimedWorld:
    """Wraps a world and adds up the time spent in its protocol methods."""

    def __init__(self, world: TinyWorld):
        self.world = world
        self.name = world.name
        self.seconds = 0.0

    @property
    def agent_count(self) -> int:
        return self.world.agent_count

    def _timed(self, method, *args):  # type: ignore[no-untyped-def]
        start = time.perf_counter()
        try:
            return method(*args)
        finally:
            self.seconds += time.perf_counter() - start

    def feature(self, name, arguments, agents):  # type: ignore[no-untyped-def]
        return self._timed(self.world.feature, name, arguments, agents)

    def act(self, behavior, arguments, agents):  # type: ignore[no-untyped-def]
        return self._timed(self.world.act, behavior, arguments, agents)

    def advance(self):  # type: ignore[no-untyped-def]
        return self._timed(self.world.advance)


def one_run(library, agents: int, ticks: int, seed: int, timed_world: bool = False):
    world = TinyWorld(TinyConfig(agents=agents, seed=seed))
    wrapped = TimedWorld(world) if timed_world else world
    interpreter = ReferenceInterpreter(library, "Forage", wrapped, seed=seed)
    depths: Counter[int] = Counter()
    start = time.perf_counter()
    for _ in range(ticks):
        record = interpreter.step()
        for agent in record.agents:
            depths[len(agent.levels)] += 1
    elapsed = time.perf_counter() - start
    in_world = wrapped.seconds if isinstance(wrapped, TimedWorld) else None
    return elapsed, depths, world.collected, in_world


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=50)
    parser.add_argument("--ticks", type=int, default=1000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--profile", action="store_true", help="print cProfile's top costs")
    args = parser.parse_args(argv)

    library = load_library(LIBRARY)
    if not library.ok:
        print(f"the forage library has errors: {library.errors[0].message}", file=sys.stderr)
        return 1
    times = []
    depths: Counter[int] = Counter()
    collected = 0
    for _ in range(args.runs):
        elapsed, depths, collected, _ = one_run(library, args.agents, args.ticks, args.seed)
        times.append(elapsed)
    # One more run with the world's methods timed (the wrapper costs a little; not in the median).
    timed_elapsed, _, _, in_world = one_run(library, args.agents, args.ticks, args.seed, True)

    steps = args.agents * args.ticks
    median = statistics.median(times)
    total = sum(depths.values())
    print(f"reference interpreter: Forage in the tiny world, {args.agents} agents x "
          f"{args.ticks} ticks = {steps:,} agent-steps, {args.runs} runs (seed {args.seed})")
    print(f"  median {median:.3f} s   fastest {min(times):.3f} s   slowest {max(times):.3f} s")
    print(f"  {steps / median:,.0f} agent-steps/s at the median "
          f"({1e6 * median / steps:.1f} us per agent-step)")
    print("  agent-ticks by stack depth: " + ", ".join(
        f"{d} levels {100 * n / total:.1f}%" for d, n in sorted(depths.items())))
    print(f"  boxes collected per run: {collected}")
    assert in_world is not None
    print(f"  time inside the world (features, acts, advance): {in_world:.3f} s of "
          f"{timed_elapsed:.3f} s ({100 * in_world / timed_elapsed:.0f}%) in a timed run")
    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        one_run(library, args.agents, args.ticks, args.seed)
        profiler.disable()
        out = io.StringIO()
        pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(15)
        print(out.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main())
