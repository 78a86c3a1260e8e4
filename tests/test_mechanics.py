"""The forage world's `[mechanics]` options (docs/worlds.md "Mechanics", docs/fidelity.md): each
changes what it should and nothing else, the defaults are the world as it was, and both
engines (and both of the batched engine's agent passes) agree under every option."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.engine import BatchedEngine
from hitab_dsl.engine.check import compare, world_config
from hitab_dsl.engine.simulation import run_seeds
from hitab_dsl.model import load_library
from hitab_dsl.runtime.interpreter import Program
from hitab_dsl.worlds.config import (BoxKind, ForageConfig, Mechanics, check_config,
                                     load_config)
from hitab_dsl.worlds.forage import MISSING_DISTANCE, ForageRuns, ForageWorld

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = ROOT / "library" / "forage"
#: Every option at the authors' setting (docs/fidelity.md), with their grab range.
AUTHORS = Mechanics(box_geometry="fixed", box_reference="corner", full_boxes_visible=False,
                    collection="release", start="deposit", placement="anywhere", wall="turn",
                    pulling="nudge")


def world(agents: int = 3, size: int = 5, **mechanics) -> ForageWorld:
    """One box of ``size`` at (50, 50), the agents parked far off facing east."""
    config = ForageConfig(agents=agents, boxes=(BoxKind(size, 1),), seed=7,
                          mechanics=Mechanics(**mechanics))
    w = ForageWorld(config)
    w.place_box(0, (50.0, 50.0))
    w.place_agents(np.arange(agents), np.full((agents, 2), 180.0), np.zeros(agents))
    return w


def feature(w: ForageWorld, name: str, *arguments: str) -> list[float]:
    return list(w.feature(name, arguments, np.arange(w.agent_count)))


# ---- the config ---------------------------------------------------------------------------------


def test_every_key_is_read_and_the_defaults_are_the_old_world() -> None:
    text = """[mechanics]
