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
    """For each next state a tree can choose: the paths that make it the most likely choice,
    as ``lo < f <= hi and ...`` text, and its largest leaf probability."""
    paths: dict[str, list[str]] = {}
    best: dict[str, float] = {}
    stack: list[tuple[ast.TreeNode, tuple[tuple[str, str, str], ...]]] = [(root, ())]
    while stack:
        node, tests = stack.pop()
        if isinstance(node, ast.Split):
            feature = call_text(node.feature)
            stack.append((node.right, tests + ((feature, ">", node.threshold.text),)))
            stack.append((node.left, tests + ((feature, "<=", node.threshold.text),)))
            continue
        top = max(p.probability.value for p in node.distribution)
        for probability in node.distribution:
            state = probability.state.text
            p = probability.probability.value
            best[state] = max(best.get(state, 0.0), p)
            if p == top:
                paths.setdefault(state, []).append(_path_text(tests))
    out: dict[str, tuple[str, float]] = {}
    for state in best:
        texts = paths.get(state, [])
        if not texts:
            condition = "never the most likely"
        elif "always" in texts:
            condition = "always"
        else:
            shown = texts[:MAX_PATHS]
            condition = " or ".join(f"({t})" if " and " in t and len(shown) > 1 else t
                                    for t in shown)
            if len(texts) > MAX_PATHS:
                condition += f" or ... ({len(texts) - MAX_PATHS} more)"
        out[state] = (condition, best[state])
    return out


def _path_text(tests: tuple[tuple[str, str, str], ...]) -> str:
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
