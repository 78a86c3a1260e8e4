"""The fused agent pass written out for one plan (hitab_dsl/engine/specialize.py): the same
numbers as the pass it is written from, a cache that never serves other code, and source made
only of the plan's numbers.

The end-to-end runs use the machine's cache (15-30 s a plan the first time); the cache's own
tests a fresh folder shared by this module."""

from __future__ import annotations

import random
import re
import warnings

import numpy as np
import pytest
from numba import njit

from hitab_dsl.engine import BatchedEngine, kernels, specialize
from hitab_dsl.engine import plan as p
from hitab_dsl.engine.check import trained_stand_ins, world_config
from hitab_dsl.engine.simulation import run_seeds
from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import Program
from hitab_dsl.worlds.forage import ForageRuns, ForageWorld

from test_engine import FORAGE_SMALL, LIBRARY, assert_same_runs, forage_pass_case


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("passes")


@pytest.fixture
def in_cache(cache, monkeypatch):
    monkeypatch.setenv("HITAB_CACHE_DIR", str(cache))
    return cache


# ---- rules as expressions ---------------------------------------------------------------------

#: Features 0-3 take any float (the comparisons and tests); 4-5 only small integers, as a
#: categorical feature does (int() of a NaN or an infinity is undefined, for holds too).
ANY_VALUES = (0.0, -0.0, 1.0, -1.0, 0.5, 4.5, 3.0, 1e300, -1e-300, np.inf, -np.inf, np.nan)
CATEGORIES = (0.0, 1.0, 2.0, 5.0, 62.0, 63.0, 64.0, -1.0, 7.9, -0.5)


def _condition(rng: random.Random, depth: int, code_i: list, code_f: list) -> None:
    """A random condition appended in postfix (kernels.holds' code)."""
    leaf = depth >= 3 or rng.random() < 0.35
    if leaf:
        kind = rng.choice(("const", "raised", "test", "member", "cmp", "cmp", "cmp"))
        if kind == "const":
            code_i.append((p.OP_CONST, rng.randint(0, 1), 0)), code_f.append(0.0)
        elif kind == "raised":
            code_i.append((p.OP_RAISED, rng.choice((0, 1, 5, 62)), 0)), code_f.append(0.0)
        elif kind == "test":
            code_i.append((p.OP_TEST, rng.randint(0, 3), 0)), code_f.append(0.0)
        elif kind == "member":
            code_i.append((p.OP_MEMBER, rng.randint(4, 5), rng.getrandbits(63))), \
                code_f.append(0.0)
        else:
            code_i.append((p.OP_CMP, rng.randint(0, 3), rng.randint(0, 5)))
            code_f.append(rng.choice(ANY_VALUES + (rng.uniform(-2, 5),)))
        return
    kind = rng.choice(("not", "and", "or"))
    if kind == "not":
        _condition(rng, depth + 1, code_i, code_f)
        code_i.append((p.OP_NOT, 0, 0)), code_f.append(0.0)
        return
    operands = rng.randint(0, 3)
    for _ in range(operands):
        _condition(rng, depth + 1, code_i, code_f)
    code_i.append((p.OP_AND if kind == "and" else p.OP_OR, operands, 0)), code_f.append(0.0)


