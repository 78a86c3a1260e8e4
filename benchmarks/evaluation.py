"""The paper's whole evaluation, projected from a representative fraction of it.

    .venv/bin/python benchmarks/evaluation.py                 # about 17 minutes here
    .venv/bin/python benchmarks/evaluation.py --only exp1     # one experiment
    .venv/bin/python benchmarks/evaluation.py --warm-cache    # this machine's compiled code

Runs the three experiment files through ``hitab experiment`` on the embedded cluster (2
workers, as a user runs them), at full steps (100,000) and every treatment, but one task per
treatment: the file's ``batch`` runs (exp1 and exp2 50 of 100, exp3 25 of 100). A task is the
unit the full evaluation is made of (the same batch, the same work per tick, the same steady
state late in a run), so the full evaluation is the same tasks, more of them: with as many
tasks per worker here as there, its wall time is the tasks' time here times the runs' ratio
(over the workers), the compiles counted once, plus what is not the tasks' (start-up, the
plan's timing, the cluster) once.

Prints per experiment the wall time, the CPU time of the command and its workers, and the
projection, then the whole evaluation's (1,200 runs x 100,000 steps). By default the kernels'
caches start empty (``NUMBA_CACHE_DIR`` and ``HITAB_CACHE_DIR`` in a temporary folder, shared
by the three experiments, as on a fresh machine): the compile is in the figure, counted once,
and the projection adds it once rather than scaling it (the workers' compiles as ``hitab
experiment`` reports them; the plan's timing, which compiles the general pass in the command's
process, is in the part counted once).

Every run it makes is also one of the committed reproduction's
(library/forage/experiments/results/expN: same seeds, same run numbers): its final count and
sampled series must be identical, and the script says how many are (a mismatch is printed and
makes the exit code 1). Nothing here asserts a time; the figures go into benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "library" / "forage" / "experiments"
COMMITTED = EXPERIMENTS / "results"
NAMES = ("exp1", "exp2", "exp3")
COMPILED = "compiling"  # what `hitab experiment` prints while numba compiles a pass


def settings(name: str) -> dict:
    """runs, steps and batch of an experiment file (tomllib: the runner's own reader is the
    package's; this script only needs three numbers)."""
    import tomllib

    text = (EXPERIMENTS / f"{name}.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    return {"runs": data["runs"], "steps": data["steps"], "batch": data["batch"],
            "treatments": len(data["treatments"])}


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_one(name: str, runs: int, out: Path, env: dict, workers: int) -> dict:
    """``hitab experiment`` for ``name`` at ``runs`` runs per treatment; wall and CPU time."""
    # --specialize yes: the full size writes out every treatment's pass (each has at least
    # SPECIALIZE_FROM agent-steps at 100 runs); at the fraction run here the automatic rule
    # would not for exp1 and exp2 (50 runs x 50 agents x 100,000 steps is 2.5e8), and the
    # fraction would time another engine than the evaluation runs.
    command = [sys.executable, "-m", "hitab_dsl.cli.entry", "experiment",
               str(EXPERIMENTS / f"{name}.toml"), "--runs", str(runs), "--out", str(out),
               "--workers", str(workers), "--specialize", "yes"]
    cpu, start = children_cpu(), time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - start, children_cpu() - cpu
    if done.returncode != 0:
        sys.stderr.write(done.stdout + done.stderr)
        raise SystemExit(f"{name}: hitab experiment failed ({done.returncode})")
    return {"wall": wall, "cpu": cpu, "compile": compile_seconds(done.stderr + done.stdout)}


def compile_seconds(printed: str) -> float:
    """What the command said its compiles took (``compiled ... in N s`` lines), 0 if none."""
    import re

    return sum(float(s) for s in re.findall(r"compiled its pass in ([0-9.]+) s", printed))


def task_seconds(out: Path) -> float:
    """The workers' busy time: the tasks' wall times (a row's ``seconds`` is its task's wall
    time over its runs)."""
    import pandas as pd

    rows = pd.read_parquet(out / "parts", columns=["seconds"])
    return float(rows["seconds"].sum())


def compare(name: str, out: Path) -> tuple[int, list[str]]:
    """(runs identical to the committed reproduction's, the differences)."""
    import pandas as pd

    mine = pd.read_parquet(out / "parts")
    theirs = pd.read_parquet(COMMITTED / name / "parts").set_index(["treatment", "run"])
    same, differences = 0, []
    for row in mine.itertuples():
        committed = theirs.loc[(row.treatment, row.run)]
        if row.final == committed.final and list(row.values) == list(committed["values"]):
            same += 1
        else:
            differences.append(f"{name} {row.treatment} run {row.run}: final {row.final} "
                               f"(committed {committed.final})")
    return same, differences


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=NAMES, default=list(NAMES))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--warm-cache", action="store_true",
                        help="use this machine's compiled kernels (default: empty caches)")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)
    env = dict(os.environ)
    scratch = Path(tempfile.mkdtemp(prefix="hitab-evaluation-"))
    if not args.warm_cache:
        env.update(NUMBA_CACHE_DIR=str(scratch / "numba"), HITAB_CACHE_DIR=str(scratch / "hitab"))
    figures, total_wall, total_cpu, compiles, bad = {}, 0.0, 0.0, 0.0, []
    for name in args.only:
        s = settings(name)
        measured = run_one(name, s["batch"], scratch / name, env, args.workers)
        same, differences = compare(name, scratch / name)
        bad += differences
        scale = s["runs"] / s["batch"]
        compiled = measured["compile"]
        # The tasks' time spread over the workers, the compiles in it not scaled (once per
        # plan per machine), and what is not the tasks' (start-up, the plan's timing, the
        # cluster) once.
        busy = task_seconds(scratch / name)
        fixed = max(measured["wall"] - busy / args.workers, 0.0)
        projected = fixed + ((busy - compiled) * scale + compiled) / args.workers
        projected_cpu = measured["cpu"] * scale - compiled * (scale - 1)
        run_ticks = s["batch"] * s["treatments"] * s["steps"]
        figures[name] = dict(measured, busy=busy, fixed=fixed,
                             runs=s["batch"] * s["treatments"], steps=s["steps"],
                             identical=same, projected_wall=projected,
                             projected_cpu=projected_cpu,
                             us_per_run_tick=measured["cpu"] / run_ticks * 1e6)
        total_wall += projected
        total_cpu += projected_cpu
        compiles += compiled
        print(f"{name}: {s['batch']} runs x {s['treatments']} treatments x {s['steps']:,} steps "
              f"in {measured['wall']:.0f} s wall, {measured['cpu']:.0f} s CPU "
              f"({figures[name]['us_per_run_tick']:.1f} us CPU a run-tick; compiles "
              f"{compiled:.0f} s); {same} of {figures[name]['runs']} runs identical to the "
              f"committed reproduction; full size ({s['runs']} runs a treatment): about "
              f"{projected / 60:.1f} min wall, {projected_cpu / 60:.1f} min CPU", flush=True)
    print(f"whole evaluation ({', '.join(args.only)}): about {total_wall / 60:.1f} min wall, "
          f"{total_cpu / 60:.1f} min CPU on {args.workers} workers (compiles {compiles:.0f} s, "
          f"{'warm' if args.warm_cache else 'empty'} caches); target 60 min wall")
    for line in bad:
        print("DIFFERS:", line)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
