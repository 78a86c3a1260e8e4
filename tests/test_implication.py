"""W219's test: which conditions imply which (hitab_dsl/model/implication.py), as a table.

Each row is (earlier rule's condition, later rule's condition, whether the later one can never
fire). The warning must be right whenever it is given (no row may warn wrongly), and it must
catch the looser-threshold case docs/language.md describes.
"""

from __future__ import annotations

import pytest

from hitab_dsl.model import load_library

HEADER = """\
behavior F;
feature Dist: continuous;
feature Angle: angle;
feature Near: boolean;
feature Far: boolean;
feature Color: categorical {red, green, blue};
flag seen;
hfa H {
    features Dist, Angle, Near, Far, Color;
    start state A: F;
    state B: F;
    from B { true -> A; }
    from A {
"""

ROWS = [
    ("Dist < 5", "Dist < 3", True),
    ("Dist < 5", "Dist <= 5", False),
    ("Dist <= 5", "Dist < 5", True),
    ("Dist <= 5", "Dist == 5", True),
    ("Dist > 2", "Dist >= 2", False),
    ("Dist > 2 and Dist < 8", "Dist > 3 and Dist < 7", True),
    ("Dist > 3 and Dist < 7", "Dist > 2 and Dist < 8", False),
    ("Dist < 5", "Dist < 3 and Near", True),
    ("Dist < 5 and Near", "Dist < 3", False),
    ("Dist < 5 or Near", "Near and Far", True),
    ("Dist < 5 or Near", "Dist < 3 or Near", True),
    ("Dist < 3 or Near", "Dist < 5 or Near", False),
    ("Angle > 0.5", "Angle > 1", True),
    ("Dist < 5", "Angle < 3", False),
    ("Near", "Near == true", True),
    ("Near", "not Near", False),
    ("not Near", "Near == false", True),
    ("Near != true", "not Near", True),
    ("Color in {red, green}", "Color == red", True),
    ("Color == red", "Color in {red, green}", False),
    ("Color != blue", "Color in {red, green}", True),
    ("Color != blue", "Color == blue", False),
    ("raised(seen)", "raised(seen) and Near", True),
    ("raised(seen) and Near", "raised(seen)", False),
    ("Dist != 3", "Dist < 2", False),  # a number's != is opaque: never claimed
    ("true", "Near", True),
    ("false", "Near", False),
    ("Near", "Dist < 3 and Dist > 4", False),  # never true at all: not "shadowed"
]


@pytest.mark.parametrize("earlier, later, shadowed", ROWS,
                         ids=[f"{e} | {l}" for e, l, _ in ROWS])
def test_a_rule_is_reported_exactly_when_an_earlier_one_implies_it(
        tmp_path, earlier: str, later: str, shadowed: bool) -> None:
    source = HEADER + f"        {earlier} -> B;\n        {later} -> A;\n    }}\n}}\n"
    path = tmp_path / "t.hfa"
    path.write_text(source, encoding="utf-8")
    library = load_library(path)
    assert library.ok, library.errors
    found = [d for d in library.diagnostics if d.code == "W219"]
    assert bool(found) == shadowed, [d.message for d in found]
    if found:
        assert found[0].span.line == HEADER.count("\n") + 2
