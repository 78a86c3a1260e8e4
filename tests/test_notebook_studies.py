"""What the research notebooks compute (hitab_dsl.notebook.studies): the experiments' runs and
statistics, and the seeds behind them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from hitab_dsl.engine.simulation import Simulation
from hitab_dsl.model import load_library
from hitab_dsl.notebook import studies
from hitab_dsl.notebook.studies import ExperimentResult, Size, Treatment
from hitab_dsl.notebook.where import library_folder
from hitab_dsl.worlds.config import load_world_config


def result_of(finals: dict[Treatment, list[int]], experiment: str = "exp1") -> ExperimentResult:
    """A result whose runs end on ``finals`` (a flat series before the last step)."""
    collected = {t: np.array([[0, v] for v in values]) for t, values in finals.items()}
    return ExperimentResult(experiment, Size(len(next(iter(finals.values()))), 2), 0, collected)


def test_the_final_step_tests_are_welch_t_tests_bonferroni_corrected():
    swarm, groups = Treatment("exp1", "Swarm50"), Treatment("exp1", "Groups10x5")
    swarm_t, groups_t = Treatment("exp1", "Swarm50", True), Treatment("exp1", "Groups10x5", True)
    finals = {swarm: [3, 4, 5, 4, 3], groups: [8, 9, 7, 9, 8], swarm_t: [4, 4, 4, 4, 4],
              groups_t: [4, 4, 4, 4, 4]}
    tests = {(t.a, t.b): t for t in studies.final_tests(result_of(finals))}
    assert set(tests) == set(studies.comparisons("exp1")) and len(tests) == 4
    first = tests[(swarm, groups)]
    welch = stats.ttest_ind(finals[swarm], finals[groups], equal_var=False)
    assert first.t == pytest.approx(welch.statistic)
    assert first.p_corrected == pytest.approx(min(1.0, welch.pvalue * 4))  # four tests
    assert first.significant and first.mean_b - first.mean_a == pytest.approx(4.4)
    low, high = first.difference_ci
    assert low < 4.4 < high and low > 0
    same = tests[(swarm_t, groups_t)]  # two constant, equal samples: no test, not significant
    assert math.isnan(same.t) and not same.significant
    html = studies.tests_table(list(tests.values()))
    assert html.count("<tr>") == 5 and "Swarm50 (hand-coded)" in html


def test_runs_are_reproducible_alone_and_no_two_treatments_share_seeds():
    result = studies.run_experiment("exp1", Size(runs=2, steps=60), seed=5)
    assert set(result.collected) == set(studies.EXPERIMENTS["exp1"])
    assert all(runs.shape == (2, 60) for runs in result.collected.values())
    # Treatment 1 (Groups10x5, hand-coded) took run indices 2 and 3 of master seed 5.
    groups = studies.EXPERIMENTS["exp1"][1]
    lib = load_library(library_folder("forage"))
    config = load_world_config(library_folder("forage") / "worlds" / "exp1.toml")
    alone = Simulation(lib, config, layout=groups.layout, seed=5, runs=[3])
    alone.run(60)
    np.testing.assert_array_equal(alone.metric()[0], result.collected[groups][1])
    assert result.engines[groups] in ("batched", "reference")


def test_the_default_size_follows_the_environment(monkeypatch):
    monkeypatch.delenv(studies.SIZE_VARIABLE, raising=False)
    assert studies.default_size() == "small"
    monkeypatch.setenv(studies.SIZE_VARIABLE, "paper")
    assert studies.SIZES[studies.default_size()] == Size(100, 100_000)
    monkeypatch.setenv(studies.SIZE_VARIABLE, "huge")
    with pytest.raises(ValueError, match="is not a size; sizes are smoke, small"):
        studies.default_size()


def test_the_collected_figure_has_a_line_per_treatment():
    swarm, groups = Treatment("exp1", "Swarm50"), Treatment("exp1", "Groups10x5")
    figure = studies.collected_figure(result_of({swarm: [1, 2], groups: [3, 5]}))
    ax = figure.axes[0]
    assert [line.get_label() for line in ax.get_lines()] == [swarm.label, groups.label]
