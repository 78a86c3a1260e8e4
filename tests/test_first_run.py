"""First-run friction (issue 10, section 3): what a new user meets on a fresh clone.

The library found from where a config or trace sits; progress while an animation encodes;
what a short run shows; `-V`; `train -o` said to be required in its help; the ratio of a swarm
that collected nothing; the shipped libraries copied out of the package.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from hitab_dsl.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library"


def run(capsys, *args: str | Path) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_run_and_traces_check_find_the_library_they_sit_in(capsys, tmp_path: Path) -> None:
    code, out, err = run(capsys, "run", LIBRARY / "forage" / "worlds" / "exp1.toml", "--hfa",
                         "Forage", "--steps", "5")
    assert code == 0, err
    assert "library: " in err and "library/forage" in err and "collected: " in out
    code, out, err = run(capsys, "traces", "check", LIBRARY / "patrol" / "traces" / "servo.jsonl")
    assert code == 0, err
    assert "library/patrol" in err and "Servo:" in out
    # Outside any library folder: a usage error that says what to give.
    config = tmp_path / "c.toml"
    shutil.copy(LIBRARY / "forage" / "worlds" / "exp1.toml", config)
    code, _, err = run(capsys, "run", config, "--hfa", "Forage", "--steps", "1")
    assert code == 2 and "--library" in err
    code, _, err = run(capsys, "traces", "check", LIBRARY / "forage" / "traces" / "goto.jsonl",
                       LIBRARY / "patrol" / "traces" / "servo.jsonl")
    assert code == 2 and "--library" in err


def test_encoding_an_animation_shows_progress(capsys, tmp_path: Path) -> None:
    out_gif = tmp_path / "a.gif"
    code, _, err = run(capsys, "run", LIBRARY / "forage" / "worlds" / "exp1.toml", "--hfa",
                       "Forage", "--steps", "40", "--every", "2", "--render", out_gif)
    assert code == 0, err
    lines = err.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("encoding "))
    frames = [line for line in lines[start:] if line.strip().startswith("frame ")]
    assert "21 frames" in lines[start] and 10 <= len(frames) <= 11  # about every tenth
    # The file is written after the last frame, all at once: the line says so (no silence).
    assert frames[-1].strip() == f"frame 21/21 (100%); writing {out_gif} ..."
    assert out_gif.exists() and lines[-1].startswith(f"wrote {out_gif}")


def test_a_short_forage_run_says_what_it_shows(capsys) -> None:
    code, _, err = run(capsys, "run", LIBRARY / "forage" / "worlds" / "exp1.toml", "--hfa",
                       "Forage", "--steps", "3")
    assert code == 0
    assert "note: 3 steps show the HFAs at work, not the paper's results" in err
    assert "benchmarks/forage_layouts.py" in err
    from hitab_dsl.cli.run_cmd import short_run_note

    assert short_run_note(20_000, 100_000) is None  # a long run needs no excuse


def test_version_and_help(capsys) -> None:
    for flag in ("-V", "--version"):
        code, out, _ = run(capsys, flag)
        assert code == 0 and out.startswith("hitab, version ")
    code, out, _ = run(capsys, "train", "--help")
    assert code == 0
    help_text = " ".join(out.split())
    assert "-o, --output OUT.hfa" in help_text and "Required, unless --replace" in help_text


def test_the_layouts_benchmark_says_when_the_swarm_collected_nothing() -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from forage_layouts import ratios_to_swarm
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    assert ratios_to_swarm({"Swarm50": 4, "Groups10x5": 10}, "Swarm50") == \
        "Swarm50 1.00, Groups10x5 2.50"
    text = ratios_to_swarm({"Swarm50": 0, "Groups10x5": 3}, "Swarm50")
    assert text.startswith("none: the swarm (Swarm50) collected 0 boxes") and "Groups10x5 3" in text


def test_examples_copies_the_shipped_libraries(capsys, tmp_path: Path) -> None:
    target = tmp_path / "mine"
    code, out, _ = run(capsys, "examples", target)
    assert code == 0 and "libraries forage, patrol" in out
    assert (target / "forage" / "forager.hfa").read_bytes() == \
        (LIBRARY / "forage" / "forager.hfa").read_bytes()
    assert main(["validate", str(target)]) == 0
    before = (target / "forage" / "forager.hfa").read_bytes()
    code, _, err = run(capsys, "examples", target)
    assert code == 1 and "not empty" in err
    assert (target / "forage" / "forager.hfa").read_bytes() == before


def test_a_first_run_says_it_compiles(capsys, monkeypatch, tmp_path: Path) -> None:
    """On a machine with no compiled kernels yet, the 15-30 s compile is said, not silent."""
    from hitab_dsl.engine import fused_sources

    real = fused_sources.kernels_compiled
    monkeypatch.setattr(fused_sources, "kernels_compiled", lambda: False)
    code, _, err = run(capsys, "run", LIBRARY / "forage" / "worlds" / "exp1.toml", "--hfa",
                       "Forage", "--steps", "3")
    assert code == 0 and "compiling the batched engine's kernels for this machine" in err
    monkeypatch.setattr(fused_sources, "kernels_compiled", lambda: True)
    code, _, err = run(capsys, "run", LIBRARY / "forage" / "worlds" / "exp1.toml", "--hfa",
                       "Forage", "--steps", "3")
    assert code == 0 and "compiling" not in err
    # The guess itself: no index newer than fused.py in an empty cache folder means "no".
    monkeypatch.setattr(fused_sources, "HERE", tmp_path)
    (tmp_path / "fused.py").write_text("", encoding="utf-8")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert real() is False
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "fused.forage_agents-245.py311.nbi").write_bytes(b"")
    assert real() is True
