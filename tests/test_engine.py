"""The batched engine (hitab_dsl/engine) gives the reference interpreter's records, tick for tick.

- every conformance fixture of the block rule (tests/conformance, by glob);
- every shipped HFA and layout of both libraries, hand-coded and with every trained HFA
  standing in, in the library's world (hitab_dsl.engine.check's cases): 400 ticks here, 60
  for the 625-agent layouts of experiment 3; CI runs every case to 2,000 ticks
  (``python -m hitab_dsl.engine.check`` in .ci/run); a four-level layout over 16 agents made
  of the shipped controllers runs 2,000 here;
- several runs in one engine give each run's own results;
- the kernels compiled and run as plain Python (``NUMBA_DISABLE_JIT=1``) agree;
- what the engine cannot run is refused before the first tick, naming the construct.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.engine import BatchedEngine
from hitab_dsl.engine.check import (check_case, compare, shipped_cases, trained_stand_ins,
                                    world_config)
from hitab_dsl.engine.simulation import Simulation, run_seeds
from hitab_dsl.model import load_library
from hitab_dsl.runtime.conformance import (check, fixture_paths, library_from_text,
                                           load_fixture)
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import Program, ReferenceInterpreter, RuntimeFault
from hitab_dsl.runtime.scripted import ScriptedWorld
from hitab_dsl.worlds.config import BoxKind, ForageConfig
from hitab_dsl.worlds.forage import ForageRuns, ForageWorld

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library"
FIXTURES = [p for p in fixture_paths(ROOT / "tests" / "conformance")
            if load_fixture(p).draws == "block"]
TICKS = int(os.environ.get("HITAB_ENGINE_TICKS", "400"))
BIG_TICKS = int(os.environ.get("HITAB_ENGINE_BIG_TICKS", "60"))  # layouts of 625 agents
FULL_TICKS = 2000
FORAGE_SMALL = world_config("forage", 0)  # agent HFAs' world: 6 agents


# ---- conformance --------------------------------------------------------------------------------


@pytest.mark.parametrize("path", FIXTURES, ids=[p.stem for p in FIXTURES])
def test_conformance_fixture_on_the_batched_engine(path: Path) -> None:
    fixture = load_fixture(path)
    library = library_from_text(fixture.source, path.with_suffix(".hfa").name)
    world = ScriptedWorld(fixture.script(), fixture.agents, latches=fixture.latches)
    engine = BatchedEngine(library, world, hfa=fixture.top, arguments=fixture.arguments,
                           seeds=fixture.seed, leaves=fixture.leaves, record=True)
    records = [r[0] for r in engine.run(len(fixture.ticks))]
    mismatches = check(fixture, records, world)
    assert not mismatches, mismatches[0].describe()


# ---- the shipped libraries ------------------------------------------------------------------
# The suite runs every case shorter than CI's full check (python -m hitab_dsl.engine.check,
# 2,000 ticks, in .ci/run): the reference interpreter takes ~5 ms a tick at 50 agents and
# ~40 ms at 625.
CASES = shipped_cases()


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_shipped_library_runs_the_same_on_both_engines(case) -> None:
    difference = check_case(case, BIG_TICKS if case.agents > 100 else TICKS)
    assert difference is None, difference


def test_every_shipped_hfa_and_layout_is_a_case() -> None:
    for name in ("forage", "patrol"):
        library = _library(name)
        ids = {c.id for c in CASES if c.library == name}
        assert {f"{name}-hand-{h}" for h in library.hfas} <= ids
        assert {f"{name}-{label}-{layout}" for layout in library.layouts
                for label in ("hand", "trained")} <= ids
    assert len(trained_stand_ins(_library("forage"))) >= 6
    assert len(trained_stand_ins(_library("patrol"))) >= 7


_LIBRARIES: dict[str, object] = {}


def _library(name: str):
    if name not in _LIBRARIES:
        _LIBRARIES[name] = load_library(LIBRARY / name)
    return _LIBRARIES[name]


def _world_config(name: str, agents: int | None):
    return world_config(name, agents or 0)


FOUR_LEVELS = """
import "layouts.hfa";

