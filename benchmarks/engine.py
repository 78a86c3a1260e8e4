"""The batched engine's speed: per tick, against the reference interpreter and against Mesa.

    .venv/bin/python benchmarks/engine.py              # everything (about 10 minutes)
    .venv/bin/python benchmarks/engine.py --quick      # fewer ticks and repeats
    .venv/bin/python benchmarks/engine.py --only exp3 mesa

Prints, in one process on this machine (medians over repeated runs; CPU time of the process,
which is what one core spends):

- ``exp3``: a tick of experiment 3 (625 agents) under FourLevel625, hand-coded and trained,
  and under Swarm625: world and engine together; and FourLevel625 again with the pass written
  out for its plan (specialize.py, as a paper-sized experiment runs it). Target: at most 0.3 ms.
- ``exp1``: 100 runs of experiment 1 in one batch, Groups10x5 and Swarm50: a tick per run.
  Target: at most 0.03 ms.
- ``steady``: the same after a long warm-up (exp1: 20,000 ticks, exp3: 10,000), where a
  100,000-step experiment spends its time: boxes spread over many states, more agents hauling
  and gathering than at the start (``--warm`` sets it); each also written out (w. o.).
- ``reference``: the reference interpreter on the same work, and the ratio.
- ``mesa``: agent-steps per second of benchmarks/mesa_forage.py (the same world and hand-coded
  Forage in Mesa 3) against the engine's, alone and in a batch of 20, measured in turn round
  after round. Target: at least 150x. Then the budget that leaves an agent-step (Mesa's time
  / 150) against the part of ours the world's own work takes (the nearest-box grid, the step,
  pymunk's calls), before any agent decides.
- ``scaling``: cost per agent-step at 625, 2,500 and 10,000 agents (arena and boxes scaled
  with the agents; FourLevel layouts with 1, 4 and 16 roots, and Forage alone). Target: the
  10,000-agent figure within 1.5x of the 625-agent one.
- ``fused``: the fused agent pass (engine/fused.py) against the level-by-level one, same code
  otherwise, in turn: exp3 FourLevel625, one run of Forage and a batch of 20.
- ``specialize``: the pass written out per plan (engine/specialize.py, what long runs use)
  against the fused pass, in turn: exp3 under FourLevel625 hand-coded and trained and under
  Swarm625, one run and a batch of 20 of Forage, a batch of 100 of exp1 Groups10x5.
- ``memory``: the engine's and the world's arrays per agent.
- ``compile``: the first call's compile time (a fresh kernel cache, in a subprocess), and
  loading the cached kernels.

Nothing here asserts a time: the figures go into benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from hitab_dsl.engine import BatchedEngine  # noqa: E402
from hitab_dsl.engine.check import trained_stand_ins  # noqa: E402
from hitab_dsl.engine.simulation import Simulation, run_seeds  # noqa: E402
from hitab_dsl.model import load_library  # noqa: E402
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter  # noqa: E402
from hitab_dsl.runtime.interpreter import Program, ReferenceInterpreter  # noqa: E402
from hitab_dsl.worlds.config import BoxKind, ForageConfig, load_config  # noqa: E402
from hitab_dsl.worlds.forage import ForageRuns, ForageWorld  # noqa: E402

LIBRARY = ROOT / "library" / "forage"
WORLDS = LIBRARY / "worlds"
SECTIONS = ("exp3", "exp1", "steady", "reference", "mesa", "scaling", "fused", "specialize",
            "memory", "compile")


def per_tick(sim: Simulation, ticks: int, warm: int = 50) -> float:
    """CPU seconds of this process per tick over ``ticks`` ticks, after ``warm`` ticks (CPU
    time, not wall time: the figure stays put when other work shares the machine)."""
    sim.run(warm)
    start = time.process_time()
    sim.run(ticks)
    return (time.process_time() - start) / ticks


def median_per_tick(make, ticks: int, repeats: int) -> float:
    return statistics.median(per_tick(make(), ticks) for _ in range(repeats))


def exp3(library, args) -> dict[str, float]:
    """The three treatments measured in turn, round after round, so that a slow moment of
    the machine (it is a shared VM) falls on all of them rather than on one."""
    config = load_config(WORLDS / "exp3.toml")
    trained = trained_stand_ins(library)
    cases = (("FourLevel625 hand-coded", "FourLevel625", {}, False),
             ("FourLevel625 trained", "FourLevel625", trained, False),
             ("Swarm625 hand-coded", "Swarm625", {}, False),
             ("FourLevel625, written out", "FourLevel625", {}, True),
             ("FourLevel625 trained, w. o.", "FourLevel625", trained, True))
    times: dict[str, list[float]] = {label: [] for label, *_ in cases}
    for _ in range(args.repeats):
        for label, layout, substitute, written_out in cases:
            sim = Simulation(library, config, layout=layout, seed=1, substitute=substitute,
                             engine="batched", specialize=written_out)
            times[label].append(per_tick(sim, args.ticks))
    out = {}
    for label, values in times.items():
        t = out[label] = statistics.median(values)
        print(f"exp3 {label:28s} {t * 1e3:7.3f} ms per tick (target 0.3); fastest "
              f"{min(values) * 1e3:.3f}, slowest {max(values) * 1e3:.3f} of {len(values)}",
              flush=True)
    return out


def fused(library, args) -> None:
    """Both agent passes on the same work, in turn round after round (see exp3)."""
    config = load_config(WORLDS / "exp3.toml")
    for label, runs, kwargs in (("exp3 FourLevel625", 1, {"layout": "FourLevel625"}),
                                ("Forage, 1 run", 1, {"hfa": "Forage"}),
                                ("Forage, 20 runs", 20, {"hfa": "Forage"})):
        times: dict[bool, list[float]] = {True: [], False: []}
        ticks = args.ticks if runs == 1 else max(args.ticks // 10, 50)
        for _ in range(args.repeats):
            for fuse in (True, False):
                seeds = run_seeds(1, runs)
                world = ForageRuns(config, [w for w, _ in seeds])
                engine = BatchedEngine(library, world, seeds=[d for _, d in seeds], fuse=fuse,
                                       **kwargs)
                engine.run(50)
                start = time.process_time()
                engine.run(ticks)
                times[fuse].append((time.process_time() - start) / ticks)
        on, off = statistics.median(times[True]), statistics.median(times[False])
        print(f"fused {label:18s}: fused {on * 1e3:7.3f} ms per tick, level by level "
              f"{off * 1e3:7.3f} ms: x{on / off:.2f}", flush=True)


def exp1(library, args) -> dict[str, float]:
    config = load_config(WORLDS / "exp1.toml")
    out = {}
    for layout in ("Groups10x5", "Swarm50"):
        t = median_per_tick(lambda: Simulation(library, config, layout=layout, seed=1, runs=100,
                                               engine="batched"),
                            max(args.ticks // 4, 50), args.repeats)
        out[layout] = t / 100
        print(f"exp1 {layout:12s} 100 runs: {t * 1e3:7.3f} ms per tick, {t / 100 * 1e3:7.4f} "
              f"ms per tick per run (target 0.03)", flush=True)
    return out


def steady(library, args) -> None:
    trained = trained_stand_ins(library)
    for experiment, layout, runs, substitute, warm, written_out in (
            ("exp1", "Groups10x5", 100, {}, args.warm or 20_000, False),
            ("exp1", "Groups10x5", 100, trained, args.warm or 20_000, False),
            ("exp1", "Groups10x5", 100, {}, args.warm or 20_000, True),
            ("exp1", "Groups10x5", 100, trained, args.warm or 20_000, True),
            ("exp3", "FourLevel625", 1, {}, args.warm or 10_000, False),
            ("exp3", "FourLevel625", 1, trained, args.warm or 10_000, False),
            ("exp3", "FourLevel625", 1, {}, args.warm or 10_000, True),
            ("exp3", "FourLevel625", 1, trained, args.warm or 10_000, True)):
        config = load_config(WORLDS / f"{experiment}.toml")
        sim = Simulation(library, config, layout=layout, seed=1, runs=runs,
                         substitute=substitute, engine="batched", specialize=written_out)
        early = per_tick(sim, 1000, warm=20)
        t = per_tick(sim, 1000, warm=warm - sim.tick)
        kind = ("trained" if substitute else "hand-coded") + (", w. o." if written_out else "")
        print(f"steady {experiment} {layout} {kind:18s} {runs:3d} run(s): ticks 20-1,020 "
              f"{early / runs * 1e3:7.4f} ms per tick per run; after {warm:,} ticks "
              f"{t / runs * 1e3:7.4f} ms: x{t / early:.2f}", flush=True)


def reference(library, args, fast: dict[str, float]) -> None:
    for experiment, layout, ticks in (("exp3", "FourLevel625", 60), ("exp1", "Groups10x5", 400)):
        config = load_config(WORLDS / f"{experiment}.toml")
        engine = Simulation(library, config, layout=layout, seed=1, engine="batched")
        slow = Simulation(library, config, layout=layout, seed=1, engine="reference")
        t_ref = per_tick(slow, ticks, warm=5)
        t_eng = per_tick(engine, max(ticks, 500), warm=5)
        print(f"reference {experiment} {layout}: {t_ref * 1e3:8.2f} ms per tick; batched "
              f"{t_eng * 1e3:7.3f} ms: {t_ref / t_eng:6.0f}x", flush=True)
        if experiment == "exp1" and "Groups10x5" in fast:
            print(f"reference exp1 Groups10x5 against a batch of 100: {t_ref * 1e3:.2f} ms per "
                  f"run-tick vs {fast['Groups10x5'] * 1e3:.4f} ms: "
                  f"{t_ref / fast['Groups10x5']:,.0f}x", flush=True)


class WorldClock:
    """CPU time a ForageRuns spends in its own work: the nearest-box grid (``geometry``), the
    step (``advance``) and, inside the step, pymunk (``_physics``). Wraps the instance's
    methods, which the engine and the world itself call through the instance."""

    PARTS = ("geometry", "advance", "_physics")

    def __init__(self, world: ForageRuns):
        self.seconds = dict.fromkeys(self.PARTS, 0.0)
        for part in self.PARTS:
            setattr(world, part, self._timed(part, getattr(world, part)))

    def _timed(self, part, method):
        def timed(*args):
            start = time.process_time()
            method(*args)
            self.seconds[part] += time.process_time() - start
        return timed


def forage_batch(library, config, runs: int, ticks: int,
                 specialize: bool = False) -> tuple[float, dict[str, float]]:
    """CPU seconds per agent-step of ``runs`` runs of Forage in one engine, and the world's
    parts of it (WorldClock's, per agent-step)."""
    seeds = run_seeds(1, runs)
    world = ForageRuns(config, [w for w, _ in seeds])
    engine = BatchedEngine(library, world, seeds=[d for _, d in seeds], hfa="Forage",
                           specialize=specialize)
    engine.run(50)
    clock = WorldClock(world)
    start = time.process_time()
    engine.run(ticks)
    steps = ticks * runs * config.agents
    return ((time.process_time() - start) / steps,
            {part: t / steps for part, t in clock.seconds.items()})


def mesa(library, args) -> None:
    """Mesa's model and the engine (one run, and a batch of 20) measured in turn, round after
    round, so that the machine's phase falls on both sides of each ratio. Then what 150x
    leaves an agent-step, against what the world's own work takes of ours."""
    try:
        import mesa_forage
    except SystemExit as missing:
        print(f"mesa: {missing}")
        return
    config = load_config(WORLDS / "exp3.toml")
    # (runs, written out per plan): the general pass alone and in a batch, and the batch as a
    # long run takes it (specialize.py; compiled before the first round's timing).
    cases = ((1, False), (20, False), (20, True))
    theirs: list[float] = []  # seconds per agent-step
    ours: dict[tuple, list[float]] = {case: [] for case in cases}
    ratios: dict[tuple, list[float]] = {case: [] for case in cases}
    world: dict[str, list[float]] = {part: [] for part in WorldClock.PARTS}
    for _ in range(args.repeats):
        theirs.append(1 / mesa_forage.agent_steps_per_second(config,
                                                             max(args.ticks // 5, 100))[0])
        for case in cases:
            runs, written_out = case
            t, parts = forage_batch(library, config, runs,
                                    max(args.ticks // max(runs // 4, 1), 50), written_out)
            ours[case].append(t)
            ratios[case].append(theirs[-1] / t)
            if case == (20, False):
                for part, value in parts.items():
                    world[part].append(value)
    mesa_step = statistics.median(theirs)
    print(f"mesa {mesa_forage.mesa.__version__} exp3 Forage, 625 agents: {1 / mesa_step:12,.0f} "
          f"agent-steps/s ({mesa_step * 1e6:.1f} us an agent-step)", flush=True)
    for case in cases:
        runs, written_out = case
        t = statistics.median(ours[case])
        how = "written out" if written_out else "general"
        print(f"batched exp3 Forage, {runs:3d} run(s) ({config.agents * runs} agents), {how:11s}:"
              f" {1 / t:12,.0f} agent-steps/s, {t * 1e9:4.0f} ns an agent-step: "
              f"{statistics.median(ratios[case]):5.0f}x Mesa (target 150; median of the "
              f"rounds' ratios, {min(ratios[case]):.0f}-{max(ratios[case]):.0f})", flush=True)
    grid, advance, pymunk = (statistics.median(world[part]) for part in WorldClock.PARTS)
    t = statistics.median(ours[(20, False)])
    budget = mesa_step / 150
    print(f"mesa budget: 150x Mesa leaves {budget * 1e9:.0f} ns an agent-step. In the batch of "
          f"20, the world's own work takes {(grid + advance) * 1e9:.0f} ns of our "
          f"{t * 1e9:.0f} (the nearest-box grid {grid * 1e9:.0f}, the step {advance * 1e9:.0f}, "
          f"pymunk's calls {pymunk * 1e9:.0f} of it), {(grid + advance) / budget:.0%} of the "
          f"budget before any agent decides; the agents' pass and the engine "
          f"{(t - grid - advance) * 1e9:.0f}", flush=True)


FOUR_LEVELS = """
import "layouts.hfa";
layout FourLevel2500 {
    roots 4;
    level 4: ForageLN runs ControlForage over 5;
    level 3: ForageLN runs ControlForage over 5;
    level 2: ForageLN runs ControlForage over 5;
    level 1: ForageL1 runs ControlForage over 5;
    level 0: Forager runs Forage;
}
layout FourLevel10000 {
    roots 16;
    level 4: ForageLN runs ControlForage over 5;
    level 3: ForageLN runs ControlForage over 5;
    level 2: ForageLN runs ControlForage over 5;
    level 1: ForageL1 runs ControlForage over 5;
    level 0: Forager runs Forage;
}
"""


def scaled(agents: int) -> ForageConfig:
    """exp3's world grown to ``agents``: the same density of agents and boxes."""
    base = load_config(WORLDS / "exp3.toml")
    factor = agents / base.agents
    return ForageConfig(name=f"exp3x{factor:g}", arena=base.arena * factor ** 0.5,
                        agents=agents, boxes=tuple(BoxKind(k.size, round(k.count * factor))
                                                   for k in base.boxes))


def scaling(args) -> None:
    folder = Path(tempfile.mkdtemp()) / "forage"
    shutil.copytree(LIBRARY, folder)
    (folder / "scaled.hfa").write_text(FOUR_LEVELS, encoding="utf-8")
    library = load_library(folder)
    layouts = {625: "FourLevel625", 2500: "FourLevel2500", 10000: "FourLevel10000"}
    for what in ("layout", "Forage"):
        first = None
        for agents in (625, 2500, 10000):
            config = scaled(agents)
            kwargs = {"layout": layouts[agents]} if what == "layout" else {"hfa": "Forage"}
            ticks = max(args.ticks * 625 // agents, 40)
            t = median_per_tick(lambda: Simulation(library, config, seed=1, engine="batched",
                                                   **kwargs), ticks, args.repeats)
            cost = t / agents
            first = first or cost
            name = layouts[agents] if what == "layout" else "Forage"
            print(f"scaling {name:15s} {agents:6d} agents: {t * 1e3:7.3f} ms per tick, "
                  f"{cost * 1e9:6.0f} ns per agent-step ({cost / first:4.2f}x the 625 figure)",
                  flush=True)


def memory(library, args) -> None:
    config = scaled(10000)
    (world_seed, decisions), = run_seeds(1, 1)
    world = ForageRuns(config, [world_seed])
    engine = BatchedEngine(library, world, hfa="Forage", seeds=[decisions])
    engine.run(5)

    def nbytes(obj) -> int:
        return sum(v.nbytes for v in vars(obj).values() if isinstance(v, np.ndarray))

    e, w = nbytes(engine), nbytes(world)
    print(f"memory, 10,000 agents running Forage: engine arrays {e / 1e6:.2f} MB "
          f"({e / config.agents:.0f} bytes per agent), world arrays {w / 1e6:.2f} MB "
          f"({w / config.agents:.0f} bytes per agent)", flush=True)


COMPILE = """
import os, time
start = time.perf_counter()
from hitab_dsl.engine.simulation import Simulation
from hitab_dsl.model import load_library
from hitab_dsl.worlds.config import load_config
library = load_library("library/forage")
imported = time.perf_counter()
sim = Simulation(library, load_config("library/forage/worlds/exp1.toml"), layout="Groups10x5",
                 engine="batched", specialize=bool(os.environ.get("SPECIALIZE")))
assert sim._batched.specialized == bool(os.environ.get("SPECIALIZE"))
sim.step()
first = time.perf_counter()
sim.run(100)
print(f"{imported - start:.2f} {first - imported:.2f} {(time.perf_counter() - first) / 100:.6f}")
"""


def compile_time() -> None:
    """exp1 Groups10x5 in a fresh process: every kernel compiled, then loaded from the cache;
    then the same with its pass written out (specialize.py), which compiles once more."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, HITAB_CACHE_DIR=cache)
        for label, specialized in (("fresh cache (compiles)", ""), ("warm cache (loads)", ""),
                                   ("specialized, compiles", "1"), ("specialized, loads", "1")):
            out = subprocess.run([sys.executable, "-c", COMPILE], cwd=ROOT,
                                 env=dict(env, SPECIALIZE=specialized), capture_output=True,
                                 text=True, check=True).stdout.split()
            print(f"compile, {label:24s}: import and load the library {out[0]} s, build and "
                  f"first tick {out[1]} s, then {float(out[2]) * 1e3:.3f} ms per tick",
                  flush=True)


def specialized(library, args) -> None:
    """The pass written out per plan (specialize.py) against the fused pass it is written
    from, in turn round after round (see exp3); the compile happens before the timing."""
    trained = trained_stand_ins(library)
    cases = (("exp3 FourLevel625", "exp3", 1, {"layout": "FourLevel625"}, {}),
             ("exp3 FourLevel625 trained", "exp3", 1, {"layout": "FourLevel625"}, trained),
             ("exp3 Swarm625", "exp3", 1, {"layout": "Swarm625"}, {}),
             ("Forage, 1 run", "exp3", 1, {"hfa": "Forage"}, {}),
             ("Forage, 20 runs", "exp3", 20, {"hfa": "Forage"}, {}),
             ("exp1 Groups10x5, 100 runs", "exp1", 100, {"layout": "Groups10x5"}, {}))
    for label, experiment, runs, kwargs, substitute in cases:
        config = load_config(WORLDS / f"{experiment}.toml")
        program = Program(library, substitute=substitute)
        times: dict[bool, list[float]] = {True: [], False: []}
        ticks = args.ticks if runs == 1 else max(args.ticks // (10 if runs <= 20 else 4), 50)
        for _ in range(args.repeats):
            for choice in (True, False):
                seeds = run_seeds(1, runs)
                engine = BatchedEngine(program, ForageRuns(config, [w for w, _ in seeds]),
                                       seeds=[d for _, d in seeds], specialize=choice,
                                       **kwargs)
                assert engine.specialized == choice
                engine.run(50)
                start = time.process_time()
                engine.run(ticks)
                times[choice].append((time.process_time() - start) / ticks)
        ratios = [on / off for on, off in zip(times[True], times[False])]
        on, off = statistics.median(times[True]), statistics.median(times[False])
        print(f"specialize {label:26s}: written out {on * 1e3:7.3f} ms per tick, fused "
              f"{off * 1e3:7.3f} ms: x{statistics.median(ratios):.2f} (median of the rounds' "
              f"ratios, {min(ratios):.2f}-{max(ratios):.2f})", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer ticks and repeats")
    parser.add_argument("--only", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    parser.add_argument("--ticks", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--warm", type=int, default=None, help="steady: ticks before measuring")
    args = parser.parse_args(argv)
    args.ticks = args.ticks or (400 if args.quick else 2000)
    args.repeats = args.repeats or (1 if args.quick else 5)
    sys.path.insert(0, str(Path(__file__).parent))
    library = load_library(LIBRARY)
    import platform

    print(f"# {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, numpy {np.__version__}; medians of {args.repeats}",
          flush=True)
    fast: dict[str, float] = {}
    if "exp3" in args.only:
        exp3(library, args)
    if "exp1" in args.only:
        fast.update(exp1(library, args))
    if "steady" in args.only:
        steady(library, args)
    if "reference" in args.only:
        reference(library, args, fast)
    if "mesa" in args.only:
        mesa(library, args)
    if "scaling" in args.only:
        scaling(args)
    if "fused" in args.only:
        fused(library, args)
    if "specialize" in args.only:
        specialized(library, args)
    if "memory" in args.only:
        memory(library, args)
    if "compile" in args.only:
        compile_time()
    return 0


if __name__ == "__main__":
    sys.exit(main())
