"""No command destroys a user's files: one test per rule (issue 10, section 1).

The rules (hitab_dsl/atomic.py, hitab_dsl/outputs.py, hitab_dsl/model/loader.py):
output options refuse protected files unless they are the command's own kind of output, and
never replace a directory, a device or a FIFO; symlinks are written through; read-only files
are refused, owner and mode kept; a session's save and write_trace never replace a file the
session did not write; a kill at any moment leaves the library valid and (when Python sees the
signal) no temporary file; imports stay inside the library; write errors name the file; Ctrl-C
is one line; ``fmt --diff`` changes nothing.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.atomic import WriteError, atomic_write
from hitab_dsl.cli.main import main
from hitab_dsl.learning.examples import Example
from hitab_dsl.learning.traces import make_header, write_trace
from hitab_dsl.model import load_library

ROOT = Path(__file__).resolve().parents[1]
HITAB = [sys.executable, "-c", "import sys; from hitab_dsl.cli.entry import main; sys.exit(main())"]

LIB = """\
target Deposit;
behavior Forward;
behavior RotateLeft;
feature DirectionTo(X: target): angle;

// Seek towards X.
hfa Seek(X: target) {
    features bearing = DirectionTo(X);
    start state Ahead: Forward;
    state Left: RotateLeft;
}

