"""Benchmark: competence curves of every behavior the shipped demonstrators teach, under each
recording rule (docs/training.md, section 2 "Recording rules" and "Measured").

For each lesson of :mod:`hitab_dsl.demonstrators.lessons` (the forage agents and controllers,
the patrol robots and controller), each seed and each number of switch examples N of the grid
(5, 10, 20, 30, 40, 80):

- **training mode only**: the teacher demonstrates in its scenes until the session holds N
  switches; the transitions are learned from the examples the rule records. One demonstration
  per seed is recorded with every decision (``stays(every=1)``) and each rule's examples are
  derived from it (:func:`hitab_dsl.learning.recording.derive`, exact), so every rule is
  measured on the very same demonstration;
- **with corrections**: the same demonstration, then testing mode with the teacher watching
  and correcting at most 5 times (:func:`hitab_dsl.demonstrators.lessons.teach`), under each
  rule of ``--rules``.

The HFA is taught from a library where it has no transitions yet (its hand-written rules
removed: a state never shown stays in itself), so nothing hand-written helps it. Agreement
with the teacher is measured on held-out situations: every tick of the teacher's own runs in
the same scenes from other seeds (``runs``, and ``switches``: only the ticks where it switched),
and feature vectors uniform over the columns' declared ranges (``uniform``). Task performance:
the learned HFA in place of the hand-coded one in the paper's worlds on the batched engine
(boxes collected in exp1 by Swarm50, Groups10x5 or TwoLevel2x5x5; intruders captured in the
patrol room under the controller, or by four independent robots for Patrol), against the
hand-coded library with the same seeds.

    .venv/bin/python benchmarks/learning_curves.py --quick         # a check, seconds (a test runs it)
    .venv/bin/python benchmarks/learning_curves.py                 # everything, 2 seeds (hours)
    # what docs/training.md quotes: the agents over 2 seeds, the controllers over 1
    .venv/bin/python benchmarks/learning_curves.py --seeds 2 --out agents.json \
        --lessons Goto Wander ReturnWithBox Forage Servo Scatter RunAway Attack Disperse Patrol
    .venv/bin/python benchmarks/learning_curves.py --seeds 1 --out controllers.json \
        --lessons ControlForageL1 ControlForageLN CollectivePatrol CollectivePatrolAndDefer
    .venv/bin/python benchmarks/learning_curves.py --from-json benchmarks/results/learning_curves.json
    .venv/bin/python benchmarks/learning_curves.py --explore       # rule variants, training only
    .venv/bin/python benchmarks/learning_curves.py --corrections   # an external Moore machine

Results go to ``--out`` (JSON, written after each lesson; ``--resume`` keeps lessons already
there), figures to ``--figures`` (one PNG per task), and the markdown table of docs/training.md
to standard output. Printed, never asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from hitab_dsl.demonstrators.lessons import LESSONS, Lesson, agreement, situations, teach, uniform
from hitab_dsl.learning.examples import ExampleKind
from hitab_dsl.learning.ranges import column_ranges
from hitab_dsl.learning.recording import (
    DEFAULT_RECORDING,
    EVERY_DECISION,
    PAPER,
    STAYS,
    RecordingRule,
    derive,
)
from hitab_dsl.model import load_library
from hitab_dsl.model import model as m

RULES = [PAPER, STAYS]  # measured in both modes; --extra adds more, training mode only

ROOT = Path(__file__).resolve().parent.parent
GRID = (5, 10, 20, 30, 40, 80)
CORRECTIONS = 5
TASK_AT = 30  # task performance is measured for the HFA taught from this many switches
HELD_SEEDS = (9001, 9002)
UNIFORM_COUNT = 500

#: The worlds of task performance: (config, layout or top hfa, runs, ticks).
FORAGE_TASKS = {
    "Goto": ("exp1.toml", {"hfa": "Forage"}), "Wander": ("exp1.toml", {"hfa": "Forage"}),
    "ReturnWithBox": ("exp1.toml", {"hfa": "Forage"}), "Forage": ("exp1.toml", {"hfa": "Forage"}),
    "ControlForageL1": ("exp1.toml", {"layout": "Groups10x5"}),
    "ControlForageLN": ("exp1.toml", {"layout": "TwoLevel2x5x5"}),
}
PATROL_LAYOUT = {"Patrol": "FourIndependentRobots"}  # the rest: FourRobotsUnderController
HELD_TICKS = {"Wander": 8000, "ControlForageL1": 5000, "ControlForageLN": 5000,
              "CollectivePatrol": 3000, "CollectivePatrolAndDefer": 3000}


# ---- libraries -----------------------------------------------------------------------------------


def library_of(task: str) -> m.Library:
    library = load_library(ROOT / "library" / task)
    assert library.ok, [d.message for d in library.errors]
    return library


def with_hfa(library: m.Library, hfa: m.HfaDef) -> m.Library:
    """A copy of ``library`` with ``hfa`` in place of the HFA of that name (in memory)."""
    if hfa.scope is None:
        return dataclasses.replace(library, hfas={**library.hfas, hfa.name: hfa})
    controller = library.controllers[hfa.scope]
    controllers = {**library.controllers, hfa.scope: dataclasses.replace(
        controller, hfas={**controller.hfas, hfa.name: hfa})}
    return dataclasses.replace(library, controllers=controllers)


def untrained(library: m.Library, name: str) -> m.Library:
    """The library with HFA ``name`` ready to be trained: its states and features, no
    hand-written rules and no learned trees."""
    hfa = library.hfa(name)
    return with_hfa(library, dataclasses.replace(hfa, rules={}, any_rules=[], learned={}))


def learned(library: m.Library, session) -> m.Library:
    """The library with the session's HFA replaced by what it learned (trees only)."""
    hfa = library.hfa(session.hfa.qualified)
    trees = {state: m.LearnedTree({}, root) for state, root in session.learned_trees().items()}
    return with_hfa(library, dataclasses.replace(hfa, rules={}, any_rules=[], learned=trees))