// The shape of FourLevel625 with groups of 2: 16 agents under 8 + 4 + 2 + 1 controllers.
layout FourLevel16 {
    roots 1;
    level 4: ForageLN runs ControlForage over 2;
    level 3: ForageLN runs ControlForage over 2;
    level 2: ForageLN runs ControlForage over 2;
    level 1: ForageL1 runs ControlForage over 2;
    level 0: Forager runs Forage;
}
"""


@pytest.mark.parametrize("label", ["hand", "trained"])
def test_four_controller_levels_run_the_same_on_both_engines(tmp_path, label) -> None:
    import shutil

    folder = tmp_path / "forage"
    shutil.copytree(LIBRARY / "forage", folder)
    (folder / "four_levels.hfa").write_text(FOUR_LEVELS, encoding="utf-8")
    library = load_library(folder)
    assert library.ok, [d.message for d in library.errors]
    config = ForageConfig(name="four-levels", arena=70.0, agents=16,
                          boxes=(BoxKind(2, 3), BoxKind(4, 1), BoxKind(16, 1)))
    program = Program(library, substitute=trained_stand_ins(library) if label == "trained"
                      else {})
    difference = compare(program, config, layout="FourLevel16", ticks=FULL_TICKS)
    assert difference is None, difference


def test_the_shipped_runs_do_something() -> None:
    """The comparisons above are worth something only if the runs move: within the ticks the
    suite compares, agents go through many different stacks; over CI's 2,000, Groups10x5
    hauls boxes home and the patrol team captures an intruder."""
    for name, layout, agents in (("forage", "Groups10x5", 50),
                                 ("patrol", "FourRobotsUnderController", 4)):
        sim = Simulation(_library(name), _world_config(name, agents), layout=layout, seed=11)
        stacks = set()
        for tick in range(FULL_TICKS):
            sim.step()
            if tick < TICKS:
                stacks.update(sim.stack(a) for a in range(agents))
        assert len(stacks) >= 6, (name, stacks)
        assert sim.metric()[0, -1] >= 1, name


# ---- batches ------------------------------------------------------------------------------


def test_runs_sharing_an_engine_give_what_each_gives_alone() -> None:
    library = _library("forage")
    config = _world_config("forage", 50)
    together = Simulation(library, config, layout="TwoLevel2x5x5", seed=3, runs=4)
    together.run(1500)
    for index in range(4):
        alone = Simulation(library, config, layout="TwoLevel2x5x5", seed=3, runs=[index])
        alone.run(1500)
        assert np.array_equal(alone.metric()[0], together.metric()[index])
        assert alone.worlds[0].state_digest() == together.worlds[index].state_digest()
    # ... and the reference interpreter agrees with a run of the batch.
    reference = Simulation(library, config, layout="TwoLevel2x5x5", seed=3, runs=[2],
                           engine="reference")
    reference.run(1500)
    assert reference.worlds[0].state_digest() == together.worlds[2].state_digest()
    digests = {w.state_digest() for w in together.worlds}
    assert len(digests) == 4  # the runs really are different runs


def test_run_seeds_are_the_spawned_children_of_the_master() -> None:
    children = np.random.SeedSequence(5).spawn(3)
    for child, (world, decisions) in zip(children, run_seeds(5, 3)):
        expected = child.spawn(2)
        assert world.generate_state(4).tolist() == expected[0].generate_state(4).tolist()
        assert decisions.generate_state(4).tolist() == expected[1].generate_state(4).tolist()
    assert run_seeds(5, [2])[0][0].generate_state(2).tolist() == \
        run_seeds(5, 3)[2][0].generate_state(2).tolist()


# ---- compiled and not ---------------------------------------------------------------------


SCRIPT = """
import numpy as np
from hitab_dsl.engine.simulation import Simulation
from hitab_dsl.model import load_library
from hitab_dsl.worlds.config import load_world_config
library = load_library("library/forage")
config = load_world_config("library/forage/worlds/exp1.toml")
sim = Simulation(library, config, layout="Groups10x5", seed=7, runs=2,
                 substitute={"Forage": "ForageTrained", "Goto": "GotoTrained"})
