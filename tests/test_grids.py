"""Experiment grids (hitab_dsl/experiments/grid.py, docs/experiments.md "Grids"): a grid of
world options and treatment fields checked before anything runs, every cell run with the same
seeds, stored as one Parquet dataset with the cell's values as columns, resumed after a kill,
run on a separate scheduler with the same rows, and reported as maps with the Bonferroni m
counted across cells.

The runs are small: a 40 x 40 arena where 50 agents collect a few boxes in 400 ticks.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.diagnostics import HitabError
from hitab_dsl.experiments.report import GridReport, summarize
from hitab_dsl.experiments.run import ExperimentError, run_experiment
from hitab_dsl.experiments.spec import load_experiment
from hitab_dsl.experiments.store import Store

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"
# Rows differ between two runs of one grid only in the wall time they record.
TIMING = ("seconds",)


def grid_file(tmp_path: Path, *, runs: int = 2, steps: int = 400, batch: int = 2,
              grid: str | None = None, extra: str = "") -> Path:
    """Two treatments (a swarm and trained groups) over a 2 x 2 grid: a world option (sight)
    and a treatment field of every treatment (behaviors)."""
    (tmp_path / "tiny.toml").write_text(
        "arena = 40.0\nagents = 50\nsight = 10.0\n[[boxes]]\nsize = 5\ncount = 10\n",
        encoding="utf-8")
    grid = grid if grid is not None else '''
[grid.world]
sight = [10.0, 20.0]

[grid.treatments]
behaviors = ["hand-coded", "trained"]
'''
    path = tmp_path / "sweep.toml"
    path.write_text(f'''
name = "sweep"
title = "A small grid"
library = "{LIBRARY}"
runs = {runs}
steps = {steps}
seed = 11
sample_every = 100
batch = {batch}
{extra}
[[treatments]]
name = "swarm"
world = "tiny.toml"
layout = "Swarm50"

[[treatments]]
name = "groups"
world = "tiny.toml"
layout = "Groups10x5"

[[comparisons]]
a = "groups"
b = "swarm"
claim = "groups beat the swarm"
{grid}''', encoding="utf-8")
    return path


def _rows(folder: Path) -> list[dict]:
    rows = [{k: v for k, v in r.items() if k not in TIMING}
            for r in Store(folder).rows(include_failed=False)]
    return sorted(rows, key=lambda r: (r["cell"], r["treatment"], r["run"]))


# ---- the file ---------------------------------------------------------------------------------


def test_a_grid_expands_to_cells_with_the_values_set(tmp_path) -> None:
    experiment = load_experiment(grid_file(tmp_path))
    assert experiment.swept and len(experiment.cells) == 4
    labels = [cell.label for cell in experiment.cells]
    assert labels == ["sight=10, behaviors=hand-coded", "sight=10, behaviors=trained",
                      "sight=20, behaviors=hand-coded", "sight=20, behaviors=trained"]
    for cell in experiment.cells:
        for treatment in cell.treatments:
            assert treatment.config.sight == cell.values["world.sight"]
            assert treatment.behaviors == cell.values["treatments.behaviors"]
    # Each (cell, treatment) its own digest; a cell's id is its values, not its place.
    digests = {t.digest() for cell in experiment.cells for t in cell.treatments}
    assert len(digests) == 8
    assert len({cell.id for cell in experiment.cells}) == 4


@pytest.mark.parametrize("grid, code, needle", [
    ("[grid.world]\narenaa = [40.0, 50.0]\n", "X116", "did you mean `arena`"),
    ("[grid.world]\narena = []\n", "X115", "lists no value"),
    ("[grid.world]\narena = 40.0\n", "X115", "must list its values"),
    ('[grid.world]\narena = [40.0, "big"]\n', "X115", "mixes values of different kinds"),
    ('[grid.world]\narena = ["big"]\n', "X116", "must be a number"),
    ("[grid.world]\narena = [40.0, 50.0, 40]\n", "X115", "lists 40 twice"),
    # a value that passes alone but exceeds a world limit: more boxes than any world holds
    ('[grid.world]\n"boxes.0.count" = [10, 200000]\n', "X116", "at most 100,000"),
    # a cell of two values fine alone: big boxes crowd a small arena
    ("[grid.world]\narena = [40.0, 30.0]\nbox_radius_scale = [1.0, 1.3]\n", "X116",
     "the cell arena=30, box_radius_scale=1.3"),
    ("[grid]\nmax_cells = 3\n[grid.world]\nsight = [5.0, 10.0]\ngrab = [2.0, 5.0]\n", "X115",
     "4 cells (2 x 2), more than the cap of 3"),
    ('[grid.treatments]\nlayuot = ["Swarm50"]\n', "X115", "did you mean `layout`"),
    ('[grid.treatments.swarm]\nlayout = ["Swarm50", "Groups10x6"]\n', "X116",
     "the library has no layout `Groups10x6`"),
    ('[grid.treatments]\nbehaviors = ["hand-coded", "traned"]\n', "X116", "did you mean"),
    ("[grid.world]\n", "X115", "the grid has no factor"),
    ("[grid.wrld]\nsight = [1.0]\n", "X101", "did you mean `world`"),
])
def test_a_bad_grid_is_a_located_error_before_anything_runs(tmp_path, capsys, grid, code,
                                                            needle) -> None:
    path = grid_file(tmp_path, grid=grid)
    with pytest.raises(HitabError) as caught:
        load_experiment(path)
    found = [d for d in caught.value.diagnostics if d.code == code]
    assert found, caught.value.diagnostics
    assert any(needle in d.message + (d.hint or "") for d in found), found
    assert all(d.span.line > 0 for d in found)  # located in the experiment file
    grid_line = path.read_text(encoding="utf-8").splitlines()
    assert any("grid" in grid_line[d.span.line - 1] or "=" in grid_line[d.span.line - 1]
               for d in found)
    out = tmp_path / "out"
    assert main(["experiment", str(path), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert code in err and "Traceback" not in err and not out.exists()


def test_the_cap_can_be_raised_by_the_file(tmp_path) -> None:
    grid = "[grid]\nmax_cells = 300\n[grid.world]\nsight = [" + ", ".join(
        f"{5 + i}.0" for i in range(20)) + "]\ngrab = [" + ", ".join(
        f"{1 + i * 0.25}" for i in range(15)) + "]\n"
    assert len(load_experiment(grid_file(tmp_path, grid=grid)).cells) == 300
    too_many = grid.replace("max_cells = 300", "max_cells = 299")
    with pytest.raises(HitabError, match="300 cells"):
        load_experiment(grid_file(tmp_path, grid=too_many))


# ---- running, storing, reporting --------------------------------------------------------------


def test_a_grid_end_to_end_resumes_and_grows(tmp_path, capsys) -> None:
    path = grid_file(tmp_path)
    out = tmp_path / "out"
    assert main(["experiment", str(path), "--out", str(out), "--dry-run"]) == 0
    err = capsys.readouterr().err
    assert "grid: 4 cells" in err and "plan: 4 cell(s) x 2 treatment(s): 16 run(s)" in err
    assert "ms a run-tick" in err and "dry run: nothing run" in err and not out.exists()
    # --only by a cell's value: half the grid, then the rest on resume.
    assert main(["experiment", str(path), "--out", str(out), "--workers", "2",
                 "--only", "sight=20"]) == 0
    assert {r["world.sight"] for r in Store(out).rows()} == {20.0}
    assert main(["experiment", str(path), "--out", str(out), "--workers", "2",
                 "--resume"]) == 0
    err = capsys.readouterr().err
    assert "8 run(s) already stored" in err
    experiment = load_experiment(path)
    rows = _rows(out)
    assert [(r["cell"], r["treatment"], r["run"]) for r in rows] == sorted(
        (c.id, t.name, i) for c in experiment.cells for t in c.treatments for i in range(2))
    # Common random numbers: a (treatment, run) has one seed in every cell.
    seeds = {}
    for r in rows:
        seeds.setdefault((r["treatment"], r["run"]), set()).add(tuple(r["spawn_key"]))
    assert all(len(s) == 1 for s in seeds.values())
    # The cell's values are columns of one Parquet dataset.
    import pandas as pd

    table = pd.read_parquet(out / "parts")
    assert len(table) == 16 and {"cell", "world.sight", "treatments.behaviors"} <= set(table)
    assert sorted(table["world.sight"].unique()) == [10.0, 20.0]
    # A stored run is the run of its cell's world: rerun alone, the same series.
    from hitab_dsl.engine.check import trained_stand_ins
    from hitab_dsl.engine.simulation import Simulation

    row = next(r for r in rows if r["world.sight"] == 20.0 and r["treatment"] == "groups"
               and r["treatments.behaviors"] == "trained" and r["run"] == 1)
    cell = next(c for c in experiment.cells if c.id == row["cell"])
    treatment = cell.treatment("groups")
    alone = Simulation(experiment.library, treatment.config, layout="Groups10x5",
                       seed=experiment.treatment_seed("groups"), runs=[1],
                       substitute=trained_stand_ins(experiment.library))
    alone.run(400)
    assert alone.metric()[0, [99, 199, 299, 399]].tolist() == row["values"]
    assert any(r["final"] > 0 for r in rows)  # the world collects: the test can tell
    # A grid that grows: a value added runs only its new cells.
    text = path.read_text(encoding="utf-8").replace("sight = [10.0, 20.0]",
                                                    "sight = [10.0, 20.0, 30.0]")
    path.write_text(text, encoding="utf-8")
    summary = run_experiment(load_experiment(path), out, workers=2, resume=True)
    assert summary.skipped == 16 and summary.stored == 24 and summary.failed == 0
    # The report: a heatmap per comparison, every cell's verdict, m across cells.
    assert main(["report", str(out), "--format", "csv"]) == 0
    report = summarize(out)
    assert isinstance(report, GridReport) and report.corrected_for == 6
    assert len(report.tests) == 6
    for test in report.tests:
        assert test.p_bonferroni == pytest.approx(min(1.0, test.p * 6))
    assert (out / "sweep-effect-1.png").stat().st_size > 5000
    assert (out / "sweep-effect-1.svg").exists()
    markdown = (out / "report.md").read_text(encoding="utf-8")
    assert "Bonferroni-corrected for 6 comparisons (1 in each of 6 cells)" in markdown
    assert markdown.count("| 30 | trained |") == 1
    runs_csv = (out / "runs.csv").read_text(encoding="utf-8").splitlines()
    assert runs_csv[0].startswith("experiment,cell,world.sight,treatments.behaviors,")
    assert len(runs_csv) == 1 + 24
    assert len((out / "tests.csv").read_text(encoding="utf-8").splitlines()) == 1 + 6


def test_a_changed_cell_refuses_the_resume_and_names_the_cell(tmp_path) -> None:
    path = grid_file(tmp_path, steps=50, runs=1, grid="[grid.world]\nsight = [10.0, 20.0]\n")
    out = tmp_path / "out"
    run_experiment(load_experiment(path), out, workers=1, only=("sight=20",))
    changed = path.read_text(encoding="utf-8").replace("arena = 40.0", "arena = 41.0")
    (tmp_path / "tiny.toml").write_text((tmp_path / "tiny.toml").read_text(
        encoding="utf-8").replace("arena = 40.0", "arena = 41.0"), encoding="utf-8")
    assert changed  # the world changed under the stored cell
    with pytest.raises(ExperimentError, match="in the cell sight=20 changed"):
        run_experiment(load_experiment(path), out, workers=1, resume=True)
    with pytest.raises(ExperimentError, match="no grid factor `arena`"):
        run_experiment(load_experiment(path), out, workers=1, resume=True, only=("arena=1",))
    with pytest.raises(ExperimentError, match="has no value 15"):
        run_experiment(load_experiment(path), out, workers=1, resume=True, only=("sight=15",))


def test_progress_moves_inside_tasks_and_the_estimate_only_comes_down(tmp_path) -> None:
    """Each task reports its ticks while it runs: progress moves before any task ends; the
    time left is one figure that never goes up by more than the clock allows."""
    from hitab_dsl.experiments.plan import make_plan

    path = grid_file(tmp_path, runs=2, steps=5000, batch=2,
                     grid="[grid.world]\nsight = [10.0, 20.0]\n")
    experiment = load_experiment(path)
    plan = make_plan(experiment)
    assert plan.runs == 8 and plan.cpu_seconds > 0 and set(plan.timed) == {"swarm", "groups"}
    states = []
    run_experiment(experiment, tmp_path / "out", workers=2, plan=plan, progress=states.append,
                   progress_every=0.2, event_every=0.1)
    moving = [s for s in states if s.runs_done == 0 and 0 < s.fraction < 1]
    assert moving, [(s.runs_done, s.fraction) for s in states]
    shown = [(s.elapsed, s.eta) for s in states if s.eta is not None]
    assert shown
    for (t0, e0), (t1, e1) in zip(shown, shown[1:]):
        overdue = e0 - (t1 - t0) <= 0  # only then is it estimated afresh
        assert overdue or e1 <= e0 - (t1 - t0) + 1e-6, shown
    assert states[-1].runs_done == 8 and states[-1].fraction == 1.0


def test_the_plain_report_prints_at_least_every_few_seconds(capsys) -> None:
    from hitab_dsl.experiments.progress import Progress, Report

    report = Report(sys.stderr, every=0.05, bar=False)
    for step in range(5):
        report(Progress(0, 4, step / 10, step * 0.06, 30.0 - step))
        time.sleep(0.06)
    report(Progress(4, 4, 1.0, 1.0, 0.0))
    report(Progress(4, 4, 1.0, 1.1, 0.0))  # the final line once
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 6 and lines[-1].startswith("runs 4/4 stored, 100% of the work")
    assert "about 30 s to go" in lines[0]


# ---- the same grid, killed and resumed; on a separate scheduler ------------------------------


@pytest.mark.slow
def test_a_grid_killed_and_resumed_gives_the_rows_of_a_clean_run(tmp_path) -> None:
    path = grid_file(tmp_path, runs=2, steps=600, batch=1)
    clean = tmp_path / "clean"
    run_experiment(load_experiment(path), clean, workers=2)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "hitab_dsl.cli.main", "experiment", str(path), "--out",
               str(out), "--workers", "1"]
    process = subprocess.Popen(command, cwd=ROOT, start_new_session=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and len(list((out / "parts").rglob("*.parquet"))) < 3:
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
    before = len(list((out / "parts").rglob("*.parquet")))
    assert 3 <= before < 16
    resumed = subprocess.run(command + ["--resume"], cwd=ROOT, capture_output=True, text=True,
                             timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{before} run(s) already stored" in resumed.stderr
    assert _rows(out) == _rows(clean)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_grid_on_a_separate_scheduler_gives_the_embedded_cluster_s_rows(tmp_path) -> None:
    path = grid_file(tmp_path, runs=2, steps=400, batch=2)
    embedded = tmp_path / "embedded"
    run_experiment(load_experiment(path), embedded, workers=2)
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
        out = tmp_path / "out"
        states = []
        summary = run_experiment(load_experiment(path), out, scheduler=address,
                                 progress=states.append)
        assert summary.failed == 0 and summary.stored == 16
        assert _rows(out) == _rows(embedded)
        assert json.loads((out / "experiment.json").read_text())["cells"] == \
            json.loads((embedded / "experiment.json").read_text())["cells"]
    finally:
        for process in [*workers, scheduler]:
            process.kill()
            process.wait(timeout=30)


def test_the_docs_grid_example_loads_on_experiment_3(tmp_path) -> None:
    """docs/experiments.md's [grid] block, added to exp3.toml, is a grid that checks."""
    import re

    docs = (ROOT / "docs" / "experiments.md").read_text(encoding="utf-8")
    block = re.search(r"```toml\n(\[grid\]\n.*?)```", docs, re.S).group(1)
    source = ROOT / "library" / "forage" / "experiments" / "exp3.toml"
    text = source.read_text(encoding="utf-8").replace('"..', f'"{source.parent}/..')
    path = tmp_path / "exp3-docs-grid.toml"
    path.write_text(text + "\n" + block, encoding="utf-8")
    experiment = load_experiment(path)
    assert [f.name for f in experiment.grid.factors] == [
        "world.arena", "world.sight", "world.deposit.radius", "world.boxes",
        "treatments.behaviors", "treatments.four-level-hand.layout"]
    assert len(experiment.cells) == 64 and experiment.grid.max_cells == 400
    cell = experiment.cells[-1]
    assert cell.treatment("four-level-hand").layout == "Swarm625"
    assert [k.count for k in cell.treatment("swarm-hand").config.boxes] == [50, 2]