# ---- one lesson ------------------------------------------------------------------------------


def counts(examples) -> dict[str, int]:
    return {k.value: sum(e.kind is k for e in examples) for k in ExampleKind}


def measure(session, held: dict) -> dict[str, float]:
    return {"runs": agreement(session, held["runs"]),
            "switches": agreement(session, held["runs"], switches_only=True),
            "uniform": agreement(session, held["uniform"])}


def fit_on(lesson: Lesson, blank: m.Library, seed: int, examples) -> Any:
    """A session (nothing stepped) that has learned ``examples``."""
    session = lesson.session(blank, seed)
    session.examples = list(examples)
    session.fit()
    return session


def training_only(lesson: Lesson, blank: m.Library, seed: int, grid, rules, held) -> dict:
    """Per rule and N: agreement of the trees learned from the first N switches."""
    full = teach(lesson, blank, seed=seed, switches=max(grid), corrections=0,
                 recording=EVERY_DECISION, checkpoints=grid)
    hfa = full.session.hfa
    once = {s: d.once or d.is_flag_state for s, d in hfa.states.items()}
    ranges = column_ranges(hfa)
    switch_ticks = [e.tick for e in full.session.examples if e.kind is ExampleKind.SWITCH]
    out: dict[str, dict] = {}
    for rule in rules:
        examples = derive(full.session.examples, rule, source=EVERY_DECISION, once=once,
                          ranges=ranges)
        by_n = {}
        for n in grid:
            if n > len(switch_ticks):
                continue
            prefix = [e for e in examples if e.tick <= switch_ticks[n - 1]]
            session = fit_on(lesson, blank, seed, prefix)
            by_n[n] = {**measure(session, held), "examples": counts(prefix),
                       "ticks": switch_ticks[n - 1] + 1}
        out[str(rule)] = by_n
    return out


