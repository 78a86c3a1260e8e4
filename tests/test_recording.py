"""Recording rules (hitab_dsl.learning.recording): what each records, deriving one rule's
examples from another's, rules in trace headers, `hitab train --recording` and refusing to
mix rules; and the learned decision by name (session.decide)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.cli.main import main
from hitab_dsl.learning import traces as tr
from hitab_dsl.learning.examples import ExampleKind as K
from hitab_dsl.learning.ranges import column_ranges
from hitab_dsl.learning.recorder import record
from hitab_dsl.learning.recording import (
    EVERY_DECISION,
    PAPER,
    STAYS,
    RecordingError,
    RecordingRule,
    RuleState,
    derive,
)
from hitab_dsl.model import load_library
from hitab_dsl.runtime.session import TrainingSession

# The issue's thermostat: heat when it is cold (under 0.35), stop when it is warm (over 0.65).
THERMOSTAT = """\
behavior Heat;
behavior Idle;
feature Temperature: continuous [0, 1];

hfa Thermostat {
    features temp = Temperature;
    start state Off: Idle;
    state On: Heat;
}
"""
LOW, HIGH = 0.35, 0.65


class Room:
    """Warms by 0.01 a tick while heating, cools by 0.01 otherwise (plus a wobble, so no two
    ticks read alike)."""

    name = "room"
    agent_count = 1

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)
        self.temp = 0.5
        self.heating = False

    def feature(self, name, arguments, agents):
        return np.full(len(agents), self.temp)

    def act(self, behavior, arguments, agents):
        self.heating = behavior == "Heat"

    def advance(self):
        self.temp += (0.01 if self.heating else -0.01) + float(self.rng.uniform(-0.002, 0.002))


def thermostat_teacher(state: str, temp: float) -> str:
    if state == "Off":
        return "On" if temp < LOW else "Off"
    return "Off" if temp > HIGH else "On"


@pytest.fixture(scope="module")
def thermostat(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("thermostat")
    (folder / "thermostat.hfa").write_text(THERMOSTAT, encoding="utf-8")
    lib = load_library(folder)
    assert lib.ok, lib.errors
    return folder, lib


def demonstrate(lib, recording, switches: int = 8, seed: int = 0) -> TrainingSession:
    session = TrainingSession(lib, "Thermostat", Room(seed), recording=recording)
    while sum(e.kind is K.SWITCH for e in session.examples) < switches:
        wanted = thermostat_teacher(session.state, session.observe()["temp"])
        session.step(None if wanted == session.state else wanted)
    return session.learn()


def threshold(session: TrainingSession, state: str) -> float:
    """Where the learned tree of ``state`` stops keeping it (a scan over [0, 1]): Off turns
    the heating on below it, On turns it off above it."""
    grid = np.linspace(0, 1, 2001)
    chosen = np.array(session.decide_many(state, grid[:, None]))
    if state == "Off":
        return float(grid[np.flatnonzero(chosen == "On")].max())
    return float(grid[np.flatnonzero(chosen == "Off")].min())


def test_the_paper_rule_learns_halfway_the_stays_rule_where_the_teacher_switches(thermostat):
    _, lib = thermostat
    paper = demonstrate(lib, "paper")
    # Off's examples: "go On" at 0.35 and "stay Off" (defaults) at 0.65: the split is halfway.
    assert abs(threshold(paper, "Off") - 0.5) < 0.03 and abs(threshold(paper, "On") - 0.5) < 0.03
    stays = demonstrate(lib, "stays")
    assert abs(threshold(stays, "Off") - LOW) < 0.02, threshold(stays, "Off")
    assert abs(threshold(stays, "On") - HIGH) < 0.02, threshold(stays, "On")
    kinds = {k: sum(e.kind is k for e in stays.examples) for k in K}
    assert kinds[K.SWITCH] == 8 and kinds[K.DEFAULT] == 0 and 8 < kinds[K.STAY] <= 8 * 5


def test_paper_rule_state_is_the_record_function() -> None:
    rng = np.random.default_rng(3)
    follow = RuleState(PAPER)
    state = "A"
    for tick in range(300):
        chosen = str(rng.choice(["A", "B", "C"], p=[0.7, 0.2, 0.1]))
        once, correction = bool(rng.random() < 0.2), bool(rng.random() < 0.1)
        tick += int(rng.random() < 0.1)  # gaps (testing mode) change nothing for this rule
        got = [(s, t, k) for s, t, k, at, _ in follow.decide(tick, state, chosen, {"x": 1.0},
                                                              once=once, correction=correction)]
        assert got == record(state, chosen, {"x": 1.0}, once=once, correction=correction)
        state = chosen


def test_stays_rule_first_moved_cap_before_and_corrections() -> None:
    ranges = {"x": tr_range()}
    follow = RuleState(RecordingRule("stays", moved=0.1, cap=3, before=True), ranges)

    def kept(tick: int, x: float, state: str = "A"):
        return [(s, t, k.value, at) for s, t, k, at, _ in
                follow.decide(tick, state, state, {"x": x}, once=False)]

    assert kept(0, 0.50) == [("A", "A", "stay", 0)]  # the first kept tick of a stay
    assert kept(1, 0.55) == []  # moved 5% of the range: not yet
    assert kept(2, 0.61) == [("A", "A", "stay", 2)]  # 11%
    assert kept(3, 0.80) == [("A", "A", "stay", 3)]
    assert kept(4, 0.99) == []  # the cap: three per stay
    switch = follow.decide(5, "A", "B", {"x": 0.2}, once=False)
    # The last kept tick (4) first, beyond the cap; no default at the switch.
    assert [(s, t, k.value, at) for s, t, k, at, _ in switch] == [
        ("A", "A", "stay", 4), ("A", "B", "switch", 5)]
    assert kept(6, 0.2, "B") == [("B", "B", "stay", 6)]
    # A gap in the ticks (testing mode ran in between) ends the stay: no "before" after it.
    correction = follow.decide(9, "B", "C", {"x": 0.3}, once=False, correction=True)
    assert [(s, t, k.value) for s, t, k, _, _ in correction] == [
        ("B", "C", "correction"), ("C", "C", "default")]
    # A once state keeps no stays; "no, stay here" is one correction.
    assert follow.decide(10, "C", "C", {"x": 0.3}, once=True) == []
    assert [(s, t, k.value) for s, t, k, _, _ in follow.decide(
        11, "C", "C", {"x": 0.3}, once=False, correction=True)] == [("C", "C", "correction")]
    # Into a state that has shown stays (A), or has its default already (C), a correction
    # records itself alone: a default there would say "stay" where the teacher just left.
    for tick, (source, target) in enumerate((("C", "A"), ("A", "C")), start=13):
        assert [(s, t, k.value) for s, t, k, _, _ in follow.decide(
            tick, source, target, {"x": 0.4}, once=False, correction=True)] == [
            (source, target, "correction")]


def tr_range():
    from hitab_dsl.learning.ranges import ColumnRange

    return ColumnRange("x", "continuous", 0.0, 1.0)


def test_rules_as_text_and_json_and_their_errors() -> None:
    for rule in (PAPER, STAYS, EVERY_DECISION, RecordingRule("stays", moved=0.05, cap=8),
                 RecordingRule.parse("custom(tool=mine, rate=10)")):
        assert RecordingRule.parse(str(rule)) == rule
        assert RecordingRule.from_json(json.loads(json.dumps(rule.to_json()))) == rule
    assert RecordingRule.parse("stays(cap=8)") == RecordingRule(
        "stays", moved=STAYS.moved, cap=8, every=STAYS.every, before=STAYS.before)
    for bad, message in (("stay", "did you mean `stays`"), ("stays(cap=-1)", "whole number"),
                         ("stays(moved=2)", "in [0, 1]"), ("stays(cpa=3)", "did you mean `cap`"),
                         ("paper(cap=3)", "the `paper` rule has no `cap`"),
                         ("stays(cap)", "name=value"), ("stays(cap=1, cap=2)", "given twice"),
                         ("stays(before=maybe)", "true or false")):
        with pytest.raises(RecordingError, match=message.replace("(", r"\(").replace(
                ")", r"\)").replace("[", r"\[").replace("]", r"\]")):
            RecordingRule.parse(bad)


def test_derive_is_exact(thermostat) -> None:
    _, lib = thermostat
    hfa = lib.hfa("Thermostat")
    once = {s: False for s in hfa.states}
    full = demonstrate(lib, EVERY_DECISION, switches=10, seed=4)
    for rule in (PAPER, STAYS, RecordingRule("stays", moved=0.02, cap=2, before=False)):
        direct = demonstrate(lib, rule, switches=10, seed=4)
        derived = derive(full.examples, rule, source=EVERY_DECISION, once=once,
                         ranges=column_ranges(hfa))

        def rows(examples):
            return [(e.id, e.tick, e.source, e.target, e.kind, e.features) for e in examples]
        assert rows(derived) == rows(direct.examples), rule
    # The paper rule's examples from any rule's; nothing else from a sampled trace.
    stays = demonstrate(lib, STAYS, switches=10, seed=4)
    paper = demonstrate(lib, PAPER, switches=10, seed=4)
    assert [(e.tick, e.source, e.target, e.kind) for e in derive(
        stays.examples, PAPER, source=STAYS, once=once)] == [
        (e.tick, e.source, e.target, e.kind) for e in paper.examples]
    with pytest.raises(RecordingError, match="every decision"):
        derive(paper.examples, STAYS, source=PAPER, once=once)


def test_traces_record_their_rule_and_train_refuses_to_mix(thermostat, tmp_path: Path,
                                                           capsys) -> None:
    folder, lib = thermostat
    paths = {}
    for rule in ("paper", "stays", str(EVERY_DECISION)):
        session = demonstrate(lib, rule, switches=10, seed=2)
        paths[rule] = tmp_path / f"{rule.split('(')[0]}-{len(paths)}.jsonl"
        session.write_trace(paths[rule])
        header, _, problems = tr.read_trace(paths[rule], lib)
        assert not problems and header.recording == RecordingRule.parse(rule)
        written = json.loads(paths[rule].read_text().splitlines()[0])
        if rule == "paper":  # version 1, which means the paper's rule: what earlier releases wrote
            assert written["version"] == 1 and "recording" not in written
        else:
            assert written["version"] == 2
            assert written["recording"] == RecordingRule.parse(rule).to_json()

    def train(*args: str) -> tuple[int, str]:
        out = tmp_path / "out.hfa"
        out.unlink(missing_ok=True)
        code = main(["train", str(folder), "--hfa", "Thermostat", "-o", str(out), *args])
        return code, capsys.readouterr().err

    code, err = train("--traces", str(paths["paper"]), str(paths["stays"]))
    assert code == 1 and "error[T113]" in err and "recorded by different rules" in err
    assert "--recording paper" in err
    code, err = train("--traces", str(paths["paper"]), str(paths["stays"]), "--mix-recordings")
    assert code == 0 and "warning[WT113]" in err
    code, err = train("--traces", str(paths["paper"]), str(paths["stays"]),
                      "--recording", "paper")
    assert code == 0 and "T113" not in err
    code, err = train("--traces", str(paths["paper"]), "--recording", "stays")
    assert code == 1 and "error[T114]" in err and "every decision" in err
    # From a trace of every decision, any rule: the trained file is what that rule recording
    # directly gives.
    code, _ = train("--traces", str(paths[str(EVERY_DECISION)]), "--recording", "stays")
    assert code == 0
    via = (tmp_path / "out.hfa").read_text()
    direct = tmp_path / "direct.jsonl"
    demonstrate(lib, "stays", switches=10, seed=2).write_trace(direct)
    assert train("--traces", str(direct))[0] == 0
    strip = [line for line in via.splitlines() if "sha256:" not in line]
    assert strip == [line for line in (tmp_path / "out.hfa").read_text().splitlines()
                     if "sha256:" not in line]
    assert train("--traces", str(direct), "--recording", "stay")[0] == 2


def test_version_1_traces_read_as_the_paper_rule(thermostat, tmp_path: Path) -> None:
    _, lib = thermostat
    session = demonstrate(lib, "paper", switches=4)
    path = tmp_path / "v1.jsonl"
    session.write_trace(path)  # the paper rule's traces are written as version 1
    lines = path.read_text().splitlines()
    head = json.loads(lines[0])
    assert head["version"] == 1 and "recording" not in head
    header, examples, problems = tr.read_trace(path, lib)
    assert not problems and header.recording == PAPER and header.version == 1
    stay = json.loads(lines[1])
    stay["kind"] = "stay"
    path.write_text("\n".join([json.dumps(head, sort_keys=True), json.dumps(stay)]) + "\n")
    (problem,) = tr.read_trace(path, lib)[2]
    assert problem.code == "T138" and "version 2" in problem.hint


def test_decide_by_name(thermostat) -> None:
    _, lib = thermostat
    session = demonstrate(lib, "stays")
    decision = session.decide("Off", {"temp": 0.2})
    assert decision.next == "On" and decision.by == "tree" and decision.distribution == {"On": 1.0}
    assert session.decide("On", {"temp": 0.5}).next == "On"
    # The same as what the running session is about to do.
    for _ in range(40):
        f = session.observe()
        assert session.decide(session.state, f).next == session.upcoming()
        session.testing().step()
    with pytest.raises(ValueError, match="did you mean `Off`"):
        session.decide("Of", {"temp": 0.2})
    with pytest.raises(ValueError, match="not a feature column"):
        session.decide("Off", {"temperature": 0.2})
    with pytest.raises(ValueError, match="no value for feature column"):
        session.decide("Off", {})
    with pytest.raises(ValueError, match="not a number"):
        session.decide("Off", {"temp": "warm"})
    fresh = TrainingSession(lib, "Thermostat", Room())
    assert fresh.decide("On", {"temp": 0.9}) == type(decision)("On", {"On": 1.0}, "stay")


def test_traces_header_command(thermostat, tmp_path: Path, capsys) -> None:
    """Another program writes a trace: the header from `hitab traces header`, then its own
    example lines; `hitab train` takes it."""
    folder, lib = thermostat
    assert main(["traces", "header", "--library", str(folder), "--hfa", "Thermostat",
                 "--recording", "paper", "--world", "room"]) == 0
    header = capsys.readouterr().out
    lines = [header.strip()]
    for i, (source, target, temp) in enumerate([("Off", "On", 0.34), ("On", "On", 0.34),
                                                 ("On", "Off", 0.66), ("Off", "Off", 0.66)]):
        lines.append(json.dumps({"id": i, "tick": 10 * (i // 2), "agent": 0,
                                 "hfa": "Thermostat", "bindings": {}, "from": source,
                                 "to": target, "features": {"temp": temp},
                                 "kind": "switch" if source != target else "default"}))
    trace = tmp_path / "theirs.jsonl"
    trace.write_text("\n".join(lines) + "\n")
    assert main(["traces", "check", "--library", str(folder), str(trace)]) == 0
    assert main(["train", str(folder), "--hfa", "Thermostat", "--traces", str(trace),
                 "-o", str(tmp_path / "t.hfa")]) == 0
    out = tmp_path / "header.jsonl"
    assert main(["traces", "header", "--library", str(folder), "--hfa", "Thermostat",
                 "-o", str(out)]) == 0
    assert json.loads(out.read_text())["recording"] == {"rule": "custom"}
    assert main(["traces", "header", "--library", str(folder), "--hfa", "Thermostat",
                 "-o", str(out)]) == 1  # never over an existing file
    assert main(["traces", "header", "--library", str(folder), "--hfa", "Thermo"]) == 2
    assert main(["traces", "header", "--library", str(folder), "--hfa", "Thermostat",
                 "--recording", "sometimes"]) == 2


# ---- a library ready to be trained, and a trace another program writes -----------------------

READY = THERMOSTAT.replace("    state On: Heat;\n", "    state On: Heat;\n\n"
                           "    from Off learned;\n    from On learned;\n")


def test_a_library_awaiting_training_validates_strictly(tmp_path: Path, capsys) -> None:
    bare, ready = tmp_path / "bare", tmp_path / "ready"
    for folder, text in ((bare, THERMOSTAT), (ready, READY)):
        folder.mkdir()
        (folder / "thermostat.hfa").write_text(text, encoding="utf-8")
    # Without the marks: an unused feature, a state never left, a state never entered.
    assert main(["validate", "--strict", str(bare)]) == 1
    warned = capsys.readouterr().err
    assert all(code in warned for code in ("W212", "W221", "W222"))
    assert main(["validate", "--strict", str(ready)]) == 0
    assert "warning[" not in capsys.readouterr().err
    assert main(["fmt", str(ready)]) == 0  # the formatter keeps the marks as they are written
    assert "    from Off learned;\n    from On learned;\n}" in (ready / "thermostat.hfa").read_text()
    assert main(["fmt", "--check", str(ready)]) == 0
    # One block per state: a mark and rules for the same state is the usual E220.
    (ready / "twice.hfa").write_text(READY.replace("Thermostat", "Twice").replace(
        "from On learned;", "from On learned;\n    from On { temp > 0.5 -> Off; }"))
    assert main(["validate", str(ready)]) == 1
    assert "error[E220]" in capsys.readouterr().err
    (ready / "twice.hfa").unlink()


def test_another_program_writes_a_trace_hitab_train_takes(tmp_path: Path, capsys) -> None:
    """docs/training.md section 5: the header from `hitab traces header`, then one example per
    line, as a program with its own way of recording would write them."""
    (tmp_path / "thermostat.hfa").write_text(READY, encoding="utf-8")
    trace = tmp_path / "mine.jsonl"
    assert main(["traces", "header", "--library", str(tmp_path), "--hfa", "Thermostat",
                 "--recording", "custom(tool=sweep, step=0.05)", "-o", str(trace)]) == 0
    capsys.readouterr()
    rows, tick = [], 0
    for state in ("Off", "On"):
        for temp in np.arange(0.0, 1.0001, 0.05):
            rows.append({"id": len(rows), "tick": tick, "agent": 0, "hfa": "Thermostat",
                         "bindings": {}, "from": state,
                         "to": thermostat_teacher(state, float(temp)),
                         "features": {"temp": float(temp)}, "kind": "switch"})
            tick += 1
    with trace.open("a", encoding="utf-8") as out:
        out.writelines(json.dumps(row) + "\n" for row in rows)
    assert main(["traces", "check", str(trace), "--library", str(tmp_path)]) == 0
    assert main(["train", str(tmp_path), "--hfa", "Thermostat", "--traces", str(trace),
                 "--replace"]) == 0
    text = (tmp_path / "thermostat.hfa").read_text()
    assert "from Off learned {" in text and "from On learned {" in text
    assert "learned;" not in text  # both states trained: the marks give way to the trees
    assert main(["validate", "--strict", str(tmp_path)]) == 0
    trained = load_library(tmp_path).hfa("Thermostat")
    assert set(trained.learned) == {"Off", "On"} and not trained.awaiting
