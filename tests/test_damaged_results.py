"""Experiment inputs and results read through one reader (hitab_dsl/reading.py): an
experiment file that is a FIFO, a device or huge is a located error, never a hang or a
traceback; a damaged Parquet part or manifest is named, moved aside on --resume (never
deleted) and its runs run again; `hitab report` refuses it unless --skip-damaged; --out never
lands among a library's sources or traces. BAD-INPUTS.md 52, 53, 55.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.experiments.run import ExperimentError, run_experiment
from hitab_dsl.experiments.spec import load_experiment
from hitab_dsl.experiments.store import Store

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "forage"


def small_file(folder: Path) -> Path:
    path = folder / "small.toml"
    path.write_text(f'''
name = "small"
library = "{LIBRARY}"
runs = 2
steps = 60
seed = 3
sample_every = 20
batch = 1

[[treatments]]
name = "swarm"
world = "{LIBRARY / 'worlds' / 'exp1.toml'}"
layout = "Swarm50"

[[treatments]]
name = "groups"
world = "{LIBRARY / 'worlds' / 'exp1.toml'}"
layout = "Groups10x5"

[[comparisons]]
a = "groups"
b = "swarm"
''', encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> tuple[Path, Path]:
    """(the experiment file, a results folder of its 4 runs, one part each)."""
    folder = tmp_path_factory.mktemp("stored")
    path = small_file(folder)
    run_experiment(load_experiment(path), folder / "out", workers=1)
    return path, folder / "out"


def _copy(stored: tuple[Path, Path], tmp_path: Path) -> tuple[Path, Path]:
    path, out = stored
    shutil.copytree(out, tmp_path / "out")
    return path, tmp_path / "out"


def _damage(part: Path, how: str) -> None:
    data = part.read_bytes()
    if how == "truncated":
        part.write_bytes(data[: len(data) // 2])
    elif how == "zero-length":
        part.write_bytes(b"")
    elif how == "foreign bytes":
        part.write_bytes(b"this is a note someone saved here\n" * 20)
    elif how == "wrong schema":
        pq.write_table(pa.table({"treatment": ["swarm"], "run": ["zero"]}), part)


@pytest.mark.parametrize("how, why", [("truncated", "truncated or not Parquet"),
                                      ("zero-length", "is empty"),
                                      ("foreign bytes", "not a Parquet file"),
                                      ("wrong schema", "has another schema")])
def test_a_damaged_part_is_named_refused_by_report_and_rerun_by_resume(stored, tmp_path, capsys,
                                                                       how, why) -> None:
    path, out = _copy(stored, tmp_path)
    part = sorted((out / "parts").glob("groups-*.parquet"))[0]
    _damage(part, how)
    # The report names the part and refuses; --skip-damaged reports from the rest, saying so.
    assert main(["report", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"{part}: damaged: " in err and why in err and "Traceback" not in err
    assert "--skip-damaged" in err
    assert main(["report", str(out), "--skip-damaged"]) == 0
    captured = capsys.readouterr()
    assert "left out, damaged" in captured.err and str(part) in captured.err
    assert "Left out, damaged" in (out / "report.md").read_text(encoding="utf-8")
    # --resume names it, moves it aside (never deletes it) and runs its runs again.
    damaged_bytes = part.read_bytes()
    assert main(["experiment", str(path), "--out", str(out), "--resume", "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert f"damaged: {part}" in err and "moved to" in err and "Traceback" not in err
    moved = out / "damaged" / "parts" / part.name
    assert moved.read_bytes() == damaged_bytes and Store(out).damaged() == []
    rows = Store(out).rows(include_failed=False)
    assert sorted((r["treatment"], r["run"]) for r in rows) == [
        ("groups", 0), ("groups", 1), ("swarm", 0), ("swarm", 1)]
    assert main(["report", str(out)]) == 0


def test_a_damaged_manifest_is_named(stored, tmp_path, capsys) -> None:
    path, out = _copy(stored, tmp_path)
    (out / "experiment.json").write_text('{"experiment": "small", "steps":', encoding="utf-8")
    assert main(["report", str(out)]) == 1
    err = capsys.readouterr().err
    assert "experiment.json: is not JSON" in err and "Traceback" not in err
    with pytest.raises(ExperimentError, match="experiment.json: is not JSON"):
        run_experiment(load_experiment(path), out, resume=True, workers=1)
    assert (out / "experiment.json").exists()  # left as it was


@pytest.mark.parametrize("make", ["fifo", "device", "huge", "not utf-8"])
def test_an_experiment_file_that_is_not_a_small_text_file_is_refused(tmp_path, make) -> None:
    path = tmp_path / "exp.toml"
    if make == "fifo":
        os.mkfifo(path)
    elif make == "device":
        path = Path("/dev/zero")
    elif make == "huge":
        path.write_bytes(b"# " + b"x" * (2 * 1024 * 1024) + b"\n")
    else:
        path.write_bytes(b'name = "\xff\xfe"\n')
    # In a subprocess: a hang (a FIFO with no writer) or a memory blow-up would fail the test by
    # its timeout, not take the suite down.
    result = subprocess.run([sys.executable, "-m", "hitab_dsl.cli.main", "experiment",
                             str(path), "--out", str(tmp_path / "out")], capture_output=True,
                            text=True, timeout=60, cwd=ROOT)
    assert result.returncode == 1, result.stderr
    assert "X100" in result.stderr and "Traceback" not in result.stderr
    expected = {"fifo": "FIFO", "device": "character device", "huge": "larger than the limit",
                "not utf-8": "not UTF-8"}[make]
    assert expected in result.stderr
    assert not (tmp_path / "out").exists()


def test_out_is_never_a_library_folder_or_a_trace_folder(stored, tmp_path, capsys) -> None:
    path, _ = stored
    library = tmp_path / "forage"
    shutil.copytree(LIBRARY, library, ignore=shutil.ignore_patterns("experiments"))
    before = sorted(p.name for p in library.iterdir())
    for folder in (library, library / "traces"):
        assert main(["experiment", str(path), "--out", str(folder), "--workers", "1"]) == 1
        err = capsys.readouterr().err
        assert "results are not written among them" in err and "Traceback" not in err
    assert sorted(p.name for p in library.iterdir()) == before
    assert not (library / "experiment.json").exists()
    with pytest.raises(ExperimentError, match="library sources"):
        run_experiment(load_experiment(path), library, workers=1)