def with_corrections(lesson: Lesson, blank: m.Library, seed: int, grid, rules, held,
                     task: dict | None, reached: int) -> dict:
    out: dict[str, dict] = {}
    for rule in rules:
        by_n = {}
        for n in grid:
            if n > reached:
                continue
            taught = teach(lesson, blank, seed=seed, switches=n, corrections=CORRECTIONS,
                           recording=rule)
            row = {**measure(taught.session, held), "corrections": taught.corrections,
                   "examples": counts(taught.session.examples),
                   "ticks": taught.session.tick}
            if task is not None and n == TASK_AT:
                row["task"] = task_metric(lesson, learned(task["library"], taught.session), task)
            by_n[n] = row
        out[str(rule)] = by_n
    return out


# ---- task performance --------------------------------------------------------------------------


def task_setup(lesson: Lesson, library: m.Library, runs: int, ticks: int) -> dict:
    from hitab_dsl.worlds.config import load_world_config

    if lesson.task == "forage":
        name, top = FORAGE_TASKS[lesson.name]
        config = load_world_config(ROOT / "library" / "forage" / "worlds" / name)
    else:
        config = patrol_task_config()
        top = {"layout": PATROL_LAYOUT.get(lesson.name, "FourRobotsUnderController")}
    task = {"library": library, "config": config, "top": top, "runs": runs, "ticks": ticks}
    task["hand_coded"] = task_metric(lesson, library, task)
    return task


def patrol_task_config():
    """The patrol room with intruders coming one after another, soon after each capture, so
    the intruders captured in a run measure how well the robots work (the shipped config's
    three are all caught by any decent team); the boss's visit as shipped."""
    from hitab_dsl.worlds.config import IntruderConfig, load_world_config

    config = load_world_config(ROOT / "library" / "patrol" / "worlds" / "patrol.toml")
    return dataclasses.replace(config, intruder=dataclasses.replace(
        config.intruder, count=40, first=(20, 60), gap=(30, 80)))


def task_metric(lesson: Lesson, library: m.Library, task: dict) -> list[int]:
    """What each run achieves by its last tick (the same seeds for every library)."""
    from hitab_dsl.engine.simulation import Simulation

    sim = Simulation(library, task["config"], seed=0, runs=task["runs"], leaves="argmax",
                     **task["top"])
    sim.run(task["ticks"])
    return [int(v) for v in sim.metric()[:, -1]]


# ---- the whole run -------------------------------------------------------------------------------


def run_lesson(lesson: Lesson, args) -> dict:
    started = time.time()
    library = library_of(lesson.task)
    blank = untrained(library, lesson.hfa)
    hfa = blank.hfa(lesson.hfa)
    held_ticks = args.held_ticks or HELD_TICKS.get(lesson.name, 2000)
    held = {"runs": situations(lesson, blank, seeds=HELD_SEEDS[:args.held], ticks=held_ticks),
            "uniform": uniform(lesson, hfa, count=args.uniform, seed=1)}
    rules_corr = [RecordingRule.parse(r) for r in args.rules]
    rules_train = rules_corr + [RecordingRule.parse(r) for r in args.extra]
    if args.explore:
        rules_train, rules_corr = explore_rules(), []
    task = None
    if args.task and not args.explore:
        task = task_setup(lesson, library, args.task_runs, args.task_ticks)
    result: dict[str, Any] = {"lesson": lesson.name, "hfa": lesson.hfa, "task": lesson.task,
                              "held_out": {"runs": len(held["runs"]),
                                           "switches": int(sum(w != s for s, w in zip(
                                               held["runs"].states, held["runs"].wanted))),
                                           "uniform": len(held["uniform"])},
                              "seeds": {}}
    if task is not None:
        result["hand_coded"] = task["hand_coded"]
        result["task_world"] = {"top": task["top"], "runs": task["runs"],
                                "ticks": task["ticks"]}
    for seed in range(1, args.seeds + 1):
        train = training_only(lesson, blank, seed, args.grid, rules_train, held)
        reached = max((int(n) for by_n in train.values() for n in by_n), default=0)
        corr = with_corrections(lesson, blank, seed, args.grid, rules_corr, held,
                                task if seed == 1 else None, reached)
        result["seeds"][seed] = {"training": train, "corrections": corr}
        print(f"  {lesson.name} seed {seed}: {time.time() - started:.0f} s", file=sys.stderr,
              flush=True)
    result["seconds"] = round(time.time() - started, 1)
    return result


