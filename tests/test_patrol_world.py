"""The patrol world of paper section 4 (hitab_dsl/worlds/patrol.py), its configs and its runs."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.diagnostics import HitabError
from hitab_dsl.model import load_library
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.protocol import UnknownPrimitive, World
from hitab_dsl.worlds.config import (BossConfig, IntruderConfig, Obstacle, PatrolConfig,
                                     check_patrol_config, check_world_config, load_world_config)
from hitab_dsl.worlds.patrol import PatrolWorld
from hitab_dsl.worlds.registry import check_library

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = ROOT / "library" / "patrol"
WORLDS = LIBRARY / "worlds"
R = PatrolConfig.robot_radius
EAST, NORTH, WEST = 0.0, math.pi / 2, math.pi


def bare_world(**overrides) -> PatrolWorld:
    """A 12 x 12 m room, no obstacles, home base in a corner, no intruder; robots 1-3 parked
    in the other corners facing the walls; robot 0 is the one under test."""
    settings = dict(width=12.0, height=12.0, obstacles=(), home=(11.0, 11.0),
                    intruder=IntruderConfig(count=0), seed=1)
    config = PatrolConfig(**{**settings, **overrides})
    world = PatrolWorld(config)
    world.place_robots([0, 1, 2, 3], [(6.0, 6.0), (0.5, 11.5), (11.5, 0.5), (0.5, 0.5)],
                       [EAST, WEST, EAST, WEST])
    return world


def one(world: PatrolWorld, name: str, *args) -> float:
    return float(world.feature(name, args, np.array([0]))[0])


def drive(world: PatrolWorld, behavior: str, ticks: int, robots=(0,)) -> None:
    for _ in range(ticks):
        world.act(behavior, (), np.array(robots))
        world.advance()


# ---- protocol -----------------------------------------------------------------------------


def test_implements_the_world_protocol_and_its_registry_entry():
    world = PatrolWorld()
    assert isinstance(world, World)
    assert world.name == "patrol" and world.agent_count == 4
    assert set(world.FEATURES) == {"FrontLeft", "FrontRight", "Rear", "X", "Size"}
    assert set(world.BEHAVIORS) == {"Forwards", "Backwards", "Left", "Right", "Stop", "Done"}
    assert world.positions(np.array([2, 0])).shape == (2, 2)


def test_unknown_primitives_are_named_with_suggestions():
    world = PatrolWorld()
    with pytest.raises(UnknownPrimitive, match="FrontLeft"):
        world.feature("FrontLeftt", (), np.arange(4))
    with pytest.raises(UnknownPrimitive, match="Forwards"):
        world.act("Forward", (), np.arange(4))
    with pytest.raises(UnknownPrimitive, match="Intruder"):
        world.feature("Size", ("Intruders",), np.arange(4))


# ---- sonar --------------------------------------------------------------------------------


def test_front_sonar_reads_the_distance_to_a_wall():
    world = bare_world()
    world.place_robots([0], [(1.0, 6.0)], [WEST])  # the wall is 1 m from the centre
    expected = 1.0 / math.cos(math.radians(10)) - R  # the +-10 degree sonars, from the rim
    assert one(world, "FrontLeft") == pytest.approx(expected, abs=1e-9)
    assert one(world, "FrontRight") == pytest.approx(expected, abs=1e-9)
    assert one(world, "Rear") == 5.0  # 11 m behind: beyond range reads the maximum


def test_rear_sonar_sees_what_is_behind_and_nothing_in_front():
    world = bare_world()
    world.place_robots([0], [(1.0, 6.0)], [EAST])
    assert one(world, "Rear") == pytest.approx(1.0 / math.cos(math.radians(10)) - R, abs=1e-9)
    assert one(world, "FrontLeft") == 5.0 and one(world, "FrontRight") == 5.0


def test_sonar_sees_a_teammate_and_obstacles_on_its_own_side():
    world = bare_world()
    world.place_robots([1], [(7.2, 6.0)])  # a teammate 1.2 m ahead, on the centre line
    assert one(world, "FrontLeft") < 1.0 and one(world, "FrontRight") < 1.0
    config = replace(bare_world().config, obstacles=(Obstacle(6.8, 6.6, 0.4, 0.4),))
    world = PatrolWorld(config)
    world.place_robots([0, 1, 2, 3], [(6.0, 6.0), (0.5, 11.5), (11.5, 0.5), (0.5, 0.5)],
                       [EAST, WEST, EAST, WEST])
    assert one(world, "FrontLeft") < 1.0 < one(world, "FrontRight")  # the box is ahead-left


# ---- camera -------------------------------------------------------------------------------


def test_x_is_negative_left_positive_right_and_zero_unseen():
    world = bare_world()
    world.place_intruder((8.0, 6.5))  # 2 m ahead, a little to the left
    assert one(world, "X", "Intruder") < 0 < one(world, "Size", "Intruder")
    world.place_intruder((8.0, 5.5))
    assert one(world, "X", "Intruder") > 0
    world.place_intruder((8.0, 6.0))
    assert one(world, "X", "Intruder") == pytest.approx(0.0, abs=1e-9)
    world.place_intruder((4.0, 6.0))  # behind
    assert one(world, "Size", "Intruder") == 0.0 and one(world, "X", "Intruder") == 0.0


def test_size_grows_as_the_robot_approaches():
    world = bare_world()
    world.place_intruder((9.0, 6.0))
    sizes = []
    for x in (5.0, 6.0, 7.0, 8.0, 8.2):
        world.place_robots([0], [(x, 6.0)], [EAST])
        sizes.append(one(world, "Size", "Intruder"))
    assert all(a < b for a, b in zip(sizes, sizes[1:])) and 0 < sizes[0] and sizes[-1] <= 1


def test_the_camera_sees_only_within_its_range_and_field_of_view():
    world = bare_world()
    world.place_intruder((6.0 + 4.3, 6.0))  # 4.15 m from the camera: beyond its 4 m
    assert one(world, "Size", "Intruder") == 0.0
    world.place_intruder((8.0, 6.0 + 2.0 * math.tan(math.radians(40))))  # 40 deg left of ahead
    assert one(world, "Size", "Intruder") == 0.0


def test_an_obstacle_hides_a_blob_but_not_the_tall_home_base():
    config = replace(bare_world().config, obstacles=(Obstacle(7.5, 6.0, 0.3, 1.0),),
                     home=(9.0, 6.0))
    world = PatrolWorld(config)
    world.place_robots([0, 1, 2, 3], [(6.0, 6.0), (0.5, 11.5), (11.5, 0.5), (0.5, 0.5)],
                       [EAST, WEST, EAST, WEST])
    world.place_intruder((9.0, 7.5))
    assert one(world, "Size", "Intruder") > 0  # past the end of the box: in view
    world.place_intruder((9.5, 6.0))
    assert one(world, "Size", "Intruder") == 0.0  # behind the box
    assert one(world, "Size", "HomeBase") > 0  # seen over it
    hidden = PatrolWorld(replace(config, home_seen_over_obstacles=False))
    hidden.place_robots([0], [(6.0, 6.0)], [EAST])
    assert one(hidden, "Size", "HomeBase") == 0.0


def test_teammate_blob_is_the_biggest_other_robot_never_itself():
    world = bare_world()
    assert one(world, "Size", "Teammate") == 0.0
    world.place_robots([1, 2], [(9.0, 6.5), (7.5, 5.5)])  # 2 is nearer, to the right
    assert one(world, "X", "Teammate") > 0
    assert one(world, "Size", "Teammate") == pytest.approx(one(world, "Size", "agent:2"))


def test_the_library_thresholds_mean_sensible_distances():
    """Attack's 0.6, Disperse's 0.15 and Scatter's 0.05 and 0.4, as centre-to-centre distances
    from a robot looking straight at the blob."""
    world = bare_world()

    def reach(target_radius: float, threshold: float, target: str) -> float:
        for gap in np.arange(3.0, 0.0, -0.005):  # the largest distance with Size > threshold
            centre = 6.0 + R + gap + target_radius
            if target == "Teammate":
                world.place_robots([1], [(centre, 6.0)])
            else:
                world.place_intruder((centre, 6.0))
            if one(world, "Size", target) > threshold:
                return gap
        return 0.0

    capture = reach(PatrolConfig().intruder.radius, 0.6, "Intruder")
    assert 0.15 <= capture <= 0.4  # bumper to intruder: a few tens of cm
    assert 0.7 <= reach(R, 0.15, "Teammate") <= 1.2  # Disperse's AvoidMate
    assert 1.4 <= reach(R, 0.05, "Teammate") <= 2.0  # Scatter is clear beyond this
    assert 0.1 <= reach(R, 0.4, "Teammate") <= 0.5  # Scatter backs off nearer than this


# ---- behaviors ----------------------------------------------------------------------------


def test_forwards_moves_backwards_slower_left_turns_ccw_right_cw():
    c = PatrolConfig()
    world = bare_world()
    drive(world, "Forwards", 10)
    assert world.position[0] == pytest.approx((6.0 + 10 * c.forward_speed * c.dt, 6.0))
    start = world.position[0].copy()
    drive(world, "Backwards", 10)
    back = start - world.position[0]
    assert back == pytest.approx((10 * c.backward_speed * c.dt, 0.0))
    assert c.backward_speed < c.forward_speed
    drive(world, "Left", 5)
    assert world.heading[0] == pytest.approx(5 * c.turn_rate * c.dt)  # counter-clockwise
    drive(world, "Right", 10)
    assert world.heading[0] == pytest.approx(-5 * c.turn_rate * c.dt)
    here = world.position[0].copy()
    drive(world, "Stop", 5)
    drive(world, "Done", 5)
    assert world.position[0] == pytest.approx(here)


def test_a_robot_pressed_against_a_wall_reads_it():
    # Its rim lies on the wall's line; a ray that starts there must still see the wall.
    world = bare_world()
    # A hair into the wall (contacts resolve over a tick), its 30-degree sonar straight at it.
    world.place_robots([0], [(R - 0.0005, 6.0)], [WEST - math.radians(30)])
    start, direction, reading = world.sonar_rays()
    ends = start[0] + direction[0] * reading[0][:, None]
    assert ends[:, 0].min() >= -1e-3  # no ray passes through the wall
    assert one(world, "FrontLeft") < 0.01


def test_robots_do_not_drive_through_walls_or_each_other():
    world = bare_world()
    world.place_robots([0, 1], [(1.0, 6.0), (6.0, 6.0)], [WEST, WEST])
    drive(world, "Forwards", 100, robots=(0, 1))
    assert world.position[0, 0] == pytest.approx(R, abs=0.005)  # at the wall
    assert world.position[1, 0] - world.position[0, 0] >= 2 * R - 0.005  # behind robot 0


# ---- intruders and the boss ---------------------------------------------------------------


def test_an_intruder_filling_the_image_is_captured_by_a_robot_declaring_it_done():
    world = bare_world()
    world.place_intruder((7.5, 6.0))  # 1.5 m: Size well under 0.5
    world.act("Done", (), np.array([0]))
    world.advance()
    assert world.intruder_present and world.captured == 0  # Done, but too far: no capture
    world.place_robots([0], [(7.5 - 0.75, 6.0)], [EAST])  # bumper gap 0.25 m
    assert one(world, "Size", "Intruder") > 0.6
    world.act("Stop", (), np.array([0]))
    world.advance()
    assert world.intruder_present and world.captured == 0  # close, but not declared: none
    tick = world.tick
    world.act("Done", (), np.array([0]))
    world.advance()
    assert not world.intruder_present and world.captured == 1
    [capture] = world.captures
    assert capture.captured == tick and capture.robot == 0
    assert one(world, "Size", "Intruder") == 0.0
    assert list(world.captured_over_time())[-2:] == [0, 1]


def test_intruders_appear_on_schedule_one_at_a_time():
    intruder = IntruderConfig(count=2, first=(5, 5), gap=(3, 3))
    world = bare_world(intruder=intruder)
    drive(world, "Stop", 5)
    assert world.intruder_present and world.captures[0].appeared == 5
    place = np.array(world.captures[0].place)
    assert np.all(np.linalg.norm(world.position - place, axis=1) > 2 * R)
    world.place_robots([0], [place - (0.7, 0.0)], [EAST])
    world.act("Done", (), np.array([0]))
    world.advance()  # captured at the end of tick 5
    assert not world.intruder_present
    drive(world, "Stop", 2)
    assert not world.intruder_present  # the gap: 3 empty ticks after the capture tick
    world.advance()
    assert world.intruder_present and world.captures[1].appeared == 5 + 1 + 3
    assert world.times_to_capture().tolist() == [1]


def test_the_boss_enters_stays_and_leaves_on_time():
    boss = BossConfig(enter=(10, 10), stay=20, speed=0.5, radius=0.3,
                      path=((11.5, 6.0), (9.0, 6.0)))
    world = bare_world(boss=boss)
    walk = math.ceil(2.5 / (0.5 * 0.1))  # ticks to walk the 2.5 m path
    seen = []
    for _ in range(10 + 2 * walk + 20 + 10):
        seen.append((world.tick, world.boss_present, one(world, "Size", "Boss")))
        world.advance()
    present = [t for t, here, _ in seen if here]
    assert present[0] == 10
    [(entered, left)] = world.boss_visits
    assert entered == 10 and left == present[-1]  # its last tick in the room
    assert 2 * walk + 20 - 1 <= left - entered <= 2 * walk + 20 + 2
    assert max(s for _, _, s in seen) > 0  # robot 0 faces the door
    standing = [t for t in range(10 + walk + 1, 10 + walk + 20)]
    assert all(s > 0 for t, _, s in seen if t in standing)


# ---- configs ------------------------------------------------------------------------------


def errors(text: str) -> list:
    config, diagnostics = check_patrol_config(text, "bad.toml")
    assert config is None and diagnostics
    return diagnostics


def test_shipped_configs_load_and_pick_the_patrol_world():
    for name in ("patrol", "boss"):
        config = load_world_config(WORLDS / f"{name}.toml")
        assert isinstance(config, PatrolConfig) and config.robots == 4
    assert load_world_config(WORLDS / "boss.toml").boss.enter == (40, 80)
    assert load_world_config(WORLDS / "patrol.toml").intruder.count == 3


def test_unknown_key_is_an_error_with_a_suggestion_and_its_line():
    [d] = errors('world = "patrol"\n[camera]\nfov = 60\nrnage = 4\n')
    assert d.code == "C101" and "camera.rnage" in d.message and d.span.line == 4
    assert d.hint == "did you mean `range`?"
    [d] = errors("[[obstacles]]\nx = 1\ny = 1\nwidth = 1\nhieght = 1\nheight = 1\n")
    assert d.code == "C101" and "obstacles[0].hieght" in d.message and d.span.line == 5


@pytest.mark.parametrize("text, code, key", [
    ("dt = nan\n", "C103", "dt"),
    ("[robot]\nforward_speed = inf\n", "C105", "robot.forward_speed"),
    ("[camera]\nfov = 200\n", "C105", "camera.fov"),
    ("robots = 0\n", "C104", "robots"),
    ("[intruder]\nfirst = [90, 10]\n", "C104", "intruder.first"),
    ("[intruder]\ncapture_size = 1.5\n", "C105", "intruder.capture_size"),
    ("seed = -1\n", "C107", "seed"),
    ('world = "patrl"\n', "C108", "world"),
])
def test_bad_values_are_diagnostics(text, code, key):
    found = errors(text)
    assert [d.code for d in found] == [code] and f"`{key}`" in found[0].message
    assert found[0].span.line > 0


def test_furniture_that_does_not_fit_is_an_error():
    [d] = errors("[[obstacles]]\nx = 5.9\ny = 1\nwidth = 1\nheight = 1\n")
    assert d.code == "C106" and "outside" in d.message and d.span.line == 1
    [d] = errors("obstacles = []\n[[spawn]]\nx = 3\ny = 3\n[[spawn]]\nx = 1\ny = 1\n"
                 "[[spawn]]\nx = 2\ny = 1\n[[spawn]]\nx = 4\ny = 1\n")
    assert d.code == "C106" and "robot 0" in d.message and "home base" in d.message
    [d] = errors("[boss]\npath = [[5.6, 3.0], [7.0, 3.0]]\n")
    assert d.code == "C106" and "path" in d.message
    assert check_world_config('world = "forage"\nagents = 5\n')[1] == []


def test_load_raises_one_error_with_every_diagnostic(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('world = "patrol"\ndt = 0\nrobts = 4\n')
    with pytest.raises(HitabError) as caught:
        load_world_config(path)
    assert sorted(d.code for d in caught.value.diagnostics) == ["C101", "C103"]


# ---- the library against the world --------------------------------------------------------


def test_the_patrol_library_matches_its_world_and_a_typo_is_e241(tmp_path):
    library = load_library(LIBRARY)
    assert library.world == "patrol" and check_library(library) == []
    path = tmp_path / "lib.hfa"
    path.write_text("world patrol;\nbehavior Forward;\nfeature Size(C: target): boolean;\n")
    found = check_library(load_library(path))
    assert [d.code for d in found] == ["E241", "E241"]
    assert "did you mean `Forwards`?" in (found[0].hint or "")
    assert "Size(target): continuous" in found[1].message


# ---- determinism and runs -----------------------------------------------------------------

DIGEST = """
import sys
import numpy as np
from hitab_dsl.worlds.config import load_world_config
from hitab_dsl.worlds.patrol import PatrolWorld
world = PatrolWorld(load_world_config(sys.argv[1]), seed=int(sys.argv[2]))
robots = np.arange(world.agent_count)
for tick in range(300):
    blocked = world.feature("FrontLeft", (), robots) < 0.7
    world.act("Forwards", (), robots[~blocked])
    world.act("Left", (), robots[blocked])
    world.advance()
