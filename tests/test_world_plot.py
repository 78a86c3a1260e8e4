"""Pictures and animations of the foraging world (hitab_dsl/viz/world_plot.py)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PIL import Image

from hitab_dsl.viz import world_plot
from hitab_dsl.viz.world_plot import (FFmpegMissing, Frame, animate_forage, draw_forage,
                                      snapshot, state_palette, to_html)
from hitab_dsl.worlds.config import BoxKind, ForageConfig
from hitab_dsl.worlds.forage import ForageWorld


def small_world() -> ForageWorld:
    return ForageWorld(ForageConfig(arena=60.0, agents=6, boxes=(BoxKind(5, 3), BoxKind(25, 1)),
                                    seed=3))


def gids(ax, gid: str) -> list:
    return [a for a in (*ax.patches, *ax.lines, *ax.collections) if a.get_gid() == gid]


def test_one_artist_per_box_and_agent_and_a_legend_of_the_states():
    world = small_world()
    states = ["Search", "Fetch", "Search", "Zeta", "Fetch", "Search"]
    figure = draw_forage(world, states=states)
    ax = figure.axes[0]
    assert len(gids(ax, "box")) == 4
    assert len(gids(ax, "agent")) == 6
    assert len(gids(ax, "arena")) == 1 and len(gids(ax, "deposit")) == 2  # circle and X
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["Fetch", "Search", "Zeta"]
    radii = sorted(p.get_radius() for p in gids(ax, "box"))
    assert radii == pytest.approx(sorted(world.box_radius))


def test_colors_are_assigned_by_sorted_state_name():
    world = small_world()
    ax = draw_forage(world, states=["B", "A", "B", "A", "C", "C"]).axes[0]
    palette = state_palette(["C", "A", "B"])
    faces = [tuple(p.get_facecolor()) for p in gids(ax, "agent")]
    assert faces[1] == pytest.approx(palette["A"]) and faces[0] == pytest.approx(palette["B"])
    assert state_palette(["B", "A"]) == state_palette(["A", "B", "A"])


def test_without_states_there_is_no_state_legend_and_rays_are_drawn():
    world = small_world()
    world.place_agents([0], [world.box_position[0] + (world.box_radius[0] + 1.0, 0.0)])
    ax = draw_forage(world, rays=True).axes[0]
    assert ax.get_legend() is None
    assert len(gids(ax, "ray")) + len(gids(ax, "sight")) == 6
    assert len(gids(ax, "ray")) >= 1


def test_wrong_number_of_states_is_refused():
    with pytest.raises(ValueError, match="one state per agent"):
        draw_forage(small_world(), states=["A"])


def record(world: ForageWorld, ticks: int) -> list[Frame]:
    frames = [snapshot(world, ["S"] * world.agent_count)]
    for tick in range(ticks):
        world.act("Forward", (), np.arange(world.agent_count))
        world.advance()
        frames.append(snapshot(world, ["S" if tick % 2 else "T"] * world.agent_count))
    return frames


def test_snapshots_are_copies():
    world = small_world()
    frame = snapshot(world)
    before = frame.position.copy()
    world.act("Forward", (), np.arange(world.agent_count))
    world.advance()
    assert np.array_equal(frame.position, before) and frame.tick == 0 and world.tick == 1


def test_gif_has_the_magic_bytes_and_one_frame_per_snapshot(tmp_path):
    frames = record(small_world(), 4)
    path = animate_forage(frames, tmp_path / "run.gif", fps=10, dpi=40)
    assert path.read_bytes()[:4] == b"GIF8"
    assert Image.open(path).n_frames == len(frames) == 5
    assert [p.name for p in tmp_path.iterdir()] == ["run.gif"]  # no temporary file left


def test_mp4_without_ffmpeg_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda *args, **kwargs: None)
    with pytest.raises(FFmpegMissing, match=r"apt-get install ffmpeg.*\.gif"):
        animate_forage(record(small_world(), 1), tmp_path / "run.mp4")
    assert not list(tmp_path.iterdir())


def test_other_suffixes_and_empty_frames_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        animate_forage(record(small_world(), 1), tmp_path / "run.avi")
    with pytest.raises(ValueError, match="at least one Frame"):
        animate_forage([], tmp_path / "run.gif")


def test_html_for_notebooks():
    html = to_html(record(small_world(), 1), dpi=30)
    assert "<script" in html and "animation" in html.lower()


def test_importing_does_not_choose_a_backend():
    import matplotlib

    assert "matplotlib.pyplot" not in world_plot.__dict__
    assert matplotlib.get_backend()  # untouched; drawing above used Figure directly


def test_a_state_has_the_same_colour_in_every_figure() -> None:
    """docs/worlds.md: the colour of a state depends on its name, not on the other states
    drawn with it; only a clash inside one figure moves the later name to a free colour."""
    alone = {name: state_palette([name])[name] for name in
             ("Search", "Fetch", "Cruise", "Attack", "GoHome", "Roam", "Haul")}
    for together in (["Search", "Fetch"], ["Fetch", "Cruise", "Haul"], list(alone)):
        palette = state_palette(together)
        clashed = len({tuple(alone[n]) for n in together}) < len(together)
        if not clashed:
            assert all(palette[n] == alone[n] for n in together), together
        assert len({tuple(c) for c in palette.values()}) == len(together)


def test_the_patrol_drawing_names_the_boss_home_base_and_intruder() -> None:
    from hitab_dsl.viz.world_plot import draw_patrol
    from hitab_dsl.worlds.config import BossConfig, PatrolConfig
    from hitab_dsl.worlds.patrol import PatrolWorld

    config = PatrolConfig(boss=BossConfig(enter=(0, 0)))
    world = PatrolWorld(config, seed=1)
    for _ in range(3):
        world.advance()
    figure = draw_patrol(world)
    names = {t.get_text() for t in figure.axes[0].texts}
    assert {"home base", "boss"} <= names
    assert ("intruder" in names) == world.intruder_present
