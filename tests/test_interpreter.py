"""The reference interpreter on the forage library in the tiny world: it forages, it servoes,
it repeats itself exactly, and it fails with messages that say what to fix."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.model import load_library
from hitab_dsl.runtime.conformance import library_from_text
from hitab_dsl.runtime.interpreter import Demonstration, ReferenceInterpreter, RuntimeFault
from hitab_dsl.runtime.predicates import (
    behaviors, entered, first_tick, flags_raised, states_of, trace)
from hitab_dsl.runtime.protocol import UnknownPrimitive, World
from hitab_dsl.runtime.scripted import ScriptedWorld
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

REPO = Path(__file__).resolve().parents[1]
FORAGE = REPO / "library" / "forage"


@pytest.fixture(scope="module")
def forage():
    library = load_library(FORAGE)
    assert library.ok, [d.message for d in library.errors]
    return library


def records_digest(records) -> str:
    """A content hash of a run: every field of every record, in order."""
    return hashlib.sha256(repr(records).encode()).hexdigest()


def forage_run(library, *, agents: int = 5, ticks: int = 1500, seed: int = 0,
               world_seed: int = 1):
    world = TinyWorld(TinyConfig(agents=agents, seed=world_seed))
    interpreter = ReferenceInterpreter(library, "Forage", world, seed=seed)
    return interpreter.run(ticks), world, interpreter


# ---- behavior ---------------------------------------------------------------------------------


def test_tiny_world_is_a_world() -> None:
    assert isinstance(TinyWorld(), World)
    assert isinstance(ScriptedWorld([{}]), World)


def test_hand_coded_forage_collects_boxes(forage) -> None:
    records, world, _ = forage_run(forage)
    assert world.collected > 0
    # Every delivery is a ReleaseBoxAndFinish raising done and finished inside ReturnWithBox
    # (Forage -> Fetch -> Release), and Forage goes back to Search on the next tick.
    finishes = [(a, tick) for a in range(5) for tick, flags in flags_raised(records, a)
                if "finished" in flags]
    assert len(finishes) >= world.collected
    agent, tick = finishes[0]
    assert states_of(records, agent)[tick] == ("Fetch", "Release")
    assert behaviors(records, agent)[tick] == "ReleaseBoxAndFinish"
    assert states_of(records, agent)[tick + 1][0] == "Search"
    assert tick + 1 in entered(records, agent, "Forage", "Search")
    # Before finishing it found a box: ReturnWithBox grabbed, then hauled to the deposit.
    fetch = first_tick(records, agent, ("Fetch",))
    haul = first_tick(records, agent, ("Fetch", "Haul"))
    assert fetch is not None and haul is not None and fetch < haul < tick
    assert "GrabBox" in behaviors(records, agent)[fetch:haul + 1]


def test_goto_deposit_reaches_the_deposit() -> None:
    library = load_library(FORAGE)
    world = TinyWorld(TinyConfig(agents=3, seed=2))
    deposit = np.array(world.points["Deposit"])
    start = np.linalg.norm(world.position - deposit, axis=1)
    interpreter = ReferenceInterpreter(library, "Goto", world, arguments={"X": "Deposit"})
    closest = start.copy()
    for _ in range(300):
        interpreter.step()
        closest = np.minimum(closest, np.linalg.norm(world.position - deposit, axis=1))
    assert (start > 5).all()  # they had somewhere to go
    assert (closest < 1.0).all(), closest


def test_demonstration_overrides_the_top_decision(forage) -> None:
    world = TinyWorld(TinyConfig(agents=2, seed=1))
    interpreter = ReferenceInterpreter(forage, "Forage", world)
    record = interpreter.step(Demonstration({1: "Fetch"}))
    assert record.agents[0].states[0] == "Search"
    # Agent 1 sees no box: the fresh ReturnWithBox gives up on the tick it is entered (S6)...
    assert record.agents[1].states == ("Fetch", "GiveUp")
    assert record.agents[1].flags == ("failed",)
    assert interpreter.stack(1) == ("Fetch", "Approach", "Ahead")
    # ... and Forage reads raised(failed) on the next tick.
    assert interpreter.step().agents[1].states[0] == "Search"
    with pytest.raises(RuntimeFault, match="not a state of `Forage`"):
        interpreter.step(Demonstration({0: "Fletch"}))


# ---- determinism (S10) ------------------------------------------------------------------------


def test_same_seed_gives_identical_records(forage) -> None:
    first, world_a, _ = forage_run(forage, ticks=400)
    second, world_b, _ = forage_run(forage, ticks=400)
    assert first == second
    assert records_digest(first) == records_digest(second)
    assert np.array_equal(world_a.position, world_b.position)


def test_a_different_world_seed_gives_a_different_run(forage) -> None:
    first, _, _ = forage_run(forage, ticks=200, world_seed=1)
    other, _, _ = forage_run(forage, ticks=200, world_seed=2)
    assert trace(first, 0) != trace(other, 0)


DIGEST_SCRIPT = """
import hashlib, sys
from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import ReferenceInterpreter
from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld
library = load_library(sys.argv[1])
world = TinyWorld(TinyConfig(agents=5, seed=1))
records = ReferenceInterpreter(library, "Forage", world, seed=0).run(400)
print(hashlib.sha256(repr(records).encode()).hexdigest())
"""


def test_two_processes_give_the_same_hash(forage) -> None:
    digests = []
    for hash_seed in ("1", "2"):  # different str hashing: no set/dict order may leak in
        done = subprocess.run([sys.executable, "-c", DIGEST_SCRIPT, str(FORAGE)], cwd=REPO,
                              capture_output=True, text=True, timeout=300,
                              env={"PYTHONHASHSEED": hash_seed, "PATH": ""})
        assert done.returncode == 0, done.stderr
        digests.append(done.stdout.strip())
    assert digests[0] == digests[1]
    records, _, _ = forage_run(forage, ticks=400)
    assert records_digest(records) == digests[0]


# ---- errors -----------------------------------------------------------------------------------


def test_a_controller_hfa_cannot_run_on_agents(forage) -> None:
    with pytest.raises(RuntimeFault, match="`ForageL1.ControlForage` is a controller HFA"):
        ReferenceInterpreter(forage, "ForageL1.ControlForage", TinyWorld())


def test_an_unknown_argument_is_refused_with_a_hint(forage) -> None:
    with pytest.raises(RuntimeFault, match=r"`Goto` has no parameter `Y` \(it takes `X`\)"):
        ReferenceInterpreter(forage, "Goto", TinyWorld(),
                             arguments={"X": "Deposit", "Y": "Deposit"})
    with pytest.raises(RuntimeFault, match="has no parameter `x`.*did you mean `X`"):
        ReferenceInterpreter(forage, "Goto", TinyWorld(), arguments={"x": "Deposit"})
    with pytest.raises(RuntimeFault, match="`Forage` has no parameter `X` \\(it takes no "):
        ReferenceInterpreter(forage, "Forage", TinyWorld(), arguments={"X": "Deposit"})


def test_a_missing_argument_is_refused(forage) -> None:
    with pytest.raises(RuntimeFault, match="`Goto` needs an argument for `X`"):
        ReferenceInterpreter(forage, "Goto", TinyWorld())


def test_an_unknown_top_hfa_names_close_matches(forage) -> None:
    with pytest.raises(KeyError, match="did you mean `Forage`"):
        ReferenceInterpreter(forage, "Forge", TinyWorld())


def test_a_feature_the_world_lacks_names_the_close_match() -> None:
    library = library_from_text("""
        world forage;
        target Deposit;
        behavior Forward;
        feature DistanseTo(X: target): continuous [0, 320];
        hfa Drive {
            features DistanseTo(Deposit);
            start state Go: Forward;
            state Stop: Forward;
            from Go {
                DistanseTo(Deposit) < 1 -> Stop;
            }
        }
    """)
    assert library.ok
    interpreter = ReferenceInterpreter(library, "Drive", TinyWorld())
    with pytest.raises(UnknownPrimitive, match="world has no feature `DistanseTo`; did you mean "
                                               "`DistanceTo`?") as caught:
        interpreter.step()
    assert (caught.value.kind, caught.value.name) == ("feature", "DistanseTo")


def test_a_behavior_the_world_lacks_names_the_close_match() -> None:
    library = library_from_text("""
        world forage;
        behavior Froward;
        hfa Drive {
            start state Go: Froward;
        }
    """)
    interpreter = ReferenceInterpreter(library, "Drive", TinyWorld())
    with pytest.raises(UnknownPrimitive, match="no behavior `Froward`; did you mean `Forward`"):
        interpreter.step()


def test_bad_leaves_mode(forage) -> None:
    with pytest.raises(ValueError, match="The 'leaves' parameter of ReferenceInterpreter must "
                                         "be 'sample' or 'argmax'. Got 'max' instead."):
        ReferenceInterpreter(forage, "Forage", TinyWorld(), leaves="max")


# ---- the scripted world -----------------------------------------------------------------------


def test_scripted_world_keeps_values_and_records_acts() -> None:
    world = ScriptedWorld([{"Near": 1, "DistanceTo(Deposit)": [2.5, 4.0]}, {"Near": 0}, {}],
                          agents=2)
    agents = np.array([0, 1])
    assert world.feature("DistanceTo", ("Deposit",), agents).tolist() == [2.5, 4.0]
    assert world.feature("Near", (), agents).tolist() == [1.0, 1.0]
    assert world.feature("Never", (), agents).tolist() == [0.0, 0.0]  # unmentioned: 0
    world.act("Cruise", (0.5, True), np.array([1]))
    world.advance()
    assert world.feature("Near", (), agents).tolist() == [0.0, 0.0]
    assert world.feature("DistanceTo", ("Deposit",), agents).tolist() == [2.5, 4.0]  # kept
    world.advance()
    world.advance()  # past the end of the script: the last values stay
    assert world.value("DistanceTo(Deposit)", 1) == 4.0
    assert [(a.tick, a.text, a.agents) for a in world.acts] == [(0, "Cruise(0.5, true)", (1,))]
    assert world.performed(1) == [(0, "Cruise(0.5, true)")]
    with pytest.raises(ValueError, match="3 entries for 2 agents"):
        ScriptedWorld([{"Near": [1, 0, 1]}], agents=2)


def test_top_level_arguments_are_checked_for_type_and_target() -> None:
    """S8: what binds the top HFA's parameters is checked like a binding in the language."""
    from hitab_dsl.runtime.interpreter import ReferenceInterpreter, RuntimeFault
    from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

    library = load_library(FORAGE)
    world = TinyWorld(TinyConfig(agents=1))
    with pytest.raises(RuntimeFault, match="did you mean `Deposit`"):
        ReferenceInterpreter(library, "Goto", world, arguments={"X": "Depost"})
    with pytest.raises(RuntimeFault, match="must be a target"):
        ReferenceInterpreter(library, "Goto", world, arguments={"X": 3.0})
    ReferenceInterpreter(library, "Goto", world, arguments={"X": "Deposit"})  # fine
