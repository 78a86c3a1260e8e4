"""`hitab train`: exit codes, nothing written on errors, byte-identical regeneration."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.learning.examples import Example
from hitab_dsl.learning.traces import make_header, write_trace
from hitab_dsl.model import load_library

LIB = """\
world forage;

target Deposit;

behavior Forward;
behavior RotateLeft;
behavior RotateRight;

feature DistanceTo(X: target): continuous [0, 320];
feature DirectionTo(X: target): angle;
feature RandomDraw: continuous [0, 1];

// Seek towards X.
hfa Seek(X: target) {
    features bearing = DirectionTo(X), distance = DistanceTo(X), RandomDraw;

    start state Ahead: Forward;  // the start
    state Left: RotateLeft;
    state Right: RotateRight;
    state Unused: Forward;
}

hfa Other {
    start state Go: Forward;
}
"""


@pytest.fixture
def lib_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "lib"
    folder.mkdir()
    (folder / "lib.hfa").write_text(LIB, encoding="utf-8")
    return folder


def examples(n: int, seed: int = 0, start: int = 0) -> list[Example]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        b, d, r = rng.uniform(-3, 3), rng.uniform(0, 50), rng.random()
        target = "Left" if b > 0.3 else "Right" if b < -0.3 else "Ahead"
        out.append(Example(start + i, start + i, 0, "Seek", {"X": "Deposit"},
                           ("Ahead", "Left", "Right")[i % 3], target,
                           {"bearing": b, "distance": d, "RandomDraw": r}))
    return out


def trace(lib_dir: Path, path: Path, n: int = 120, seed: int = 0) -> Path:
    library = load_library(lib_dir)
    write_trace(path, make_header(library, "Seek", seed=seed), examples(n, seed))
    return path


def run(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_train_writes_a_valid_trained_hfa(lib_dir: Path, tmp_path: Path, capsys) -> None:
    t = trace(lib_dir, tmp_path / "a.jsonl")
    out = lib_dir / "seek_trained.hfa"
    code, stdout, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(t),
                               "-o", str(out))
    assert code == 0, stderr
    assert "hfa Seek: 120 examples from 1 trace -> SeekTrained" in stdout
    assert "Ahead" in stdout and "nodes" in stdout and "depth" in stdout
    assert "Unused" in stdout and "[trimmed]" in stdout
    assert f"wrote {out}" in stderr
    library = load_library(lib_dir)
    assert library.errors == []
    trained = library.hfa("SeekTrained")
    assert set(trained.learned) == {"Ahead", "Left", "Right"} and "Unused" not in trained.states
    import hashlib
    digest = "sha256:" + hashlib.sha256(t.read_bytes()).hexdigest()
    assert trained.learned["Ahead"].provenance["traces"] == [digest]
    svg = tmp_path / "s.svg"
    assert run(capsys, "render", str(lib_dir), "--hfa", "SeekTrained", "-o", str(svg))[0] == 0


def test_regeneration_is_byte_identical(lib_dir: Path, tmp_path: Path, capsys) -> None:
    a = trace(lib_dir, tmp_path / "a.jsonl", seed=1)
    b = trace(lib_dir, tmp_path / "b.jsonl", n=60, seed=2)
    outputs = []
    (tmp_path / "out").mkdir()
    for name in ("one.hfa", "two.hfa", "one.hfa"):
        code, stdout, _ = run(capsys, "train", str(lib_dir / "lib.hfa"), "--hfa", "Seek",
                              "--traces", str(a), str(b), "--random-state", "3",
                              "-o", str(tmp_path / "out" / name))
        assert code == 0
        outputs.append(((tmp_path / "out" / name).read_bytes(), stdout))
    assert outputs[0] == outputs[1] == outputs[2]
    # Provenance names both traces and counts every example of each learned state.
    text = outputs[0][0].decode()
    for digest in (a, b):
        assert hashlib.sha256(digest.read_bytes()).hexdigest() in text
    counted = sum(int(n) for n in re.findall(r"examples (\d+);", text))
    assert counted == len(a.read_text().splitlines()) + len(b.read_text().splitlines()) - 2
    # Another process, same bytes (no hash seeds, no set order, no time).
    script = ("import sys; from hitab_dsl.cli.main import main; sys.exit(main(sys.argv[1:]))")
    subprocess.run([sys.executable, "-c", script, "train", str(lib_dir / "lib.hfa"), "--hfa",
                    "Seek", "--traces", str(a), "--traces", str(b), "--random-state", "3",
                    "-o", str(tmp_path / "out" / "three.hfa")], check=True,
                   capture_output=True, env={"PYTHONHASHSEED": "123", "PATH": ""})
    assert (tmp_path / "out" / "three.hfa").read_bytes() == outputs[0][0]


def test_options_reach_the_trees(lib_dir: Path, tmp_path: Path, capsys) -> None:
    t = trace(lib_dir, tmp_path / "a.jsonl", n=300)
    out = tmp_path / "o.hfa"
    code, _, _ = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(t), "-o",
                     str(out), "--max-depth", "2", "--min-samples-leaf", "4", "--random-state",
                     "9", "--name", "Servo", "--criterion", "entropy")
    assert code == 0
    text = out.read_text(encoding="utf-8")
    assert "hfa Servo(X: target)" in text and "max_depth 2;" in text
    assert "min_samples_leaf 4;" in text and "random_state 9;" in text
    assert 'criterion "entropy";' in text
    library = load_library(out)
    assert library.errors == []
    assert set(library.hfa("Servo").states) == {"Ahead", "Left", "Right"}
    code, _, _ = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(t), "-o",
                     str(tmp_path / "full.hfa"), "--no-trim")
    assert code == 0 and "state Unused" in (tmp_path / "full.hfa").read_text(encoding="utf-8")


def test_replace_rewrites_the_original(lib_dir: Path, tmp_path: Path, capsys) -> None:
    t = trace(lib_dir, tmp_path / "a.jsonl")
    code, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(t),
                          "--replace")
    assert code == 0, stderr
    text = (lib_dir / "lib.hfa").read_text(encoding="utf-8")
    assert "// Seek towards X." in text and "start state Ahead: Forward;  // the start" in text
    assert "from Ahead learned {" in text and "hfa Other {" in text
    assert text.startswith(LIB.split("// Seek")[0])
    assert load_library(lib_dir).errors == []


def _bad_trace(lib_dir: Path, path: Path, change) -> Path:
    good = trace(lib_dir, path, n=30)
    lines = good.read_text(encoding="utf-8").splitlines(keepends=True)
    path.write_text(change(lines), encoding="utf-8")
    return path


def _line5(ls: list[str], edit) -> str:
    return "".join(ls[:5]) + edit(ls[5]) + "".join(ls[6:])


def _unknown_state(line: str) -> str:
    return re.sub(r'"from": "\w+"', '"from": "Ahed"', line)


@pytest.mark.parametrize("change,code", [
    (lambda ls: _line5(ls, lambda l: l.replace('"bearing": ', '"bearing": NaN, "x": ')), "T121"),
    (lambda ls: _line5(ls, _unknown_state), "T132"),
    (lambda ls: "".join(ls)[:-20], "T124"),  # a last line cut short
])
def test_trace_errors_exit_1_and_write_nothing(lib_dir: Path, tmp_path: Path, capsys, change,
                                               code) -> None:
    bad = _bad_trace(lib_dir, tmp_path / "bad.jsonl", change)
    out = tmp_path / "o.hfa"
    status, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(bad),
                            "-o", str(out))
    assert status == 1 and not out.exists()
    assert f"error[{code}]" in stderr and "nothing written" in stderr
    assert "Traceback" not in stderr


def test_an_existing_output_survives_an_error(lib_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "o.hfa"
    out.write_text("// keep me\n", encoding="utf-8")
    bad = _bad_trace(lib_dir, tmp_path / "bad.jsonl", lambda ls: "".join(ls)[:-20])
    assert run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(bad), "-o",
               str(out))[0] == 1
    assert out.read_text(encoding="utf-8") == "// keep me\n"


def test_drop_truncated_and_allow_stale(lib_dir: Path, tmp_path: Path, capsys) -> None:
    cut = _bad_trace(lib_dir, tmp_path / "cut.jsonl", lambda ls: "".join(ls)[:-20])
    status, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(cut),
                            "-o", str(tmp_path / "o.hfa"), "--drop-truncated")
    assert status == 0 and "warning[WT124]" in stderr
    t = trace(lib_dir, tmp_path / "a.jsonl")
    # A primitive Seek does not name leaves its traces valid; one it runs, changed, does not.
    (lib_dir / "lib.hfa").write_text(LIB + "\nbehavior Extra;\n", encoding="utf-8")
    status, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(t),
                            "-o", str(tmp_path / "q.hfa"))
    assert status == 0 and "T110" not in stderr
    (lib_dir / "lib.hfa").write_text(LIB.replace("behavior RotateLeft;",
                                                 "behavior RotateLeft once;"), encoding="utf-8")
    status, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(t),
                            "-o", str(tmp_path / "p.hfa"))
    assert status == 1 and "error[T110]" in stderr and not (tmp_path / "p.hfa").exists()
    status, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(t),
                            "-o", str(tmp_path / "p.hfa"), "--allow-stale")
    assert status == 0 and "warning[WT110]" in stderr


def test_training_errors_exit_1(lib_dir: Path, tmp_path: Path, capsys) -> None:
    library = load_library(lib_dir)
    empty = tmp_path / "empty.jsonl"
    write_trace(empty, make_header(library, "Seek"), [])
    status, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces",
                            str(empty), "-o", str(tmp_path / "o.hfa"))
    assert status == 1 and "error[L105]" in stderr and not (tmp_path / "o.hfa").exists()


def test_library_errors_exit_1(lib_dir: Path, tmp_path: Path, capsys) -> None:
    t = trace(lib_dir, tmp_path / "a.jsonl")
    (lib_dir / "lib.hfa").write_text(LIB.replace("state Left: RotateLeft", "state Left: Rotate"),
                                     encoding="utf-8")
    status, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(t),
                            "-o", str(tmp_path / "o.hfa"))
    assert status == 1 and "E202" in stderr


@pytest.mark.parametrize("extra", [
    ["--hfa", "Nope", "--traces", "{t}", "-o", "{o}"],  # unknown HFA
    ["--hfa", "Seek", "-o", "{o}"],  # no traces
    ["--hfa", "Seek", "--traces", "{t}"],  # no output
    ["--hfa", "Seek", "--traces", "{t}", "--replace", "-o", "{o}"],
    ["--hfa", "Seek", "--traces", "{t}", "{t}", "-o", "{o}"],  # the same trace twice
    ["--hfa", "Seek", "--traces", "{t}", "-o", "{o}", "--max-depth", "0"],
    ["--hfa", "Seek", "--traces", "{t}", "-o", "{o}", "--random-state", "-1"],
])
def test_usage_errors_exit_2(lib_dir: Path, tmp_path: Path, capsys, extra) -> None:
    t = trace(lib_dir, tmp_path / "a.jsonl")
    args = [a.format(t=t, o=tmp_path / "o.hfa") for a in extra]
    status, _, stderr = run(capsys, "train", str(lib_dir), *args)
    assert status == 2 and not (tmp_path / "o.hfa").exists()
    assert "Traceback" not in stderr


def test_name_taken_exits_1(lib_dir: Path, tmp_path: Path, capsys) -> None:
    t = trace(lib_dir, tmp_path / "a.jsonl")
    status, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(t),
                            "-o", str(tmp_path / "o.hfa"), "--name", "Other")
    assert status == 1 and "error[L111]" in stderr and not (tmp_path / "o.hfa").exists()


def test_trace_of_another_hfa(lib_dir: Path, tmp_path: Path, capsys) -> None:
    library = load_library(lib_dir)
    other = tmp_path / "other.jsonl"
    write_trace(other, make_header(library, "Other"), [])
    status, _, stderr = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces",
                            str(other), "-o", str(tmp_path / "o.hfa"))
    assert status == 1 and "error[T111]" in stderr
    json.dumps(stderr)  # plain text


def test_train_never_overwrites_a_library_file(lib_dir: Path, tmp_path: Path, capsys) -> None:
    """Nothing already saved is lost: -o naming a file of the library is refused (L112)."""
    a = trace(lib_dir, tmp_path / "a.jsonl", seed=1)
    original = (lib_dir / "lib.hfa").read_bytes()
    code, _, err = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(a),
                       "-o", str(lib_dir / "lib.hfa"))
    assert code == 1 and "L112" in err
    assert (lib_dir / "lib.hfa").read_bytes() == original
    # Regenerating an earlier training output of the same HFA is allowed.
    out = lib_dir / "seek_trained.hfa"
    assert run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(a), "-o",
               str(out))[0] == 0
    assert run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(a), "-o",
               str(out))[0] == 0


def test_train_output_must_be_hfa_and_writable(lib_dir: Path, tmp_path: Path, capsys) -> None:
    a = trace(lib_dir, tmp_path / "a.jsonl", seed=1)
    assert run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(a), "-o",
               str(tmp_path / "x.txt"))[0] == 2
    code, _, err = run(capsys, "train", str(lib_dir), "--hfa", "Seek", "--traces", str(a), "-o",
                       str(tmp_path / "no" / "such" / "dir" / "x.hfa"))
    assert code == 1 and "Traceback" not in err and "cannot" in err
