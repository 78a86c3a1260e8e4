"""The pymunk foraging world (hitab_dsl/worlds/forage.py) and its TOML configs."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.diagnostics import HitabError
from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import ReferenceInterpreter
from hitab_dsl.runtime.protocol import UnknownPrimitive, World
from hitab_dsl.worlds.config import BoxKind, ForageConfig, check_config, load_config
from hitab_dsl.worlds.forage import MISSING_DISTANCE, ForageWorld

ROOT = Path(__file__).resolve().parent.parent
WORLDS = ROOT / "library" / "forage" / "worlds"
EVERYONE = None


def world_with_one_box(size: int = 5, agents: int = 5, **overrides) -> ForageWorld:
    """One box of ``size`` at (50, 50); the agents parked far away, facing east."""
    config = ForageConfig(agents=agents, boxes=(BoxKind(size, 1),), seed=7, **overrides)
    world = ForageWorld(config)
    world.place_box(0, (50.0, 50.0))
    world.place_agents(np.arange(agents), np.full((agents, 2), 180.0), np.zeros(agents))
    return world


def all_agents(world: ForageWorld) -> np.ndarray:
    return np.arange(world.agent_count)


def attach_around(world: ForageWorld, agents: np.ndarray, box: int = 0) -> None:
    """Put ``agents`` on a ring 1 unit outside the box's edge and let them grab it."""
    centre, r = world.box_position[box], world.box_radius[box]
    angles = np.linspace(0, 2 * math.pi, len(agents), endpoint=False)
    ring = centre + (r + 1.0) * np.column_stack((np.cos(angles), np.sin(angles)))
    world.place_agents(agents, ring)
    world.act("GrabBox", (), agents)
    assert np.all(world.attached[agents] == box)


# ---- protocol -----------------------------------------------------------------------------


def test_implements_the_world_protocol():
    world = ForageWorld(ForageConfig(agents=3))
    assert isinstance(world, World)
    assert world.name == "forage" and world.agent_count == 3


def test_unknown_primitives_are_named_with_suggestions():
    world = ForageWorld(ForageConfig(agents=2))
    with pytest.raises(UnknownPrimitive, match="DistanceTo"):
        world.feature("DistanceTO", (), all_agents(world))
    with pytest.raises(UnknownPrimitive, match="Forward"):
        world.act("Forwards", (), all_agents(world))
    with pytest.raises(UnknownPrimitive, match="Deposit"):
        world.feature("DistanceTo", ("Depot",), all_agents(world))


# ---- behaviors ----------------------------------------------------------------------------


def test_forward_moves_speed_per_tick_and_stops_at_the_wall():
    world = world_with_one_box(agents=2)
    world.place_agents([0, 1], [(10.0, 10.0), (199.95, 10.0)], [math.pi / 2, 0.0])
    world.act("Forward", (), np.array([0, 1]))
    world.advance()
    assert world.position[0] == pytest.approx((10.0, 10.1))
    assert world.position[1] == pytest.approx((200.0, 10.0))  # clipped to the arena


def test_rotate_left_and_right_turn_at_the_turn_rate():
    world = world_with_one_box(agents=2)
    world.act("RotateLeft", (), np.array([0]))
    world.act("RotateRight", (), np.array([1]))
    world.advance()
    rate = world.config.turn_rate
    assert world.heading[0] == pytest.approx(rate)
    assert world.heading[1] == pytest.approx(-rate)
    assert world.position[0] == pytest.approx((180.0, 180.0))  # turning in place


def test_grab_box_works_within_grab_range_and_not_beyond():
    world = world_with_one_box(agents=2)
    r = world.box_radius[0]
    world.place_agents([0, 1], [(50.0 + r + 4.9, 50.0), (50.0 + r + 5.1, 50.0)])
    world.act("GrabBox", (), np.array([0, 1]))
    assert list(world.attached) == [0, -1]
    assert list(world.feature("IAmAttachedToABox", (), all_agents(world))) == [1.0, 0.0]
    assert list(world.feature("AttachedBoxSize", (), all_agents(world))) == [5.0, 0.0]


@pytest.mark.parametrize("release", ["ReleaseBox", "ReleaseBoxAndFinish"])
def test_release_lets_go(release):
    world = world_with_one_box(agents=2)
    attach_around(world, np.array([0, 1]))
    world.act(release, (), np.array([0]))
    assert list(world.attached) == [-1, 0]