sim.run(60)
print(sim.worlds[0].state_digest(), sim.worlds[1].state_digest())
"""


@pytest.mark.slow
def test_kernels_run_as_plain_python_give_the_same_result() -> None:
    runs = []
    for disable in ("0", "1"):
        env = dict(os.environ, NUMBA_DISABLE_JIT=disable)
        out = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stderr
        runs.append(out.stdout.strip())
    assert runs[0] == runs[1]


# ---- refusals -----------------------------------------------------------------------------


def test_the_sequence_rule_is_refused_with_the_reason() -> None:
    library = library_from_text("behavior Wait;\nhfa A {\n    start state S: Wait;\n}\n")
    with pytest.raises(RuntimeFault, match="block rule"):
        BatchedEngine(library, ScriptedWorld([{}]), hfa="A", draws="sequence")


def test_closest_over_controllers_is_refused_before_the_first_tick() -> None:
    text = """
target T;
behavior Wait;
behavior Go(X: target);
feature F: boolean;
agent Bot;
hfa Idle {
    start state S: Wait;
}
controller Low over Bot {
    feature AnyF = any(F);
    hfa Run {
        start state R: direct Idle;
    }
    hfa Visit(X: target) {
        start state V: direct Go(X);
    }
}
controller High over Low {
    feature AnyF = any(AnyF);
    target Near = closest(AnyF);
    hfa Lead {
        start state L: direct Visit(Near);
    }
}
layout Two {
    roots 1;
    level 2: High runs Lead over 2;
    level 1: Low runs Run over 2;
    level 0: Bot runs Idle;
}
"""
    library = library_from_text(text)
    assert library.ok, [d.message for d in library.errors]
    world = ScriptedWorld([{}], agents=4)
    with pytest.raises(RuntimeFault, match="closest.*not supported"):
        BatchedEngine(library, world, layout="Two")
    # The reference interpreter fails the same way, but only once it directs.
    reference = HierarchyInterpreter(library, "Two", ScriptedWorld([{}], agents=4))
    with pytest.raises(RuntimeFault, match="closest.*not supported"):
        reference.step()


MANY_FLAGS = "\n".join(f"flag f{i};" for i in range(70)) + """
world forage;
target Deposit;
behavior Forward;
behavior RotateLeft;
feature DistanceTo(X: target): continuous [0, 320];
hfa Spin {
    features DistanceTo(Deposit);
    start state Go: Forward;
    state Turn: RotateLeft;
    from Go {
        DistanceTo(Deposit) < 50 -> Turn;
    }
    from Turn {
        DistanceTo(Deposit) >= 50 -> Go;
    }
}
"""


def test_what_the_engine_cannot_run_falls_back_to_the_reference_and_says_why(
        tmp_path, capsys) -> None:
    library = library_from_text(MANY_FLAGS)
    assert library.ok, [d.message for d in library.errors]
    with pytest.raises(RuntimeFault, match="at most 63 flags"):
        BatchedEngine(library, ForageRuns(FORAGE_SMALL, [0]), hfa="Spin")
    with pytest.raises(RuntimeFault, match="at most 63 flags"):
        Simulation(library, FORAGE_SMALL, hfa="Spin", engine="batched")
    auto = Simulation(library, FORAGE_SMALL, hfa="Spin")
    assert auto.engine == "reference" and "63 flags" in auto.fallback
    auto.run(50)
    assert {auto.stack(a)[0] for a in range(6)} <= {"Go", "Turn"}
    with pytest.raises(ValueError, match="engine"):
        Simulation(library, FORAGE_SMALL, hfa="Spin", engine="fast")
    # `hitab run` says so once, then runs.
    from hitab_dsl.cli.main import main

    (tmp_path / "spin.hfa").write_text(MANY_FLAGS, encoding="utf-8")
    config = tmp_path / "small.toml"
    config.write_text('arena = 60.0\nagents = 6\n[[boxes]]\nsize = 1\ncount = 4\n',
                      encoding="utf-8")
    assert main(["run", str(config), "--library", str(tmp_path / "spin.hfa"), "--hfa", "Spin",
                 "--steps", "20"]) == 0
    err = capsys.readouterr().err
    assert err.count("note: running on the reference interpreter") == 1 and "63 flags" in err


def test_hitab_run_gives_the_same_output_on_both_engines(capsys) -> None:
    from hitab_dsl.cli.main import main

    outputs = []
    for engine in ("batched", "reference"):
        assert main(["run", str(LIBRARY / "forage" / "worlds" / "exp1.toml"), "--library",
                     str(LIBRARY / "forage"), "--layout", "TwoLevel2x5x5", "--steps", "400",
                     "--seed", "4", "--engine", engine]) == 0
        outputs.append(capsys.readouterr().out)
    assert outputs[0] == outputs[1] and "collected over time" in outputs[0]


def test_stack_names_the_states_top_to_leaf() -> None:
    library = _library("forage")
    engine = BatchedEngine(library, ForageRuns(FORAGE_SMALL, [0]), hfa="Forage")
    engine.run(5)
    reference = ReferenceInterpreter(library, "Forage", ForageWorld(FORAGE_SMALL, seed=0))
    reference.run(5)
    assert [engine.stack(a) for a in range(6)] == [reference.stack(a) for a in range(6)]
    assert all(len(engine.stack(a)) >= 2 for a in range(6))


# ---- the docs' examples run ------------------------------------------------------------------


def _python_blocks(path: Path, containing: str) -> list[str]:
    import re

    text = path.read_text(encoding="utf-8")
    return [b for b in re.findall(r"^```python\n(.*?)^```", text, re.M | re.S) if containing in b]


@pytest.mark.parametrize("doc", ["README.md", "docs/engine.md"])
def test_the_docs_simulation_examples_run(doc, monkeypatch) -> None:
    """The Python examples of the engine in the README and docs/engine.md run as written
    (with each run shortened to 30 ticks)."""
    blocks = _python_blocks(ROOT / doc, "Simulation")
    assert blocks, doc
    run = Simulation.run
    monkeypatch.setattr(Simulation, "run", lambda self, ticks, *a, **k: run(self, min(ticks, 30),
                                                                           *a, **k))
    monkeypatch.chdir(ROOT)
    for block in blocks:
        scope: dict = {}
        exec(compile(block, doc, "exec"), scope)
        sim = scope["sim"]
        assert sim.engine == "batched" and sim.tick == 30 and sim.metric().shape[1] == 30


# ---- the kernels' view of the arrays --------------------------------------------------------------


def test_the_arrays_object_names_every_field_its_constructor_takes() -> None:
    """arrays.FIELDS and the written-out constructor cannot drift apart: a field the
    constructor does not set would be garbage in the kernels."""
    import inspect

    from hitab_dsl.engine import arrays

    constructor = inspect.signature(arrays._construct.py_func)
    assert tuple(constructor.parameters) == arrays.NAMES
    source = inspect.getsource(arrays._construct.py_func)
    for name in arrays.NAMES:
        assert f"b.{name} = {name}\n" in source, name


def test_the_kernels_write_the_engines_own_arrays() -> None:
    """The arrays object holds references, not copies: what the kernels write is what the
    engine's attributes (records, stack, top_states) show."""
    library = load_library(LIBRARY / "forage")
    engine = BatchedEngine(library, ForageWorld(FORAGE_SMALL, seed=3), hfa="Forage", seeds=[4])
    before = engine.node.copy()
    engine.run(50)
    from numba import njit

    @njit
    def seen(view):  # what the kernels see, as numba gives it back
        return view.node, view.state, view.features, view.behavior, view.flags, view.last_flags

    for name, array in zip(("node", "state", "features", "behavior", "flags", "last_flags"),
                           seen(engine._arrays)):
        assert array is getattr(engine, name), name
    assert engine.tick == 50 and (engine.behavior >= 0).all()
    assert not np.array_equal(engine.state, np.zeros_like(engine.state)) or \
        not np.array_equal(engine.node, before)


