"""What the research notebooks compute (hitab_dsl.notebook.studies): the experiments' runs and
statistics, and the seeds behind them."""

from __future__ import annotations

import numpy as np
import pytest

from hitab_dsl.engine.simulation import Simulation
from hitab_dsl.notebook import studies
from hitab_dsl.notebook.studies import Size
from hitab_dsl.notebook.where import library_folder


def test_notebook_04_runs_the_experiment_files_through_the_runner(tmp_path):
    """What notebook 04 shows is the experiments runner's: the file's treatments, stored runs,
    the report's series and tests."""
    report = studies.run_experiment("exp1", Size(runs=2, steps=60), out=tmp_path / "exp1",
                                    workers=1)
    assert [s.treatment for s in report.series] == ["swarm-hand", "groups-hand",
                                                    "swarm-trained", "groups-trained"]
    assert all(s.n == 2 and s.ticks == [0, 60] for s in report.series)
    assert len(report.tests) == 4 and report.steps == 60
    # A run is the runner's: rerun alone from the file's seed, it gives the same final count.
    from hitab_dsl.experiments import load_experiment

    spec = load_experiment(library_folder("forage") / "experiments" / "exp1.toml")
    treatment = spec.treatment("groups-hand")
    alone = Simulation(spec.library, treatment.config, layout=treatment.layout,
                       seed=spec.treatment_seed("groups-hand"), runs=[1])
    alone.run(60)
    assert int(alone.metric()[0, -1]) == report.series[1].finals[1]


def test_the_default_size_follows_the_environment(monkeypatch):
    monkeypatch.delenv(studies.SIZE_VARIABLE, raising=False)
    assert studies.default_size() == "small"
    monkeypatch.setenv(studies.SIZE_VARIABLE, "paper")
    assert studies.SIZES[studies.default_size()] == Size(100, 100_000)
    monkeypatch.setenv(studies.SIZE_VARIABLE, "huge")
    with pytest.raises(ValueError, match="is not a size; sizes are smoke, small"):
        studies.default_size()