def test_done_does_nothing():
    world = world_with_one_box(agents=1)
    before = world.position.copy()
    world.act("Done", (), np.array([0]))
    world.advance()
    assert np.array_equal(world.position, before)


def test_a_box_moves_only_once_its_number_of_agents_pull_it():
    world = world_with_one_box(size=5, agents=5)
    attach_around(world, np.arange(4))
    start, holders = world.box_position[0].copy(), world.position[:4].copy()
    for _ in range(100):
        world.act("Forward", (), np.arange(4))
        world.advance()
    assert np.allclose(world.box_position[0], start)  # four pull, nothing moves
    assert np.allclose(world.position[:4], holders)  # and they stay where they hold it

    attach_around(world, np.arange(5))
    holders_before = world.position[:5].copy()
    for _ in range(100):
        world.act("Forward", (), np.arange(5))
        world.advance()
    moved = world.box_position[0] - start
    lead = holders_before[np.argmin(np.linalg.norm(holders_before - world.deposit, axis=1))]
    toward = world.deposit - lead  # the lead puller (nearest the deposit) walks straight home
    assert np.linalg.norm(moved) == pytest.approx(100 * world.config.speed, rel=1e-6)
    assert np.dot(moved, toward) / (np.linalg.norm(moved) * np.linalg.norm(toward)) \
        == pytest.approx(1.0)
    assert np.allclose(world.position[:5] - holders_before, moved)  # agents move with the box


def test_attached_agents_that_only_turn_do_not_pull():
    world = world_with_one_box(size=5, agents=5)
    attach_around(world, np.arange(5))
    start = world.box_position[0].copy()
    for _ in range(10):
        world.act("Forward", (), np.arange(4))
        world.act("RotateLeft", (), np.array([4]))
        world.advance()
    assert np.allclose(world.box_position[0], start)


def test_a_collected_box_reappears_elsewhere_and_collected_counts_it():
    world = world_with_one_box(size=5, agents=5)
    d = world.deposit
    world.place_box(0, (d[0] + world.box_radius[0] + 3.5, d[1]))
    attach_around(world, np.arange(5))
    ticks = 0
    while world.collected == 0 and ticks < 50:
        world.act("Forward", (), np.arange(5))
        world.advance()
        ticks += 1
    assert world.collected == 1
    assert np.all(world.attached == -1)  # its agents let go
    assert not world.arrived.any()
    edge = np.linalg.norm(world.box_position[0] - d) - world.box_radius[0]
    assert edge > world.config.deposit_radius + world.config.grab  # away from the deposit
    assert world.collected_over_time()[-1] == 1 and world.collected_over_time()[0] == 0
    assert len(world.collected_over_time()) == ticks


# ---- features -----------------------------------------------------------------------------


def test_i_can_see_a_box_within_sight_and_not_beyond():
    world = world_with_one_box(agents=2)
    r = world.box_radius[0]
    world.place_agents([0, 1], [(50.0, 50.0 + r + 9.9), (50.0, 50.0 + r + 10.1)])
    assert list(world.feature("ICanSeeABox", (), all_agents(world))) == [1.0, 0.0]


def test_distance_to_box_edge_and_deposit():
    world = world_with_one_box(agents=2)
    r = world.box_radius[0]
    world.place_agents([0, 1], [(50.0 + r + 6.0, 50.0), (100.0, 130.0)])
    distance = world.feature("DistanceTo", ("NearestVisibleBox",), all_agents(world))
    assert distance[0] == pytest.approx(6.0)
    assert distance[1] == MISSING_DISTANCE  # no box in sight: the declared maximum
    assert world.feature("DistanceTo", ("Deposit",), np.array([1]))[0] == pytest.approx(30.0)


def test_direction_to_is_the_relative_bearing_in_minus_pi_pi():
    world = world_with_one_box(agents=4)
    # the deposit (100, 100) seen from (90, 100): due east
    world.place_agents(np.arange(4), np.full((4, 2), (90.0, 100.0)),
                       [0.0, math.pi / 2, -math.pi / 2, math.pi - 0.1])
    bearing = world.feature("DirectionTo", ("Deposit",), all_agents(world))
    assert bearing == pytest.approx([0.0, -math.pi / 2, math.pi / 2, -(math.pi - 0.1)])
    rng = np.random.default_rng(0)
    world.place_agents(np.arange(4), rng.uniform(0, 200, (4, 2)), rng.uniform(-9, 9, 4))
    bearing = world.feature("DirectionTo", ("Deposit",), all_agents(world))
    assert np.all((bearing >= -math.pi) & (bearing <= math.pi))
    # a missing box reads 0
    world.place_agents([0], [(190.0, 190.0)])
    assert world.feature("DirectionTo", ("NearestVisibleBox",), np.array([0]))[0] == 0.0