def test_an_array_of_the_wrong_kind_is_refused_by_name() -> None:
    from hitab_dsl.engine import arrays

    library = load_library(LIBRARY / "forage")
    engine = BatchedEngine(library, ForageWorld(FORAGE_SMALL, seed=3), hfa="Forage", seeds=[4])
    values = engine._array_fields()
    values["features"] = values["features"].astype(np.float32)
    with pytest.raises(TypeError, match="features"):
        arrays.make_arrays(**values)
    del values["features"]
    with pytest.raises(TypeError, match="missing.*features"):
        arrays.make_arrays(**values)


def test_the_kernels_name_the_plan_constants_they_were_compiled_for() -> None:
    """numba's cache keeps machine code with plan.py's constants baked in and watches only
    kernels.py: every constant kernels.py imports is listed there with the value it was
    compiled for, so changing one in plan.py means editing kernels.py too (a new compile)."""
    import ast

    from hitab_dsl.engine import kernels, plan

    tree = ast.parse((ROOT / "hitab_dsl" / "engine" / "kernels.py").read_text(encoding="utf-8"))
    imported = {alias.name for node in tree.body
                if isinstance(node, ast.ImportFrom) and node.module == "hitab_dsl.engine.plan"
                for alias in node.names}
    assert imported == set(kernels.COMPILED_FOR)
    stale = {name: (value, getattr(plan, name)) for name, value in kernels.COMPILED_FOR.items()
             if getattr(plan, name) != value}
    assert not stale, f"update kernels.COMPILED_FOR (compiled for, now): {stale}"


