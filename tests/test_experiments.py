"""Experiments (hitab_dsl/experiments): files checked strictly, runs on Dask stored as Parquet,
resumed after a crash, and reported with the paper's statistics.

The end-to-end runs are small (a few runs of a few hundred ticks in the shipped exp1 world);
the full-size reproduction is recorded in docs/experiments.md, never run here.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.diagnostics import HitabError
from hitab_dsl.engine.simulation import Simulation
from hitab_dsl.experiments.report import summarize
from hitab_dsl.experiments.run import ExperimentError, run_experiment
from hitab_dsl.experiments.spec import load_experiment
from hitab_dsl.experiments.store import Store

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "library" / "forage" / "experiments"
LIBRARY = ROOT / "library" / "forage"


def small(tmp_path: Path, *, runs: int = 3, steps: int = 300, batch: int = 2,
          extra: str = "") -> Path:
    """An experiment file over the shipped library and exp1 world, two treatments."""
    path = tmp_path / "small.toml"
    path.write_text(f'''
name = "small"
title = "A small experiment"
library = "{LIBRARY}"
runs = {runs}
steps = {steps}
seed = 7
sample_every = 100
batch = {batch}

[[treatments]]
name = "swarm"
label = "Swarm50"
world = "{LIBRARY / 'worlds' / 'exp1.toml'}"
layout = "Swarm50"

[[treatments]]
name = "groups"
label = "Groups10x5, trained"
world = "{LIBRARY / 'worlds' / 'exp1.toml'}"
layout = "Groups10x5"
behaviors = "trained"
{extra}
[[comparisons]]
a = "groups"
b = "swarm"
claim = "groups beat the swarm"
''', encoding="utf-8")
    return path


def _each_run_once(folder: Path, experiment) -> list[dict]:
    rows = Store(folder).rows(include_failed=False)
    keys = [(r["treatment"], r["run"]) for r in rows]
    assert sorted(keys) == sorted({(t.name, i) for t in experiment.treatments
                                   for i in range(experiment.runs)}), keys
    return rows


# ---- experiment files -------------------------------------------------------------------------


@pytest.mark.parametrize("path", sorted(EXPERIMENTS.glob("*.toml")), ids=lambda p: p.stem)
def test_the_shipped_experiment_files_load(path: Path) -> None:
    """The paper's experiments at the paper's size; the grids with every cell's treatments
    resolved; the other reduced studies (screens) at least at a screen's size, 20 runs x
    20,000 steps."""
    experiment = load_experiment(path)
    assert len(experiment.treatments) >= 2 and experiment.comparisons
    if experiment.swept:
        assert len(experiment.cells) == experiment.grid.size >= 4
        assert all(len(cell.treatments) == len(experiment.treatments)
                   for cell in experiment.cells)
        return
    if experiment.name not in ("exp1", "exp2", "exp3"):
        assert experiment.runs >= 20 and experiment.steps >= 20_000
        assert experiment.sample_ticks()[-1] == experiment.steps
        return
    assert experiment.runs == 100 and experiment.steps == 100_000
    assert experiment.sample_ticks()[-1] == 100_000


def test_the_paper_s_three_experiments_are_shipped() -> None:
    shapes = {}
    for path in EXPERIMENTS.glob("*.toml"):
        e = load_experiment(path)
        shapes[e.name] = {(t.layout, t.behaviors) for t in e.treatments}
    assert {("Swarm50", "hand-coded"), ("Groups10x5", "hand-coded"), ("Swarm50", "trained"),
            ("Groups10x5", "trained")} <= shapes["exp1"]
    assert {"Groups10x5", "TwoLevel2x5x5"} <= {layout for layout, _ in shapes["exp2"]}
    assert {"Swarm625", "FourLevel625"} <= {layout for layout, _ in shapes["exp3"]}


@pytest.mark.parametrize("old,new,code,needle", [
    ("runs = 3", "runz = 3", "X101", "did you mean `runs`"),
    ("runs = 3", "runs = -1", "X104", "positive integer"),
    ("runs = 3", "runs = 'many'", "X102", "positive integer"),
    ("seed = 7", "seed = -3", "X107", "non-negative"),
    ("seed = 7", "seed = [", "X100", "not valid TOML"),
])
def test_a_bad_top_level_key_is_a_located_error(tmp_path, old, new, code, needle) -> None:
    path = small(tmp_path)
    text = path.read_text(encoding="utf-8")
    line = text[:text.index(old)].count("\n") + 1
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    with pytest.raises(HitabError) as caught:
        load_experiment(path)
    found = [d for d in caught.value.diagnostics if d.code == code]
    assert found and needle in (found[0].message + " " + (found[0].hint or ""))
    assert line <= found[0].span.line <= line + (code == "X100")  # where the mistake is


@pytest.mark.parametrize("old,new,code,needle", [
    ('layout = "Swarm50"', 'layout = "Swarm5"', "X110", "did you mean `Swarm50`"),
    ('layout = "Swarm50"', 'layout = "Swarm625"', "X110", "625 agents"),
    ('layout = "Swarm50"', 'hfa = "Goto"', "X110", "needs an argument"),
    ('layout = "Swarm50"', 'layout = "Swarm50"\nhfa = "Forage"', "X110", "exactly one"),
    ('behaviors = "trained"', 'behaviors = "learned"', "X110", "hand-coded, trained"),
    ('b = "swarm"', 'b = "swarn"', "X111", "did you mean `swarm`"),
    ('name = "groups"', 'name = "swarm"', "X110", "a second treatment"),
    ("exp1.toml'", "nope.toml'", "X114", "cannot read"),
])
def test_a_bad_treatment_or_comparison_is_a_located_error(tmp_path, old, new, code,
                                                          needle) -> None:
    path = small(tmp_path)
    text = path.read_text(encoding="utf-8")
    old = old.replace("exp1.toml'", "exp1.toml\"").replace("nope.toml'", "nope.toml\"") \
        if "toml'" in old else old
    new = new.replace("nope.toml'", "nope.toml\"")
    assert old in text, old
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    with pytest.raises(HitabError) as caught:
        load_experiment(path)
    messages = [d.message + " " + (d.hint or "") for d in caught.value.diagnostics
                if d.code == code]
    assert any(needle in m for m in messages), [str(d.message) for d in caught.value.diagnostics]


def test_every_mistake_of_a_file_is_reported_at_once(tmp_path, capsys) -> None:
    path = small(tmp_path)
    text = path.read_text(encoding="utf-8").replace("runs = 3", "runz = 3") \
        .replace('b = "swarm"', 'b = "swarn"')
    path.write_text(text, encoding="utf-8")
    assert main(["experiment", str(path)]) == 1
    err = capsys.readouterr().err
    assert "X101" in err and "X111" in err and "small.toml:" in err and "Traceback" not in err


# ---- running ------------------------------------------------------------------------------------


def test_a_small_experiment_end_to_end_on_the_embedded_cluster(tmp_path, capsys) -> None:
    path = small(tmp_path, extra='''
[[treatments]]
name = "broken"
label = "boxes that cannot be placed"
world = "WORLD"
hfa = "Forage"
'''.replace("WORLD", str(tmp_path / "tight.toml")))
    # A world whose big box can never be placed clear of the deposit: every run raises.
    (tmp_path / "tight.toml").write_text(
        'arena = 22.0\nagents = 2\n[[boxes]]\nsize = 25\ncount = 1\n', encoding="utf-8")
    out = tmp_path / "out"
    code = main(["experiment", str(path), "--out", str(out), "--workers", "2"])
    captured = capsys.readouterr()
    assert code == 1  # failed runs make the command fail, after storing everything else
    assert "3 FAILED" in captured.out and "runs 9/9 stored, 100% of the work" in captured.err
    experiment = load_experiment(path)
    store = Store(out)
    ok = store.rows(include_failed=False)
    assert sorted((r["treatment"], r["run"]) for r in ok) == \
        [("groups", 0), ("groups", 1), ("groups", 2), ("swarm", 0), ("swarm", 1), ("swarm", 2)]
    failed = [r for r in store.rows() if r["status"] == "failed"]
    assert len(failed) == 3 and all("PlacementError" in r["error"] for r in failed)
    assert all(r["spawn_key"][-1] == r["run"] for r in failed)  # the seed is kept
    for row in ok:
        assert row["ticks"] == [100, 200, 300] and row["values"][-1] == row["final"]
        assert row["engine"] == "batched" and len(row["library_hash"]) == 64
        assert "numba" in row["versions"]
    # Any run can be rerun alone from its seed, and gives the same series.
    row = next(r for r in ok if r["treatment"] == "groups" and r["run"] == 1)
    treatment = experiment.treatment("groups")
    from hitab_dsl.engine.check import trained_stand_ins

    alone = Simulation(experiment.library, treatment.config, layout="Groups10x5",
                       seed=experiment.treatment_seed("groups"), runs=[1],
                       substitute=trained_stand_ins(experiment.library))
    alone.run(300)
    assert alone.metric()[0, [99, 199, 299]].tolist() == row["values"]
    # The report: the figures, and the table's numbers are scipy's.
    assert main(["report", str(out)]) == 0
    assert (out / "small.png").stat().st_size > 1000 and (out / "small.svg").exists()
    report = summarize(out)
    from scipy import stats

    groups = [r["final"] for r in ok if r["treatment"] == "groups"]
    swarm = [r["final"] for r in ok if r["treatment"] == "swarm"]
    test = report.tests[0]
    expected = stats.ttest_ind(groups, swarm, equal_var=False)
    if np.std(groups) or np.std(swarm):
        assert test.p == pytest.approx(expected.pvalue) and test.t == pytest.approx(
            expected.statistic)
    assert test.p_bonferroni == pytest.approx(min(1.0, test.p))  # one comparison
    assert "groups beat the swarm" in (out / "report.md").read_text(encoding="utf-8")


def test_a_folder_of_other_results_is_refused_and_resume_says_what_changed(tmp_path) -> None:
    path = small(tmp_path, runs=1, steps=50)
    out = tmp_path / "out"
    experiment = load_experiment(path)
    Store(out).write_manifest({"experiment": "other", "experiment_hash": "x",
                               "library_hash": "y"})
    with pytest.raises(ExperimentError, match="--resume to continue"):
        run_experiment(experiment, out)
    with pytest.raises(ExperimentError, match="holds experiment `other`"):
        run_experiment(experiment, out, resume=True)
    from hitab_dsl.experiments.run import manifest_of

    stored = manifest_of(experiment)
    changed = {**stored["treatments"], "groups": {**stored["treatments"]["groups"],
                                                 "digest": "before"}}
    Store(out).write_manifest({**stored, "treatments": changed, "steps": 99})
    with pytest.raises(ExperimentError, match="steps was 99"):  # no run stored: groups may
        run_experiment(experiment, out, resume=True)
    # An edit that does not touch what ran is noted, not refused; --redo forgets a treatment.
    from hitab_dsl.experiments.run import changes

    matters, noted = changes({**stored, "library_hash": "other"}, stored)
    assert not matters and "library" in noted[0]
    with pytest.raises(ExperimentError, match="no treatment `grups`"):
        run_experiment(experiment, out, resume=True, redo=("grups",))


def test_only_runs_one_treatment_and_the_others_may_change_until_they_ran(tmp_path) -> None:
    """A long reproduction in parts: --only runs one treatment's runs; a treatment with no run
    stored yet may change (its behaviors retrained) without refusing the resume."""
    path = small(tmp_path, runs=2, steps=40)
    out = tmp_path / "out"
    experiment = load_experiment(path)
    with pytest.raises(ExperimentError, match="--only grups: the experiment has no treatment"):
        run_experiment(experiment, out, only=("grups",))
    run_experiment(experiment, out, workers=1, only=("swarm",))
    assert {(r["treatment"], r["run"]) for r in Store(out).rows()} == {("swarm", 0), ("swarm", 1)}
    partial = summarize(out)  # a comparison waits for its treatments, still counted
    assert not partial.tests and partial.pending == ["groups beat the swarm (groups − swarm)"]
    from hitab_dsl.experiments.run import changes

    stored = Store(out).manifest()
    retrained = {**stored["treatments"], "groups": {**stored["treatments"]["groups"],
                                                   "digest": "retrained"}}
    assert not changes({**stored, "treatments": retrained}, stored, {("", "swarm")})[0]
    assert changes({**stored, "treatments": retrained}, stored, {("", "swarm"), ("", "groups")})[0]
    Store(out).write_manifest({**stored, "treatments": retrained})
    summary = run_experiment(experiment, out, workers=1, resume=True)
    assert summary.skipped == 2 and summary.failed == 0
    _each_run_once(out, experiment)
    assert len(summarize(out).tests) == 1 and not summarize(out).pending


def test_what_a_treatment_runs_is_its_plan(tmp_path) -> None:
    """A treatment's digest changes with the HFAs it runs, not with the rest of the library."""
    import shutil

    folder = tmp_path / "forage"
    shutil.copytree(LIBRARY, folder)
    path = small(tmp_path)
    path.write_text(path.read_text(encoding="utf-8").replace(str(LIBRARY), str(folder)),
                    encoding="utf-8")
    before = {t.name: t.digest() for t in load_experiment(path).treatments}
    # A comment, and a new HFA nobody runs: nothing changes.
    with open(folder / "forager.hfa", "a", encoding="utf-8") as handle:
        handle.write("\n// a comment\nhfa Unused {\n    start state S: Forward;\n}\n")
    assert {t.name: t.digest() for t in load_experiment(path).treatments} == before
    # The trained Goto's threshold: the trained treatment changes, the hand-coded one does not.
    text = (folder / "goto_trained.hfa").read_text(encoding="utf-8")
    import re

    first = re.search(r"<= (-?[0-9.e-]+)", text)
    (folder / "goto_trained.hfa").write_text(text.replace(first.group(0), "<= 0.123", 1),
                                             encoding="utf-8")
    after = {t.name: t.digest() for t in load_experiment(path).treatments}
    assert after["swarm"] == before["swarm"] and after["groups"] != before["groups"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_an_external_cluster_and_a_worker_killed_mid_experiment(tmp_path, capsys) -> None:
    """`--scheduler`: a `dask scheduler` and two `dask worker` processes started here, on
    127.0.0.1; one worker is killed while it runs a task; Dask runs the task again elsewhere
    and every run is stored exactly once."""
    bin_dir = Path(sys.executable).parent
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    scheduler = subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1",
                                  "--port", str(port), "--no-dashboard"], env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers = [subprocess.Popen([str(bin_dir / "dask"), "worker", address, "--nthreads", "1",
                                 "--no-dashboard", "--no-nanny", "--name", f"w{i}"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
               for i in range(2)]
    try:
        path = small(tmp_path, runs=4, steps=1500, batch=1)
        out = tmp_path / "out"
        killed = []

        def progress(state):
            if state.runs_done >= 1 and not killed:  # a task in flight on the other worker: kill one
                victim = workers[0]
                victim.send_signal(signal.SIGKILL)
                victim.wait(timeout=30)
                killed.append(victim.pid)

        experiment = load_experiment(path)
        summary = run_experiment(experiment, out, scheduler=address, progress=progress)
        assert killed and summary.failed == 0 and summary.stored == 8
        rows = _each_run_once(out, experiment)
        assert all(r["status"] == "ok" for r in rows)
        # The CLI's --scheduler path, resuming what is there (nothing left to run).
        assert main(["experiment", str(path), "--out", str(out), "--scheduler", address,
                     "--resume"]) == 0
        assert "8 run(s) already stored" in capsys.readouterr().err
    finally:
        for process in [*workers, scheduler]:
            process.kill()
            process.wait(timeout=30)


@pytest.mark.slow
def test_resume_after_the_whole_command_is_killed(tmp_path) -> None:
    path = small(tmp_path, runs=6, steps=600, batch=1)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "hitab_dsl.cli.main", "experiment", str(path), "--out",
               str(out), "--workers", "1"]
    process = subprocess.Popen(command, cwd=ROOT, start_new_session=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and len(list((out / "parts").glob("*.parquet"))) < 2:
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)  # the command and its cluster, at once
    process.wait(timeout=30)
    before = len(list((out / "parts").glob("*.parquet")))
    assert 2 <= before < 12
    import pyarrow.parquet as pq

    for part in (out / "parts").glob("*.parquet"):  # a kill leaves no half-written part
        assert pq.read_table(part).num_rows == 1
    resumed = subprocess.run(command + ["--resume"], cwd=ROOT, capture_output=True, text=True,
                             timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{before} run(s) already stored" in resumed.stderr
    _each_run_once(out, load_experiment(path))


# ---- the committed reproduction still comes out ----------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name, treatment", [("exp1", "groups-hand"), ("exp1", "swarm-trained"),
                                             ("exp2", "two-level-trained")])
