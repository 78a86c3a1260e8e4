"""What README.md shows is what you get: its transcripts and Python blocks are run.

- Every ```` ```console ```` block is a transcript: a line starting with ``$ `` is a command
  (``hitab`` is this checkout's CLI; a trailing ``# comment`` is ignored; ``2>/dev/null`` drops
  standard error), every other line is what the commands print, standard output and error as
  they interleave. The HTML comment just before a block, ``<!-- readme-test: ... -->``, may set
  it up: ``edit FILE "OLD" "NEW"`` changes a file of the copy first (steps joined by ``&&``).
- Every ```` ```python ```` block runs on its own in a fresh interpreter.

Each block runs in a fresh folder holding a copy of ``library/``, as from the top of a
checkout; ``library/`` must be left as it was (a README snippet must never write into it).
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
BLOCK = re.compile(r"(?:<!-- readme-test:?(?P<setup>.*?)-->\n)?```(?P<lang>console|python)\n"
                   r"(?P<body>.*?)```", re.S)
BLOCKS = [(m.group("lang"), (m.group("setup") or "").strip(), m.group("body"))
          for m in BLOCK.finditer(README)]
HITAB = [sys.executable, "-c", "import sys; from hitab_dsl.cli.entry import main; sys.exit(main())"]


def _copy(tmp_path: Path) -> Path:
    shutil.copytree(ROOT / "library", tmp_path / "library")
    return tmp_path


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _setup(folder: Path, setup: str) -> None:
    for step in filter(None, (s.strip() for s in setup.split(" && "))):
        words = shlex.split(step)
        assert words[0] == "edit" and len(words) == 4, f"unknown README test step: {step}"
        path = folder / words[1]
        text = path.read_text(encoding="utf-8")
        assert words[2] in text, f"{words[1]} does not contain {words[2]!r}"
        path.write_text(text.replace(words[2], words[3], 1), encoding="utf-8")


def _environment() -> dict[str, str]:
    # Unbuffered, so standard output and error interleave as on a terminal.
    return dict(os.environ, PYTHONUNBUFFERED="1", COLUMNS="100")


def _transcript(body: str) -> list[tuple[str, list[str]]]:
    """(command, expected output lines) pairs of a console block."""
    out: list[tuple[str, list[str]]] = []
    lines = body.rstrip("\n").split("\n")
    index = 0
    while index < len(lines):
        line = lines[index]
        assert line.startswith("$ "), f"a transcript starts with a command: {line!r}"
        command = line[2:]
        while command.endswith("\\"):
            index += 1
            command = command[:-1] + lines[index].strip()
        index += 1
        expected: list[str] = []
        while index < len(lines) and not lines[index].startswith("$ "):
            expected.append(lines[index])
            index += 1
        out.append((command, expected))
    return out


def test_the_readme_has_transcripts_and_snippets() -> None:
    kinds = [lang for lang, _, _ in BLOCKS]
    assert kinds.count("console") >= 2 and kinds.count("python") >= 2, kinds


@pytest.mark.parametrize("index", [i for i, b in enumerate(BLOCKS) if b[0] == "console"])
def test_a_transcript_prints_what_the_readme_shows(index: int, tmp_path: Path) -> None:
    _, setup, body = BLOCKS[index]
    folder = _copy(tmp_path)
    _setup(folder, setup)
    for command, expected in _transcript(body):
        command = re.sub(r"\s+#.*$", "", command)
        quiet = command.endswith("2>/dev/null")
        words = shlex.split(command.removesuffix("2>/dev/null"))
        assert words[0] == "hitab", f"README transcripts run hitab, not {words[0]}"
        result = subprocess.run(HITAB + words[1:], cwd=folder, env=_environment(),
                                stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL if quiet else subprocess.STDOUT,
                                text=True, timeout=600)
        shown = [line.rstrip() for line in result.stdout.rstrip("\n").split("\n")]
        assert shown == [line.rstrip() for line in expected], (
            f"README.md shows for `{command}`:\n" + "\n".join(expected)
            + "\n\nbut it prints:\n" + result.stdout)


@pytest.mark.parametrize("index", [i for i, b in enumerate(BLOCKS) if b[0] == "python"])
def test_a_python_block_runs_alone_and_leaves_the_library_alone(index: int,
                                                                tmp_path: Path) -> None:
    _, setup, body = BLOCKS[index]
    folder = _copy(tmp_path)
    _setup(folder, setup)
    before = _snapshot(folder / "library")
    result = subprocess.run([sys.executable, "-c", body], cwd=folder, env=_environment(),
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, f"README block {index} failed:\n{body}\n{result.stderr}"
    assert _snapshot(folder / "library") == before, "a README snippet wrote into library/"


# ---- the tour's commands, in order --------------------------------------------------------------

TOUR = README[README.index("## A tour"):README.index("## The notebooks")]
# Sizes the test runs a paper-sized experiment at: full-size runs are never part of the suite.
REDUCED = ["--runs", "2", "--steps", "200"]


def _tour_commands() -> list[list[str]]:
    """Every command of the tour's plain code blocks (fences with no language) and of its
    inline `hitab ...` spans that name a file, in the order they appear."""
    found: list[list[str]] = []
    inline = re.compile(r"`(hitab [a-z]+ [^`]*/[^`]*)`")
    fence: str | None = None  # the language of the block we are in, "" for a plain one
    pending = ""
    for line in TOUR.splitlines():
        if line.startswith("```"):
            fence = line[3:].strip() if fence is None else None
            continue
        if fence is None:
            found += [shlex.split(m)[1:] for m in inline.findall(line)]
        elif fence == "":
            line = pending + line.split("  #")[0].strip()
            pending = ""
            if line.endswith("\\"):
                pending = line[:-1] + " "
            elif line.startswith(("hitab ", "mkdir ")):
                found.append(shlex.split(line)[1:] if line.startswith("hitab ")
                             else shlex.split(line))
    return found


def test_the_tour_s_commands_run_in_order_on_a_fresh_copy(tmp_path) -> None:
    """As a new user would: each command of the tour, in order, from the top of a fresh copy
    (library/ only); each succeeds, and everything written lands in out/."""
    folder = _copy(tmp_path)
    before = _snapshot(folder / "library")
    commands = _tour_commands()
    assert any(c[:2] == ["train", "library/forage"] for c in commands)
    assert any(c[0] == "render" for c in commands) and any(c[0] == "report" for c in commands)
    assert commands[0] == ["mkdir", "-p", "out"]
    for command in commands:
        if command[0] == "experiment" and "--dry-run" not in command:
            command = [*command, *REDUCED]
        argv = command if command[0] == "mkdir" else [*HITAB, *command]
        result = subprocess.run(argv, cwd=folder, capture_output=True, text=True,
                                env=_environment(), timeout=900)
        assert result.returncode == 0, (command, result.stderr[-2000:])
        assert "Traceback" not in result.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["library", "out"]
    assert _snapshot(folder / "library") == before
