"""The batched engine against the reference interpreter on random libraries and layouts.

Each example builds a library from one seed: agent HFAs of one to three levels (parameters
bound through them, `any` blocks, hand-written rules over boolean, continuous, categorical and
flag features, learned trees with pure and probabilistic leaves, flag states, once behaviors),
and, for a layout, a Level 1 controller over the agents and sometimes a Level 2 controller over
those (aggregate features of every kind, some `within N`, a world-provided feature, derived
targets by closest/argmax/argmin, direct states of HFAs and of basic behaviors, own sub-HFAs,
controller flag states). Both engines run it in a world whose features are a pure function of
the tick, the agent and the call (so either engine, asking in any order, gets the same
numbers), and every tick's records must be identical: every agent's stack, states entered,
feature vectors, behavior, arguments and flags, every controller's stack and features, and the
world's act calls. Some examples run two seeds as two runs of one engine.

``HITAB_ENGINE_EXAMPLES=2000 pytest tests/test_engine_properties.py`` searches harder.
"""

from __future__ import annotations

import os
import random
import zlib

import numpy as np
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

from hitab_dsl.engine import BatchedEngine
from hitab_dsl.runtime.conformance import library_from_text
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import Program, ReferenceInterpreter
from hitab_dsl.worlds.batch import ProtocolRuns

EXAMPLES = int(os.environ.get("HITAB_ENGINE_EXAMPLES", "60"))
MASK = (1 << 64) - 1

PRELUDE = """\
flag alarm;
target TA;
target TB;
behavior Act0;
behavior Act1;
behavior Once0 once;
behavior Fin raises done;
behavior FinOnce once raises done;
behavior Fail raises failed;
behavior Alarm once raises alarm;
behavior Move(X: target);
behavior Cruise(v: float [0, 1]);
feature B0: boolean;
feature B1: boolean;
feature C0: continuous [0, 10];
feature C1: continuous [0, 10];
feature K: categorical {red, green, blue};
feature Near(X: target): boolean;
feature Dist(X: target): continuous [0, 10];
feature Done: boolean = raised(done);
feature Failed: boolean = raised(failed);
agent Bot;
"""
BASIC = ["Act0", "Act0", "Act1", "Once0", "Fin", "FinOnce", "Fail", "Alarm", "Move", "Move",
         "Cruise"]
CALM = ["Act0", "Act1", "Once0", "Move", "Cruise"]
FLAGS = ["done", "failed", "alarm"]
NUMERIC = ("C0", "C1", "Dist")
CATEGORIES = ("red", "green", "blue")


# ---- the world ----------------------------------------------------------------------------------


def _mix(*parts: int) -> int:
    h = 0x9E3779B97F4A7C15
    for part in parts:
        h = ((h ^ (part & MASK)) * 0xBF58476D1CE4E5B9) & MASK
        h ^= h >> 31
        h = (h * 0x94D049BB133111EB) & MASK
        h ^= h >> 29
    return h


def _text_hash(text: str) -> int:
    return zlib.crc32(text.encode())