def explore_rules() -> list[RecordingRule]:
    rules = [PAPER]
    for moved in (0.02, 0.05, 0.1, 0.2):
        for cap in (2, 4, 8, 16):
            for before in (True, False):
                rules.append(RecordingRule("stays", moved=moved, cap=cap, before=before))
    for every in (5, 20):
        rules.append(RecordingRule("stays", every=every, cap=8, before=True))
    rules.append(RecordingRule("stays", cap=1, before=True))  # the first kept tick and the last
    return rules


# ---- reading the results -------------------------------------------------------------------------


def curve(result: dict, mode: str, rule: str, metric: str = "runs") -> dict[int, float]:
    """N -> the median over seeds of ``metric``."""
    values: dict[int, list[float]] = {}
    for per_seed in result["seeds"].values():
        for n, row in per_seed[mode].get(rule, {}).items():
            values.setdefault(int(n), []).append(row[metric])
    return {n: statistics.median(v) for n, v in sorted(values.items())}


def table(results: list[dict], rules: list[str]) -> str:
    grid = sorted({int(n) for r in results for s in r["seeds"].values()
                   for mode in s.values() for by_n in mode.values() for n in by_n})
    head = ("| behavior | rule | " + " | ".join(f"N = {n}" for n in grid)
            + " | uniform, N = 30 (with corrections) | task, N = 30 (hand-coded) |")
    lines = [head, "|" + "---|" * (len(grid) + 4)]
    for result in results:
        for rule in rules:
            train = curve(result, "training", rule)
            corr = curve(result, "corrections", rule)
            used = curve(result, "corrections", rule, "corrections")
            cells = []
            for n in grid:
                if n not in train:
                    cells.append("-")
                    continue
                text = f"{train[n]:.2f}"
                if n in corr:
                    text += f" / {corr[n]:.2f} ({used[n]:.0f})"
                cells.append(text)
            uni = curve(result, "corrections", rule, "uniform")
            measured = task_at(result, rule)
            task = "" if measured is None else \
                f"{sum(measured)} ({sum(result['hand_coded'])})"
            short = rule.split("(")[0]
            lines.append(f"| {result['lesson']} | {short} | " + " | ".join(cells)
                         + f" | {uni.get(30, float('nan')):.2f} | {task} |")
    return "\n".join(lines)


TARGET_AGREEMENT, TARGET_SWITCHES = 0.95, 30


def targets(results: list[dict], rule: str) -> str:
    """Per lesson, the issue's target under ``rule``: the fewest switch examples of the grid,
    at most 30, after which the median agreement on the teacher's runs, with at most 5
    corrections, is 0.95 or more; the corrections and examples that took (medians), or the
    best reached by 30 when the target is not met."""
    lines = [f"| behavior | target met ({rule.split('(')[0]}) | switches | corrections | "
             "examples (switch / stay / default / correction) | agreement |",
             "|---|---|---|---|---|---|"]
    for result in results:
        corr = curve(result, "corrections", rule)
        within = [n for n in sorted(corr) if n <= TARGET_SWITCHES]
        met = [n for n in within if corr[n] >= TARGET_AGREEMENT]
        n = met[0] if met else (max(within, key=lambda k: corr[k]) if within else None)
        if n is None:
            lines.append(f"| {result['lesson']} | not measured | | | | |")
            continue
        used = curve(result, "corrections", rule, "corrections")[n]
        kinds = [statistics.median(row["examples"][k] for s in result["seeds"].values()
                                   if (row := s["corrections"][rule].get(str(n)) or
                                       s["corrections"][rule].get(n)))
                 for k in ("switch", "stay", "default", "correction")]
        lines.append(f"| {result['lesson']} | {'yes' if met else 'no'} | {n} | {used:.0f} | "
                     + " / ".join(f"{k:.0f}" for k in kinds) + f" | {corr[n]:.3f} |")
    return "\n".join(lines)