hfa Spin {
    start state Turning: RotateLeft;
}
"""


def examples(n: int = 60) -> list[Example]:
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        bearing = float(rng.uniform(-3, 3))
        out.append(Example(i, i, 0, "Seek", {"X": "Deposit"}, ("Ahead", "Left")[i % 2],
                           "Left" if bearing > 0.3 else "Ahead", {"bearing": bearing}))
    return out


@pytest.fixture
def lib(tmp_path: Path) -> Path:
    """A library folder with one .hfa file, a world config and a trace under traces/."""
    folder = tmp_path / "lib"
    (folder / "traces").mkdir(parents=True)
    (folder / "worlds").mkdir()
    (folder / "lib.hfa").write_text(LIB, encoding="utf-8")
    (folder / "worlds" / "tiny.toml").write_text('name = "tiny"\nagents = 2\n')
    write_trace(folder / "traces" / "seek.jsonl", make_header(load_library(folder), "Seek"),
                examples())
    return folder


def hitab(capsys, *args: str | Path) -> tuple[int, str]:
    code = main([str(a) for a in args])
    return code, capsys.readouterr().err


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


# ---- rule 1: output options refuse protected files ----------------------------------------


def _commands(lib: Path, out: Path) -> dict[str, list[str | Path]]:
    trace = lib / "traces" / "seek.jsonl"
    return {
        "compile": ["compile", lib, "-o", out],
        "render": ["render", lib, "--hfa", "Seek", "-o", out],
        "train": ["train", lib, "--hfa", "Seek", "--traces", trace, "-o", out],
        "run": ["run", lib / "worlds" / "tiny.toml", "--library", lib, "--hfa", "Spin",
                "--steps", "1", "--render", out],
    }


@pytest.mark.parametrize("command", ["compile", "render", "train", "run"])
def test_output_options_refuse_protected_files(lib: Path, tmp_path: Path, capsys,
                                               command: str) -> None:
    # Each protected kind, renamed so that the command's own suffix check lets it through to
    # the rule: a .hfa file, a trace, and an unrelated file of the library folder.
    suffix = {"compile": ".json", "render": ".svg", "train": ".hfa", "run": ".png"}[command]
    victims = {"hfa": lib / "lib.hfa",
               "trace": lib / "traces" / f"seek{suffix}",
               "library file": lib / "worlds" / f"notes{suffix}"}
    shutil.copy(lib / "traces" / "seek.jsonl", victims["trace"])
    victims["library file"].write_text("my notes\n")
    if command == "train":  # -o must end in .hfa: the .hfa cases are those that reach the rule
        victims = {"hfa": lib / "lib.hfa", "hand-written hfa elsewhere": tmp_path / "mine.hfa"}
        victims["hand-written hfa elsewhere"].write_text(LIB)
    else:
        del victims["hfa"]  # their own suffix check already refuses .hfa outputs
    for what, victim in victims.items():
        before = snapshot(lib), snapshot(tmp_path)
        code, err = hitab(capsys, *_commands(lib, victim)[command])
        assert code == 1, (what, err)
        assert str(victim) in err and ("left as it is" in err or "would overwrite" in err), err
        assert (snapshot(lib), snapshot(tmp_path)) == before, f"{command} wrote over {what}"
    # The command's own kind of output, an earlier one, is replaced as usual.
    own = tmp_path / f"earlier{suffix}"
    assert hitab(capsys, *_commands(lib, own)[command])[0] == 0
    first = own.read_bytes()
    own.write_bytes(first)  # still an earlier output of this command
    assert hitab(capsys, *_commands(lib, own)[command])[0] == 0
    # ... also inside the library folder, for the kinds that are recognized by content.
    if command == "compile":
        inside = lib / "bundle.json"
        assert hitab(capsys, "compile", lib, "-o", inside)[0] == 0
        assert hitab(capsys, "compile", lib, "-o", inside)[0] == 0


def test_outputs_never_replace_directories_devices_or_fifos(lib: Path, tmp_path: Path,
                                                              capsys) -> None:
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    folder = tmp_path / "folder.json"
    folder.mkdir()
    for target, what in ((fifo, "FIFO"), (Path("/dev/null"), "character device")):
        code, err = hitab(capsys, "compile", lib, "-o", target)
        assert code == 1 and what in err and "only regular files are replaced" in err, err
    assert fifo.exists() and not fifo.is_file()
    code, err = hitab(capsys, "compile", lib, "-o", folder)  # click says so: usage
    assert code == 2 and "directory" in err
    with pytest.raises(WriteError, match="a directory"):
        atomic_write(folder, "x")
    assert folder.is_dir()


def test_symlinks_are_written_through_never_replaced(lib: Path, tmp_path: Path, capsys) -> None:
    real = tmp_path / "real.json"
    real.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    # A plain file the link points to: the target is written, the link stays a link.
    assert hitab(capsys, "compile", lib, "-o", link)[0] == 0
    assert link.is_symlink() and json.loads(real.read_text())["format"] == "hitab-bundle"
    # A link to a protected file: refused, said with both names.
    to_hfa = tmp_path / "sneaky.json"
    to_hfa.symlink_to(lib / "lib.hfa")
    code, err = hitab(capsys, "compile", lib, "-o", to_hfa)
    assert code == 1 and "sneaky.json (-> " in err and "a .hfa file" in err
    assert (lib / "lib.hfa").read_text() == LIB
    # A symlink loop: refused, not a traceback.
    loop = tmp_path / "loop.json"
    loop.symlink_to(loop)
    code, err = hitab(capsys, "compile", lib, "-o", loop)
    assert code == 1 and "symlink loop" in err and loop.is_symlink()


def test_read_only_files_are_refused_and_owner_and_mode_kept(lib: Path, capsys) -> None:
    source = lib / "lib.hfa"
    trace = lib / "traces" / "seek.jsonl"
    os.chmod(source, 0o444)
    for args in (["train", lib, "--hfa", "Seek", "--traces", trace, "--replace"],
                 ["fmt", source]):
        code, err = hitab(capsys, *args)
        assert code == 1 and "read-only" in err and str(source) in err, err
        assert source.read_text() == LIB
    # Writable again, with another owner and a narrow mode: both survive the rewrite.
    os.chmod(source, 0o640)
    if os.geteuid() == 0:
        os.chown(source, 1234, 4321)
    assert hitab(capsys, "train", lib, "--hfa", "Seek", "--traces", trace, "--replace")[0] == 0
    info = source.stat()
    assert "learned" in source.read_text() and (info.st_mode & 0o777) == 0o640
    if os.geteuid() == 0:
        assert (info.st_uid, info.st_gid) == (1234, 4321)


def test_a_session_never_replaces_a_file_it_did_not_write(lib: Path, tmp_path: Path) -> None:
    from hitab_dsl.runtime.session import TrainingSession
    from hitab_dsl.worlds.tiny import TinyConfig, TinyWorld

    def session() -> TrainingSession:
        made = TrainingSession(load_library(lib), "Seek", TinyWorld(TinyConfig(seed=3)),
                               arguments={"X": "Deposit"})
        made.step("Left")
        made.step("Ahead")
        return made

    shipped = tmp_path / "shipped.hfa"  # a trained file someone else saved
    session().save(shipped)
    hand_written = tmp_path / "mine.hfa"
    hand_written.write_text(LIB)
    current = session()
    for method, path in (("save", shipped), ("write_trace", lib / "traces" / "seek.jsonl")):
        before = path.read_bytes()
        with pytest.raises(WriteError) as refused:
            getattr(current, method)(path)
        assert str(path) in str(refused.value) and "overwrite=True" in str(refused.value)
        assert path.read_bytes() == before
    mine = tmp_path / "out.hfa"
    saved = current.save(mine)
    current.step("Left")
    assert current.save(mine).path == saved.path  # its own file: saved again
    assert current.save(shipped, overwrite=True).path.samefile(shipped)  # told to
    with pytest.raises(WriteError, match="not an earlier trained HFA"):  # never hand-written
        current.save(hand_written, overwrite=True)
    assert hand_written.read_text() == LIB
    assert repr(saved).startswith("<TrainedHfa SeekTrained -> ") and len(repr(saved)) < 200


# ---- rule 4: interruptions leave nothing behind -------------------------------------------


@pytest.mark.parametrize("failing", ["fsync", "replace"])
def test_an_interrupted_write_removes_its_temporary_file(tmp_path: Path, monkeypatch,
                                                          failing: str) -> None:
    import hitab_dsl.atomic as atomic

    target = tmp_path / "a.hfa"
    target.write_text("behavior Old;\n")

    def interrupt(*args: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, failing, interrupt)
    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, "behavior New;\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.hfa"]
    assert target.read_text() == "behavior Old;\n"


KILLER = r"""
import json, os, signal, sys, time
from hitab_dsl.cli.main import main
import hitab_dsl.learning.fit, hitab_dsl.learning.export  # imported once, before the forks
from hitab_dsl.model import load_library