# ---- the fused agent pass (fused.py) ------------------------------------------------------------


def _fused_and_level_by_level(library, config, runs: int, **kwargs):
    seeds = run_seeds(5, runs)
    engines = [BatchedEngine(library, ForageRuns(config, [w for w, _ in seeds]),
                             seeds=[d for _, d in seeds], record=True, fuse=fuse, **kwargs)
               for fuse in (True, False)]
    assert engines[0]._fused is not None and engines[1]._fused is None
    return engines


def forage_pass_case(kind: str):
    """(program, world config, engine arguments) of a pass comparison: ``hfa`` (hand-coded
    Forage on every agent), ``layout`` (Groups10x5) or ``trained-layout`` (with the trained
    stand-ins, so trees)."""
    library = load_library(LIBRARY / "forage")
    if kind == "hfa":
        config, kwargs = FORAGE_SMALL, {"hfa": "Forage"}
    else:
        config, kwargs = world_config("forage", 50), {"layout": "Groups10x5"}
    program = Program(library, substitute=trained_stand_ins(library)
                      if kind == "trained-layout" else {})
    return program, config, kwargs


def assert_same_runs(first, second, ticks: int = 300) -> None:
    """Two recording engines over the same runs: the same records every tick, the same worlds,
    features and stamps after."""
    for tick in range(ticks):
        assert first.step() == second.step(), f"tick {tick}"
    for run in range(first.world.runs):
        assert first.world.world(run).state_digest() == second.world.world(run).state_digest()
    assert (first.features == second.features).all() and (first.stamp == second.stamp).all()


@pytest.mark.parametrize("kind", ["hfa", "layout", "trained-layout"])
def test_the_fused_pass_gives_what_the_level_by_level_pass_gives(kind) -> None:
    """The forage world's features computed inside the agents' loop, each agent's whole stack
    at once, against the general pass (a level of every agent, then the world, then the next):
    the same records every tick, in a batch of runs, and the same worlds after."""
    program, config, kwargs = forage_pass_case(kind)
    fused, levels = _fused_and_level_by_level(program, config, 3, **kwargs)
    assert_same_runs(fused, levels)


@pytest.mark.parametrize("fuse", [True, False])
def test_a_target_the_world_lacks_is_named_by_both_passes(fuse) -> None:
    from hitab_dsl.runtime.protocol import UnknownPrimitive
    from hitab_dsl.worlds import forage_kernels

    library = load_library(LIBRARY / "forage")
    engine = BatchedEngine(library, ForageRuns(FORAGE_SMALL, [3]), hfa="Forage", seeds=[4],
                           fuse=fuse)
    assert (engine._fused is not None) == fuse
    engine.world._target_kind[:] = forage_kernels.T_UNKNOWN  # as if bound to another world
    with pytest.raises(UnknownPrimitive,
                       match="world has no target `(NearestVisibleBox|Deposit)`"):
        engine.run(5)