def test_rule_expressions_give_what_holds_gives() -> None:
    """Random conditions of every operation (constants, flag bits, tests, set membership, the
    six comparisons against finite, infinite and NaN thresholds, not, and/or of 0-3 operands)
    compiled as the specialized pass writes them, against kernels.holds on the same inputs."""
    rng = random.Random(8)
    code_i: list = []
    code_f: list = []
    spans = []
    for _ in range(120):
        start = len(code_i)
        _condition(rng, 0, code_i, code_f)
        spans.append((start, len(code_i) - start))
    ci, cf = np.array(code_i, dtype=np.int64), np.array(code_f, dtype=np.float64)
    ops = {int(op) for op in ci[:, 0]}
    assert ops == {p.OP_CONST, p.OP_RAISED, p.OP_TEST, p.OP_MEMBER, p.OP_CMP, p.OP_NOT,
                   p.OP_AND, p.OP_OR}
    assert {int(c) for op, _, c in ci if op == p.OP_CMP} == set(range(6))
    lines = ["def evaluate(r, x, flags):"]
    for r, (start, length) in enumerate(spans):
        lines.append(f"    if r == {r}:")
        lines.append(f"        return {specialize.rule_expression(ci, cf, start, length)}")
    lines.append("    return False")
    namespace = {"np": np}
    exec("\n".join(lines), namespace)
    evaluate = njit(namespace["evaluate"])
    stack = np.zeros(64, dtype=np.bool_)
    checked = 0
    for sample in range(40):
        x = np.array([rng.choice(ANY_VALUES) for _ in range(4)] +
                     [rng.choice(CATEGORIES) for _ in range(2)])
        flags = rng.getrandbits(63)
        for r, (start, length) in enumerate(spans):
            expected = kernels.holds(ci, cf, start, length, x, flags, stack)
            assert evaluate(r, x, flags) == expected, (r, x, flags)
            checked += expected
    assert 0 < checked < 40 * len(spans)  # both outcomes occur


def _random_tree(rng: random.Random, tree_nodes: list, thresholds: list, depth: int,
                 leaves: list) -> int:
    """A random tree appended to the plan's node arrays; returns its root's row."""
    at = len(tree_nodes)
    tree_nodes.append(None)
    thresholds.append(0.0)
    if depth == 0 or rng.random() < 0.2:
        tree_nodes[at] = (-2, -1, -1, len(leaves))
        leaves.append(at)
        return at
    feature = rng.randint(0, 3)
    # 0.1 against x = 0.1: float32(x) is above it, x itself is not (a writer that compared in
    # float64, or rounded the threshold to float32, gives another leaf).
    thresholds[at] = rng.choice((0.5, -0.0, 1.5, 2.999999, np.float64(np.float32(0.1)), 0.1,
                                 1e30))
    left = _random_tree(rng, tree_nodes, thresholds, depth - 1, leaves)
    right = _random_tree(rng, tree_nodes, thresholds, depth - 1, leaves)
    tree_nodes[at] = (feature, left, right, -1)
    return at


def test_tree_tests_give_the_leaf_the_walk_gives() -> None:
    """Random trees written as nested float32 tests against fused.py's walk over the node
    arrays (thresholds at and next to float32 roundings, x at the thresholds); a tree deeper
    than DEEPEST_TREE keeps the walk."""
    rng = random.Random(3)
    tree_nodes: list = []
    thresholds: list = []
    leaves: list = []
    roots = [_random_tree(rng, tree_nodes, thresholds, rng.randint(1, 7), leaves)
             for _ in range(12)]
    chain = len(tree_nodes)  # node i tests x[0] <= i: left goes on down, right is a leaf
    for level in range(specialize.DEEPEST_TREE + 2):
        tree_nodes += [(0, chain + 2 * level + 2, chain + 2 * level + 1, -1),
                       (-2, -1, -1, len(leaves))]
        thresholds += [float(level), 0.0]
        leaves.append(chain + 2 * level + 1)
    tree_nodes.append((-2, -1, -1, len(leaves)))
    thresholds.append(0.0)
    roots.append(chain)
    nodes = np.array(tree_nodes, dtype=np.int64)
    limits = np.array(thresholds, dtype=np.float64)
    trees = np.array([(root, 3) for root in roots], dtype=np.int64)
    tables = (None,) * 7 + (nodes, limits, trees)
    walk = ("at = trees[t, 0]\nk = trees[t, 1]\nwhile tree_nodes[at, 1] != -1:\n"
            "    if np.float32(x[tree_nodes[at, 0]]) <= thresholds[at]:\n"
            "        at = tree_nodes[at, 1]\n    else:\n        at = tree_nodes[at, 2]\n"
            "lf = tree_nodes[at, 3]")
    lines = specialize._trees(tables, walk)
    assert f"elif t == {len(roots) - 2}:" in lines and f"t == {len(roots) - 1}:" not in \
        " ".join(lines)  # the deep chain keeps the walk
    namespace = {"np": np}
    exec("def written(t, x, tree_nodes, thresholds, trees):\n" +
         "\n".join("    " + line for line in lines) + "\n    return lf, k\n", namespace)
    exec("def walked(t, x, tree_nodes, thresholds, trees):\n" +
         "\n".join("    " + line for line in walk.splitlines()) + "\n    return lf, k\n",
         namespace)
    written, walked = njit(namespace["written"]), njit(namespace["walked"])
    values = [0.5, 0.49999997, 0.50000006, -0.0, 0.0, 1.5, 3.0, 0.1, float(np.float32(0.1)),
              1e30, np.inf, np.nan, 30.0, 7.0]
    for _ in range(300):
        x = np.array([rng.choice(values) for _ in range(4)], dtype=np.float64)
        for t in range(len(roots)):
            assert written(t, x, nodes, limits, trees) == walked(t, x, nodes, limits, trees)


