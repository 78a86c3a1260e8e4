"""The resolved library as deterministic JSON: the contract between the compiler and the runtimes.

Sorted keys, fixed indentation, paths relative to the library folder and no time stamps, so
compiling the same library twice gives byte-identical output. The JSON Schema is
``hitab_dsl/schemas/bundle.schema.json`` (:func:`schema`).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from hitab_dsl.language import ast
from hitab_dsl.model import model as m

BUNDLE_FORMAT = "hitab-bundle"
BUNDLE_VERSION = 1


def schema() -> dict[str, Any]:
    from hitab_dsl.reading import package_text

    return json.loads(package_text("schemas/bundle.schema.json"))


def bundle_json(library: m.Library) -> str:
    return json.dumps(bundle(library), indent=2, sort_keys=True, ensure_ascii=True,
                      allow_nan=False) + "\n"


def bundle(library: m.Library) -> dict[str, Any]:
    root = _common_root(list(library.files))
    rel = lambda path: _rel(path, root)  # noqa: E731
    hfas = library.all_hfas()
    return {
        "format": BUNDLE_FORMAT,
        "version": BUNDLE_VERSION,
        "world": library.world,
        "files": {rel(p): hashlib.sha256(t.encode("utf-8")).hexdigest()
                  for p, t in library.files.items()},
        "flags": sorted(library.flags),
        "targets": {n: _target(t, rel) for n, t in library.targets.items()},
        "behaviors": {n: _behavior(b, rel) for n, b in library.behaviors.items()},
        "features": {n: _feature(f, rel) for n, f in library.features.items()},
        "agents": {n: {"source": _source(a.path, a.span, rel)} for n, a in library.agents.items()},
        "hfas": {q: _hfa(h, rel) for q, h in hfas.items()},
        "controllers": {n: _controller(c, rel) for n, c in library.controllers.items()},
        "layouts": {n: _layout(lay, rel) for n, lay in library.layouts.items()},
    }


def _common_root(paths: list[str]) -> str:
    if not paths:
        return "."
    directories = [os.path.dirname(os.path.abspath(p)) for p in paths]
    return os.path.commonpath(directories)


def _rel(path: str, root: str) -> str:
    return Path(os.path.relpath(os.path.abspath(path), root)).as_posix()


def _source(path: str, span: Any, rel: Any) -> dict[str, Any]:
    return {"file": rel(path), "line": span.line, "column": span.column}


def _params(params: list[m.ParamDef]) -> list[dict[str, Any]]:
    return [{"name": p.name, "type": p.kind, "low": p.low, "high": p.high} for p in params]


def _bound(arguments: dict[str, m.Bound]) -> dict[str, Any]:
    return {k: {"kind": b.kind, "value": b.value} for k, b in arguments.items()}


def _target(target: m.TargetDef, rel: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"source": _source(target.path, target.span, rel),
                           "derivation": target.derivation}
    if target.argument is not None:
        out["argument"] = _expr(target.argument, None)
    return out


def _behavior(behavior: m.BehaviorDef, rel: Any) -> dict[str, Any]:
    return {"params": _params(behavior.params), "once": behavior.once,
            "raises": list(behavior.raises), "source": _source(behavior.path, behavior.span, rel)}


def _feature(feature: m.FeatureDef, rel: Any) -> dict[str, Any]:
    out: dict[str, Any] = {
        "type": feature.kind, "values": list(feature.values), "low": feature.low,
        "high": feature.high, "params": _params(feature.params), "source_kind": feature.source,
        "source": _source(feature.path, feature.span, rel),
    }
    if feature.flag is not None:
        out["flag"] = feature.flag
    if feature.aggregate is not None:
        out["aggregate"] = feature.aggregate
        out["window"] = feature.window
        if feature.argument is not None:
            out["argument"] = _expr(feature.argument, None)
    return out


def _hfa(hfa: m.HfaDef, rel: Any) -> dict[str, Any]:
    return {
        "name": hfa.name,
        "scope": hfa.scope,
        "params": _params(hfa.params),
        "columns": [{"index": c.index, "key": c.key, "feature": c.feature,
                     "arguments": _bound(c.arguments), "type": c.kind, "values": list(c.values)}
                    for c in hfa.columns],
        "start": hfa.start,
        "flags": list(hfa.flags),
        "states": {s.name: {"behavior": s.behavior, "kind": s.behavior_kind,
                            "directs": dict(s.directs),
                            "arguments": _bound(s.arguments), "raises": list(s.raises),
                            "once": s.once, "start": s.name == hfa.start,
                            "source": _source(hfa.path, s.span, rel)}
                   for s in hfa.states.values()},
        "any_rules": [_rule(r, hfa) for r in hfa.any_rules],
        "rules": {state: [_rule(r, hfa) for r in rules] for state, rules in hfa.rules.items()},
        "learned": {state: {"provenance": tree.provenance, "tree": _tree(tree.root, hfa)}
                    for state, tree in hfa.learned.items()},
        "source": _source(hfa.path, hfa.span, rel),
    }


def _rule(rule: m.RuleDef, hfa: m.HfaDef) -> dict[str, Any]:
    return {"condition": _expr(rule.condition, hfa), "target": rule.target}


def _reference(call: ast.Call, hfa: m.HfaDef | None) -> dict[str, Any]:
    if hfa is not None:
        column = m.column_of(hfa, call)
        if column is not None:
            return {"column": column.index, "key": column.key}
    return {"feature": call.name.text,
            "arguments": [m._argument_text(a) if a.keyword is None else
                          f"{a.keyword.text}={m._argument_text(a)}" for a in call.arguments]}


def _value(value: ast.Value) -> Any:
    if isinstance(value, ast.NumberValue):
        return value.value
    if isinstance(value, ast.Constant):
        return value.value
    return value.name.text


def _expr(expr: ast.Expr, hfa: m.HfaDef | None) -> dict[str, Any]:
    if isinstance(expr, ast.Or):
        return {"op": "or", "args": [_expr(e, hfa) for e in expr.operands]}
    if isinstance(expr, ast.And):
        return {"op": "and", "args": [_expr(e, hfa) for e in expr.operands]}
    if isinstance(expr, ast.Not):
        return {"op": "not", "args": [_expr(expr.operand, hfa)]}
    if isinstance(expr, ast.Constant):
        return {"op": "const", "value": expr.value}
    if isinstance(expr, ast.Raised):
        return {"op": "raised", "flag": expr.flag.text}
    if isinstance(expr, ast.FeatureTest):
        return {"op": "test", **_reference(expr.feature, hfa)}
    if isinstance(expr, ast.Membership):
        return {"op": "in", "values": [v.text for v in expr.values],
                **_reference(expr.feature, hfa)}
    assert isinstance(expr, ast.Comparison)
    return {"op": "compare", "operator": expr.operator, "value": _value(expr.value),
            **_reference(expr.feature, hfa)}


def _tree(root: ast.TreeNode, hfa: m.HfaDef) -> dict[str, Any]:
    """Trees nest; built with an explicit stack so a deep tree cannot exhaust recursion."""
    def shell(node: ast.TreeNode) -> dict[str, Any]:
        if isinstance(node, ast.Split):
            return {**_reference(node.feature, hfa), "threshold": node.threshold.value}
        return {"leaf": {p.state.text: p.probability.value for p in node.distribution},
                "samples": node.samples}
    out = shell(root)
    stack = [(root, out)]
    while stack:
        node, built = stack.pop()
        if isinstance(node, ast.Split):
            built["left"], built["right"] = shell(node.left), shell(node.right)
            stack.append((node.left, built["left"]))
            stack.append((node.right, built["right"]))
    return out


def _controller(controller: m.ControllerDef, rel: Any) -> dict[str, Any]:
    return {
        "subordinates": list(controller.subordinates),
        "features": {n: _feature(f, rel) for n, f in controller.features.items()},
        "targets": {n: _target(t, rel) for n, t in controller.targets.items()},
        "hfas": [h.qualified for h in controller.hfas.values()],
        "source": _source(controller.path, controller.span, rel),
    }


def _layout(layout: m.LayoutDef, rel: Any) -> dict[str, Any]:
    return {
        "roots": layout.roots,
        "agents": layout.agents,
        "controllers": layout.controllers,
        "levels": [{"level": lv.level, "kind": lv.kind, "runs": lv.runs,
                    "arguments": _bound(lv.arguments), "group": lv.group}
                   for lv in layout.levels],
        "source": _source(layout.path, layout.span, rel),
    }