box_geometry = "fixed"
box_diameter = 4.0
box_reference = "corner"
full_boxes_visible = false
collection = "release"
collect_radius = 12.5
start = "deposit"
placement = "anywhere"
wall = "turn"
pulling = "nudge"
"""
    config, diagnostics = check_config(text)
    assert diagnostics == []
    assert config.mechanics == Mechanics("fixed", 4.0, "corner", False, "release", 12.5,
                                         "deposit", "anywhere", "turn", "nudge")
    assert check_config("")[0].mechanics == Mechanics() == ForageConfig().mechanics
    # The experiments' worlds: the paper's reading, except those that name the authors' (whose
    # mechanics are then the preset's, with their own `start`; load_config applies a preset).
    authors = Mechanics("fixed", 5.0, "corner", False, "release", 10.0, "deposit", "anywhere",
                        "turn", "nudge")
    for path in sorted((LIBRARY / "worlds").glob("*.toml")):
        named = tomllib.loads(path.read_text(encoding="utf-8")).get("preset", "paper")
        assert load_config(path).mechanics == (authors if named == "authors" else Mechanics()), \
            path


@pytest.mark.parametrize("text, code, where, hint", [
    ('[mechanics]\nbox_geometery = "fixed"\n', "C101", 2, "box_geometry"),
    ('[mechanics]\nbox_geometry = "fix"\n', "C109", 2, "fixed"),
    ('[mechanics]\nbox_reference = "centre"\n', "C109", 2, "authors' code"),
    ('[mechanics]\ncollection = 3\n', "C102", 2, 'collection = "release"'),
    ('[mechanics]\nfull_boxes_visible = "no"\n', "C102", 2, "true or false"),
    ('[mechanics]\nbox_geometry = "fixed"\nbox_diameter = -1\n', "C105", 3, None),
    ('[mechanics]\nbox_geometry = "fixed"\nbox_diameter = nan\n', "C105", 3, None),
    ('[mechanics]\ncollect_radius = 5.0\n', "C109", 2, "collection = 'release'"),
    ('[mechanics]\nbox_diameter = 5.0\n', "C109", 2, "box_geometry = 'fixed'"),
    ('mechanics = 1\n', "C102", 1, None),
    ('arena = 20.0\n[mechanics]\nbox_geometry = "fixed"\nbox_diameter = 12.0\n', "C106", 0,
     None),
])
def test_bad_mechanics_are_located_diagnostics(text, code, where, hint) -> None:
    config, diagnostics = check_config(text, "w.toml")
    assert config is None
    assert {d.code for d in diagnostics} == {code}, diagnostics
    if where:
        assert diagnostics[0].span.line == where
    if hint:
        assert hint in (diagnostics[0].hint or "")


def test_writing_the_defaults_out_changes_nothing() -> None:
    """A `[mechanics]` table giving every default is the world without one, tick for tick."""
    text = (LIBRARY / "worlds" / "exp1.toml").read_text()
    spelled = text + ('\n[mechanics]\nbox_geometry = "grows"\nbox_reference = "edge"\n'
                      'full_boxes_visible = true\ncollection = "arrival"\nstart = "uniform"\n')
    digests = []
    for source in (text, spelled):
        config, diagnostics = check_config(source)
        assert not diagnostics
        digests.append(_run(config, "Groups10x5", 600)[0])
    assert digests[0] == digests[1]


# ---- each option changes what it should ----------------------------------------------------


def test_fixed_geometry_gives_every_box_one_diameter() -> None:
    """Authors: every box is a circle of diameter 5 (Box.java L32); ours grows with size."""
    boxes = (BoxKind(5, 2), BoxKind(25, 1), BoxKind(125, 1))
    grows = ForageWorld(ForageConfig(boxes=boxes))
    fixed = ForageWorld(ForageConfig(boxes=boxes, mechanics=Mechanics(box_geometry="fixed")))
    assert grows.box_radius == pytest.approx([math.sqrt(5)] * 2 + [5.0, math.sqrt(125)])
    assert list(fixed.box_radius) == [2.5] * 4
    assert [s.radius for b in fixed.bodies for s in b.shapes] == [2.5] * 4  # pymunk's too
    assert list(fixed.box_size) == list(grows.box_size)  # the requirement does not change
    # The distance to the edge follows the radius.
    w = world(agents=1, box_geometry="fixed", box_diameter=3.0)
    w.place_agents([0], [(56.0, 50.0)])
    assert feature(w, "DistanceTo", "NearestVisibleBox") == pytest.approx([4.5])
    # A big box that does not fit the arena at its grown size fits at the authors' size.
    config = "arena = 40.0\n[[boxes]]\nsize = 125\ncount = 1\n"
    assert check_config(config)[0] is None
    assert check_config(config + '[mechanics]\nbox_geometry = "fixed"\n')[0] is not None


def test_corner_reference_measures_everything_to_one_point() -> None:
    """Authors: distances to a box are to Box.loc, its bounding square's corner (Box.java
    L54-57); ours: to the edge, directions to the centre."""
    r = math.sqrt(5)
    corner = np.array([50.0 - r, 50.0 - r])
    edge, point = world(agents=2), world(agents=2, box_reference="corner")
    for w in (edge, point):
        w.place_agents([0, 1], [(53.0, 50.0), (50.0, 50.0 + r + 9.0)], [0.0, 0.0])
    assert feature(edge, "DistanceTo", "NearestVisibleBox") == pytest.approx([3.0 - r, 9.0])
    seen_from = np.array([(53.0, 50.0), (50.0, 50.0 + r + 9.0)])
    far = np.linalg.norm(seen_from - corner, axis=1)
    assert far[1] > 10.0  # the top agent sees the edge within 10, the corner not
    assert feature(point, "DistanceTo", "NearestVisibleBox") == \
        pytest.approx([far[0], MISSING_DISTANCE])
    assert feature(edge, "ICanSeeABox") == [1.0, 1.0]
    assert feature(point, "ICanSeeABox") == [1.0, 0.0]
    # Directions: to the centre (dead ahead, east of it facing west) or to the corner.
    for w in (edge, point):
        w.place_agents([0], [(53.0, 50.0)], [math.pi])
    assert feature(edge, "DirectionTo", "NearestVisibleBox")[0] == pytest.approx(0.0)
    toward = math.atan2(corner[1] - 50.0, corner[0] - 53.0) - math.pi
    assert feature(point, "DirectionTo", "NearestVisibleBox")[0] == pytest.approx(
        (toward + math.pi) % (2 * math.pi) - math.pi)
    # Grab: within 5 of the edge but not of the corner.
    for w in (edge, point):
        w.place_agents([0], [(50.0 + r + 4.0, 50.0 + r)])
        w.act("GrabBox", (), np.array([0]))
    assert edge.attached[0] == 0 and point.attached[0] == -1
    # The deposit is a point either way.
    assert feature(edge, "DistanceTo", "Deposit") == feature(point, "DistanceTo", "Deposit")


def test_a_full_box_is_hidden_from_i_can_see_a_box_only() -> None:
    """Authors: CanSeeBox ignores boxes with all their pullers (CanSeeBox.java L41), but
    ClosestBox and Grab still find them."""
    shown, hidden = world(agents=3, size=2), world(agents=3, size=2, full_boxes_visible=False)
    r = shown.box_radius[0]
    for w in (shown, hidden):
        w.place_agents([0, 1, 2], [(50.0 + r + 1.0, 50.0), (50.0 - r - 1.0, 50.0),
                                   (50.0, 50.0 + r + 3.0)])
        w.act("GrabBox", (), np.array([0, 1]))
        w.advance()  # the grab is seen from the next tick on (S1)
    assert feature(shown, "ICanSeeABox") == [1.0, 1.0, 1.0]
    assert feature(hidden, "ICanSeeABox") == [0.0, 0.0, 0.0]
    for name in ("DistanceTo", "DirectionTo"):  # still a target
        assert feature(hidden, name, "NearestVisibleBox") == feature(shown, name,
                                                                       "NearestVisibleBox")
    hidden.act("GrabBox", (), np.array([2]))  # and still grabbed: no cap
    assert hidden.attached[2] == 0
    hidden.act("ReleaseBox", (), np.array([0, 2]))
    hidden.advance()
    assert feature(hidden, "ICanSeeABox") == [1.0, 1.0, 1.0]  # one short again: seen


def _haul_home(w: ForageWorld, ticks: int) -> None:
    for _ in range(ticks):
        w.act("Forward", (), np.arange(w.agent_count))
        w.advance()


def test_release_collection_counts_a_box_only_when_let_go_near_home() -> None:
    """Authors: a box is collected when an agent lets go of it within 10 of home; a release
    farther away only loses a puller (Box.java L68-109). Ours: on arrival, a tick later."""
    arrival, release = world(agents=5), world(agents=5, collection="release")
    for w in (arrival, release):
        d = w.deposit
        w.place_box(0, (d[0] + w.box_radius[0] + 25.0, d[1]))
        centre, r = w.box_position[0], w.box_radius[0]
        angles = np.linspace(0, 2 * math.pi, 5, endpoint=False)
        w.place_agents(np.arange(5), centre + (r + 1.0) * np.column_stack(
            (np.cos(angles), np.sin(angles))))
        w.act("GrabBox", (), np.arange(5))
    _haul_home(arrival, 400)
    _haul_home(release, 400)
    assert arrival.collected == 1
    assert release.collected == 0 and np.all(release.attached == 0)  # at home, still held
    assert not release.arrived.any()
    # At home the box waits; the first to let go delivers it, and the others are let go.
    release.act("ReleaseBox", (), np.array([0]))
    release.act("Forward", (), np.arange(1, 5))
    release.advance()
    assert release.collected == 1 and np.all(release.attached == -1)
    assert np.linalg.norm(release.box_position[0] - release.deposit) > 10.0  # respawned
    # Let go far from home: only a puller lost, nothing counted.
    far = world(agents=2, collection="release")
    far.place_agents([0, 1], [(50.0 + far.box_radius[0] + 1.0, 50.0), (50.0, 52.0 + 2.3)])
    far.act("GrabBox", (), np.array([0, 1]))
    far.act("ReleaseBox", (), np.array([0]))
    far.advance()
    assert far.collected == 0 and list(far.attached) == [-1, 0]
    assert far.box_position[0] == pytest.approx((50.0, 50.0))


def test_the_release_radius_is_measured_to_the_box_as_distances_are() -> None:
    """collect_radius: the box's edge (or corner point) within it of the deposit."""
    for reference, inside in (("edge", True), ("corner", False)):
        w = world(agents=1, collection="release", collect_radius=2.0, box_reference=reference)
        d, r = w.deposit, w.box_radius[0]
        w.place_box(0, (d[0] + r + 1.5, d[1]))  # edge 1.5 from the deposit, corner farther
        w.place_agents([0], [(d[0] + 3.5, d[1] - r + 0.5)])  # inside the box, by the corner
        w.act("GrabBox", (), np.array([0]))
        assert w.attached[0] == 0
        w.act("ReleaseBox", (), np.array([0]))
        w.advance()
        assert w.collected == (1 if inside else 0), reference