def test_direction_to_a_box_positive_means_left():
    world = world_with_one_box(agents=1)
    world.place_agents([0], [(50.0, 40.0)], [0.0])  # facing east, box to the north
    assert world.feature("DirectionTo", ("NearestVisibleBox",), np.array([0]))[0] \
        == pytest.approx(math.pi / 2)


def test_random_draw_is_fresh_each_tick_and_in_unit_interval():
    world = world_with_one_box(agents=20)
    first = world.feature("RandomDraw", (), all_agents(world))
    again = world.feature("RandomDraw", (), all_agents(world))
    world.advance()
    later = world.feature("RandomDraw", (), all_agents(world))
    assert np.array_equal(first, again) and not np.array_equal(first, later)
    assert np.all((first >= 0) & (first < 1))


# ---- placement ----------------------------------------------------------------------------


def test_boxes_start_apart_and_clear_of_the_deposit():
    world = ForageWorld(load_config(WORLDS / "exp3.toml"))
    p, r = world.box_position, world.box_radius
    gaps = np.linalg.norm(p[:, None] - p[None], axis=2) - r[:, None] - r[None]
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() > 0
    assert np.all(np.linalg.norm(p - world.deposit, axis=1) - r
                  > world.config.deposit_radius + world.config.grab)
    assert np.all((p >= r[:, None]) & (p <= world.config.arena - r[:, None]))


# ---- experiment configs and the forage library --------------------------------------------


@pytest.fixture(scope="module")
def forage_library():
    return load_library(ROOT / "library" / "forage")


@pytest.mark.parametrize("name, agents, boxes, ticks", [
    ("exp1", 50, {5: 10}, 300),
    ("exp2", 50, {5: 8, 25: 2}, 300),
    ("exp3", 625, {5: 25, 25: 5, 125: 1}, 20),
])
def test_experiment_config_loads_and_forage_runs(forage_library, name, agents, boxes, ticks):
    config = load_config(WORLDS / f"{name}.toml")
    assert config.agents == agents
    assert {kind.size: kind.count for kind in config.boxes} == boxes
    world = ForageWorld(config)
    run = ReferenceInterpreter(forage_library, "Forage", world, seed=0)
    for _ in range(ticks):
        run.step()
    assert world.tick == ticks and len(world.collected_over_time()) == ticks
    assert np.all((world.position >= 0) & (world.position <= config.arena))


DIGEST = """
import sys
from hitab_dsl.worlds.config import load_config
from hitab_dsl.worlds.forage import ForageWorld
import numpy as np
world = ForageWorld(load_config(sys.argv[1]), seed=int(sys.argv[2]))
everyone = np.arange(world.agent_count)
for tick in range(200):
    near = world.feature("ICanSeeABox", (), everyone) > 0
    world.act("GrabBox", (), everyone[near])
    draw = world.feature("RandomDraw", (), everyone)
    world.act("Forward", (), everyone[draw < 0.8])
    world.act("RotateLeft", (), everyone[draw >= 0.8])
    world.advance()
print(world.state_digest())
"""


def test_same_seed_same_state_in_two_processes():
    def digest(seed: int) -> str:
        out = subprocess.run([sys.executable, "-c", DIGEST, str(WORLDS / "exp2.toml"), str(seed)],
                             capture_output=True, text=True, check=True, cwd=ROOT)
        return out.stdout.strip()

    first, second, other = digest(3), digest(3), digest(4)
    assert first == second and len(first) == 64
    assert first != other


# ---- config errors -----------------------------------------------------------------------


def errors(text: str) -> list:
    config, diagnostics = check_config(text, "bad.toml")
    assert config is None and diagnostics
    return diagnostics


def test_unknown_key_is_an_error_with_a_suggestion():
    [d] = errors("agents = 50\nsigth = 10\n")
    assert d.code == "C101" and d.is_error and "sigth" in d.message
    assert d.hint == "did you mean `sight`?" and d.span.line == 2


def test_unknown_key_in_a_box_entry_names_its_path():
    [d] = errors("[[boxes]]\nsize = 5\ncount = 2\n[[boxes]]\nsize = 25\ncuont = 1\n")
    assert d.code == "C101" and "boxes[1].cuont" in d.message and d.span.line == 6
    assert "count" in d.hint


