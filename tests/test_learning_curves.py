"""benchmarks/learning_curves.py --quick: the competence-curve benchmark runs end to end (one
lesson, two points of the curve), and on that one lesson the stays rule learns Goto from the
same demonstration better than the paper's (docs/training.md, "Measured")."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quick_learning_curves(tmp_path: Path, capsys) -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import learning_curves
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    out = tmp_path / "curves.json"
    assert learning_curves.main(["--quick", "--out", str(out), "--figures", str(tmp_path)]) == 0
    (result,) = json.loads(out.read_text())["results"]
    seed = result["seeds"]["1"]
    rules = ["paper", str(learning_curves.STAYS)]
    assert sorted(seed["training"]) == sorted(seed["corrections"]) == sorted(rules)
    for mode in ("training", "corrections"):
        for rule in rules:
            for n in ("5", "10"):
                row = seed[mode][rule][n]
                assert all(0 <= row[k] <= 1 for k in ("runs", "switches", "uniform"))
                assert row["examples"]["switch"] >= int(n)
    paper, stays = seed["training"]["paper"]["10"], seed["training"][rules[1]]["10"]
    # The very same demonstration (derived exactly from one trace of every decision).
    assert paper["examples"]["switch"] == stays["examples"]["switch"]
    assert stays["examples"]["default"] == 0 and stays["examples"]["stay"] > 0
    assert stays["runs"] > paper["runs"] and stays["runs"] >= 0.95
    assert seed["corrections"][rules[1]]["10"]["corrections"] <= learning_curves.CORRECTIONS
    table = capsys.readouterr().out
    assert "| Goto | paper |" in table and "| Goto | stays |" in table
    assert (tmp_path / "learning-curves-forage.png").stat().st_size > 1000
