"""Benchmark: learn every state of an HFA from 10,000 examples, export it, predict with it.

A synthetic HFA with 8 states and 6 feature columns (continuous, angle, boolean) is written to
a temporary folder; 10,000 examples are drawn from a fixed seed (sources spread over the 8
states; next states a function of the features, with 5% label noise, so the trees are of a
realistic size). Then, as medians of ``--runs`` runs:

- **fit**: :class:`hitab_dsl.learning.fit.StateTrees` ``.fit`` over every state (the checks —
  non-finite values, contradictions, constant and duplicated features — included);
- **export**: the trained HFA as .hfa text (:func:`hitab_dsl.learning.export.trained_hfa` and
  the formatter), and the full :func:`~hitab_dsl.learning.export.save_trained_hfa` (which also
  loads the text to check it, and writes atomically);
- **predictions**: the walker of :mod:`hitab_dsl.learning.trees` on the loaded arrays — one
  vector per call (what the reference interpreter does per agent) and a batch of 10,000 —
  against scikit-learn's ``predict_proba``, per call and per batch.

    .venv/bin/python benchmarks/fit_states.py
    .venv/bin/python benchmarks/fit_states.py --examples 50000 --runs 3
    .venv/bin/python benchmarks/fit_states.py --trace 200000   # `hitab train` on a trace file

With ``--trace N`` it instead writes a trace file of N such examples and times the whole
`hitab train` command on it, once (reading, checking, fitting, exporting, loading the result
to check it, writing), then loads the trained file; it prints the tree sizes and depths.

Target: fit under 0.5 s for 10,000 examples. Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

from hitab_dsl.language import ast
from hitab_dsl.language.fmt import format_ast
from hitab_dsl.learning.examples import Example, ExampleKind
from hitab_dsl.learning.export import save_trained_hfa, trained_hfa
from hitab_dsl.learning.fit import StateTrees
from hitab_dsl.learning.trees import from_ast
from hitab_dsl.model import load_library

TARGET_FIT_SECONDS = 0.5
STATES = ("Cruise", "TurnLeft", "TurnRight", "Approach", "Grab", "Haul", "Wait", "Back")

LIBRARY = """\
world synthetic;

target Goal;

behavior Forward;
behavior RotateLeft;
behavior RotateRight;
behavior Stop;

feature DistanceTo(X: target): continuous [0, 100];
feature DirectionTo(X: target): angle;
feature Seen: boolean;
feature Load: continuous [0, 1];
feature Noise: continuous [0, 1];