def task_at(result: dict, rule: str) -> list[int] | None:
    """The task metric per run of the HFA taught under ``rule`` from TASK_AT switches (seed 1)."""
    seed1 = result["seeds"].get("1") or result["seeds"].get(1) or {}
    by_n = seed1.get("corrections", {}).get(rule, {})
    row = by_n.get(str(TASK_AT)) or by_n.get(TASK_AT)
    return row.get("task") if row else None


def task_note(result: dict, rules: list[str]) -> str:
    """``"\n task at N=30: paper 16, stays 16, hand-coded 17"`` (sums over runs), if measured."""
    found = [(rule.split("(")[0], task_at(result, rule)) for rule in rules]
    if "hand_coded" not in result or not any(v is not None for _, v in found):
        return ""
    what = "boxes" if result["task"] == "forage" else "captures"
    return (f"\n{what} at N = {TASK_AT}: " + ", ".join(f"{r} {sum(v)}" for r, v in found
                                                      if v is not None)
            + f", hand-coded {sum(result['hand_coded'])}")


def figures(results: list[dict], rules: list[str], folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for task in ("forage", "patrol"):
        mine = [r for r in results if r["task"] == task]
        if not mine:
            continue
        cols = 4
        rows = -(-len(mine) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
        for ax, result in zip(axes.flat, mine):
            for rule, colour in zip(rules, ("tab:red", "tab:blue", "tab:green", "tab:purple")):
                short = rule.split("(")[0]
                train = curve(result, "training", rule)
                corr = curve(result, "corrections", rule)
                if train:
                    ax.plot(list(train), list(train.values()), "--", color=colour, marker="o",
                            ms=3, label=f"{short}, training mode")
                if corr:
                    ax.plot(list(corr), list(corr.values()), "-", color=colour, marker="s",
                            ms=3, label=f"{short}, + ≤{CORRECTIONS} corrections")
            ax.axhline(0.95, color="grey", lw=0.8, ls=":")
            ax.set_xscale("log", base=2)
            ax.set_xticks(list(GRID), [str(n) for n in GRID])
            ax.set_ylim(0.0, 1.02)  # the paper rule's worst (Attack 0.02) in view
            ax.set_title(result["lesson"] + task_note(result, rules), fontsize=9)
            ax.set_xlabel("switch examples", fontsize=8)
            ax.set_ylabel("agreement, teacher's runs", fontsize=8)
            ax.tick_params(labelsize=7)
        for ax in list(axes.flat)[len(mine):]:
            ax.axis("off")
        handles, labels = axes.flat[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
        fig.suptitle(f"{task}: agreement with the teacher on held-out ticks of its own runs "
                     "(median over seeds)", fontsize=11)
        fig.tight_layout(rect=(0, 0.05, 1, 0.96))
        path = folder / f"learning-curves-{task}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--lessons", nargs="*", default=list(LESSONS), choices=list(LESSONS))
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--held", type=int, default=2, help="held-out seeds of teacher runs")
    parser.add_argument("--grid", type=lambda s: tuple(int(x) for x in s.split(",")),
                        default=GRID)
    parser.add_argument("--rules", nargs="*", default=[str(r) for r in RULES],
                        help="the rules measured in both modes (default: paper and the default)")
    parser.add_argument("--extra", nargs="*", default=[], help="more rules, training mode only")
    parser.add_argument("--explore", action="store_true",
                        help="many stays variants, training mode only (picks the default)")
    parser.add_argument("--no-task", dest="task", action="store_false")
    parser.add_argument("--task-runs", type=int, default=4)
    parser.add_argument("--task-ticks", type=int, default=3000)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results"
                        / "learning_curves.json")
    parser.add_argument("--figures", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--from-json", type=Path, nargs="+", default=None,
                        help="print the table and draw the figures from saved results (several "
                             "files: their lessons together)")
    parser.add_argument("--held-ticks", type=int, default=0,
                        help="ticks per held-out run (0: the lesson's)")
    parser.add_argument("--uniform", type=int, default=UNIFORM_COUNT,
                        help="uniform held-out vectors per state")
    parser.add_argument("--corrections", action="store_true",
                        help="only the corrections study against an external Moore machine "
                             "(benchmarks/corrections_study.py)")
    parser.add_argument("--quick", action="store_true",
                        help="a check that runs in seconds: Goto, N = 5 and 10, one seed, "
                             "short held-out runs, no task (tests/test_learning_curves.py)")
    args = parser.parse_args(argv)
    if args.corrections:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from corrections_study import table as corrections_table

        print(corrections_table(args.seeds if args.seeds != 2 else 6))
        return 0
    if args.quick:
        args.lessons, args.seeds, args.held, args.grid = ["Goto"], 1, 1, (5, 10)
        args.held_ticks, args.uniform, args.task = 600, 100, False

    if args.from_json is not None:
        results = [r for path in args.from_json for r in json.loads(path.read_text())["results"]]
    else:
        results = []
        if args.resume and args.out.exists():
            results = json.loads(args.out.read_text())["results"]
        done = {r["lesson"] for r in results}
        for name in args.lessons:
            if name in done:
                continue
            print(f"{name} ...", file=sys.stderr, flush=True)
            results.append(run_lesson(LESSONS[name], args))
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps({"default": str(DEFAULT_RECORDING),
                                            "results": results}, indent=1, sort_keys=True))
    if args.explore:
        print(explore_summary(results))
        return 0
    rules = list(next(iter(results[0]["seeds"].values()))["corrections"])
    print(table(results, rules))
    print()
    for rule in rules:
        print(targets(results, rule))
        print()
    for path in figures(results, rules, args.figures):
        print(f"wrote {path}", file=sys.stderr)
    return 0


