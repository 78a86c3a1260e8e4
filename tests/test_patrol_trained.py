"""The patrol robot's trained HFAs (tools/make_trained_patrol.py): `hitab train` on each
committed trace gives the committed file byte for byte, each learned HFA agrees with its
teacher (hitab_dsl.demonstrators.patrol) on held-out feature vectors, and does its job in the
patrol world from starts the demonstration never used."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.demonstrators.patrol import DEMONSTRATIONS, TEACHERS, room
from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import ARGMAX, ReferenceInterpreter, most_likely_next
from hitab_dsl.worlds.config import BossConfig

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "patrol"
ORDER = [stem for _, stem, _, _, _ in DEMONSTRATIONS]
HFA = {stem: hfa for hfa, stem, _, _, _ in DEMONSTRATIONS}
USES = {stem: uses for _, stem, _, _, uses in DEMONSTRATIONS}
#: The least agreement with the teacher each trained HFA must keep, its trees alone (measured,
#: library/README.md: 0.971, 0.954, 0.947, 0.999, 0.968, 0.995).
AGREEMENT = {"Servo": 0.97, "Scatter": 0.95, "RunAway": 0.94, "Attack": 0.99,
             "Disperse": 0.96, "Patrol": 0.99}
#: At most this many switches and examples in all. RunAway is over a person's worth (45, 100):
#: its seven trees each need all six choices (X, Size and Rear), and with fewer marks and
#: no scenes (41 switches, 100 examples, agreement 0.938) the trained robot lost the boss.
LIMITS = {"RunAway": (55, 170)}
#: The controller traces (tools/make_trained_patrol.py) -> the HFA each trains; both are saved
#: as `<Name>Trained` beside the originals in controller.hfa.
CONTROLLERS = {"control_patrol": "PatrolController.CollectivePatrol",
               "control_patrol_and_defer": "PatrolController.CollectivePatrolAndDefer"}
CONTROLLER_USES = {"control_patrol_and_defer": {"CollectivePatrol": "CollectivePatrolTrained"}}

def _examples(stem: str) -> list[dict]:
    lines = (LIBRARY / "traces" / f"{stem}.jsonl").read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines[1:]]


@pytest.fixture(scope="module")
def library():
    lib = load_library(LIBRARY)
    assert lib.ok, [f"{d.location()} {d.message}" for d in lib.errors]
    return lib


# ---- the committed files ----------------------------------------------------------------


@pytest.mark.parametrize("stem", ORDER)
def test_retraining_gives_the_committed_file(stem: str, tmp_path: Path) -> None:
    folder = tmp_path / "patrol"
    later = [f"{s}_trained.hfa" for s in ORDER[ORDER.index(stem):]]
    shutil.copytree(LIBRARY, folder, ignore=shutil.ignore_patterns(*later))
    out = folder / f"{stem}_trained.hfa"
    uses = [a for old, new in USES[stem].items() for a in ("--use", f"{old}={new}")]
    code = main(["train", str(folder), "--hfa", HFA[stem],
                 "--traces", str(folder / "traces" / f"{stem}.jsonl"),
                 "-o", str(out), "--name", f"{HFA[stem]}Trained", *uses])
    assert code == 0
    assert out.read_bytes() == (LIBRARY / f"{stem}_trained.hfa").read_bytes()


@pytest.mark.parametrize("stem", sorted(CONTROLLERS))
def test_retraining_a_controller_gives_the_committed_file(stem: str, tmp_path: Path) -> None:
    # Saved beside the original in its controller block (no -o): retraining on a copy replaces
    # the earlier trained declaration of that name, byte for byte.
    folder = tmp_path / "patrol"
    shutil.copytree(LIBRARY, folder)
    hfa = CONTROLLERS[stem]
    uses = [a for old, new in CONTROLLER_USES.get(stem, {}).items()
            for a in ("--use", f"{old}={new}")]
    code = main(["train", str(folder), "--hfa", hfa,
                 "--traces", str(folder / "traces" / f"{stem}.jsonl"),
                 "--name", f"{hfa.split('.')[-1]}Trained", *uses])
    assert code == 0
    assert (folder / "controller.hfa").read_bytes() == (LIBRARY / "controller.hfa").read_bytes()
    assert load_library(folder).hfa(f"{hfa}Trained").learned, "no learned transitions"


@pytest.mark.parametrize("stem", [*ORDER, *sorted(CONTROLLERS)])
def test_committed_traces_check_and_are_not_stale(stem: str) -> None:
    assert main(["traces", "check", "--library", str(LIBRARY),
                 str(LIBRARY / "traces" / f"{stem}.jsonl")]) == 0


@pytest.mark.parametrize("stem", ORDER)
def test_few_examples_and_one_slip_taken_back(stem: str) -> None:
    examples = _examples(stem)
    switches = sum(e["kind"] == "switch" for e in examples)
    most_switches, most = LIMITS.get(HFA[stem], (45, 100))
    assert 0 < switches <= most_switches and len(examples) <= most, (switches, len(examples))
    # The taken-back slip left nothing behind: every switch is what the teacher wanted.
    teacher = TEACHERS[HFA[stem]]
    for e in examples:
        if e["kind"] == "switch":
            assert teacher(e["from"], e["features"]) == e["to"], e


def test_trained_library_validates_cleanly(library) -> None:
    assert not library.diagnostics, [f"{d.location()} {d.message}" for d in library.diagnostics]
    for hfa in HFA.values():
        assert library.hfa(f"{hfa}Trained").learned


# ---- agreement with the teacher on held-out feature vectors ------------------------------

def _held_out(hfa: str, state: str, rng: np.random.Generator) -> dict[str, float]:
    """One feature vector of a situation the teacher defined for ``state``."""
    if hfa in ("Servo", "RunAway", "Scatter"):
        seen = rng.random() < 0.7
        f = {"blobX": rng.uniform(-1, 1) if seen else 0.0,
             "blobSize": rng.uniform(0.001, 0.7) if seen else 0.0,
             "Rear": rng.uniform(0.1, 5.0)}
        return f
    if hfa == "Attack":
        return {"blobSize": rng.uniform(0, 1)}
    if hfa == "Disperse":
        return {"FrontLeft": rng.uniform(0.1, 3.0), "FrontRight": rng.uniform(0.1, 3.0),
                "Rear": rng.uniform(0.1, 3.0), "mate": rng.uniform(0, 0.5),
                "Done": float(state == "AvoidMate" and rng.random() < 0.5)}
    if hfa == "Patrol":  # done comes from the sub-behavior; the intruder is gone once captured
        done = state != "Roam" and rng.random() < 0.5
        return {"intruder": 0.0 if done or rng.random() < 0.5 else rng.uniform(0, 0.6),
                "Done": float(done)}
    raise AssertionError(hfa)


def _decide(hfa, state: str, f: dict[str, float]) -> str:
    """What the trained HFA chooses: its rules first (a trained state has none: saving moves an
    `any` block's rules into the untrained states), then the tree."""
    return most_likely_next(hfa, state, np.array([f[c.key] for c in hfa.columns]))


@pytest.mark.parametrize("stem", ORDER)
def test_learned_hfa_agrees_with_its_teacher(stem: str, library) -> None:
    name = HFA[stem]
    hfa = library.hfa(f"{name}Trained")
    teacher = TEACHERS[name]
    rng = np.random.default_rng(np.random.SeedSequence([101, ORDER.index(stem)]))
    flag_states = {s for s, d in hfa.states.items() if d.is_flag_state}
    agree = total = 0
    for state in hfa.states:
        if state in flag_states:
            continue
        for _ in range(1000):
            f = _held_out(name, state, rng)
            wanted = teacher(state, f)
            agree += _decide(hfa, state, f) == wanted
            total += 1
    assert agree / total >= AGREEMENT[name], f"{name}: agreement {agree / total:.3f}"


# ---- in the world, from new starts -------------------------------------------------------


def _run(library, top: str, world, arguments=None, seed: int = 0) -> ReferenceInterpreter:
    # The trained files already run the trained sub-behaviors they were saved with (--use).
    return ReferenceInterpreter(library, top, world, arguments=arguments or {}, seed=seed,
                                leaves=ARGMAX)


@pytest.mark.parametrize("top", ["ServoTrained", "AttackTrained"])
def test_servo_and_attack_reach_the_intruder(top: str, library) -> None:
    reached = 0
    # New starts, the target within the camera's 4 m: ahead, behind, off to either side.
    starts = [((1.0, 1.0, 0.0), (3.8, 2.2)), ((5.0, 1.2, 2.5), (2.0, 2.8)),
              ((3.0, 5.0, -1.0), (4.8, 2.4)), ((1.2, 4.8, -2.0), (3.9, 4.6))]
    for (x, y, heading), target in starts:
        world = room(1, seed=41)
        world.place_robots([0], [(x, y)], [heading])
        world.place_intruder(target)
        run = _run(library, top, world, {"C": "Intruder"})
        for _ in range(900):
            run.step()
            if world.captured or world.blob("Intruder")[1][0] > 0.5:
                break
        reached += bool(world.captured) or world.blob("Intruder")[1][0] > 0.5
    assert reached == len(starts), f"{top}: reached {reached} of {len(starts)}"


def test_disperse_keeps_away_from_walls_and_robots(library) -> None:
    world = room(3, seed=43)
    run = _run(library, "DisperseTrained", world)
    c = world.config
    nearest = np.inf
    start = world.position.copy()
    for _ in range(1500):
        run.step()
        gap_wall = min(world.position[:, 0].min(), world.position[:, 1].min(),
                       c.width - world.position[:, 0].max(), c.height - world.position[:, 1].max())
        d = np.linalg.norm(world.position[:, None] - world.position[None], axis=-1)
        gap_mate = (d + np.eye(3) * 99).min() - 2 * c.robot_radius
        nearest = min(nearest, gap_wall - c.robot_radius, gap_mate)
    moved = np.linalg.norm(world.position - start, axis=1)
    assert nearest > -0.02, f"touched a wall or a robot: gap {nearest:.3f} m"
    assert moved.min() > 0.5, moved


def test_runaway_backs_away_from_the_boss(library) -> None:
    boss = BossConfig(enter=(0, 0), stay=1_000_000)
    for place, heading in (((2.5, 2.0), 1.5), ((2.0, 4.0), -0.5)):
        world = room(1, seed=47, boss=boss)
        world.place_robots([0], [place], [heading])
        run = _run(library, "RunAwayTrained", world, {"C": "Boss"})
        for _ in range(40):  # the boss walks in
            run.step()
        first = np.linalg.norm(world.position[0] - world.boss_position)
        for _ in range(400):
            run.step()
        last = np.linalg.norm(world.position[0] - world.boss_position)
        x, size = world.blob("Boss")
        assert last > first + 0.5, (first, last)
        assert size[0] > 0 and abs(x[0]) <= 0.35, "not facing the boss"


def test_scatter_gets_away_from_a_teammate(library) -> None:
    for me, heading, mate in (((2.0, 3.0), 0.0, (2.9, 3.2)), ((3.0, 2.0), 1.6, (2.8, 3.0))):
        world = room(2, seed=53)
        world.place_robots([0, 1], [me, mate], [heading, 0.0])
        run = _run(library, "ScatterTrained", world, {"C": "Teammate"})
        done = False
        for _ in range(300):
            world.place_robots([1], [mate])
            if run.step().agents[0].levels[0].state == "Clear":
                done = True
                break
        assert done and world.blob("Teammate")[1][0] < 0.05


def test_trained_patrol_captures_and_returns_home(library) -> None:
    world = room(1, seed=59)
    world.place_robots([0], [(1.0, 1.0)], [0.7])
    run = _run(library, "PatrolTrained", world)
    home = np.inf
    states = []
    for tick in range(2500):
        if tick == 100:
            world.place_intruder((4.2, 1.6))
        states.append(run.step().agents[0].levels[0].state)
        if world.captured:
            home = min(home, float(np.linalg.norm(world.position[0] - world.home)))
        if world.captured and states[-1] == "Roam" and "GoHome" in states:
            break
    assert world.captured == 1
    assert home < 1.2 and states[-1] == "Roam", (home, states[-1])
    assert math.isfinite(home)
