"""Readable text for transition labels: conditions and summaries of learned trees."""

from __future__ import annotations

from typing import Callable

from hitab_dsl.language import ast
from hitab_dsl.language.fmt import expr_text as _expr_text

MAX_PATHS = 3
"""A learned edge label lists at most this many tree paths, then says how many more."""


def expr_text(expr: ast.Expr) -> str:
    return _expr_text(expr)


def call_text(call: ast.Call) -> str:
    from hitab_dsl.language.fmt import call_text as _call_text
    return _call_text(call)


Describe = Callable[[ast.Call], "tuple[str, tuple[str, ...]] | None"]
"""How a tree's feature reads: (kind, categorical values) of the column it names, or None."""

SHOWN_DIGITS = 3
"""Significant digits of thresholds in readable summaries (the file keeps every digit)."""


def tree_summary(root: ast.TreeNode, describe: Describe | None = None
                 ) -> dict[str, tuple[str, float]]:
    """For each next state a tree can choose: the paths that make it the most likely choice
    (ties included), as ``lo < f <= hi and ...`` text, and its largest leaf probability.

    A state that is most likely on both sides of a split does not depend on that split, so
    the test is dropped: a state chosen everywhere reads ``always``. With ``describe`` the text
    is for people, as the paper's figures read: thresholds rounded to :data:`SHOWN_DIGITS`
    significant digits, a boolean feature as ``Done`` or ``not Done``, a categorical one as
    ``Color = red`` or ``Color in {red, green}`` (trees test categories by their index)."""
    paths, best = _most_likely(root)
    out: dict[str, tuple[str, float]] = {}
    for state in best:
        found = [_path_text(p, describe) for p in paths.get(state, [])]
        if not found:
            condition = "never the most likely"
        elif found == ["always"]:
            condition = "always"
        else:
            shown = found[:MAX_PATHS]
            condition = " or ".join(f"({t})" if " and " in t and len(shown) > 1 else t
                                    for t in shown)
            if len(found) > MAX_PATHS:
                condition += f" or ... ({len(found) - MAX_PATHS} more)"
        out[state] = (condition, best[state])
    return out


_Test = tuple[str, str, str, ast.Call]  # feature text, operator, threshold text, the call


def _most_likely(node: ast.TreeNode) -> tuple[dict[str, list[tuple[_Test, ...]]],
                                              dict[str, float]]:
    """(state -> paths on which it is most likely, state -> its largest probability).
    Recursion depth is bounded by the nesting limit of the language (E107)."""
    if not isinstance(node, ast.Split):
        top = max(p.probability.value for p in node.distribution)
        best = {p.state.text: p.probability.value for p in node.distribution}
        return {s: [()] for s, p in best.items() if p == top}, best
    feature = call_text(node.feature)
    left, left_best = _most_likely(node.left)
    right, right_best = _most_likely(node.right)
    paths: dict[str, list[tuple[_Test, ...]]] = {}
    for state in dict.fromkeys([*left, *right]):
        on_left, on_right = left.get(state, []), right.get(state, [])
        if on_left == [()] and on_right == [()]:
            paths[state] = [()]
            continue
        paths[state] = ([((feature, "<=", node.threshold.text, node.feature),) + p
                         for p in on_left]
                        + [((feature, ">", node.threshold.text, node.feature),) + p
                           for p in on_right])
    best = dict(left_best)
    for state, p in right_best.items():
        best[state] = max(best.get(state, 0.0), p)
    return paths, best


def _path_text(tests: tuple[_Test, ...], describe: Describe | None = None) -> str:
    """Merge the tests on one feature into one interval: ``0.5 < f <= 2``."""
    if not tests:
        return "always"
    low: dict[str, tuple[float, str]] = {}
    high: dict[str, tuple[float, str]] = {}
    order: list[str] = []
    calls: dict[str, ast.Call] = {}
    for feature, operator, threshold, call in tests:
        if feature not in order:
            order.append(feature)
            calls[feature] = call
        value = float(threshold)
        if operator == "<=":
            if feature not in high or value < high[feature][0]:
                high[feature] = (value, threshold)
        elif feature not in low or value > low[feature][0]:
            low[feature] = (value, threshold)
    parts = []
    for feature in order:
        lo, hi = low.get(feature), high.get(feature)
        kind = describe(calls[feature]) if describe is not None else None
        if kind is not None and kind[0] in ("boolean", "categorical"):
            part = _discrete(feature, kind, lo[0] if lo else None, hi[0] if hi else None)
            if part:
                parts.append(part)
            continue
        shown = _shown(lo, hi) if describe is not None else (lo and lo[1], hi and hi[1])
        if lo and hi:
            parts.append(f"{shown[0]} < {feature} <= {shown[1]}")
        elif hi:
            parts.append(f"{feature} <= {shown[1]}")
        elif lo:
            parts.append(f"{feature} > {shown[0]}")
    return " and ".join(parts) or "always"


def _shown(lo: tuple[float, str] | None, hi: tuple[float, str] | None) -> tuple[str, str]:
    """Both bounds rounded alike, with as many more digits as keep them apart."""
    digits = SHOWN_DIGITS
    while True:
        texts = tuple(f"{b[0]:.{digits}g}" if b else "" for b in (lo, hi))
        if not (lo and hi) or texts[0] != texts[1] or digits >= 17:
            return texts  # type: ignore[return-value]
        digits += 1


def _discrete(feature: str, kind: tuple[str, tuple[str, ...]], lo: float | None,
              hi: float | None) -> str:
    """A boolean or categorical column's interval as the values it lets through."""
    values = ("false", "true") if kind[0] == "boolean" else kind[1]
    allowed = [i for i in range(len(values))
               if (lo is None or i > lo) and (hi is None or i <= hi)]
    if len(allowed) == len(values):
        return ""
    if kind[0] == "boolean":
        return feature if allowed == [1] else f"not {feature}" if allowed == [0] else "never"
    if len(allowed) == 1:
        return f"{feature} = {values[allowed[0]]}"
    return f"{feature} in {{{', '.join(values[i] for i in allowed)}}}"
