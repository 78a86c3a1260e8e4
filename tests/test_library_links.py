"""A library folder holding a symlink loop or a dangling link (BAD-INPUTS.md 52): every
command that loads the library names each link with a located E401, never a traceback."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from hitab_dsl.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"


@pytest.fixture(scope="module")
def linked(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("links") / "forage"
    shutil.copytree(LIBRARY, folder, ignore=shutil.ignore_patterns("experiments"))
    (folder / "loop.hfa").symlink_to("loop.hfa")
    (folder / "dangling.hfa").symlink_to("missing.hfa")
    return folder


@pytest.mark.parametrize("command", ["validate", "compile", "render", "train", "run"])
def test_every_command_names_the_links(linked, tmp_path, capsys, command) -> None:
    args = {
        "validate": ["validate", str(linked)],
        "compile": ["compile", str(linked), "-o", str(tmp_path / "b.json")],
        "render": ["render", str(linked), "--hfa", "Forage", "-o", str(tmp_path / "f.svg")],
        "train": ["train", str(linked), "--hfa", "Goto", "--traces",
                  str(linked / "traces" / "goto.jsonl"), "-o", str(tmp_path / "g.hfa")],
        "run": ["run", str(LIBRARY / "worlds" / "exp1.toml"), "--library", str(linked),
                "--layout", "Swarm50", "--steps", "5"],
    }[command]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "RuntimeError" not in err
    assert "loop.hfa: error[E401]: cannot read file: it is a symlink loop" in err
    assert "dangling.hfa: error[E401]: cannot read file: it is a symlink to `missing.hfa`, " \
        "which does not exist" in err
    assert not list(tmp_path.iterdir())  # nothing written