lib, args = sys.argv[1], sys.argv[2:]
source = os.path.join(lib, "lib.hfa")
original = open(source).read()

def child():
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.dup2(write, 2)
        os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
        os._exit(main(args))
    os.close(write)
    return pid, read

def finish(pid, read):
    _, status = os.waitpid(pid, 0)
    err = b""
    while chunk := os.read(read, 65536):
        err += chunk
    os.close(read)
    return status, err.decode()

# The slowest of three whole runs: a machine busy with something else for one of them
# would otherwise put every later kill before the write.
duration = 0.0
for _ in range(3):
    open(source, "w").write(original)
    start = time.perf_counter()
    status, err = finish(*child())
    duration = max(duration, time.perf_counter() - start)
trained = open(source).read()
names = sorted(os.listdir(lib))
results = []
kinds = [signal.SIGKILL, signal.SIGTERM, signal.SIGINT]
for index in range(15):
    fraction = 0.05 + index * 0.1  # 0.05 .. 1.45 of a run: the last ones land after it
    open(source, "w").write(original)
    pid, read = child()
    time.sleep(duration * fraction)
    os.kill(pid, kinds[index % 3])
    status, err = finish(pid, read)
    library = load_library(lib)
    results.append({"fraction": fraction, "signal": int(kinds[index % 3]),
                    "traceback": "Traceback" in err, "ok": library.ok,
                    "errors": [d.message for d in library.errors],
                    "text": ("original" if open(source).read() == original else
                             "trained" if open(source).read() == trained else "other"),
                    "strays": sorted(set(os.listdir(lib)) - set(names))})