@pytest.mark.parametrize("value", ["0", "-0.5", "nan", "inf"])
def test_dt_must_be_positive_and_finite(value):
    [d] = errors(f"dt = {value}\n")
    assert d.code == "C103" and "dt" in d.message and d.span.line == 1


@pytest.mark.parametrize("text, key", [
    ("[[boxes]]\nsize = 5\ncount = -1\n", "count"),
    ("[[boxes]]\nsize = 0\ncount = 1\n", "size"),
    ("agents = -3\n", "agents"),
    ("[experiment]\nsteps = 0\n", "steps"),
])
def test_counts_must_be_positive(text, key):
    [d] = errors(text)
    assert d.code == "C104" and key in d.message and d.span.line > 0


def test_boxes_that_do_not_fit_are_errors():
    [d] = errors("arena = 50\n[[boxes]]\nsize = 125\ncount = 20\n")
    assert d.code == "C106"
    found = errors("arena = 20\n[[boxes]]\nsize = 125\ncount = 1\n")
    assert {d.code for d in found} == {"C106"}
    assert any("too big" in d.message and d.span.line == 3 for d in found)


def test_wrong_types_and_bad_toml_are_diagnostics_not_tracebacks():
    [d] = errors('agents = "many"\n')
    assert d.code == "C102"
    [d] = errors("agents = [5\n")
    assert d.code == "C100"


def test_load_config_raises_one_error_with_every_diagnostic(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("dt = 0\nagnets = 5\n")
    with pytest.raises(HitabError) as caught:
        load_config(path)
    assert sorted(d.code for d in caught.value.diagnostics) == ["C101", "C103"]


# ---- delivery: release at home, then the box is collected ---------------------------------


def test_an_arrived_box_is_held_one_more_tick_then_collected():
    world = world_with_one_box(size=5, agents=5)
    d = world.deposit
    world.place_box(0, (d[0] + world.box_radius[0] + 3.5, d[1]))
    attach_around(world, np.arange(5))
    while not world.arrived.any():
        world.act("Forward", (), np.arange(5))
        world.advance()
    assert world.collected == 0 and np.all(world.attached == 0)  # still held, at the deposit
    home = np.linalg.norm(world.position - d, axis=1) <= world.config.deposit_radius
    assert home.any()
    at_rest = world.box_position[0].copy()
    world.act("ReleaseBoxAndFinish", (), np.flatnonzero(home))  # the one at home lets go
    world.act("Forward", (), np.flatnonzero(~home))
    world.advance()
    assert world.collected == 1 and np.all(world.attached == -1)
    assert not np.allclose(world.box_position[0], at_rest)  # respawned elsewhere


def _hauling_group(seed: int, behind: bool = False):
    """Five agents round a size-5 box 30 units from the deposit, each running the forage
    library's ReturnWithBox; ``behind``: all on the far side of the box from the deposit."""
    rng = np.random.default_rng(seed)
    world = ForageWorld(ForageConfig(agents=5, boxes=(BoxKind(5, 1),), seed=seed))
    centre = world.deposit + np.array([30.0, 0.0])
    world.place_box(0, centre)
    angles = (rng.uniform(-0.6, 0.6, 5) if behind else rng.uniform(0, 2 * math.pi, 5))
    ring = centre + 7.0 * np.column_stack((np.cos(angles), np.sin(angles)))
    world.place_agents(np.arange(5), ring, rng.uniform(-math.pi, math.pi, 5))
    library = load_library(ROOT / "library" / "forage")
    return world, ReferenceInterpreter(library, "ReturnWithBox", world, seed=seed)


@pytest.mark.parametrize("seed, behind", [(0, False), (1, False), (2, False), (3, True),
                                          (4, True)])
def test_a_group_hauling_a_box_raises_finished_and_the_box_is_counted(seed, behind):
    world, run = _hauling_group(seed, behind)
    finished_at = None
    for tick in range(1500):
        record = run.step()
        if finished_at is None and any("finished" in a.flags for a in record.agents):
            finished_at = tick
            assert world.collected == 1  # released at home, and collected at the end of it
            assert [a.states[:1] for a in record.agents].count(("Release",)) >= 1
        if world.collected:
            break
    assert finished_at is not None, "nobody released the box at home"
    assert world.collected == 1 and world.collected_over_time()[-1] == 1
    assert finished_at == world.tick - 1  # the release tick is the collection tick