# Every [mechanics] option of the forage world (docs/fidelity.md), each swept over its default
# and the authors' code's value: the grid sets it, the cells run, and the rows say which.
MECHANICS = [("box_geometry", ["grows", "fixed"]), ("box_reference", ["edge", "corner"]),
             ("full_boxes_visible", [True, False]), ("collection", ["arrival", "release"]),
             ("start", ["uniform", "deposit"]), ("placement", ["clear", "anywhere"]),
             ("wall", ["slide", "turn"]), ("pulling", ["straight", "nudge"])]


def test_every_mechanics_option_sweeps_end_to_end(tmp_path) -> None:
    from hitab_dsl.worlds.config import Mechanics

    assert {key for key, _ in MECHANICS} >= {k for k in Mechanics.__dataclass_fields__
                                             if not k.endswith(("_diameter", "_radius"))}
    # One grid per option (crossing all eight would be 256 cells), each run end to end.
    for key, values in MECHANICS:
        assert getattr(Mechanics(), key) == values[0]  # the default first
        folder = tmp_path / key
        folder.mkdir()
        grid = f'[grid.world]\n"mechanics.{key}" = {json.dumps(values)}\n'
        path = grid_file(folder, runs=1, steps=60, batch=1, grid=grid)
        experiment = load_experiment(path)
        assert [cell.treatments[0].config.mechanics.__dict__[key]
                for cell in experiment.cells] == values
        summary = run_experiment(experiment, path.parent / "out", workers=1)
        assert summary.failed == 0 and summary.stored == 4, key
        rows = Store(path.parent / "out").rows()
        assert {r[f"world.mechanics.{key}"] for r in rows} == set(values), key


