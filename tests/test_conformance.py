"""The conformance suite of docs/semantics.md: every fixture in tests/conformance, by glob.

Each fixture pins one rule (S1-S10) with a tiny library, a scripted feature sequence and the
expected stack (and behaviors, flags, feature vectors, world calls) of every tick; see
:mod:`hitab_dsl.runtime.conformance` for the format.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.runtime.conformance import (
    RULES, execute, fixture_paths, library_from_text, load_fixture, main, run_all, run_fixture)
from hitab_dsl.runtime.interpreter import ReferenceInterpreter
from hitab_dsl.runtime.predicates import states_of
from hitab_dsl.runtime.scripted import ScriptedWorld

CONFORMANCE = Path(__file__).parent / "conformance"
FIXTURES = fixture_paths(CONFORMANCE)
REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("path", FIXTURES, ids=[p.stem for p in FIXTURES])
def test_fixture(path: Path) -> None:
    result = run_fixture(load_fixture(path))
    assert result.passed, result.describe()


def test_every_rule_has_at_least_two_fixtures() -> None:
    counts = Counter(load_fixture(p).rule for p in FIXTURES)
    thin = {rule: counts[rule] for rule in RULES if counts[rule] < 2}
    assert not thin, f"rules with fewer than two fixtures: {thin}"


def test_fixtures_libraries_are_clean() -> None:
    """A fixture's library has no errors; warnings are allowed (tiny HFAs have dead ends)."""
    for path in FIXTURES:
        library = library_from_text(load_fixture(path).source)
        assert library.ok, (path.name, [d.message for d in library.errors])


# ---- the runner -------------------------------------------------------------------------------


def _broken_copy(tmp_path: Path) -> Path:
    source = CONFORMANCE / "S4-enter-restarts-child.toml"
    text = source.read_text().replace('stack = ["A", "M1", "L0"]', 'stack = ["A", "M1", "L1"]')
    assert text != source.read_text()
    (tmp_path / source.name).write_text(text)
    shutil.copy(CONFORMANCE / "S3-first-match-wins.toml", tmp_path)
    return tmp_path


def test_table_reports_the_first_mismatch(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main([str(_broken_copy(tmp_path))]) == 1
    out = capsys.readouterr().out
    lines = {line.split()[0]: line for line in out.splitlines() if line.strip()}
    assert lines["S3"].split()[1:4] == ["1", "1", "0"]
    assert lines["S4"].split()[1:4] == ["1", "0", "1"]
    assert "tick 2 agent 0: stack expected ('A', 'M1', 'L1'), got ('A', 'M1', 'L0')" in lines["S4"]


def test_table_passes_and_exits_zero(capsys: pytest.CaptureFixture) -> None:
    assert main([str(CONFORMANCE)]) == 0
    out = capsys.readouterr().out
    for rule in RULES:
        assert any(line.startswith(rule + " ") for line in out.splitlines()), rule


def test_module_runs_as_a_program() -> None:
    done = subprocess.run([sys.executable, "-m", "hitab_dsl.runtime.conformance"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[0].split() == ["rule", "fixtures", "passed", "failed",
                                                   "first", "mismatch"]


def test_a_malformed_fixture_fails_with_its_reason(tmp_path: Path) -> None:
    text = (CONFORMANCE / "S7-once-runs-once.toml").read_text().replace(
        'behavior = "Grab"\nacts', 'behaviour = "Grab"\nacts', 1)
    (tmp_path / "S7-typo.toml").write_text(text)
    (result,) = run_all(tmp_path)
    assert not result.passed and "unknown key(s) behaviour" in (result.error or "")


def test_a_fixture_named_for_another_rule_is_refused(tmp_path: Path) -> None:
    shutil.copy(CONFORMANCE / "S7-once-runs-once.toml", tmp_path / "S6-misfiled.toml")
    (result,) = run_all(tmp_path)
    assert "must start with `S7-`" in (result.error or "")


# ---- checks the fixture format cannot state ---------------------------------------------------


def test_s1_every_decision_reads_the_world_before_any_act() -> None:
    """S1: per tick, all feature reads (both agents, all levels), then the acts, then advance."""
    fixture = load_fixture(CONFORMANCE / "S1-snapshot-two-agents.toml")
    _, world = execute(fixture)
    phases = {"feature": 0, "act": 1, "advance": 2}
    for tick in range(len(fixture.ticks)):
        events = [e for e in world.log if e[1] == tick]
        order = [phases[e[0]] for e in events]
        assert order == sorted(order) and order[-1] == 2 and order.count(2) == 1, events
        assert {e[3] for e in events if e[0] == "feature"} == {(0,), (1,)}


def test_s9_sampled_states_follow_numpy_draws_by_hand() -> None:
    """The S9 sampling fixture, recomputed: u from default_rng(SeedSequence(3)); states in
    declaration order A, B, C with cumulative probabilities 0.3, 0.8, 1.0."""
    fixture = load_fixture(CONFORMANCE / "S9-sampling-seeded.toml")
    rng = np.random.default_rng(np.random.SeedSequence(3))
    cumulative = {"A": 0.3, "B": 0.8, "C": 1.0}
    by_hand = []
    for _ in fixture.ticks:
        u = rng.random()
        by_hand.append(next(s for s, c in cumulative.items() if c > u))
    assert [t.expect[0].stack for t in fixture.ticks] == [(s,) for s in by_hand]
    records, _ = execute(fixture)
    assert [s[0] for s in states_of(records, 0)] == by_hand


def test_s10_a_seed_sequence_is_the_same_as_its_integer() -> None:
    fixture = load_fixture(CONFORMANCE / "S10-reproducible-three-levels.toml")
    library = library_from_text(fixture.source)

    def run(seed: int | np.random.SeedSequence) -> list:
        interpreter = ReferenceInterpreter(library, fixture.top,
                                           ScriptedWorld(fixture.script()), seed=seed)
        return interpreter.run(len(fixture.ticks))

    assert run(5) == run(np.random.SeedSequence(5))
    assert run(5) != run(6)
