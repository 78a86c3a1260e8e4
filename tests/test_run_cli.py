"""`hitab run`: a forage world run from a config, with a render (hitab_dsl/cli/run_cmd.py)."""

from __future__ import annotations

import shutil
from pathlib import Path

from PIL import Image

from hitab_dsl.cli.main import main
from hitab_dsl.cli.run_cmd import metric_ticks

ROOT = Path(__file__).resolve().parents[1]
EXP1 = str(ROOT / "library" / "forage" / "worlds" / "exp1.toml")
LIBRARY = str(ROOT / "library" / "forage")


def small_config(tmp_path: Path, extra: str = "") -> str:
    path = tmp_path / "small.toml"
    path.write_text('name = "small"\narena = 60.0\nagents = 8\n' + extra
                    + "[[boxes]]\nsize = 5\ncount = 3\n", encoding="utf-8")
    return str(path)


def test_exp1_runs_and_renders_a_gif(tmp_path, capsys):
    out = tmp_path / "out.gif"
    code = main(["run", EXP1, "--library", LIBRARY, "--hfa", "Forage", "--steps", "200",
                 "--render", str(out), "--every", "20"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert out.read_bytes()[:4] == b"GIF8"
    assert Image.open(out).n_frames == 200 // 20 + 1  # tick 0, then every 20
    assert "collected" in captured.out
    over_time = [line for line in captured.out.splitlines()
                 if line.startswith("collected over time")]
    assert len(over_time) == 1 and over_time[0].count(":") == 11  # the label and 10 ticks
    progress = [line for line in captured.err.splitlines() if line.startswith("step ")]
    assert len(progress) == 10 and progress[-1].startswith("step 200/200 (100%)")


def test_png_draws_the_final_state(tmp_path, capsys):
    out = tmp_path / "final.png"
    assert main(["run", small_config(tmp_path), "--library", LIBRARY, "--hfa", "Forage",
                 "--steps", "5", "--render", str(out), "--rays"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_seed_same_output(tmp_path, capsys):
    args = ["run", small_config(tmp_path), "--library", LIBRARY, "--hfa", "Forage",
            "--steps", "30", "--seed", "4"]
    assert main(args) == 0
    first = capsys.readouterr().out
    assert main(args) == 0
    assert capsys.readouterr().out == first


def test_a_cache_folder_it_cannot_write_is_a_note_and_the_run_goes_on(tmp_path, capsys,
                                                                      monkeypatch):
    (tmp_path / "file").write_text("not a folder")
    monkeypatch.setenv("HITAB_CACHE_DIR", str(tmp_path / "file" / "passes"))
    code = main(["run", small_config(tmp_path), "--library", LIBRARY, "--hfa", "Forage",
                 "--steps", "5", "--specialize", "yes"])
    err = capsys.readouterr().err
    assert code == 0
    assert "note: not specialized: cannot write" in err and "set HITAB_CACHE_DIR" in err
    assert "RuntimeWarning" not in err and "Traceback" not in err


def test_a_bad_config_key_is_exit_1_with_the_diagnostic(tmp_path, capsys):
    config = small_config(tmp_path, "speeed = 0.2\n")
    code = main(["run", config, "--library", LIBRARY, "--hfa", "Forage", "--steps", "5"])
    err = capsys.readouterr().err
    assert code == 1
    assert "C101" in err and "speeed" in err and "speed" in err and "small.toml:4" in err


def test_unknown_hfa_is_exit_2_with_a_close_match(tmp_path, capsys):
    code = main(["run", small_config(tmp_path), "--library", LIBRARY, "--hfa", "Forag",
                 "--steps", "5"])
    assert code == 2
    assert "did you mean `Forage`" in capsys.readouterr().err


def test_bad_render_suffix_is_exit_2(tmp_path, capsys):
    code = main(["run", small_config(tmp_path), "--library", LIBRARY, "--hfa", "Forage",
                 "--render", str(tmp_path / "out.avi")])
    assert code == 2 and ".png, .gif, .mp4" in capsys.readouterr().err


def test_mp4_without_ffmpeg_is_exit_1_before_running(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda *args, **kwargs: None)
    code = main(["run", small_config(tmp_path), "--library", LIBRARY, "--hfa", "Forage",
                 "--render", str(tmp_path / "out.mp4")])
    captured = capsys.readouterr()
    assert code == 1 and "apt-get install ffmpeg" in captured.err and "step" not in captured.err
    assert not (tmp_path / "out.mp4").exists()


def test_metric_ticks():
    assert metric_ticks(200) == [20, 40, 60, 80, 100, 120, 140, 160, 180, 200]
    assert metric_ticks(5) == [1, 2, 3, 4, 5]


def test_a_layout_runs_with_controllers(capsys):
    code = main(["run", EXP1, "--library", LIBRARY, "--layout", "Groups10x5", "--steps", "50"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "collected" in captured.out and "layout Groups10x5" in captured.out
    steps = [line for line in captured.err.splitlines() if line.startswith("step ")]
    assert steps[-1].startswith("step 50/50 (100%)")


def test_a_layout_renders_with_top_states(tmp_path, capsys):
    out = tmp_path / "layout.gif"
    assert main(["run", EXP1, "--library", LIBRARY, "--layout", "Groups10x5", "--steps", "10",
                 "--render", str(out), "--every", "5"]) == 0
    assert Image.open(out).n_frames == 3


def test_a_layout_of_another_agent_count_is_exit_1(capsys):
    exp3 = str(ROOT / "library" / "forage" / "worlds" / "exp3.toml")
    code = main(["run", exp3, "--library", LIBRARY, "--layout", "Groups10x5", "--steps", "5"])
    err = capsys.readouterr().err
    assert code == 1
    assert "50 agents" in err and "625" in err and "step" not in err


def test_hfa_and_layout_together_are_exit_2(tmp_path, capsys):
    code = main(["run", EXP1, "--library", LIBRARY, "--hfa", "Forage", "--layout",
                 "Groups10x5", "--steps", "5"])
    assert code == 2 and "exactly one of --hfa" in capsys.readouterr().err


def test_neither_hfa_nor_layout_is_exit_2(capsys):
    assert main(["run", EXP1, "--library", LIBRARY, "--steps", "5"]) == 2


def test_unknown_layout_is_exit_2_with_a_close_match(capsys):
    code = main(["run", EXP1, "--library", LIBRARY, "--layout", "Groups10x6", "--steps", "5"])
    assert code == 2 and "did you mean `Groups10x5`" in capsys.readouterr().err