class HashWorld:
    """A protocol world whose every value is a pure function of (seed, tick, agent, call):
    features hold for a few ticks (so states persist), continuous values fall on a grid of
    0.5 (so they meet thresholds exactly), positions are integers (so distances tie)."""

    name = "hash"

    def __init__(self, library, agents: int, seed: int):
        self.library = library
        self.agents = agents
        self.seed = seed
        self.tick = 0
        self.acts: list[tuple[int, str, tuple, tuple]] = []

    @property
    def agent_count(self) -> int:
        return self.agents

    def _value(self, key: int, agent: int, kind: str, values: tuple, low, high) -> float:
        period = 1 + key % 4
        h = _mix(self.seed, key, agent, self.tick // period)
        if kind == "boolean":
            return float(h % 3 == 0)
        if kind == "categorical":
            return float(h % max(len(values), 1))
        lo, hi = (low or 0.0), (high if high is not None else 10.0)
        steps = int((hi - lo) * 2)
        return lo + (h % (steps + 1)) / 2

    def feature(self, name, arguments, agents):
        feature = self.library.features[name]
        key = _text_hash(name + repr(tuple(arguments)))
        return np.array([self._value(key, int(a), feature.kind, feature.values, feature.low,
                                     feature.high) for a in agents])

    def controller_feature(self, name, arguments, agents):
        h = _mix(self.seed, _text_hash(name), self.tick, *[int(a) for a in agents])
        return (h % 11) / 10

    def positions(self, agents):
        return np.array([[float(_mix(self.seed, 1, int(a), self.tick // 3) % 8),
                          float(_mix(self.seed, 2, int(a), self.tick // 3) % 8)]
                         for a in agents])

    def act(self, behavior, arguments, agents):
        self.acts.append((self.tick, behavior, tuple(arguments), tuple(int(a) for a in agents)))

    def advance(self):
        self.tick += 1


# ---- random libraries -----------------------------------------------------------------------


class _Gen:
    def __init__(self, seed: int):
        self.rng = random.Random(seed)

    def chance(self, p: float) -> bool:
        return self.rng.random() < p

    def pick(self, items):
        return self.rng.choice(list(items))

    # -- conditions over a feature vector of aliased columns --------------------------------

    def atom(self, columns: list[tuple[str, str]], flags: bool) -> str:
        """``columns``: (alias, kind) pairs; kind boolean/continuous/categorical."""
        options = []
        for alias, kind in columns:
            if kind == "boolean":
                options += [alias, f"not {alias}", f"{alias} == true", f"{alias} != false"]
            elif kind == "continuous":
                v = self.rng.randint(0, 20) / 2
                options += [f"{alias} {self.pick(['<', '<=', '>', '>='])} {v:g}",
                            f"{alias} == {v:g}"]
            else:
                options += [f"{alias} == {self.pick(CATEGORIES)}",
                            f"{alias} in {{{', '.join(self.rng.sample(CATEGORIES, 2))}}}",
                            f"{alias} != {self.pick(CATEGORIES)}"]
        if flags:
            options += [f"raised({self.pick(FLAGS)})"] * 2
        if self.chance(0.05):
            options.append(self.pick(["true", "false"]))
        return self.pick(options) if options else "true"

    def condition(self, columns, flags: bool, depth: int = 0) -> str:
        kind = self.pick(["atom"] * 5 + (["and", "or", "not"] if depth < 2 else []))
        if kind == "atom":
            return self.atom(columns, flags)
        if kind == "not":
            return f"not ({self.condition(columns, flags, depth + 1)})"
        return (f"({self.condition(columns, flags, depth + 1)} {kind} "
                f"{self.condition(columns, flags, depth + 1)})")

    def tree(self, columns, states: list[str], depth: int = 0) -> list[str]:
        numeric = [(a, k) for a, k in columns]
        if not numeric or depth >= 3 or (depth and self.chance(0.4)):
            if self.chance(0.5):
                return [f"-> {self.pick(states)};"]
            chosen = self.rng.sample(states, min(len(states), self.rng.randint(2, 3)))
            shares = self.pick([(0.5, 0.5), (0.25, 0.75), (0.125, 0.875), (0.5, 0.25, 0.25),
                                (0.25, 0.25, 0.5)])[:len(chosen)]
            if len(shares) < len(chosen) or abs(sum(shares) - 1) > 1e-12:
                shares = (1 / len(chosen),) * len(chosen) if len(chosen) == 2 else \
                    (0.5, 0.25, 0.25)
            body = ", ".join(f"{s}: {p}" for s, p in zip(chosen, shares))
            return [f"-> {{{body}}} samples {self.rng.randint(1, 9)};"]
        alias, kind = self.pick(numeric)
        if kind == "continuous":
            threshold = repr(self.pick([self.rng.randint(0, 20) / 2,
                                        round(self.rng.uniform(0, 10), 6),
                                        0.30000001192092896]))
        elif kind == "categorical":
            threshold = self.pick(["0.5", "1.5"])
        else:
            threshold = "0.5"
        left = self.tree(columns, states, depth + 1)
        right = self.tree(columns, states, depth + 1)
        return ([f"if {alias} <= {threshold} {{"] + ["    " + line for line in left]
                + ["} else {"] + ["    " + line for line in right] + ["}"])

    def transitions(self, lines: list[str], names: list[str], columns, runs_hfa: dict) -> None:
        if self.chance(0.3):
            rules = [f"        {self.condition(columns, False)} -> {self.pick(names)};"
                     for _ in range(self.rng.randint(1, 2))]
            lines += ["    any {"] + rules + ["    }"]
        for state in names:
            choice = self.pick(["rules", "rules", "tree", "tree", "none"])
            if choice == "rules":
                others = [n for n in names if n != state] * 3 + [state]
                rules = [f"        {self.condition(columns, runs_hfa[state])} -> "
                         f"{self.pick(others)};" for _ in range(self.rng.randint(1, 3))]
                lines += [f"    from {state} {{"] + rules + ["    }"]
            elif choice == "tree":
                lines += [f"    from {state} learned {{", "        provenance {", "        }"]
                lines += ["        " + line for line in self.tree(columns, names)]
                lines.append("    }")

    # -- agent HFAs ---------------------------------------------------------------------------

    def agent_hfas(self) -> list[dict]:
        """Bottom level first; each {name, param, text}."""
        hfas: list[dict] = []
        for level in range(self.rng.randint(1, 3)):
            for i in range(1 if level == 0 else self.rng.randint(1, 2)):
                hfas.append(self.agent_hfa(f"H{level}{'ab'[i]}", hfas))
        return hfas

    def agent_hfa(self, name: str, lower: list[dict]) -> dict:
        param = self.chance(0.5)
        targets = ["TA", "TB"] + (["X"] if param else [])
        pool = [("B0", "boolean"), ("B1", "boolean"), ("C0", "continuous"),
                ("C1", "continuous"), ("K", "categorical"), ("Done", "boolean"),
                ("Failed", "boolean")]
        pool += [(f"Near({t})", "boolean") for t in targets]
        pool += [(f"Dist({t})", "continuous") for t in targets]
        chosen = self.rng.sample(pool, self.rng.randint(1, 4))
        columns = [(f"f{j}", kind) for j, (_, kind) in enumerate(chosen)]
        names = [f"S{j}" for j in range(self.rng.randint(2, 4))]
        start = self.rng.randrange(len(names))
        lines = [f"hfa {name}{'(X: target)' if param else ''} {{",
                 "    features " + ", ".join(f"f{j} = {call}"
                                             for j, (call, _) in enumerate(chosen)) + ";"]
        runs_hfa = {}
        for index, state in enumerate(names):
            calm = index == start and not self.chance(0.1)
            if lower and self.chance(0.6):
                child = self.pick(lower)
                binding = child["name"] + (f"(X = {self.pick(targets)})" if child["param"]
                                           else "")
                runs_hfa[state] = True
            else:
                basic = self.pick(CALM if calm else BASIC)
                binding = {"Move": f"Move({self.pick(targets)})",
                           "Cruise": f"Cruise({self.pick(['0', '0.5', '1'])})"}.get(basic, basic)
                runs_hfa[state] = False
            if not calm and self.chance(0.1):
                binding += f" raises {self.pick(FLAGS)}"
            lines.append(f"    {'start ' if index == start else ''}state {state}: {binding};")
        self.transitions(lines, names, columns, runs_hfa)
        lines.append("}")
        return {"name": name, "param": param, "text": "\n".join(lines)}

    # -- controllers ------------------------------------------------------------------------

    def level1(self, agent_hfas: list[dict]) -> tuple[str, list[dict], list[tuple[str, str]]]:
        """Controller Ctl1 over Bot: its text, its HFAs and its features (name, kind)."""
        features: list[tuple[str, str]] = [("Crowd", "continuous")]
        lines = ["controller Ctl1 over Bot {", "    feature Crowd: continuous [0, 1];"]
        conditions = ["B0", "not B1", "Near(TA)", "Dist(TB) < 5", "C0 >= 5", "K == red",
                      "Done", "raised(alarm)", "raised(done) or B1", "Failed"]
        for i in range(self.rng.randint(2, 5)):
            aggregate = self.pick(["any", "all", "count", "fraction", "mean", "min", "max"])
            if aggregate in ("mean", "min", "max"):
                argument = self.pick(["C0", "C1", "Dist(TA)"])
                kind = "continuous"
            else:
                argument = self.pick(conditions)
                kind = "boolean" if aggregate in ("any", "all") else "continuous"
            window = f" within {self.rng.randint(2, 5)}" if self.chance(0.3) else ""
            lines.append(f"    feature A{i} = {aggregate}({argument}){window};")
            features.append((f"A{i}", kind))
        # The name C0 at this level too, so a level above can argmax down to an agent.
        lines.append("    feature C0 = max(C0);")
        features.append(("C0", "continuous"))
        lines += ["    target Cl = closest(B0);", "    target Mx = argmax(C0);",
                  "    target Mn = argmin(Dist(TA));"]
        hfas: list[dict] = []
        for i in range(self.rng.randint(1, 3)):
            hfas.append(self.controller_hfa(f"G{i}", hfas, agent_hfas, features,
                                            ["TA", "TB", "Cl", "Mx", "Mn"]))
        lines += ["    " + line for h in hfas for line in h["text"].splitlines()]
        lines.append("}")
        return "\n".join(lines), hfas, features

    def level2(self, level1_hfas: list[dict], level1_features) -> tuple[str, list[dict]]:
        numeric = [n for n, k in level1_features if k == "continuous"]
        lines = ["controller Ctl2 over Ctl1 {", "    feature Crowd: continuous [0, 1];"]
        features: list[tuple[str, str]] = [("Crowd", "continuous")]
        for i in range(self.rng.randint(1, 3)):
            name, kind = self.pick(level1_features)
            if kind == "continuous" and self.chance(0.5):
                aggregate = self.pick(["mean", "min", "max"])
                lines.append(f"    feature D{i} = {aggregate}({name});")
                features.append((f"D{i}", "continuous"))
            else:
                condition = name if kind == "boolean" else f"{name} > 0.5"
                if self.chance(0.3):
                    condition = "raised(done)"
                aggregate = self.pick(["any", "all", "count", "fraction"])
                window = f" within {self.rng.randint(2, 4)}" if self.chance(0.3) else ""
                lines.append(f"    feature D{i} = {aggregate}({condition}){window};")
                features.append((f"D{i}", "boolean" if aggregate in ("any", "all")
                                 else "continuous"))
        del numeric
        lines.append("    target Top = argmax(C0);")
        hfas: list[dict] = []
        for i in range(self.rng.randint(1, 2)):
            hfas.append(self.controller_hfa(f"T{i}", hfas, level1_hfas, features, ["TA", "Top"],
                                            basics=False))
        lines += ["    " + line for h in hfas for line in h["text"].splitlines()]
        lines.append("}")
        return "\n".join(lines), hfas

    def controller_hfa(self, name: str, own: list[dict], below: list[dict], features,
                       targets: list[str], basics: bool = True) -> dict:
        param = self.chance(0.3)
        targets = targets + (["X"] if param else [])
        chosen = self.rng.sample(features, self.rng.randint(1, min(3, len(features))))
        columns = [(f"c{j}", kind) for j, (_, kind) in enumerate(chosen)]
        names = [f"R{j}" for j in range(self.rng.randint(2, 3))]
        start = self.rng.randrange(len(names))
        lines = [f"hfa {name}{'(X: target)' if param else ''} {{",
                 "    features " + ", ".join(f"c{j} = {n}" for j, (n, _) in enumerate(chosen))
                 + ";"]
        runs_hfa = {}
        for index, state in enumerate(names):
            options = ["hfa"] * 3 + (["basic"] * 2 if basics else []) + (["own"] if own else [])
            what = self.pick(options)
            if what == "own":
                child = self.pick(own)
                binding = child["name"] + (f"(X = {self.pick(targets)})" if child["param"]
                                           else "")
            elif what == "hfa":
                child = self.pick(below)
                binding = "direct " + child["name"] + (f"(X = {self.pick(targets)})"
                                                       if child["param"] else "")
            else:
                basic = self.pick(["Act0", "Act1", "Move", "Fin", "Once0", "Alarm"])
                binding = "direct " + (f"Move({self.pick(targets)})" if basic == "Move"
                                       else basic)
            runs_hfa[state] = False
            if index != start and self.chance(0.15):
                binding += f" raises {self.pick(['done', 'alarm'])}"
            lines.append(f"    {'start ' if index == start else ''}state {state}: {binding};")
        self.transitions(lines, names, columns, runs_hfa)
        lines.append("}")
        return {"name": name, "param": param, "text": "\n".join(lines)}

    # -- the whole library --------------------------------------------------------------------

    def library(self) -> dict:
        agent_hfas = self.agent_hfas()
        top = agent_hfas[-1]
        parts = [PRELUDE] + [h["text"] for h in agent_hfas]
        spec = {"top": top["name"], "arguments": {"X": "TA"} if top["param"] else {},
                "layout": None, "agents": self.rng.randint(1, 4)}
        if self.chance(0.65):
            # Level-0 agents run a parameterless HFA (the layout binds none here).
            runs = next((h for h in reversed(agent_hfas) if not h["param"]), None)
            if runs is None:
                extra = {"name": "Idle", "param": False,
                         "text": "hfa Idle {\n    start state I: Act0;\n}"}
                parts.append(extra["text"])
                runs = extra
            text1, hfas1, features1 = self.level1(agent_hfas)
            parts.append(text1)
            g1 = self.rng.randint(1, 4)
            plain1 = [h for h in hfas1 if not h["param"]]
            if not plain1:
                hfas1.append({"name": "Gx", "param": False,
                              "text": "hfa Gx {\n    start state R: direct Act0;\n}"})
                parts[-1] = parts[-1][:-1] + "    hfa Gx {\n        start state R: direct " \
                                             "Act0;\n    }\n}"
                plain1 = [hfas1[-1]]
            levels = [f"    level 1: Ctl1 runs {self.pick(plain1)['name']} over {g1};",
                      f"    level 0: Bot runs {runs['name']};"]
            roots = self.rng.randint(1, 2)
            agents = roots * g1
            if self.chance(0.5):
                text2, hfas2 = self.level2(hfas1, features1)
                plain2 = [h for h in hfas2 if not h["param"]]
                if plain2:
                    parts.append(text2)
                    g2 = self.rng.randint(1, 3)
                    levels.insert(0, f"    level 2: Ctl2 runs {self.pick(plain2)['name']} "
                                     f"over {g2};")
                    agents = roots * g2 * g1
            parts.append("layout Random {\n" + f"    roots {roots};\n" + "\n".join(levels)
                         + "\n}")
            spec.update(layout="Random", agents=agents)
        spec["text"] = "\n\n".join(parts) + "\n"
        spec["leaves"] = self.pick(["sample", "sample", "argmax"])
        return spec


# ---- running both engines -------------------------------------------------------------------


def _reference(library, spec, seed: int):
    world = HashWorld(library, spec["agents"], seed)
    program = Program(library)
    if spec["layout"]:
        run = HierarchyInterpreter(program, spec["layout"], world, seed=seed,
                                   leaves=spec["leaves"])
    else:
        run = ReferenceInterpreter(program, spec["top"], world, arguments=spec["arguments"],
                                   seed=seed, leaves=spec["leaves"])
    return run, world


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), ticks=st.integers(25, 60), runs=st.sampled_from([1, 1, 2]))
def test_batched_engine_gives_the_reference_records(seed: int, ticks: int, runs: int) -> None:
    spec = _Gen(seed).library()
    note(spec["text"])
    library = library_from_text(spec["text"], "random.hfa")
    assert library.ok, [f"{d.location()}: {d.message}" for d in library.errors]
    seeds = [seed % 1000 + r for r in range(runs)]
    references = [_reference(library, spec, s) for s in seeds]
    expected = [[run.step() for _ in range(ticks)] for run, _ in references]
    worlds = [HashWorld(library, spec["agents"], s) for s in seeds]
    kwargs = ({"layout": spec["layout"]} if spec["layout"]
              else {"hfa": spec["top"], "arguments": spec["arguments"]})
    engine = BatchedEngine(Program(library), ProtocolRuns(worlds), seeds=seeds,
                           leaves=spec["leaves"], record=True, **kwargs)
    got = engine.run(ticks)
    for r in range(runs):
        for tick in range(ticks):
            assert got[tick][r] == expected[r][tick], (
                f"run {r} tick {tick}:\nbatched   {got[tick][r]}\nreference {expected[r][tick]}")
        assert worlds[r].acts == references[r][1].acts


def test_the_generator_reaches_every_construct() -> None:
    """The examples above are only as good as what they contain: over the first seeds the
    generated libraries use every construct the engine runs."""
    text = "\n".join(_Gen(seed).library()["text"] for seed in range(40))
    for construct in ("learned", "any {", " raises ", "raised(", "within ", "closest(",
                      "argmax(", "argmin(", "direct Move", "direct Fin", "level 2:",
                      " in {", "samples", "(X = X)", "= mean(", "= count(", "= fraction(",
                      "Once0", "FinOnce", "Cruise("):
        assert construct in text, construct