def test_agents_can_start_at_the_deposit_and_nothing_else_changes() -> None:
    """Authors' hand-coded agents start at home (CodedAgent.java L38); ours uniformly. The
    draws are the same, so headings, boxes and every later number are too."""
    config = load_config(LIBRARY / "worlds" / "exp1.toml")
    uniform = ForageRuns(config, [3, 4])
    home = ForageRuns(dataclasses.replace(config, mechanics=Mechanics(start="deposit")), [3, 4])
    assert np.all(home.position == home.deposit)
    assert np.ptp(uniform.position, axis=0).min() > 100.0
    assert np.array_equal(home.heading, uniform.heading)
    assert np.array_equal(home.box_position, uniform.box_position)
    assert np.array_equal(home.draw, uniform.draw)


def test_boxes_can_be_placed_anywhere() -> None:
    """Authors: a box goes to a uniform random place, at the start and after collection,
    wherever that is (Box.java L43-52); ours keeps clear of the deposit and of other boxes."""
    config = ForageConfig(arena=60.0, agents=2, boxes=(BoxKind(5, 12), BoxKind(25, 3)), seed=2)
    anywhere = dataclasses.replace(config, mechanics=Mechanics(placement="anywhere"))
    clear, free = ForageWorld(config), ForageWorld(anywhere)
    assert clear.resamples > 0 and free.resamples == 0
    rng = np.random.default_rng(np.random.SeedSequence(2))
    first = rng.uniform(math.sqrt(5), 60.0 - math.sqrt(5), size=2)
    assert np.array_equal(free.box_position[0], first)  # the first draw, kept
    assert np.array_equal(clear.box_position[0], first)  # here the first draw was clear too
    # Across seeds, some box overlaps another or lies within grab reach of the deposit.
    keep_out = config.deposit_radius + config.grab + 1.0
    crowded = 0
    for seed in range(20):
        w = ForageWorld(anywhere, seed=seed)
        centres, radii = w.box_position, w.box_radius
        near = np.linalg.norm(centres - w.deposit, axis=1) - radii <= keep_out
        gaps = np.linalg.norm(centres[:, None] - centres[None], axis=2) - radii[:, None] - radii
        crowded += near.any() or (gaps[~np.eye(len(radii), dtype=bool)] <= 1.0).any()
        assert np.all((centres >= radii[:, None]) & (centres <= 60.0 - radii[:, None]))
    assert crowded > 0


