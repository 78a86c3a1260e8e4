"""Whether one hand-written condition implies another: the test behind W219.

A rule can never fire when an earlier rule of its block matches whenever it does, that is
when its condition implies the earlier one (``Dist < 3`` after ``Dist < 5``). Conditions are
brought to a disjunction of conjunctions of tests on columns; a test is a set of values the
column may take (an interval for numbers, a set of indices for booleans and categories) or,
for what has no such set (``raised(flag)``, ``!=`` on a number, a negated group), an opaque
test that implies only itself. ``later`` implies ``earlier`` when each conjunction of
``later`` implies some conjunction of ``earlier``. The test is sound (a warning is always
right) and stops short of what would need a solver: conditions of more than
:data:`MAX_CONJUNCTIONS` conjunctions are compared only for equality.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Union

from hitab_dsl.language import ast
from hitab_dsl.model import model as m

MAX_CONJUNCTIONS = 16
_NEVER = -1  # a column index no HFA has: `false` is a test nothing passes


@dataclass(frozen=True)
class Interval:
    """Numbers from ``low`` to ``high``; ``*_open``: the bound itself is not included."""

    low: float = -math.inf
    low_open: bool = True
    high: float = math.inf
    high_open: bool = True

    def meet(self, other: "Interval") -> "Interval":
        low, low_open = max((self.low, self.low_open), (other.low, other.low_open),
                            key=lambda b: (b[0], b[1]))
        high, high_open = min((self.high, not self.high_open), (other.high, not other.high_open),
                              key=lambda b: (b[0], b[1]))
        return Interval(low, low_open, high, not high_open)

    def empty(self) -> bool:
        return self.low > self.high or (self.low == self.high and (self.low_open
                                                                    or self.high_open))

    def within(self, other: "Interval") -> bool:
        low_ok = self.low > other.low or (self.low == other.low
                                          and (self.low_open or not other.low_open))
        high_ok = self.high < other.high or (self.high == other.high
                                             and (self.high_open or not other.high_open))
        return low_ok and high_ok


Allowed = Union[Interval, frozenset]  # what one column may be: numbers, or value indices
Conjunction = tuple[dict[int, Allowed], frozenset]  # per column; opaque tests
ColumnOf = Callable[[ast.Call], "m.Column | None"]


def implies(later: ast.Expr, earlier: ast.Expr, column_of: ColumnOf) -> bool:
    """True when ``later`` holds only where ``earlier`` holds (and ``later`` can hold)."""
    if later == earlier or (isinstance(earlier, ast.Constant) and earlier.value):
        return True
    mine, theirs = _dnf(later, column_of), _dnf(earlier, column_of)
    if mine is None or theirs is None:
        return False
    satisfiable = [c for c in mine if not _empty(c)]
    if not satisfiable:
        return False  # never true at all: another problem than being shadowed
    return all(any(_conjunction_implies(c, e) for e in theirs) for c in satisfiable)


def _empty(conjunction: Conjunction) -> bool:
    return any((a.empty() if isinstance(a, Interval) else not a)
               for a in conjunction[0].values())


def _conjunction_implies(mine: Conjunction, theirs: Conjunction) -> bool:
    columns, opaque = mine
    if not theirs[1] <= opaque:
        return False
    for index, allowed in theirs[0].items():
        have = columns.get(index)
        if have is None or type(have) is not type(allowed):
            return False
        if isinstance(have, Interval):
            if not have.within(allowed):  # type: ignore[arg-type]
                return False
        elif not have <= allowed:
            return False
    return True


def _dnf(expr: ast.Expr, column_of: ColumnOf) -> list[Conjunction] | None:
    """The condition as conjunctions, or None when it has too many of them."""
    if isinstance(expr, ast.Or):
        out: list[Conjunction] = []
        for part in expr.operands:
            found = _dnf(part, column_of)
            if found is None:
                return None
            out.extend(found)
        return out if len(out) <= MAX_CONJUNCTIONS else None
    if isinstance(expr, ast.And):
        product: list[Conjunction] = [({}, frozenset())]
        for part in expr.operands:
            found = _dnf(part, column_of)
            if found is None or len(product) * len(found) > MAX_CONJUNCTIONS:
                return None
            product = [_meet(a, b) for a in product for b in found]
        return product
    if isinstance(expr, ast.Constant):
        return [({}, frozenset())] if expr.value else [({_NEVER: frozenset()}, frozenset())]
    test = _test(expr, column_of)
    if test is None:
        return [({}, frozenset([expr]))]
    return [({test[0]: test[1]}, frozenset())]


def _meet(a: Conjunction, b: Conjunction) -> Conjunction:
    columns = dict(a[0])
    for index, allowed in b[0].items():
        have = columns.get(index)
        if have is None:
            columns[index] = allowed
        elif isinstance(have, Interval) and isinstance(allowed, Interval):
            columns[index] = have.meet(allowed)
        elif isinstance(have, frozenset) and isinstance(allowed, frozenset):
            columns[index] = have & allowed
    return columns, a[1] | b[1]


def _test(expr: ast.Expr, column_of: ColumnOf) -> tuple[int, Allowed] | None:
    """(column index, what it may be) for a test of one column; None for an opaque one."""
    if isinstance(expr, ast.Not) and isinstance(expr.operand, ast.FeatureTest):
        column = column_of(expr.operand.feature)
        return (column.index, frozenset({0})) if column is not None else None
    if isinstance(expr, ast.FeatureTest):
        column = column_of(expr.feature)
        return (column.index, frozenset({1})) if column is not None else None
    if isinstance(expr, ast.Membership):
        column = column_of(expr.feature)
        if column is None or column.kind != "categorical":
            return None
        return column.index, frozenset(column.values.index(v.text) for v in expr.values
                                       if v.text in column.values)
    if not isinstance(expr, ast.Comparison):
        return None
    column = column_of(expr.feature)
    if column is None:
        return None
    value, op = expr.value, expr.operator
    if column.kind in ("boolean", "categorical"):
        domain = (0, 1) if column.kind == "boolean" else tuple(range(len(column.values)))
        if isinstance(value, ast.Constant) and column.kind == "boolean":
            index = int(value.value)
        elif isinstance(value, ast.NameValue) and value.name.text in column.values:
            index = column.values.index(value.name.text)
        else:
            return None
        if op == "==":
            return column.index, frozenset({index})
        if op == "!=":
            return column.index, frozenset(domain) - {index}
        return None
    if not isinstance(value, ast.NumberValue) or op == "!=":
        return None
    v = value.value
    interval = {"<": Interval(high=v), "<=": Interval(high=v, high_open=False),
                ">": Interval(low=v), ">=": Interval(low=v, low_open=False),
                "==": Interval(v, False, v, False)}.get(op)
    return (column.index, interval) if interval is not None else None


__all__ = ["Interval", "MAX_CONJUNCTIONS", "implies"]