def test_fused_py_is_what_generate_fused_writes_now() -> None:
    """fused.py holds copies of kernels.py's and forage_kernels.py's marked blocks and the digest
    of the files its compiled code comes from: regenerate it after editing them."""
    from hitab_dsl.engine import fused, generate_fused

    assert generate_fused.TARGET.read_text(encoding="utf-8") == generate_fused.render(), \
        "run: python -m hitab_dsl.engine.generate_fused"
    assert fused.CURRENT and fused.AGENT_PASSES


STALE_FUSED = """
import sys, types, warnings
fake = types.ModuleType("hitab_dsl.engine.fused_sources")
fake.sources_digest = lambda: "edited since"  # as if kernels.py changed after generating
import hitab_dsl
sys.modules["hitab_dsl.engine.fused_sources"] = fake
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    from hitab_dsl.engine import BatchedEngine, fused
from hitab_dsl.model import load_library
from hitab_dsl.engine.check import world_config
from hitab_dsl.worlds.forage import ForageRuns
engine = BatchedEngine(load_library("library/forage"), ForageRuns(world_config("forage", 0), [1]),
                       hfa="Forage", seeds=[2])
engine.run(3)
print(fused.CURRENT, fused.AGENT_PASSES, engine._fused, [str(w.message)[:40] for w in caught])
"""


UNIMPORTABLE_FUSED = """
import sys, warnings
import hitab_dsl
sys.modules["hitab_dsl.engine.fused"] = None  # importing it fails, as when it names a kernel
with warnings.catch_warnings(record=True) as caught:  # that kernels.py no longer has
    warnings.simplefilter("always")
    from hitab_dsl.engine import BatchedEngine
from hitab_dsl.model import load_library
from hitab_dsl.engine.check import world_config
from hitab_dsl.worlds.forage import ForageRuns
engine = BatchedEngine(load_library("library/forage"), ForageRuns(world_config("forage", 0), [1]),
                       hfa="Forage", seeds=[2])
engine.run(3)
print(engine._fused, [str(w.message)[:44] for w in caught])
"""


def test_an_unimportable_fused_py_leaves_the_engine_working() -> None:
    """A stale copy may fail to import at all; the engine must still import and run (and the
    generator, which imports the package, still regenerate it)."""
    out = subprocess.run([sys.executable, "-c", UNIMPORTABLE_FUSED], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    assert out.strip() == "None ['hitab_dsl/engine/fused.py cannot be imported']", out


def test_a_stale_fused_py_is_not_used_and_says_so() -> None:
    """Copies older than their source would run old code: the engine takes the level-by-level
    pass instead, which runs the sources as they are, and a warning names the fix."""
    out = subprocess.run([sys.executable, "-c", STALE_FUSED], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout
    assert out.strip() == "False {} None ['hitab_dsl/engine/fused.py is older than ']", out


def test_generate_fused_names_a_missing_or_doubled_marker() -> None:
    from hitab_dsl.engine import generate_fused

    source = (ROOT / "hitab_dsl" / "engine" / "kernels.py").read_text(encoding="utf-8")
    with pytest.raises(SystemExit, match="kernels.py: expected one '# fused: begin level'.*"
                                         "found 0 and 1"):
        generate_fused.block(source.replace("# fused: begin level", "#"), "level",
                             "hitab_dsl/engine/kernels.py")
    doubled = source.replace("        # fused: end level\n",
                             "            continue\n        # fused: end level\n")
    with pytest.raises(SystemExit, match="exactly one 'continue', one level in.*found 2"):
        generate_fused.level_block(doubled)
    begin = source.index("# fused: begin level")  # an inner loop's break made a continue
    inner = source[:begin] + source[begin:].replace("                    break\n",
                                                    "                    continue\n", 1)
    with pytest.raises(SystemExit, match="and have no other; found 2"):
        generate_fused.level_block(inner)
