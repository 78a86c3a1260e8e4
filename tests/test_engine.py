"""The batched engine (hitab_dsl/engine) gives the reference interpreter's records, tick for tick.

- every conformance fixture of the block rule (tests/conformance, by glob);
- every shipped HFA and layout of both libraries, hand-coded and with every trained HFA
  standing in, in the library's world, 2,000 ticks; the 625-agent layouts of experiment 3 run
  100 ticks here (the reference takes ~40 ms a tick there; ``tools/check_engine.py`` runs
  every case to 2,000 and more), and a four-level layout over 16 agents made of the same
  controllers runs 2,000;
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

from hitab_dsl.demonstrators.forage_controllers import l1_world, ln_world
from hitab_dsl.engine import BatchedEngine
from hitab_dsl.engine.simulation import Simulation, run_seeds
from hitab_dsl.model import load_library
from hitab_dsl.runtime.conformance import (check, fixture_paths, library_from_text,
                                           load_fixture)
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import Program, ReferenceInterpreter, RuntimeFault
from hitab_dsl.runtime.scripted import ScriptedWorld
from hitab_dsl.worlds.config import ForageConfig, BoxKind, load_world_config
from hitab_dsl.worlds.forage import ForageRuns, ForageWorld
from hitab_dsl.worlds.patrol import PatrolWorld

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library"
FIXTURES = [p for p in fixture_paths(ROOT / "tests" / "conformance")
            if load_fixture(p).draws == "block"]
TICKS = int(os.environ.get("HITAB_ENGINE_TICKS", "2000"))
BIG_TICKS = int(os.environ.get("HITAB_ENGINE_BIG_TICKS", "100"))  # layouts of 625 agents

# The world each library's HFAs and layouts run in, by the number of agents they need: the
# experiments' and the demonstrators' training worlds; agent HFAs run in a small world.
FORAGE_SMALL = ForageConfig(name="engine-test", arena=60.0, agents=6, boxes=(BoxKind(1, 4),
                                                                              BoxKind(2, 2)))
WORLDS = {"forage": {50: "exp1.toml", 625: "exp3.toml"}, "patrol": {4: "patrol.toml"}}
TRAINING_WORLDS = {5: l1_world(0).config, 25: ln_world(0).config}
# What a target parameter of a top HFA is bound to in these runs.
TARGET = {"forage": "NearestVisibleBox", "patrol": "Intruder"}


def _trained(library) -> dict[str, str]:
    """Every trained HFA standing in for the one it was trained from (`XTrained` for `X`)."""
    every = library.all_hfas()
    return {name[:-len("Trained")]: name for name in every
            if name.endswith("Trained") and name[:-len("Trained")] in every}


def _records(run, ticks: int) -> list:
    return [run.step() for _ in range(ticks)]


def _first_difference(got: list, expected: list) -> str | None:
    for tick, (a, b) in enumerate(zip(got, expected)):
        if a != b:
            return f"tick {tick}:\nbatched   {a}\nreference {b}"
    return None if len(got) == len(expected) else "different lengths"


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


def _cases() -> list:
    cases = []
    for name in ("forage", "patrol"):
        library = load_library(LIBRARY / name)
        for label, substitute in (("hand", {}), ("trained", _trained(library))):
            for hfa in sorted(library.hfas):
                # With the stand-ins, only the HFAs that run trained ones below them differ
                # from what the hand-coded pass runs already.
                if label == "trained" and (hfa in substitute or hfa.endswith("Trained")):
                    continue
                cases.append(pytest.param(name, label, "hfa", hfa, id=f"{name}-{label}-{hfa}"))
            for layout in sorted(library.layouts):
                cases.append(pytest.param(name, label, "layout", layout,
                                          id=f"{name}-{label}-{layout}"))
    return cases


_LIBRARIES: dict[str, object] = {}


def _library(name: str):
    if name not in _LIBRARIES:
        _LIBRARIES[name] = load_library(LIBRARY / name)
    return _LIBRARIES[name]


def _world_config(name: str, agents: int | None):
    if agents is None:  # an agent HFA: a small world of its library's kind
        return FORAGE_SMALL if name == "forage" else load_world_config(
            LIBRARY / "patrol" / "worlds" / "patrol.toml")
    if name == "forage" and agents in TRAINING_WORLDS:
        return TRAINING_WORLDS[agents]
    return load_world_config(LIBRARY / name / "worlds" / WORLDS[name][agents])


def _make_world(config, seed):
    return PatrolWorld(config, seed=seed) if config.__class__.__name__ == "PatrolConfig" \
        else ForageWorld(config, seed=seed)


@pytest.mark.parametrize("name,label,kind,what", _cases())
def test_shipped_library_runs_the_same_on_both_engines(name, label, kind, what) -> None:
    _compare(_library(name), name, label, kind, what)


def _compare(library, name: str, label: str, kind: str, what: str) -> None:
    substitute = _trained(library) if label == "trained" else {}
    program = Program(library, substitute=substitute)
    agents = library.layouts[what].agents if kind == "layout" else None
    config = _world_config(name, agents)
    ticks = BIG_TICKS if (agents or 0) > 100 else TICKS
    (world_seed, decisions), = run_seeds(11, 1)
    if kind == "layout":
        reference = HierarchyInterpreter(program, what, _make_world(config, world_seed),
                                         seed=decisions)
        kwargs = {"layout": what}
    else:
        hfa = library.hfa(what)
        arguments = {p.name: TARGET[name] for p in hfa.params}
        reference = ReferenceInterpreter(program, what, _make_world(config, world_seed),
                                         arguments=arguments, seed=decisions)
        kwargs = {"hfa": what, "arguments": arguments}
    expected = _records(reference, ticks)
    batch = (ForageRuns(config, [world_seed]) if name == "forage"
             else _make_world(config, world_seed))
    engine = BatchedEngine(program, batch, seeds=[decisions], record=True, **kwargs)
    got = [r[0] for r in engine.run(ticks)]
    difference = _first_difference(got, expected)
    assert difference is None, difference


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
    TRAINING_WORLDS[16] = config
    try:
        _compare(library, "forage", label, "layout", "FourLevel16")
    finally:
        del TRAINING_WORLDS[16]


def test_the_shipped_runs_do_something() -> None:
    """The comparisons above are worth something only if the runs move: in exp1, Groups10x5
    hauls boxes, and the patrol team captures an intruder, in their first 2,000 ticks."""
    forage = Simulation(_library("forage"), _world_config("forage", 50), layout="Groups10x5",
                        seed=11)
    forage.run(TICKS)
    patrol = Simulation(_library("patrol"), _world_config("patrol", 4),
                        layout="FourRobotsUnderController", seed=11)
    patrol.run(TICKS)
    assert forage.metric()[0, -1] >= 1 and patrol.metric()[0, -1] >= 1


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
