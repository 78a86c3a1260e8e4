"""Input classes that used to crash, hang or blow up (issue 10, section 2), one test per class.

Each gets a clear error with its place and code and never a traceback: numbers with thousands
of digits anywhere in a .hfa file; FIFOs, devices, directories and symlink loops where a file
is expected; deep nesting; absurd world sizes; trees deeper than a file can hold.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.learning.examples import Example
from hitab_dsl.learning.traces import make_header, write_trace
from hitab_dsl.model import load_library
from hitab_dsl.worlds.config import LIMITS, check_world_config

ROOT = Path(__file__).resolve().parents[1]
FORAGE = ROOT / "library" / "forage"
HITAB = [sys.executable, "-c", "import sys; from hitab_dsl.cli.entry import main; sys.exit(main())"]
BIG = "9" * 5000

# ---- numbers with thousands of digits -------------------------------------------------------

#: Every place of the grammar that holds a number, with a 5,000-digit one in it.
NUMBER_PLACES = {
    "format": f"format {BIG};\nbehavior F;\n",
    "range": f"behavior Cruise(speed: float [0, {BIG}]);\n",
    "argument": f"behavior Cruise(speed: float);\nhfa H {{ start state S: Cruise({BIG}); }}\n",
    "comparison": "feature D: continuous;\nbehavior F;\n"
                  f"hfa H {{ features D; start state S: F; from S {{ D > {BIG} -> S; }} }}\n",
    "roots": f"agent A;\nbehavior F;\nlayout L {{ roots {BIG}; level 0: A runs F; }}\n",
    "count": f"agent A;\nbehavior F;\nlayout L {{ roots 1; agents {BIG}; level 0: A runs F; }}\n",
    "level": f"agent A;\nbehavior F;\nlayout L {{ roots 1; level {BIG}: A runs F; }}\n",
    "threshold": "feature D: continuous;\nbehavior F;\nhfa H { features D; start state S: F;\n"
                 f"  from S learned {{ provenance {{ examples 1; }} if D <= {BIG} {{ -> S; }} else {{ -> S; }} }} }}\n",
    "samples": "behavior F;\nhfa H { start state S: F;\n"
               f"  from S learned {{ provenance {{ examples 1; }} -> S samples {BIG}; }} }}\n",
    "probability": "behavior F;\nhfa H { start state S: F; state T: F;\n"
                   f"  from S learned {{ provenance {{ examples 1; }} -> {{S: 0.{BIG}, T: 0.5}}; }} }}\n",
}


@pytest.mark.parametrize("place", sorted(NUMBER_PLACES))
def test_a_number_of_thousands_of_digits_is_reported_not_a_traceback(place: str,
                                                                     tmp_path: Path) -> None:
    path = tmp_path / "t.hfa"
    path.write_text(NUMBER_PLACES[place], encoding="utf-8")
    library = load_library(path)  # no exception
    errors = library.errors
    assert errors, place
    assert all(BIG not in d.message for d in library.diagnostics), "the number is echoed whole"
    if place != "probability":  # a 0.999... probability is a fine number; its sum is not 1
        e110 = [d for d in errors if d.code == "E110"]
        assert e110 and e110[0].span.line >= 1 and e110[0].span.column >= 1, errors
        assert len(errors) == 1, [(d.code, d.message) for d in errors]  # no follow-on errors


# ---- files that are not regular files -------------------------------------------------------


def _not_files(tmp_path: Path, suffix: str) -> dict[str, Path]:
    fifo = tmp_path / f"fifo{suffix}"
    os.mkfifo(fifo)
    loop = tmp_path / f"loop{suffix}"
    loop.symlink_to(loop)
    folder = tmp_path / f"folder{suffix}"
    folder.mkdir()
    return {"fifo": fifo, "symlink loop": loop, "device": Path("/dev/zero"), "directory": folder}


def _hitab(args: list[str | Path], cwd: Path) -> subprocess.CompletedProcess[str]:
    # A subprocess with a timeout: a hang (a FIFO read) fails the test instead of stalling it.
    return subprocess.run(HITAB + [str(a) for a in args], cwd=cwd, capture_output=True,
                          text=True, timeout=60)


@pytest.mark.parametrize("where", ["hfa", "trace", "config"])
def test_a_fifo_device_directory_or_symlink_loop_is_refused_without_hanging(
        where: str, tmp_path: Path) -> None:
    suffix = {"hfa": ".hfa", "trace": ".jsonl", "config": ".toml"}[where]
    for what, path in _not_files(tmp_path, suffix).items():
        if where == "hfa":  # a directory is a library to validate, a tree of files to fmt
            runs = [["validate", path]] + ([["fmt", "--check", path]] if what != "directory"
                                           else [])
        elif where == "trace":
            runs = [["traces", "check", path, "--library", FORAGE],
                    ["train", FORAGE, "--hfa", "Goto", "--traces", path, "-o", tmp_path / "o.hfa"]]
        else:
            runs = [["run", path, "--library", FORAGE, "--hfa", "Forage", "--steps", "1"]]
        for args in runs:
            result = _hitab(args, tmp_path)
            assert result.returncode in (1, 2), (what, args, result.stderr)
            assert "Traceback" not in result.stderr, (what, args, result.stderr)
            words = {"fifo": "FIFO", "symlink loop": "symlink loop",
                     "device": "character device", "directory": "directory"}[what]
            assert words in result.stderr, (what, args, result.stderr)
    assert not (tmp_path / "o.hfa").exists()


def test_dev_zero_never_fills_memory() -> None:
    """Read through the capped reader: /dev/zero is refused before a byte is read."""
    from hitab_dsl.reading import UnreadableInput, read_capped

    with pytest.raises(UnreadableInput, match="character device"):
        read_capped("/dev/zero", 1024)


# ---- deep nesting ---------------------------------------------------------------------------


@pytest.mark.parametrize("depth", [100, 20_000])
def test_deep_nesting_is_an_error_not_a_recursion_error(depth: int, tmp_path: Path) -> None:
    # .hfa: brackets, parentheses and `not` (E107)
    for text in ("behavior F;\nfeature B: boolean;\nhfa H { features B; start state S: F; "
                 "from S { " + "(" * depth + "B" + ")" * depth + " -> S; } }\n",
                 "behavior F;\nfeature B: boolean;\nhfa H { features B; start state S: F; "
                 "from S { " + "not " * depth + "B -> S; } }\n",
                 "{" * depth + "}" * depth):
        path = tmp_path / "t.hfa"
        path.write_text(text, encoding="utf-8")
        assert [d.code for d in load_library(path).errors] == ["E107"]
    # TOML config: nested arrays (C100 with its place)
    config, found = check_world_config("agents = " + "[" * depth + "]" * depth)
    assert config is None and [d.code for d in found] == ["C100"]
    assert "nested deeper" in found[0].message and found[0].span.line == 1
    # JSON trace line
    library = load_library(FORAGE)
    trace = tmp_path / "t.jsonl"
    trace.write_text(json.dumps(make_header(library, "Goto").to_json()) + "\n"
                     + '{"a": ' + "[" * depth + "]" * depth + "}\n", encoding="utf-8")
    result = _hitab(["traces", "check", trace, "--library", FORAGE], tmp_path)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert ("T120" if depth > 1000 else "T130") in result.stderr  # too deep / not an example


# ---- absurd world sizes ---------------------------------------------------------------------


@pytest.mark.parametrize("text, key, limit", [
    ("agents = 1000000000", "agents", f"{LIMITS['agents']:,}"),
    ("agents = 99999999999999999999999999", "agents", f"{LIMITS['agents']:,}"),
    ("[[boxes]]\nsize = 5\ncount = 1000000000", "count", f"{LIMITS['count']:,}"),
    ("[experiment]\nsteps = 99999999999999999999", "steps", f"{LIMITS['steps']:,}"),
    ("seed = 99999999999999999999999", "seed", "9,223,372,036,854,775,807"),
    ('world = "patrol"\nrobots = 1000000000', "robots", f"{LIMITS['robots']:,}"),
    ('world = "patrol"\n[boss]\nenter = [0, 99999999999999999999]', "enter", "1,000,000,000"),
    (f"agents = {BIG}", None, None),
])
def test_an_absurd_world_size_is_refused_up_front(text: str, key: str | None,
                                                  limit: str | None) -> None:
    config, found = check_world_config(text)
    assert config is None and found, text
    assert all(d.span.line >= 1 for d in found)
    message = " ".join(d.message for d in found)
    if key is not None:
        assert key in message and limit in message, message
    assert BIG not in message


# ---- trees deeper than a file holds, files larger than it may be ----------------------------


LIB = """\
behavior F;
behavior G;
feature X: continuous;
hfa H {
    features X;
    start state A: F;
    state B: G;
}
"""


def _noisy(n: int) -> list[Example]:
    rng = np.random.default_rng(0)
    return [Example(i, i, 0, "H", {}, "A", "B" if rng.random() < 0.5 else "A",
                    {"X": float(rng.random())}) for i in range(n)]


def test_a_tree_stops_at_the_depth_a_file_holds_and_says_so(tmp_path: Path,
                                                             monkeypatch) -> None:
    from hitab_dsl.learning import fit

    (tmp_path / "lib.hfa").write_text(LIB)
    library = load_library(tmp_path / "lib.hfa")
    monkeypatch.setattr(fit, "MAX_TREE_DEPTH", 4)  # the mechanism, at a size a test can afford
    trees = fit.StateTrees().fit(_noisy(400), library.hfa("H"))
    assert trees.trees_["A"].get_depth() == 4
    assert [d.code for d in trees.diagnostics_ if d.code == "WL138"] == ["WL138"]
    given = fit.StateTrees(max_depth=3).fit(_noisy(400), library.hfa("H"))
    assert given.trees_["A"].get_depth() == 3 and "WL138" not in [d.code for d in
                                                                 given.diagnostics_]
    monkeypatch.undo()
    # The real limit: a tree that deep, inside a controller's HFA, still parses (E107 not hit).
    from hitab_dsl.language.parser import MAX_NESTING

    assert fit.MAX_TREE_DEPTH + 4 == MAX_NESTING


def test_a_trained_file_too_large_to_load_is_refused_before_writing(tmp_path: Path,
                                                                     monkeypatch) -> None:
    from hitab_dsl.diagnostics import HitabError
    from hitab_dsl.learning import export
    from hitab_dsl.learning.fit import StateTrees

    (tmp_path / "lib.hfa").write_text(LIB)
    library = load_library(tmp_path / "lib.hfa")
    trees = StateTrees().fit(_noisy(400), library.hfa("H"))
    monkeypatch.setattr(export, "MAX_FILE_BYTES", 2000)
    with pytest.raises(HitabError) as refused:
        export.save_trained_hfa(library, "H", trees, tmp_path / "out.hfa")
    (diagnostic,) = refused.value.diagnostics
    assert diagnostic.code == "L119" and "--min-samples-leaf" in (diagnostic.hint or "")
    assert not (tmp_path / "out.hfa").exists()


def test_a_large_trace_trains_and_its_file_loads(tmp_path: Path, capsys) -> None:
    """A few thousand contradictory examples (the shape of a long, noisy demonstration):
    training and export work, the tree stays within the nesting limit, the file loads."""
    (tmp_path / "lib.hfa").write_text(LIB)
    library = load_library(tmp_path / "lib.hfa")
    trace = tmp_path / "t.jsonl"
    write_trace(trace, make_header(library, "H"), _noisy(6000))
    out = tmp_path / "trained.hfa"
    assert main(["train", str(tmp_path / "lib.hfa"), "--hfa", "H", "--traces", str(trace),
                 "-o", str(out)]) == 0, capsys.readouterr().err
    assert load_library(out).ok