def test_a_committed_run_comes_out_again_to_the_box(name, treatment) -> None:
    """Run 0 of a treatment, rerun at full length (100,000 steps) with today's code, gives the
    boxes its committed row records at every sampled tick: whatever is made faster (the
    engine, the world's physics loop), the paper's reproduction does not move."""
    from hitab_dsl.experiments.run import run_task, tasks

    experiment = load_experiment(EXPERIMENTS / f"{name}.toml")
    stored = {(r["treatment"], r["run"]): r
              for r in Store(EXPERIMENTS / "results" / name).rows(include_failed=False)}
    task = next(t for t in tasks(experiment, set()) if t["treatment"] == treatment)
    task["runs"] = [0]
    row, = run_task(task)
    assert row["status"] == "ok", row["error"]
    committed = stored[(treatment, 0)]
    assert committed["config_hash"] == row["config_hash"]  # the same treatment as committed
    assert [int(v) for v in committed["values"]] == row["values"]
    assert row["final"] == committed["final"] > 0


@pytest.mark.parametrize("name", ["exp1", "exp2", "exp3", "exp3-grid", "exp3-authors"])
def test_the_committed_reports_regenerate_from_the_committed_runs(name, tmp_path) -> None:
    """`hitab report` on a committed results folder writes its committed report again, table
    for table: the figures in the docs come from the runs stored beside them."""
    committed = EXPERIMENTS / "results" / name
    assert main(["report", str(committed), "--out", str(tmp_path)]) == 0
    for report in ("report.md", "report.json"):
        assert (tmp_path / report).read_text(encoding="utf-8") == \
            (committed / report).read_text(encoding="utf-8"), report