print(world.state_digest())
"""


def test_same_seed_same_state_in_two_processes():
    def digest(seed: int) -> str:
        out = subprocess.run([sys.executable, "-c", DIGEST, str(WORLDS / "patrol.toml"),
                              str(seed)], capture_output=True, text=True, check=True, cwd=ROOT)
        return out.stdout.strip()

    first, second, other = digest(3), digest(3), digest(4)
    assert first == second and len(first) == 64
    assert first != other


@pytest.mark.parametrize("layout", ["FourIndependentRobots", "FourRobotsUnderController"])
def test_both_layouts_run_a_few_hundred_steps(layout):
    config = load_world_config(WORLDS / "patrol.toml")
    world = PatrolWorld(replace(config, intruder=replace(config.intruder, first=(20, 40))))
    run = HierarchyInterpreter(load_library(LIBRARY), layout, world, seed=0)
    run.run(300)
    assert world.tick == 300 and len(world.captured_over_time()) == 300
    inside = (world.position >= R - 0.02) & (world.position <= 6.0 - R + 0.02)
    assert inside.all()
    assert len(world.captures) >= 1  # the intruder came


def test_hitab_run_patrol_prints_the_metric_and_renders(tmp_path, capsys):
    out = tmp_path / "patrol.gif"
    code = main(["run", str(WORLDS / "boss.toml"), "--library", str(LIBRARY), "--layout",
                 "FourRobotsUnderController", "--steps", "120", "--render", str(out),
                 "--every", "40", "--rays"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert out.read_bytes()[:4] == b"GIF8"
    assert captured.out.startswith("captured: 0 intruder(s)")
    assert "boss: in at" in captured.out and "captured over time:" in captured.out
    png = tmp_path / "final.png"
    assert main(["run", str(WORLDS / "patrol.toml"), "--library", str(LIBRARY), "--hfa",
                 "Patrol", "--steps", "5", "--render", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["run", str(WORLDS / "patrol.toml"), "--library", str(LIBRARY), "--layout",
                 "Swarm50", "--steps", "5"]) == 2