hfa Synth(X: target) {
    features dist = DistanceTo(X), bearing = DirectionTo(X), Seen, Load, Noise, home = DistanceTo(Goal);

    start state Cruise: Forward;
    state TurnLeft: RotateLeft;
    state TurnRight: RotateRight;
    state Approach: Forward;
    state Grab: Stop;
    state Haul: Forward;
    state Wait: Stop;
    state Back: RotateLeft;
}
"""
KEYS = ("dist", "bearing", "Seen", "Load", "Noise", "home")


def make_examples(n: int, seed: int) -> list[Example]:
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(0, 100, n), rng.uniform(-np.pi, np.pi, n),
                         (rng.random(n) < 0.4).astype(float), rng.random(n), rng.random(n),
                         rng.uniform(0, 100, n)])
    sources = rng.integers(0, len(STATES), n)
    out = []
    for i in range(n):
        dist, bearing, seen, load, noise, home = X[i]
        if bearing > 0.4:
            target = "TurnLeft"
        elif bearing < -0.4:
            target = "TurnRight"
        elif seen and dist < 10:
            target = "Grab" if dist < 2 else "Approach"
        elif load > 0.7:
            target = "Haul" if home > 5 else "Back"
        elif noise < 0.1:
            target = "Wait"
        else:
            target = "Cruise"
        if rng.random() < 0.05:
            target = STATES[int(rng.integers(len(STATES)))]
        out.append(Example(i, i, 0, "Synth", {"X": "Goal"}, STATES[int(sources[i])], target,
                           dict(zip(KEYS, map(float, X[i]))), ExampleKind.SWITCH))
    return out


def median_time(fn: Callable[[], object], runs: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(runs):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def train_trace(n: int, seed: int) -> None:
    """`hitab train` on a trace of ``n`` examples, whole process, timed once."""
    import subprocess
    import sys

    from hitab_dsl.learning.traces import make_header, write_trace

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "lib"
        folder.mkdir()
        (folder / "synth.hfa").write_text(LIBRARY, encoding="utf-8")
        library = load_library(folder)
        trace = Path(tmp) / "synth.jsonl"
        start = time.perf_counter()
        write_trace(trace, make_header(library, "Synth"), make_examples(n, seed))
        written = time.perf_counter() - start
        out = folder / "synth_trained.hfa"
        command = [sys.executable, "-c", "import sys; from hitab_dsl.cli.entry import main; "
                   "sys.exit(main())", "train", str(folder), "--hfa", "Synth", "--traces",
                   str(trace), "-o", str(out)]
        start = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True)
        took = time.perf_counter() - start
        print(f"`hitab train` on a trace of {n:,} examples ({trace.stat().st_size / 2**20:.1f} "
              f"MiB, written in {written:.1f} s): exit {result.returncode}, {took:.1f} s "
              "whole process")
        if result.returncode != 0:
            print(result.stderr[-2000:])
            return
        for line in result.stdout.splitlines()[1:]:
            print("  " + line)
        deep = result.stderr.count("WL138")
        start = time.perf_counter()
        reloaded = load_library(out)
        print(f"  trained file: {out.stat().st_size / 2**20:.1f} MiB, loads in "
              f"{time.perf_counter() - start:.1f} s ({len(reloaded.errors)} errors); trees "
              f"stopped at the depth limit: {deep}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--examples", type=int, default=10_000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--seed", type=int, default=20261213)
    parser.add_argument("--trace", type=int, metavar="N",
                        help="time `hitab train` on a trace file of N examples instead")
    args = parser.parse_args()
    if args.trace:
        train_trace(args.trace, args.seed)
        return

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "lib"
        folder.mkdir()
        (folder / "synth.hfa").write_text(LIBRARY, encoding="utf-8")
        library = load_library(folder)
        assert library.ok, library.errors
        hfa = library.hfa("Synth")
        examples = make_examples(args.examples, args.seed)

        fit_s, est = median_time(lambda: StateTrees(random_state=0).fit(examples, hfa),
                                 args.runs)
        assert isinstance(est, StateTrees)
        nodes = {s: t.tree_.node_count for s, t in est.trees_.items()}
        text_s, text = median_time(lambda: format_ast(ast.FileAst(
            (trained_hfa(library, "Synth", est, name="SynthTrained").decl,))), args.runs)
        out = folder / "synth_trained.hfa"
        save_s, _ = median_time(lambda: save_trained_hfa(library, "Synth", est, out,
                                                         traces=["sha256:" + "0" * 64]),
                                args.runs)
        reloaded = load_library(folder)
        assert reloaded.ok, reloaded.errors
        trained = reloaded.hfa("SynthTrained")
        order = [KEYS.index(c.key) for c in trained.columns]

        print(f"HFA Synth: {len(STATES)} states, {len(KEYS)} features, {len(examples):,} "
              f"examples (seed {args.seed}); medians of {args.runs} runs")
        verdict = "met" if fit_s < TARGET_FIT_SECONDS else "MISSED"
        print(f"  fit, every state        {fit_s * 1000:8.1f} ms   (target < "
              f"{TARGET_FIT_SECONDS * 1000:.0f} ms: {verdict})")
        print(f"  export to .hfa text     {text_s * 1000:8.1f} ms   ({len(str(text)):,} "
              f"characters, {str(text).count(chr(10)):,} lines)")
        print(f"  save_trained_hfa        {save_s * 1000:8.1f} ms   (export + load check + "
              "atomic write)")
        print("  tree sizes (nodes):     " + ", ".join(f"{s} {n}" for s, n in nodes.items()))

        rng = np.random.default_rng(1)
        X = np.column_stack([rng.uniform(0, 100, 10_000), rng.uniform(-np.pi, np.pi, 10_000),
                             (rng.random(10_000) < 0.4).astype(float), rng.random(10_000),
                             rng.random(10_000), rng.uniform(0, 100, 10_000)])
        state = "Cruise"
        clf = est.trees_[state]
        arrays = from_ast(trained.learned[state].root, trained)
        Xw = np.ascontiguousarray(X[:, order])
        assert np.array_equal(arrays.proba(Xw)[:, [list(trained.states).index(c)
                                                   for c in est.classes_of(state)]],
                              clf.predict_proba(X))
        singles = 2_000

        def walker_one() -> None:
            for i in range(singles):
                arrays.value[arrays.leaf_of(Xw[i])]

        def sklearn_one() -> None:
            for i in range(singles // 10):
                clf.predict_proba(X[i:i + 1])

        w1, _ = median_time(walker_one, args.runs)
        s1, _ = median_time(sklearn_one, args.runs)
        wb, _ = median_time(lambda: arrays.proba(Xw), args.runs)
        sb, _ = median_time(lambda: clf.predict_proba(X), args.runs)
        print(f"  predictions, state {state} ({arrays.node_count} nodes, depth "
              f"{clf.get_depth()}):")
        print(f"    walker, one vector per call    {singles / w1:12,.0f} /s   "
              f"({w1 / singles * 1e6:6.2f} us per call)")
        print(f"    sklearn predict_proba, one     {singles / 10 / s1:12,.0f} /s   "
              f"({s1 / (singles / 10) * 1e6:6.2f} us per call)")
        print(f"    walker, batch of 10,000        {10_000 / wb:12,.0f} /s   "
              f"({wb * 1000:6.2f} ms per batch)")
        print(f"    sklearn predict_proba, batch   {10_000 / sb:12,.0f} /s   "
              f"({sb * 1000:6.2f} ms per batch)")


if __name__ == "__main__":
    main()
