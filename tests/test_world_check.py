"""BAD-INPUTS 23: a library is checked against the world it names."""

from __future__ import annotations

from pathlib import Path

import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.model import load_library
from hitab_dsl.worlds.registry import WORLDS, check_library

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_forage_library_matches_its_world() -> None:
    library = load_library(ROOT / "library" / "forage")
    assert library.world == "forage" and check_library(library) == []


@pytest.mark.parametrize("text, message, line", [
    ("world forage;\nbehavior Jump;\n", "does not implement behavior `Jump`", 2),
    ("world forage;\nbehavior Forwrd;\n", "did you mean `Forward`?", 2),
    ("world forage;\nbehavior Forward(speed: float);\n", "with parameters (none), not (float)", 2),
    ("world forage;\nfeature DistanceTo: continuous;\n", "DistanceTo(target): continuous", 2),
    ("world forage;\nfeature ICanSeeABox: continuous;\n", "not ICanSeeABox(): continuous", 2),
    ("world forage;\ntarget Home;\n", "has no target `Home`", 2),
    ("world forage;\nagent A;\ncontroller C over A {\n    feature Panic: boolean;\n}\n",
     "does not implement controller feature `Panic`", 4),
])
def test_mismatches_are_errors_naming_them(tmp_path: Path, text: str, message: str,
                                           line: int) -> None:
    path = tmp_path / "lib.hfa"
    path.write_text(text)
    library = load_library(path)
    assert library.ok
    found = check_library(library)
    assert [d.code for d in found] == ["E241"]
    shown = found[0].message + " " + (found[0].hint or "")
    assert message in shown and found[0].span.line == line


def test_validate_reports_world_mismatches(tmp_path: Path, capsys) -> None:
    path = tmp_path / "lib.hfa"
    path.write_text("world forage;\nbehavior Jump;\n")
    assert main(["validate", str(path)]) == 1
    assert "error[E241]" in capsys.readouterr().err
    assert main(["validate", str(ROOT / "library")]) == 0


def test_unimplemented_worlds_are_not_checked(tmp_path: Path) -> None:
    path = tmp_path / "lib.hfa"
    path.write_text("world mars;\nbehavior Jump;\n")
    assert "mars" not in WORLDS and check_library(load_library(path)) == []