def test_a_condition_the_writer_does_not_know_is_refused() -> None:
    with pytest.raises(specialize.NotSpecialized, match="operation code 99"):
        specialize.rule_expression(np.array([[99, 0, 0]]), np.zeros(1), 0, 1)
    with pytest.raises(specialize.NotSpecialized, match="leaves 2 values"):
        specialize.rule_expression(np.array([[p.OP_CONST, 1, 0]] * 2), np.zeros(2), 0, 2)


# ---- the pass, end to end ---------------------------------------------------------------------


def _engines(program, config, runs: int, **kwargs):
    seeds = run_seeds(5, runs)
    return [BatchedEngine(program, ForageRuns(config, [w for w, _ in seeds]),
                          seeds=[d for _, d in seeds], record=True, specialize=choice, **kwargs)
            for choice in (True, False)]


@pytest.mark.parametrize("kind", ["hfa", "layout", "trained-layout"])
def test_the_specialized_pass_gives_what_the_fused_pass_gives(kind) -> None:
    """Hand-coded Forage on every agent, the Groups10x5 hierarchy hand-coded and with trained
    stand-ins (trees): the same records every tick in a batch of three runs, the same worlds
    and features after. In the machine's own cache (as the CLI and the experiments use it):
    a pass there is named by its text's digest, so it is this plan's, and a cold cache only
    costs the compile."""
    program, config, kwargs = forage_pass_case(kind)
    special, fused = _engines(program, config, 3, **kwargs)
    assert special.specialized and not fused.specialized
    assert special._tick_pass is not None and fused._tick_pass is None
    assert_same_runs(special, fused)
    codes = special.world.feature_codes(special.plan.slots)
    assert specialize.is_cached(special.plan, codes)