print(json.dumps({"duration": duration, "results": results}))
"""


def test_killed_at_many_moments_the_library_stays_valid(lib: Path) -> None:
    """``train --replace`` killed (SIGKILL, SIGTERM, SIGINT) at 15 moments spread over its
    run: the library validates after each; the .hfa file is the old one or the new one; when
    Python saw the signal no file is left behind. (The runs are forked from one process that
    imported everything once, so 15 runs take seconds.)"""
    trace = lib / "traces" / "seek.jsonl"
    result = subprocess.run([sys.executable, "-c", KILLER, str(lib), "train", str(lib), "--hfa",
                             "Seek", "--traces", str(trace), "--replace"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    for run in report["results"]:
        assert run["ok"] and not run["traceback"], run
        assert run["text"] in ("original", "trained"), run
        if run["signal"] != signal.SIGKILL:
            assert run["strays"] == [], run
        else:  # nothing can clean up after SIGKILL: what is left is hidden and not a .hfa file
            assert all(s.startswith(".") and not s.endswith(".hfa") for s in run["strays"]), run
    assert {r["text"] for r in report["results"]} == {"original", "trained"}, \
        "no kill landed before, or none after, the write"


def test_the_loader_ignores_hidden_files(lib: Path) -> None:
    # What an older hitab left behind when killed: a hidden copy that redefines everything.
    (lib / ".lib.hfa.abc123.check.hfa").write_text(LIB)
    (lib / ".ipynb_checkpoints").mkdir()
    (lib / ".ipynb_checkpoints" / "lib-checkpoint.hfa").write_text(LIB)
    assert load_library(lib).ok
    assert main(["validate", str(lib)]) == 0


# ---- rule 5: imports stay inside the library ----------------------------------------------


def test_imports_that_leave_the_library_are_refused_unread(tmp_path: Path) -> None:
    outside = tmp_path / "secret"
    outside.mkdir()
    (outside / "passwd").write_text("root:x:0:0:SECRET\n")
    (outside / "other.hfa").write_text("behavior SECRET;\n")
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "a.hfa").write_text('import "../secret/passwd";\nimport "../secret/other.hfa";\n'
                               'import "/etc/hostname.hfa";\nbehavior Forward;\n')
    (lib / "b.hfa").symlink_to(outside / "other.hfa")
    (lib / "link").symlink_to(outside)
    (lib / "c.hfa").write_text('import "link/other.hfa";\nbehavior Back;\n')
    library = load_library(lib)
    found = [(d.code, d.path.rsplit("/", 1)[-1], d.span.line) for d in library.errors]
    assert found == [("E409", "a.hfa", 1), ("E409", "a.hfa", 2), ("E409", "a.hfa", 3),
                     ("E409", "b.hfa", 0), ("E409", "c.hfa", 1)], found
    text = "\n".join(f"{d.message} {d.hint}" for d in library.diagnostics)
    assert "SECRET" not in text and "root:" not in text
    assert "leaves the library folder" in text and "absolute path" in text
    assert all("secret" not in p for p in library.files), "a file outside was read"


# ---- rule 6: errors name the file; Ctrl-C is one line ------------------------------------


def test_write_errors_name_the_file(lib: Path, tmp_path: Path, capsys, monkeypatch) -> None:
    import hitab_dsl.atomic as atomic

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "fsync", full)
    out = tmp_path / "b.json"
    code, err = hitab(capsys, "compile", lib, "-o", out)
    assert code == 1
    assert err.strip().splitlines()[-1] == (f"error: cannot write {out}: No space left on device "
                                            "(free some space and try again)")
    assert not out.exists() and list(tmp_path.glob(".b.json*")) == []


def test_ctrl_c_at_any_moment_is_one_line(tmp_path: Path) -> None:
    """From the moment the package's first line runs (before it, Python itself is starting
    up: about 20 ms on which no program has a say), Ctrl-C ends in one line."""
    args = [*HITAB, "validate", str(ROOT / "library")]
    start = time.perf_counter()
    whole = subprocess.run(args, check=True, capture_output=True).stderr.decode()
    duration = time.perf_counter() - start
    codes = set()
    for fraction in (0.12, 0.2, 0.35, 0.5, 0.7, 0.9):
        process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        time.sleep(duration * fraction)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
        text = err.decode()
        assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
        if process.returncode == 130:
            assert text.strip().splitlines()[-1] == "interrupted", text
        if process.returncode == -signal.SIGINT:
            # On a busy machine the signal can land while the interpreter itself is still
            # starting, or already shutting down after the command finished (both are moments
            # when Python handles no signal): the system ends it silently, with nothing or with
            # exactly what the whole run prints.
            assert text in ("", whole), text
        codes.add(process.returncode)
    assert codes <= {0, 130, -signal.SIGINT} and 130 in codes, codes


# ---- rule 7: fmt --diff changes nothing ---------------------------------------------------


def test_fmt_diff_prints_the_diff_and_changes_nothing(tmp_path: Path, capsys) -> None:
    source = tmp_path / "a.hfa"
    source.write_text("behavior   Forward ;\n")
    code = main(["fmt", "--diff", str(source)])
    out, err = capsys.readouterr()
    assert code == 0 and "-behavior   Forward ;" in out and "+behavior Forward;" in out
    assert "would reformat" in err
    assert source.read_text() == "behavior   Forward ;\n"
    assert main(["fmt", str(source)]) == 0 and source.read_text() == "behavior Forward;\n"
