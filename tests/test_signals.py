"""SIGTERM and Ctrl-C stop every command within a second or two, whatever it is doing, and
leave no partial output (BAD-INPUTS.md 54): a large render (a graph library's loop), a long
validate, a training run (parsing a large trace, fitting), an experiment (a Dask cluster of
worker processes). Exit 143 for SIGTERM, 130 for SIGINT, one line, no traceback.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"
HITAB = [sys.executable, "-m", "hitab_dsl.cli.entry"]
LIMIT = 3.0  # seconds from the signal to the exit: the grace of 1.5 s and a loaded machine's


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("signals")
    huge = root / "huge"
    shutil.copytree(LIBRARY, huge, ignore=shutil.ignore_patterns("experiments", "traces"))
    levels = "".join(f"    level {n}: ForageLN runs ControlForage over 5;\n"
                     for n in range(9, 1, -1))
    with open(huge / "layouts.hfa", "a", encoding="utf-8") as handle:
        handle.write("\nlayout Huge {\n    roots 1;\n    agents 1953125;\n    controllers "
                     f"488281;\n{levels}    level 1: ForageL1 runs ControlForage over 5;\n"
                     "    level 0: Forager runs Forage;\n}\n")
    many = root / "many"
    many.mkdir()
    (many / "world.hfa").write_text("behavior Forward;\nbehavior RotateLeft;\n"
                                    "feature Near: boolean;\n", encoding="utf-8")
    body = "".join(f"hfa H{{f}}_{h} {{{{\n    features n = Near;\n    start state A: Forward;\n"
                   "    state B: RotateLeft;\n    from A {{\n        n -> B;\n    }}\n}}\n"
                   for h in range(40))
    for f in range(600):
        (many / f"f{f}.hfa").write_text('import "world.hfa";\n' + body.format(f=f),
                                        encoding="utf-8")
    trace = root / "big.jsonl"
    header = (LIBRARY / "traces" / "goto.jsonl").read_text(encoding="utf-8").splitlines()[0]
    rnd = random.Random(5)
    states = ["Ahead", "TurnLeft", "TurnRight"]
    lines = [header] + [json.dumps({
        "agent": i % 50, "bindings": {"X": "Deposit"},
        "features": {"bearing": rnd.uniform(-3.1, 3.1)}, "from": rnd.choice(states),
        "hfa": "Goto", "id": i, "kind": "switch", "tick": i // 50,
        "to": rnd.choice(states)}) for i in range(150_000)]
    trace.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return {"huge": huge, "many": many, "trace": trace, "out": root / "out"}


def _command(kind: str, inputs: dict[str, Path], out: Path) -> tuple[list[str], float]:
    """(the command, how long to let it work before the signal)."""
    if kind == "render":
        return [*HITAB, "render", str(inputs["huge"]), "--layout", "Huge", "--max-nodes",
                "10000000", "-o", str(out / "huge.svg")], 3.0
    if kind == "validate":
        return [*HITAB, "validate", str(inputs["many"])], 2.5
    if kind == "train":
        return [*HITAB, "train", str(LIBRARY), "--hfa", "Goto", "--name", "GotoBig",
                "--traces", str(inputs["trace"]), "-o", str(out / "big.hfa")], 3.5
    path = ROOT / "library" / "forage" / "experiments" / "exp1.toml"
    return [*HITAB, "experiment", str(path), "--runs", "4", "--steps", "100000", "--out",
            str(out / "exp"), "--workers", "2"], 7.0


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("kind", ["render", "validate", "train", "experiment",
                                  "experiment-cold"])
def test_a_signal_stops_the_command_promptly_and_leaves_nothing_partial(inputs, tmp_path, kind,
                                                                        signum) -> None:
    out = tmp_path / "out"
    out.mkdir()
    command, delay = _command(kind, inputs, out)
    env = dict(os.environ)
    if kind == "experiment-cold":
        # Empty caches: the signal lands while numba compiles the kernels (15-30 s cold), in
        # this process (the plan's timing) or in the workers.
        env.update(NUMBA_CACHE_DIR=str(tmp_path / "numba"), HITAB_CACHE_DIR=str(tmp_path / "hitab"))
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True, env=env)
    time.sleep(delay)
    assert process.poll() is None, f"{kind} ended before the signal: {process.stderr.read()}"
    children = _descendants(process.pid)
    # The cluster's processes, to be stopped too (on a cold cache the plan's timing is still
    # compiling in this process: no cluster yet).
    assert kind != "experiment" or children
    sent = time.monotonic()
    process.send_signal(signum)
    process.wait(timeout=30)
    took = time.monotonic() - sent
    err = process.stderr.read()
    assert took <= LIMIT, f"{kind} took {took:.2f} s to stop"
    assert process.returncode == (143 if signum == signal.SIGTERM else 130), err
    assert err.strip().splitlines()[-1] == ("terminated" if signum == signal.SIGTERM
                                            else "interrupted"), err
    assert "Traceback" not in err
    # No partial output: no diagram, no trained file, no temporary file of a write.
    left = [p for p in out.rglob("*") if p.is_file() and not p.match("exp/*")
            and "exp" not in p.relative_to(out).parts]
    assert not left, left
    assert not [p for p in out.rglob(".*") if p.is_file()], "temporary files left"
    if kind.startswith("experiment") and (out / "exp").exists():  # the parts written are whole
        import pyarrow.parquet as pq

        for part in (out / "exp" / "parts").rglob("*.parquet"):
            assert pq.read_table(part).num_rows >= 1
    time.sleep(1.0)
    assert not [pid for pid in children if _running(pid)], "worker processes left running"


def _descendants(pid: int) -> list[int]:
    found, queue = [], [pid]
    while queue:
        parent = queue.pop()
        listed = subprocess.run(["ps", "-o", "pid=", "--ppid", str(parent)],
                                capture_output=True, text=True).stdout.split()
        found += [int(p) for p in listed]
        queue += [int(p) for p in listed]
    return found


def _running(pid: int) -> bool:
    """Alive and not a zombie (a reparented child waits for init to reap it)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "State:\tZ" not in status


@pytest.mark.parametrize("inner, code, said", [(KeyboardInterrupt, 130, "interrupted"),
                                               ("terminated", 143, "terminated")])
def test_an_interruption_wrapped_by_python_is_still_one_line(monkeypatch, capsys, inner, code,
                                                             said) -> None:
    """Ctrl-C while a class is created during an import reaches the CLI as RuntimeError("Error
    calling __set_name__ ...") caused by the KeyboardInterrupt (seen once in CI, in
    test_user_files): still one line and the interruption's exit code, no traceback."""
    import importlib

    from hitab_dsl.cli import main as cli_main

    cause = KeyboardInterrupt() if inner is KeyboardInterrupt else cli_main.Terminated()

    def interrupted_import(name, *args, **kwargs):
        raise RuntimeError("Error calling __set_name__ on 'Field' instance") from cause

    monkeypatch.setattr(importlib, "import_module", interrupted_import)
    assert cli_main.main(["validate", str(ROOT / "library")]) == code
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == said and "Traceback" not in err
    with pytest.raises(ValueError):  # any other error is not taken for one
        monkeypatch.setattr(importlib, "import_module",
                            lambda *a, **k: (_ for _ in ()).throw(ValueError("other")))
        cli_main.main(["validate", str(ROOT / "library")])