#: Two levels of controllers whose features use every aggregate, over agents (their features
#: and last tick's flags) and over controllers (their features), with windows and conditions
#: of several parts, every one read by a rule: a written aggregate that is wrong changes
#: what the controllers decide.
EVERY_AGGREGATE = """
import "forager.hfa";

controller Mix1 over Forager {
    feature AnySees = any(ICanSeeABox);
    feature AllSee = all(ICanSeeABox or IAmAttachedToABox);
    feature Holding = count(IAmAttachedToABox);
    feature FarShare = fraction(DistanceTo(Deposit) > 40) within 7;
    feature MeanHome = mean(DistanceTo(Deposit));
    feature Closest = min(DistanceTo(Deposit)) within 4;
    feature Biggest = max(AttachedBoxSize);
    feature Finished = any(raised(finished)) within 3;
    feature Counted = count(raised(done) or DistanceTo(Deposit) < 30);
    hfa Mix {
        features AnySees, AllSee, Holding, FarShare, MeanHome, Closest, Biggest, Finished,
                 Counted;
        start state Roam: direct Forage;
        state Home: direct ReturnWithBox;
        from Roam { Holding >= 2 or FarShare < 0.5 -> Home; AllSee and Closest < 50 -> Home; }
        from Home {
            Finished or MeanHome > 60 -> Roam;
            Biggest > 4 and Counted >= 3 -> Roam;
            AnySees and Closest > 90 -> Roam;
        }
    }
}

controller Mix2 over Mix1 {
    feature AnyHolding = any(Holding > 0);
    feature AllFar = all(FarShare > 0.2) within 5;
    feature MostHolding = max(Holding);
    feature LeastHome = min(MeanHome);
    feature MeanBig = mean(Biggest) within 3;
    feature HowManySee = count(AnySees);
    feature ShareFinished = fraction(Finished);
    hfa Boss {
        features AnyHolding, AllFar, MostHolding, LeastHome, MeanBig, HowManySee, ShareFinished;
        start state A: direct Mix;
        state B: direct Mix;
        from A { HowManySee >= 2 or (AnyHolding and MostHolding >= 2) -> B; }
        from B { ShareFinished > 0 or LeastHome < 20 -> A; AllFar and MeanBig > 1 -> A; }
    }
}

layout MixedTwoLevel {
    roots 2;
    agents 30;
    controllers 8;
    level 2: Mix2 runs Boss over 3;
    level 1: Mix1 runs Mix over 5;
    level 0: Forager runs Forage;
}
"""


def test_written_controller_aggregates_give_what_the_general_ones_give(tmp_path) -> None:
    """Every aggregate (any, all, count, fraction, mean, min, max), windows, flags and
    features of agents and of controllers below: the same controller features (cfeat), records
    and worlds every tick as kernels.controller_features, in a batch of three runs."""
    for path in (LIBRARY / "forage").glob("*.hfa"):
        (tmp_path / path.name).write_text(path.read_text())
    (tmp_path / "mixed.hfa").write_text(EVERY_AGGREGATE)
    library = load_library(tmp_path)
    assert library.ok, [d.message for d in library.errors]
    special, general = _engines(library, world_config("forage", 30), 3,
                                layout="MixedTwoLevel")
    assert special.specialized and special._tick_pass is not None
    source = specialize.render(special.plan, special.world.feature_codes(special.plan.slots))
    assert "def _controller_aggregates" in source and "pairwise_sum(values, 5)" in source
    assert "history[u, slot" in source  # a window, through kernels' block
    states, values = set(), set()
    for tick in range(400):
        assert special.step() == general.step(), f"tick {tick}"
        assert np.array_equal(special.cfeat, general.cfeat, equal_nan=True), f"tick {tick}"
        states |= {tuple(row) for row in special.c_state.tolist()}
        values |= {tuple(row) for row in special.cfeat.tolist()}
    assert states == {(0,), (1,)} and len(values) > 20  # they did change their minds


def test_the_cache_serves_only_the_plans_own_source(in_cache) -> None:
    library = load_library(LIBRARY / "forage")
    make = lambda choice: BatchedEngine(library, ForageRuns(FORAGE_SMALL, [3]),  # noqa: E731
                                        hfa="Forage", seeds=[4], specialize=choice)
    first = make(True)
    assert first.specialized
    codes = first.world.feature_codes(first.plan.slots)
    path = specialize.cached_path(specialize.render(first.plan, codes), in_cache)
    assert path.is_file() and specialize.is_cached(first.plan, codes)
    written = path.stat().st_mtime_ns
    assert make(True).specialized and path.stat().st_mtime_ns == written  # not rewritten
    assert make("cached").specialized
    source = path.read_text()
    path.write_text(source.replace("target = -1", "target = 0", 1))  # damaged or edited
    assert make(True).specialized
    assert path.read_text() == source  # written again
    first.run(20)  # and it runs


