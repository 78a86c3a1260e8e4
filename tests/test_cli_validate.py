"""`hitab validate`: exit codes, gcc-style text, JSON, --strict, and never a traceback.

Exit codes: 0 clean (or warnings only), 1 errors (or warnings with --strict), 2 usage errors.
"""

from __future__ import annotations

import json
import pickle
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hitab_dsl.cli.main import main

CLEAN = """\
target Box;
behavior Forward;
behavior Stop raises done;
feature DistanceTo(X: target): continuous [0, 300];
hfa Goto(X: target) {
  features DistanceTo(X);
  start state Go: Forward;
  state Arrived: Stop;
  from Go { DistanceTo(X) < 1 -> Arrived; }
  from Arrived { raised(done) -> Go; }
}
"""

# Line 3, column 18: `Froward` is not a behavior (E202); line 5, column 5: no start state (E203).
ERRORS = """\
behavior Forward;
hfa H {
  start state A: Froward;
}
hfa G {
  state B: Forward;
}
"""

# Line 4, column 12: a feature on the features line that no rule uses (W212) - a warning only.
WARNINGS = """\
behavior F;
feature Near: boolean;
hfa H {
  features Near;
  start state A: F;
}
"""


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["validate", *argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def write(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return path


def test_clean_file_exits_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, str(write(tmp_path, "clean.hfa", CLEAN)))
    assert code == 0
    assert "error[" not in err and "warning[" not in err
    assert "1 file checked: 0 errors, 0 warnings" in err


def test_errors_exit_1_gcc_style(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, "bad.hfa", ERRORS)
    code, out, err = run(capsys, str(path))
    assert code == 1
    lines = err.splitlines()
    shown = re.escape(str(path.resolve()))
    first = next(i for i, line in enumerate(lines) if re.match(shown + r":\d+:\d+: ", line))
    assert re.fullmatch(shown + r":3:18: error\[E202\]: unknown behavior or HFA `Froward`",
                        lines[first])
    # The source line, then a caret line with the caret under column 18 of the source.
    assert lines[first + 1].endswith("| " + "  start state A: Froward;")
    source_start = lines[first + 1].index("| ") + 2
    caret = lines[first + 2]
    assert caret[source_start + 17] == "^"
    assert set(caret[source_start + 17:]) <= {"^", "~"}
    assert "hint: did you mean `Forward`?" in err
    assert re.search(shown + r":5:5: error\[E203\]: ", err)
    assert "2 errors" in err


def test_json_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, "bad.hfa", ERRORS)
    code, out, err = run(capsys, "--format", "json", str(path))
    assert code == 1
    report = json.loads(out)
    found = [(d["code"], d["line"], d["column"]) for d in report["diagnostics"]]
    assert ("E202", 3, 18) in found
    for diagnostic in report["diagnostics"]:
        assert {"code", "line", "column", "message", "severity", "path"} <= set(diagnostic)
    assert report["errors"] == 2


def test_json_output_of_clean_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "--format", "json", str(write(tmp_path, "clean.hfa", CLEAN)))
    assert code == 0
    assert json.loads(out)["diagnostics"] == []


def test_warnings_alone_exit_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, "warn.hfa", WARNINGS)
    code, out, err = run(capsys, str(path))
    assert code == 0
    assert re.search(re.escape(str(path.resolve())) + r":4:12: warning\[W212\]: ", err)


def test_strict_makes_warnings_exit_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write(tmp_path, "warn.hfa", WARNINGS)
    code, out, err = run(capsys, "--strict", str(path))
    assert code == 1
    code, out, err = run(capsys, "--strict", "--format", "json", str(path))
    assert code == 1
    assert [d["code"] for d in json.loads(out)["diagnostics"]] == ["W212"]


def test_strict_on_clean_file_exits_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run(capsys, "--strict", str(write(tmp_path, "clean.hfa", CLEAN)))[0] == 0


@pytest.mark.parametrize("argv", [
    pytest.param([], id="no-arguments"),
    pytest.param(["--bogus", "x.hfa"], id="unknown-option"),
    pytest.param(["--format", "xml", "x.hfa"], id="bad-format-choice"),
    pytest.param(["does/not/exist.hfa"], id="nonexistent-path"),
])
def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert "Error" in err or "Usage" in err


def test_no_subcommand_is_usage(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert main(["frobnicate"]) == 2
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err


@pytest.mark.parametrize("content, code", [
    pytest.param(pickle.dumps({"x": 1}), "E402", id="pickle"),
    pytest.param(b"behavior F\xff;\n", "E101", id="invalid-utf8"),
    pytest.param(b"behavior\x00F;\n", "E102", id="nul"),
    pytest.param(b"", "E109", id="empty"),
    pytest.param(b"hfa H {" + b"(" * 5000 + b"\n", "E107", id="deep-nesting"),
])
def test_hostile_files_exit_1_without_traceback(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str],
                                                 content: bytes, code: str) -> None:
    for output in ("text", "json"):
        status, out, err = run(capsys, "--format", output, str(write(tmp_path, "x.hfa", content)))
        assert status == 1
        assert f"[{code}]" in err if output == "text" else \
            json.loads(out)["diagnostics"][0]["code"] == code


def test_a_symlink_loop_inside_a_library_folder_is_e401_not_a_traceback(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Found by the language server's tests: naming the folder (not the loop) crashed.
    write(tmp_path, "a.hfa", b"behavior F;\n")
    (tmp_path / "loop.hfa").symlink_to(tmp_path / "loop.hfa")
    status, out, err = run(capsys, str(tmp_path))
    assert status == 1 and "Traceback" not in out + err
    assert "loop.hfa: error[E401]: cannot read file: it is a symlink loop" in err


def test_library_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "lib").mkdir()
    write(tmp_path / "lib", "a.hfa", "behavior Go;\n")
    write(tmp_path / "lib", "b.hfa", "behavior Go;\n")
    code, out, err = run(capsys, str(tmp_path / "lib"))
    assert code == 1
    assert "error[E407]" in err and "note: " in err


def test_installed_script(tmp_path: Path) -> None:
    """The `hitab` console script, as a user runs it."""
    script = Path(sys.executable).parent / "hitab"
    command = str(script) if script.exists() else shutil.which("hitab")
    assert command, "the hitab script is not installed"
    bad = write(tmp_path, "bad.hfa", ERRORS)
    done = subprocess.run([command, "validate", str(bad)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 1
    assert re.search(r"bad\.hfa:3:18: error\[E202\]: ", done.stderr)
    assert "^" in done.stderr
    assert "Traceback" not in done.stdout + done.stderr
    usage = subprocess.run([command, "validate"], capture_output=True, text=True, timeout=120)
    assert usage.returncode == 2
    assert "Traceback" not in usage.stdout + usage.stderr


def test_writes_keep_permissions_and_report_bad_paths(tmp_path, capsys) -> None:
    """fmt keeps a file's mode; an unwritable -o is a message and exit 1, not a traceback."""
    import os

    from hitab_dsl.cli.main import main as hitab

    source = tmp_path / "a.hfa"
    source.write_text("behavior   Forward ;\n")
    os.chmod(source, 0o644)
    assert hitab(["fmt", str(source)]) == 0
    assert source.read_text() == "behavior Forward;\n"
    assert (source.stat().st_mode & 0o777) == 0o644
    capsys.readouterr()
    assert hitab(["compile", str(source), "-o", str(tmp_path / "missing" / "b.json")]) == 1
    err = capsys.readouterr().err
    assert "cannot write" in err and "missing/b.json" in err and "does not exist" in err
    assert "Traceback" not in err