def test_an_agent_at_a_wall_can_turn_to_the_centre() -> None:
    """Authors: a step that would leave the arena turns the agent to face the centre from
    where it would have ended, and is taken that way (Forward.java L37-50); ours slides."""
    slide, turn = world(agents=2), world(agents=2, wall="turn")
    for w in (slide, turn):
        w.place_agents([0, 1], [(199.95, 100.0), (60.0, 150.0)], [0.0, 0.3])
        w.act("Forward", (), np.array([0, 1]))
        w.advance()
    assert slide.position[0] == pytest.approx((200.0, 100.0)) and slide.heading[0] == 0.0
    assert turn.heading[0] == pytest.approx(-math.pi)  # west, to the centre
    assert turn.position[0] == pytest.approx((199.85, 100.0))
    assert np.array_equal(slide.position[1], turn.position[1])  # away from walls: the same
    assert slide.heading[1] == turn.heading[1] == pytest.approx(0.3)
    # In a corner, diagonally toward the centre.
    turn.place_agents([0], [(0.05, 0.05)], [-3 * math.pi / 4])
    turn.act("Forward", (), np.array([0]))
    turn.advance()
    assert turn.heading[0] == pytest.approx(math.pi / 4, abs=1e-3)


def test_nudged_boxes_follow_their_holders_at_their_speed() -> None:
    """Authors: holders of a box with all its holders walk freely and each draws the box 10%
    of the way to its own goal every step (SimAgent.java L339-359); an understaffed box's
    holders cannot move (Forward.java L56-61); more pullers are no faster."""
    w = world(agents=6, pulling="nudge")
    r = w.box_radius[0]
    ring = np.array([(50.0 + (r + 1) * math.cos(t), 50.0 + (r + 1) * math.sin(t))
                     for t in np.linspace(0, 2 * math.pi, 6, endpoint=False)])
    w.place_agents(np.arange(6), ring, np.zeros(6))  # all facing east
    w.act("GrabBox", (), np.arange(4))
    _haul(w, np.arange(4), 50)
    assert w.box_position[0] == pytest.approx((50.0, 50.0))  # four of five: nobody moves
    assert np.array_equal(w.position[:4], ring[:4])
    w.act("GrabBox", (), np.array([4]))
    _haul(w, np.arange(5), 300)
    walked = w.position[:5] - ring[:5]
    assert walked == pytest.approx(np.tile((30.0, 0.0), (5, 1)))  # holders walk freely
    lag = 0.1 * 0.9 ** 5 / (1 - 0.9 ** 5)  # the steady lag of five 10% pulls a step
    assert w.box_position[0] == pytest.approx((80.0 - lag, 50.0), abs=1e-6)
    # A sixth holder makes it no faster: the lag only shrinks.
    w.act("GrabBox", (), np.array([5]))
    before = w.box_position[0].copy()
    _haul(w, np.arange(6), 100)
    assert w.box_position[0][0] - before[0] == pytest.approx(10.0, abs=0.1)
    # Holders walking apart pull it toward their compromise.
    w.place_agents(np.arange(6), w.position[:6], [math.pi / 2] * 3 + [-math.pi / 2] * 3)
    before = w.box_position[0].copy()
    _haul(w, np.arange(6), 50)
    assert w.box_position[0][1] == pytest.approx(before[1], abs=0.5)
    assert np.ptp(w.position[:6, 1]) > 9.0