def test_report_after_the_runs_instead_of_a_next_line(tmp_path, capsys) -> None:
    """`--report` (what the demo uses): the report is written when the runs are done, and no
    "next: hitab report" line asks for what is then already done."""
    path = grid_file(tmp_path, runs=1, steps=50, grid="[grid.world]\nsight = [10.0, 20.0]\n")
    out = tmp_path / "out"
    assert main(["experiment", str(path), "--out", str(out), "--workers", "1",
                 "--report"]) == 0
    err = capsys.readouterr().err
    assert "next: hitab report" not in err and f"wrote {out / 'report.md'}" in err
    assert (out / "sweep-effect-1.png").exists()  # one factor: the effect as a line


def test_the_demo_s_animation_shows_boxes_delivered() -> None:
    """The demo's headline run (tools/bootstrap.sh, out/forage.gif) is long enough that boxes
    come in: run as the demo runs it, without drawing."""
    import re
    import subprocess

    script = (ROOT / "tools" / "bootstrap.sh").read_text(encoding="utf-8")
    line = next(l for l in script.splitlines() if "--layout Groups10x5 --steps" in l)
    steps = int(re.search(r"--steps (\d+)", line).group(1))
    result = subprocess.run([sys.executable, "-m", "hitab_dsl.cli.entry", "run",
                             str(LIBRARY / "worlds" / "exp1.toml"), "--library", str(LIBRARY),
                             "--layout", "Groups10x5", "--steps", str(steps)],
                            capture_output=True, text=True, timeout=300, cwd=ROOT)
    collected = int(re.search(r"collected: (\d+) box", result.stdout).group(1))
    assert result.returncode == 0 and collected > 0, result.stdout[-500:]
    help_text = subprocess.run(["bash", str(ROOT / "tools" / "bootstrap.sh"), "--help"],
                               capture_output=True, text=True, timeout=30).stderr
    assert "retrain" in help_text and "experiment 1" in help_text  # --help says what demo does


def test_specialize_yes_plans_the_compile_and_no_refuses_nothing(tmp_path, capsys,
                                                                 monkeypatch) -> None:
    """``--specialize yes`` writes out every forage treatment's pass even where its runs are
    few (the plan counts the compile it will cost on an empty cache); auto does not for runs
    this small; a choice outside auto/yes/no is a usage error."""
    monkeypatch.setenv("HITAB_CACHE_DIR", str(tmp_path / "passes"))
    path = grid_file(tmp_path)
    out = tmp_path / "out"
    assert main(["experiment", str(path), "--out", str(out), "--dry-run"]) == 0
    assert "compiling" not in capsys.readouterr().err
    assert main(["experiment", str(path), "--out", str(out), "--dry-run",
                 "--specialize", "yes"]) == 0
    assert "compiling" in capsys.readouterr().err
    assert main(["experiment", str(path), "--out", str(out), "--dry-run",
                 "--specialize", "no"]) == 0
    assert "compiling" not in capsys.readouterr().err
    assert main(["experiment", str(path), "--specialize", "always"]) == 2
    assert "'always' is not one of" in capsys.readouterr().err