def explore_summary(results: list[dict]) -> str:
    """Per rule: agreement on the teacher's runs at N = 10, 20, 30, training mode only, the
    median over lessons, and the worst lesson."""
    rules = list(next(iter(results[0]["seeds"].values()))["training"])
    lines = ["rule | N=10 median (worst) | N=20 | N=30 | switches@20 | uniform@20 | examples@20"]
    for rule in rules:
        cells = []
        for n in (10, 20, 30):
            values = [(curve(r, "training", rule).get(n), r["lesson"]) for r in results]
            values = [(v, name) for v, name in values if v is not None]
            worst = min(values)
            cells.append(f"{statistics.median(v for v, _ in values):.3f} "
                         f"({worst[0]:.2f} {worst[1]})")
        sw = statistics.median(v for r in results
                               if (v := curve(r, "training", rule, "switches").get(20))
                               is not None)
        un = statistics.median(v for r in results
                               if (v := curve(r, "training", rule, "uniform").get(20))
                               is not None)
        ex = statistics.median(sum(row["examples"].values()) for r in results
                               for s in r["seeds"].values()
                               if (row := s["training"][rule].get("20") or
                                   s["training"][rule].get(20)))
        lines.append(f"{rule} | " + " | ".join(cells) + f" | {sw:.3f} | {un:.3f} | {ex:.0f}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
