"""Two checkouts of hitab_dsl side by side in lock step: is a change faster, on a noisy machine?

    git worktree add --detach /tmp/before <commit>          # the code to compare against
    .venv/bin/python benchmarks/ab.py --base /tmp/before     # every case
    .venv/bin/python benchmarks/ab.py --base /tmp/before --cases exp3 exp1 --windows 80
    .venv/bin/python benchmarks/ab.py --base /tmp/before --specialize   # this side written out
    .venv/bin/python benchmarks/ab.py --base /tmp/before --specialize-both --cases exp3-25

This machine is a shared VM whose speed drifts by half over minutes: the same exp3 tick has
measured 0.24 ms and 0.44 ms an hour apart, so two runs of benchmarks/engine.py, one per
checkout, cannot tell a 15% change. Here one worker process per checkout builds the same
simulation (same library, world, layout and seed, each importing its own checkout's
hitab_dsl), and the two take turns: a window of ticks in one, then a window in the other, the
order alternating, each timing its own window in CPU time. Both see the machine's same
moments, so the ratio of their window times holds still while the times themselves drift.
Prints each side's median window (per tick) and the median and quartiles of the per-window
ratio this checkout / base.

The first run in a checkout compiles its kernels (about 40 s). Nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: name -> (world, layout or hfa, runs, ticks per window, trained stand-ins)
CASES = {
    "exp3": ("exp3", "FourLevel625", 1, 200, False),
    "exp3-trained": ("exp3", "FourLevel625", 1, 200, True),
    "exp3-swarm": ("exp3", "Swarm625", 1, 200, False),
    "exp1": ("exp1", "Groups10x5", 100, 50, False),
    "exp1-trained": ("exp1", "Groups10x5", 100, 50, True),
    "forage20": ("exp3", "Forage", 20, 20, False),
    # As an experiment's tasks run them: exp3's batch of 25, exp1's of 50.
    "exp3-25": ("exp3", "FourLevel625", 25, 20, False),
    "exp3-swarm-25": ("exp3", "Swarm625", 25, 20, False),
    "exp1-50": ("exp1", "Groups10x5", 50, 100, False),
}


def worker(root: str, case: str, warm: int, specialize: bool = False) -> None:
    """Build the case from ``root``'s hitab_dsl, warm it up, then run a window of ticks for
    every number read from stdin and print its CPU seconds per tick. ``specialize``: with the
    pass written out for its plan (a checkout that has engine/specialize.py)."""
    sys.path.insert(0, root)
    from hitab_dsl.engine.check import trained_stand_ins
    from hitab_dsl.engine.simulation import Simulation
    from hitab_dsl.model import load_library
    from hitab_dsl.worlds.config import load_config

    world, what, runs, _, trained = CASES[case]
    library = load_library(Path(root) / "library" / "forage")
    config = load_config(Path(root) / "library" / "forage" / "worlds" / f"{world}.toml")
    kwargs = {"hfa": what} if what == "Forage" else {"layout": what}
    if specialize:
        kwargs["specialize"] = True
    sim = Simulation(library, config, seed=1, runs=runs, engine="batched",
                     substitute=trained_stand_ins(library) if trained else {}, **kwargs)
    if specialize and not sim._batched.specialized:
        raise SystemExit(f"ab: {root} did not write the pass out (see the warning)")
    sim.run(warm)
    print("ready", flush=True)
    for line in sys.stdin:
        ticks = int(line)
        start = time.process_time()
        sim.run(ticks)
        print((time.process_time() - start) / ticks, flush=True)


def compare(base: Path, case: str, windows: int, warm: int, specialize: bool = False) -> str:
    sides = {"base": base, "this": ROOT}
    procs = {name: subprocess.Popen([sys.executable, __file__, "--worker", str(root), case,
                                     "--warm", str(warm),
                                     *(["--specialize"] if specialize is True and name == "this"
                                       or specialize == "both" else [])],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
             for name, root in sides.items()}
    try:
        for name, proc in procs.items():
            if proc.stdout.readline().strip() != "ready":
                raise SystemExit(f"ab: the {name} worker ({sides[name]}) did not start")
        ticks = CASES[case][3]
        times: dict[str, list[float]] = {name: [] for name in procs}
        order = list(procs.items())
        for window in range(windows):
            for name, proc in (order if window % 2 == 0 else order[::-1]):
                proc.stdin.write(f"{ticks}\n")
                proc.stdin.flush()
                times[name].append(float(proc.stdout.readline()))
    finally:
        for proc in procs.values():
            proc.stdin.close()
            proc.wait()
    ratios = sorted(a / b for a, b in zip(times["this"], times["base"]))
    q = len(ratios) // 4
    world, what, runs, _, trained = CASES[case]
    label = (f"{case} ({world} {what}{' trained' if trained else ''}, {runs} run(s)"
             f"{', both written out' if specialize == 'both' else ''}"
             f"{', this one written out' if specialize is True else ''})")
    return (f"{label}: base {statistics.median(times['base']) * 1e3:.3f} ms a tick, this "
            f"{statistics.median(times['this']) * 1e3:.3f} ms (medians of {windows} windows); "
            f"this/base per window {statistics.median(ratios):.3f} "
            f"(quartiles {ratios[q]:.3f}-{ratios[-1 - q]:.3f})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, help="the other checkout (a git worktree)")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES))
    parser.add_argument("--windows", type=int, default=60, help="windows per side")
    parser.add_argument("--warm", type=int, default=300, help="ticks before the first window")
    parser.add_argument("--specialize", action="store_true",
                        help="this checkout runs each plan's pass written out (specialize.py)")
    parser.add_argument("--specialize-both", action="store_true",
                        help="both checkouts run the passes written out (as experiments do)")
    parser.add_argument("--worker", nargs=2, metavar=("ROOT", "CASE"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        worker(args.worker[0], args.worker[1], args.warm, args.specialize)
        return 0
    if args.base is None or not (args.base / "hitab_dsl").is_dir():
        parser.error("--base must name a checkout of hitab_dsl (git worktree add --detach ...)")
    print(f"# {time.strftime('%Y-%m-%d %H:%M')}: {ROOT} against {args.base.resolve()}",
          flush=True)
    for case in args.cases:
        how = "both" if args.specialize_both else args.specialize
        print(compare(args.base.resolve(), case, args.windows, args.warm, how), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
