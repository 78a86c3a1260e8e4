"""A written pass compiles once per machine: of the processes that start the same plan together
(an experiment's workers), one compiles and the others wait, then load numba's cache
(specialize.FirstCall). And an experiment says what a compile took."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hitab_dsl.engine.specialize import FirstCall

ROOT = Path(__file__).resolve().parents[1]

CALLER = textwrap.dedent("""
    import importlib.util, json, sys, time
    from pathlib import Path
    sys.path.insert(0, {root!r})
    from hitab_dsl.engine.specialize import FirstCall
    path = Path({module!r})
    spec = importlib.util.spec_from_file_location("written_pass", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["written_pass"] = module  # as specialized_pass imports it: numba caches by it
    spec.loader.exec_module(module)
    go = Path({go!r})
    while not go.exists():  # every process calls at the same moment
        time.sleep(0.005)
    first = FirstCall(module.agents, path)
    value = first(20)
    print(json.dumps({{"value": value, "compiled": first.compiled}}))
""")

MODULE = textwrap.dedent("""
    from numba import njit

    @njit(cache=True)
    def agents(n):
        total = 0.0
        for i in range(n):
            for j in range(i):
                total += (i * j) % 7
        return total
""")


@pytest.mark.slow
def test_of_processes_starting_one_plan_together_one_compiles(tmp_path: Path) -> None:
    module = tmp_path / "pass_demo.py"
    module.write_text(MODULE, encoding="utf-8")
    go = tmp_path / "go"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    script = CALLER.format(root=str(ROOT), module=str(module), go=str(go))
    processes = [subprocess.Popen([sys.executable, "-c", script], env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for _ in range(3)]
    time.sleep(3.0)  # all three have imported numba and the module, and are waiting
    go.touch()
    results = []
    for process in processes:
        out, err = process.communicate(timeout=120)
        assert process.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert {r["value"] for r in results} == {sum((i * j) % 7 for i in range(20)
                                                 for j in range(i))}
    # Without the lock all three miss the cache at the same moment and each compiles.
    assert sorted(r["compiled"] for r in results) == [False, False, True], results
    assert (tmp_path / "pass_demo.lock").exists()


def test_the_first_call_waits_while_another_process_holds_the_lock(tmp_path: Path) -> None:
    path = tmp_path / "pass_x.py"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import fcntl, sys, time
        handle = open({str(path.with_suffix('.lock'))!r}, "a")
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        print("held", flush=True)
        time.sleep(1.5)
    """)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    first = FirstCall(lambda a, b: a + b, path)
    start = time.perf_counter()
    assert first(2, 3) == 5
    waited = time.perf_counter() - start
    holder.wait(timeout=30)
    assert waited >= 1.0 and first.seconds >= 1.0
    assert first.compiled is False  # a plain function: nothing numba compiled
    start = time.perf_counter()
    assert FirstCall(lambda: 7, path)() == 7  # nobody holds it now: no wait
    assert time.perf_counter() - start < 0.5


def test_an_unwritable_cache_folder_only_loses_the_lock(tmp_path: Path) -> None:
    first = FirstCall(lambda: "ran", tmp_path / "missing" / "pass_y.py")
    assert first() == "ran"


def test_a_worker_that_compiled_tells_the_client(monkeypatch) -> None:
    """run_task's first tick: a compile (or a wait of a second or more) is sent to the client
    as a progress event, which `hitab experiment` prints as a note."""
    import distributed
    from types import SimpleNamespace

    from hitab_dsl.experiments import run

    sent = []
    worker = SimpleNamespace(log_event=lambda topic, message: sent.append((topic, message)))
    monkeypatch.setattr(distributed, "get_worker", lambda: worker)
    task = {"key": "exp/t/0-1", "treatment": "t"}
    for compiled, seconds in ((True, 12.34), (False, 3.0), (False, 0.2)):
        first = SimpleNamespace(compiled=compiled, seconds=seconds)
        run._tell_compile(task, SimpleNamespace(_batched=SimpleNamespace(first_call=first)))
    assert sent == [(run.PROGRESS_TOPIC, {"key": "exp/t/0-1", "tick": 1, "treatment": "t",
                                          "compile": 12.3, "compiled": True}),
                    (run.PROGRESS_TOPIC, {"key": "exp/t/0-1", "tick": 1, "treatment": "t",
                                          "compile": 3.0, "compiled": False})]
    run._tell_compile(task, SimpleNamespace(_batched=None))  # the reference engine: nothing
    assert len(sent) == 2