def _haul(w: ForageWorld, agents: np.ndarray, ticks: int) -> None:
    for _ in range(ticks):
        w.act("Forward", (), agents)
        w.advance()


# ---- both engines, every option -------------------------------------------------------------


def small_config(mechanics: Mechanics, agents: int = 0):
    base = world_config("forage", agents)
    if agents == 0:  # a world where boxes get found and delivered in a few hundred ticks
        base = dataclasses.replace(base, arena=50.0, agents=10,
                                   boxes=(BoxKind(1, 3), BoxKind(2, 2)))
    return dataclasses.replace(base, mechanics=mechanics, grab=14.0 if
                               mechanics.box_reference == "corner" else base.grab)


OPTIONS = {"fixed": Mechanics(box_geometry="fixed"), "corner": Mechanics(box_reference="corner"),
           "hidden": Mechanics(full_boxes_visible=False), "release": Mechanics(
               collection="release"), "deposit": Mechanics(start="deposit"),
           "anywhere": Mechanics(placement="anywhere"), "turn": Mechanics(wall="turn"),
           "nudge": Mechanics(pulling="nudge"), "authors": AUTHORS}


@pytest.mark.parametrize("option", OPTIONS)
def test_both_engines_agree_under_each_option(option) -> None:
    """The reference interpreter and the batched engine (fused pass), record for record."""
    program = Program(load_library(LIBRARY))
    config = small_config(OPTIONS[option])
    assert compare(program, config, hfa="Forage", ticks=500) is None
    layout = small_config(OPTIONS[option], 50)
    assert compare(program, layout, layout="Groups10x5", ticks=300) is None


