"""Readable text for transition labels: conditions and summaries of learned trees."""

from __future__ import annotations

from hitab_dsl.language import ast
from hitab_dsl.language.fmt import expr_text as _expr_text

MAX_PATHS = 3
"""A learned edge label lists at most this many tree paths, then says how many more."""


def expr_text(expr: ast.Expr) -> str:
    return _expr_text(expr)


def call_text(call: ast.Call) -> str:
    from hitab_dsl.language.fmt import call_text as _call_text
    return _call_text(call)


def tree_summary(root: ast.TreeNode) -> dict[str, tuple[str, float]]:
    """For each next state a tree can choose: the paths that make it the most likely choice
    (ties included), as ``lo < f <= hi and ...`` text, and its largest leaf probability.

    A state that is most likely on both sides of a split does not depend on that split, so
    the test is dropped: a state chosen everywhere reads ``always``."""
    paths, best = _most_likely(root)
    out: dict[str, tuple[str, float]] = {}
    for state in best:
        found = [_path_text(p) for p in paths.get(state, [])]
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


_Test = tuple[str, str, str]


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
        paths[state] = ([((feature, "<=", node.threshold.text),) + p for p in on_left]
                        + [((feature, ">", node.threshold.text),) + p for p in on_right])
    best = dict(left_best)
    for state, p in right_best.items():
        best[state] = max(best.get(state, 0.0), p)
    return paths, best


def _path_text(tests: tuple[_Test, ...]) -> str:
    """Merge the tests on one feature into one interval: ``0.5 < f <= 2``."""
    if not tests:
        return "always"
    low: dict[str, tuple[float, str]] = {}
    high: dict[str, tuple[float, str]] = {}
    order: list[str] = []
    for feature, operator, threshold in tests:
        if feature not in order:
            order.append(feature)
        value = float(threshold)
        if operator == "<=":
            if feature not in high or value < high[feature][0]:
                high[feature] = (value, threshold)
        elif feature not in low or value > low[feature][0]:
            low[feature] = (value, threshold)
    parts = []
    for feature in order:
        lo, hi = low.get(feature), high.get(feature)
        if lo and hi:
            parts.append(f"{lo[1]} < {feature} <= {hi[1]}")
        elif hi:
            parts.append(f"{feature} <= {hi[1]}")
        elif lo:
            parts.append(f"{feature} > {lo[1]}")
    return " and ".join(parts)