def test_cached_only_compiles_nothing_and_says_nothing(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("HITAB_CACHE_DIR", str(tmp_path / "empty"))
    library = load_library(LIBRARY / "forage")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        engine = BatchedEngine(library, ForageRuns(FORAGE_SMALL, [3]), hfa="Forage",
                               seeds=[4], specialize="cached")
    assert not engine.specialized and not (tmp_path / "empty").exists()


def test_where_it_cannot_specialize_it_says_why_and_runs_the_general_pass(tmp_path,
                                                                          monkeypatch) -> None:
    library = load_library(LIBRARY / "forage")
    (tmp_path / "file").write_text("not a folder")
    monkeypatch.setenv("HITAB_CACHE_DIR", str(tmp_path / "file" / "passes"))
    with pytest.warns(RuntimeWarning, match="not specialized: cannot write .*passes"):
        engine = BatchedEngine(library, ForageRuns(FORAGE_SMALL, [3]), hfa="Forage",
                               seeds=[4], specialize=True)
    assert not engine.specialized and engine._fused is not None
    engine.run(10)
    with pytest.warns(RuntimeWarning, match="not specialized: only the fused agent pass"):
        engine = BatchedEngine(library, ForageWorld(FORAGE_SMALL, seed=3), hfa="Forage",
                               seeds=[4], specialize=True)  # a protocol world: no fused pass
    assert not engine.specialized
    with pytest.warns(RuntimeWarning, match="fused agent pass is off"):
        BatchedEngine(library, ForageRuns(FORAGE_SMALL, [3]), hfa="Forage", seeds=[4],
                      specialize=True, fuse=False)
    with pytest.raises(ValueError, match="'specialize' parameter"):
        BatchedEngine(library, ForageRuns(FORAGE_SMALL, [3]), hfa="Forage", seeds=[4],
                      specialize="always")


#: What a written-out line may name besides numbers: the pass's own variables, Python's words
#: and numpy's constants. A library's names (HFAs, states, features, targets) never.
ALLOWED = {"if", "elif", "else", "and", "or", "not", "True", "False", "int", "np", "nan", "inf",
           "g", "here", "target", "x", "flags", "nc", "n", "stamp", "a", "tick", "j", "feature",
           "features", "value", "child_flags", "d", "t", "k", "lf", "float32"}
#: And the controllers' part: the aggregates' variables (``x<k>`` an argument's value) and the
#: whole tick's call of the kernels' functions, over the engine's arrays (``b``).
CONTROLLER_NAMES = {"def", "import", "from", "noqa", "E402", "hitab_dsl", "engine", "kernels",
                    "_aggregate_window", "decide_controllers", "mark_controller_slots",
                    "pairwise_sum", "_controller_aggregates", "forage_agents", "forage_tick",
                    "return", "for", "in", "range", "break", "pass", "levels", "runs",
                    "agents_per_run", "last_flags", "unit_raised", "cfeat", "history",
                    "history_count", "history_next", "values", "window", "first", "below",
                    "run", "i", "u", "sub0", "sub", "v", "slot", "size", "aggregate", "b",
                    "positions", "draw_base"}


def test_the_written_source_holds_only_numbers_from_the_plan() -> None:
    from hitab_dsl.engine.generate_fused import block
    from hitab_dsl.engine.fused_sources import FORAGE_KERNELS, KERNELS

    library = load_library(LIBRARY / "forage")
    program = Program(library, substitute=trained_stand_ins(library))
    engine = BatchedEngine(program, ForageRuns(world_config("forage", 50), [3]),
                           layout="Groups10x5", seeds=[4])
    source = specialize.render(engine.plan, engine.world.feature_codes(engine.plan.slots))
    fused = specialize.FUSED.read_text().replace("cache=CURRENT", "cache=True")
    known = {line.strip() for line in fused.splitlines()}
    known |= {line.strip() for line in block(FORAGE_KERNELS.read_text(), "feature",
                                             "").splitlines()}
    written = [line for line in source.splitlines()
               if line.strip() not in known and not line.strip().startswith('"""')]
    assert len(written) > 50 and any("float32" in line for line in written)  # a tree too
    assert any("cfeat[u, " in line for line in written)  # the controllers' aggregates too
    names = {name for line in written for name in re.findall(r"[A-Za-z_]\w*", line)
             if not re.fullmatch(r"x\d+", name)}
    feature_block_names = set(re.findall(r"[A-Za-z_]\w*", block(FORAGE_KERNELS.read_text(),
                                                                "feature", "")))
    window_block_names = set(re.findall(r"[A-Za-z_]\w*", block(KERNELS.read_text(),
                                                               "window", "")))
    allowed = ALLOWED | CONTROLLER_NAMES | feature_block_names | window_block_names
    assert names <= allowed, names - allowed
    for name in ("Forage", "Wander", "Goto", "ReturnWithBox", "ICanSeeABox", "Deposit"):
        assert name not in "\n".join(written)


def test_paper_sized_treatments_write_their_pass_out_and_small_ones_do_not() -> None:
    from hitab_dsl.experiments.run import tasks
    from hitab_dsl.experiments.spec import load_experiment

    experiments = LIBRARY / "forage" / "experiments"
    exp3 = load_experiment(experiments / "exp3.toml")
    assert exp3.runs * exp3.steps * 625 >= specialize.SPECIALIZE_FROM
    assert {task["specialize"] for task in tasks(exp3, set())} == {"yes"}
    small = exp3.with_sizes(runs=2, steps=1000)
    assert {task["specialize"] for task in tasks(small, set())} == {"cached"}
    assert {task["specialize"] for task in tasks(small, set(), specialize="yes")} == {"yes"}
    assert {task["specialize"] for task in tasks(exp3, set(), specialize="no")} == {"no"}


def test_a_folder_that_cannot_be_looked_into_is_no_cache(tmp_path, monkeypatch) -> None:
    library = load_library(LIBRARY / "forage")
    monkeypatch.setenv("HITAB_CACHE_DIR", str(tmp_path / ("x" * 300)))  # ENAMETOOLONG
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        engine = BatchedEngine(library, ForageRuns(FORAGE_SMALL, [3]), hfa="Forage",
                               seeds=[4], specialize="cached")
    assert not engine.specialized
    with pytest.warns(RuntimeWarning, match="not specialized: cannot write"):
        engine = BatchedEngine(library, ForageRuns(FORAGE_SMALL, [3]), hfa="Forage",
                               seeds=[4], specialize=True)
    assert not engine.specialized


def test_a_pass_python_cannot_import_falls_back(tmp_path, monkeypatch) -> None:
    """Whatever goes wrong importing the written pass (here: a plan's pass Python refuses)
    is a warning and the general pass, not a traceback."""
    monkeypatch.setenv("HITAB_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(specialize, "render", lambda tables, codes: "def forage_agents(:\n")
    library = load_library(LIBRARY / "forage")
    with pytest.warns(RuntimeWarning, match="not specialized: cannot import .*SyntaxError"):
        engine = BatchedEngine(library, ForageRuns(FORAGE_SMALL, [3]), hfa="Forage",
                               seeds=[4], specialize=True)
    assert not engine.specialized and not any(
        name.startswith("hitab_dsl_specialized_") and name.endswith(
            specialize.cached_path("def forage_agents(:\n", tmp_path).stem)
        for name in __import__("sys").modules)
    engine.run(5)


def test_when_specializing_pays() -> None:
    from hitab_dsl.cli.run_cmd import _specialize

    assert not specialize.worth_specializing(625 * 100_000)  # one exp3 run: not alone
    assert specialize.worth_specializing(100 * 625 * 100_000)  # a treatment of them
    assert specialize.worth_specializing(10, cached=True)
    assert _specialize("auto", 10, False) == "cached"
    assert _specialize("auto", 10**9, False) is True
    assert _specialize("auto", 10**9, True) == "cached"  # the patrol world has no fused pass
    assert _specialize("yes", 10, True) is True and _specialize("no", 10**9, False) is False