def _run(config: ForageConfig, layout: str | None, ticks: int, *, fuse: bool = True,
         hfa: str | None = None):
    seeds = run_seeds(5, 2)
    runs = ForageRuns(config, [w for w, _ in seeds])
    kwargs = {"layout": layout} if layout else {"hfa": hfa}
    engine = BatchedEngine(load_library(LIBRARY), runs, seeds=[d for _, d in seeds],
                           record=True, fuse=fuse, **kwargs)
    assert (engine._fused is not None) == fuse  # the pass asked for is the one that runs
    records = [engine.step() for _ in range(ticks)]
    return tuple(runs.world(r).state_digest() for r in range(2)), records, runs


@pytest.mark.parametrize("option", ["corner", "hidden", "authors"])
def test_the_fused_pass_gives_the_level_by_level_pass_under_the_options(option) -> None:
    """The features fused.py computes in the agents' loop read the options' arrays (the
    reference points, ICanSeeABox's distances) as the general pass does."""
    config = small_config(OPTIONS[option])
    fused = _run(config, None, 400, hfa="Forage")
    levels = _run(config, None, 400, fuse=False, hfa="Forage")
    assert fused[0] == levels[0] and fused[1] == levels[1]


def test_the_pass_written_out_per_plan_gives_the_fused_pass_under_the_options() -> None:
    """specialize.py writes its pass from fused.py, so it reads the options' arrays too."""
    seeds = run_seeds(5, 2)
    config = small_config(AUTHORS)
    special, fused = [BatchedEngine(load_library(LIBRARY),
                                    ForageRuns(config, [w for w, _ in seeds]),
                                    seeds=[d for _, d in seeds], record=True, specialize=choice,
                                    hfa="Forage") for choice in (True, False)]
    assert special.specialized and not fused.specialized
    for tick in range(300):
        assert special.step() == fused.step(), f"tick {tick}"
    for run in range(2):
        assert special.world.world(run).state_digest() == fused.world.world(run).state_digest()


def test_the_options_change_the_runs() -> None:
    """Each option moves something in a run (so the agreement tests above test something), and
    the authors' release rule still delivers boxes."""
    digests = {name: _run(small_config(m), None, 500, hfa="Forage")
               for name, m in {"ours": Mechanics(), **OPTIONS}.items()}
    ours = digests.pop("ours")[0]
    for name, (digest, _, _) in digests.items():
        assert digest != ours, name
    assert digests["release"][2].collected.sum() > 0


def test_the_engine_check_runs_the_shipped_cases_under_mechanics(capsys) -> None:
    """python -m hitab_dsl.engine.check --mechanics KEY=VALUE ...: checked as a config is."""
    from hitab_dsl.engine.check import main, parse_mechanics

    assert parse_mechanics(["start=deposit", "full_boxes_visible=false"]) == (
        Mechanics(start="deposit", full_boxes_visible=False), [])
    options, errors = parse_mechanics(["box_geometry=fix"])
    assert options is None and "C109" in errors[0] and "fixed" in errors[0]
    assert main(["--mechanics", "start"]) == 2
    assert main(["--only", "forage-hand-Forage", "--ticks", "60", "--mechanics",
                 "collection=release", "box_reference=corner"]) == 0
    assert "2 the same, 0 different" in capsys.readouterr().out


def test_the_authors_world_of_fidelity_md_checks_and_runs() -> None:
    """docs/fidelity.md's world file at the authors' settings is a valid config and runs."""
    import re

    text = (ROOT / "docs" / "fidelity.md").read_text(encoding="utf-8")
    blocks = re.findall(r"^```toml\n(.*?)^```", text, re.M | re.S)
    assert blocks
    for block in blocks:
        config, diagnostics = check_config(block, "docs/fidelity.md")
        assert diagnostics == [], diagnostics
    assert config.mechanics == dataclasses.replace(AUTHORS, start="uniform")
    digests, _, runs = _run(config, "Groups10x5", 300)
    assert np.all(runs.position >= 0) and len(set(digests)) == 2
