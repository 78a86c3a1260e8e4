"""AST -> resolved model, and every semantic check, in one pass that never stops early.

Build first, check after: declarations are collected into namespaces (duplicates reported),
then every body is resolved against them, reporting each unknown name with close matches and
the file that defines it when that file is not imported.

Namespaces of a library: flags; targets; features; behaviors and HFAs together (a state binds
to either); agent kinds and controllers together (a layout level names either); layouts. A
controller opens its own features, targets and HFAs. Names in one namespace must differ even
ignoring case.
"""

from __future__ import annotations

import functools
import graphlib
import math
from dataclasses import dataclass, replace
from typing import Callable, Iterable

from hitab_dsl.diagnostics import NOWHERE, Diagnostic, DiagnosticSink, Related, Span, did_you_mean
from hitab_dsl.language import ast
from hitab_dsl.model import model as m
from hitab_dsl.model.implication import implies
from hitab_dsl.model.loader import LoadedFiles

MAX_RELATED_USES = 20
"""A name error found in several places lists at most this many of the others."""
#: Name errors outside the E2 range, grouped with them (one mistake, one error): a layout
#: level's HFA that its controller does not have.
NAME_ERRORS_ELSEWHERE = frozenset({"E308"})

MAX_LAYOUT_UNITS = 10_000_000
"""Layouts may hold at most this many agents and controllers together (E309)."""

KNOWN_PROVENANCE = {"traces": "string", "examples": "int", "random_state": "int",
                    "sklearn": "string", "criterion": "string", "max_depth": "int",
                    "min_samples_leaf": "int", "trimmed": "string", "hfa_signature": "string",
                    "library_hash": "string", "states": "int", "features": "string",
                    "classes": "string", "corrections": "int", "trained_by": "string"}

_NON_FINITE = frozenset({"nan", "inf", "infinity"})
"""Names written where a number belongs: reported as E110, like ``1e999``."""

_NAMESPACE_LABEL = {"flag": "flag", "target": "target", "feature": "feature",
                    "behavior": "behavior or HFA", "kind": "agent kind or controller",
                    "layout": "layout", "state": "state"}


@dataclass
class _Entry:
    name: str
    label: str  # what it is: "behavior", "hfa", "feature" ...
    node: object  # the AST declaration
    path: str
    span: Span


class _Namespace:
    """Names of one kind, keyed case-insensitively, with the file that defines each."""

    def __init__(self, label: str):
        self.label = label
        self.entries: dict[str, _Entry] = {}

    def add(self, entry: _Entry, sink: DiagnosticSink) -> bool:
        key = entry.name.lower()
        first = self.entries.get(key)
        if first is None:
            self.entries[key] = entry
            return True
        same_text = first.name == entry.name
        what = f"{entry.label} `{entry.name}`"
        if first.path != entry.path:
            sink.error("E407", f"{what} is defined in two files of the library", entry.path,
                       entry.span, hint="keep one definition; rename or delete the other",
                       related=[Related(first.path, first.span, "first defined here")])
        elif same_text:
            sink.error("E201", f"duplicate {_NAMESPACE_LABEL[self.label]} `{entry.name}`",
                       entry.path, entry.span, hint="rename one of them",
                       related=[Related(first.path, first.span, "first defined here")])
        else:
            sink.error("E201", f"`{entry.name}` differs only by case from `{first.name}`",
                       entry.path, entry.span,
                       hint="names in one scope must differ by more than case",
                       related=[Related(first.path, first.span, f"`{first.name}` defined here")])
        return False

    def get(self, name: str) -> _Entry | None:
        entry = self.entries.get(name.lower())
        return entry if entry is not None and entry.name == name else None

    def case_variant(self, name: str) -> _Entry | None:
        entry = self.entries.get(name.lower())
        return entry if entry is not None and entry.name != name else None

    def names(self) -> list[str]:
        return [e.name for e in self.entries.values()]


NUMERIC_KINDS = ("continuous", "angle")
"""Feature kinds ``mean``, ``min``, ``max``, ``argmax`` and ``argmin`` aggregate."""


@dataclass
class _Scope:
    """Where a body is resolved: its file, its controller (if any), the enclosing HFA params."""

    path: str
    visible: frozenset[str]
    controller: m.ControllerDef | None = None
    params: dict[str, m.ParamDef] | None = None


def resolve(loaded: LoadedFiles) -> m.Library:
    return _Resolver(loaded).run()


class _Resolver:
    def __init__(self, loaded: LoadedFiles):
        self.loaded = loaded
        self.sink = DiagnosticSink(list(loaded.diagnostics))
        self.library = m.Library({p: r.text for p, r in loaded.parsed.items()})
        self.spaces = {k: _Namespace(k) for k in
                       ("flag", "target", "feature", "behavior", "kind", "layout")}
        self.visible: dict[str, frozenset[str]] = {
            p: frozenset(loaded.visible_from(p)) for p in loaded.parsed}
        self.controller_spaces: dict[str, dict[str, _Namespace]] = {}
        self.worlds: list[tuple[str, str, Span]] = []
        # Controller HFAs, with the controller defs they belong to, resolved after all defs exist.
        self._pending_hfas: list[tuple[ast.HfaDecl, m.HfaDef, _Scope]] = []
        # Unknown names as reported (label, name) -> their E202s, and the E211s "does not
        # observe feature X" of an X no file declares: one mistake gives one error.
        self._unknown_uses: dict[tuple[str, str], list[Diagnostic]] = {}
        self._unobserved: list[tuple[str, Diagnostic]] = []
        self._used_columns: set[tuple[str, int]] = set()
        # Follow-on errors of one unknown name, left out: controllers over a kind that is
        # unknown (what their subordinates offer is unknown, not missing), and an HFA's columns
        # whose feature is unknown (their alias is unknown where the HFA reads it).
        self._blind_controllers: set[str] = set()
        self._broken_columns: set[tuple[str, str]] = set()

    # ---- driver ------------------------------------------------------------------------------

    def run(self) -> m.Library:
        for path, result in self.loaded.parsed.items():
            if result.ast is not None:
                self._collect(path, result.ast)
        for flag in m.BUILTIN_FLAGS:
            self.library.flags.setdefault(flag, m.FlagDef(flag, builtin=True))
        self._define_primitives()
        self._define_hfas_and_controllers()
        for decl, hfa, scope in self._pending_hfas:
            self._resolve_hfa_body(decl, hfa, scope)
        self._check_recursion()
        for hfa in self.library.all_hfas().values():
            self._check_hfa_structure(hfa)
        self._define_layouts()
        self._check_world()
        for hfa in self.library.all_hfas().values():
            hfa.library = self.library
        self.library.diagnostics = self._one_per_name(self._without_cascade(self.sink.sorted()))
        return self.library

    def _one_per_name(self, diagnostics: list[Diagnostic]) -> list[Diagnostic]:
        """One error per mistake: a declaration renamed or misspelt once is "unknown state
        `Cruise`" at every use, a feature alias renamed is "does not observe feature `bearing`"
        at every condition, and a feature unknown in a `features` line is also "does not
        observe" wherever it is read. Name errors (E2) with the same message are one mistake:
        the first (in file and line order) stays, its message counts the places and its
        related places list the others; the "does not observe" errors of a feature no file
        declares are left out (its E202 says it). A layout's level naming an HFA its
        controller lacks (E308) is a name error too."""
        unknown_features = {name for (label, name) in self._unknown_uses if label == "feature"}
        drop = {id(d) for name, d in self._unobserved if name in unknown_features}
        groups: dict[tuple[str, str], list[Diagnostic]] = {}
        for d in diagnostics:
            if (d.code.startswith("E2") or d.code in NAME_ERRORS_ELSEWHERE) and \
                    id(d) not in drop:
                groups.setdefault((d.code, d.message), []).append(d)
        out = []
        for d in diagnostics:
            if id(d) in drop:
                continue
            same = groups.get((d.code, d.message), [d])
            if len(same) > 1:
                if same[0] is not d:
                    continue
                related = tuple(Related(o.path, o.span, "also here")
                                for o in same[1:MAX_RELATED_USES + 1])
                d = replace(d, message=f"{d.message} ({len(same)} places)",
                            related=d.related + related)
            out.append(d)
        return out

    def _without_cascade(self, diagnostics: list[Diagnostic]) -> list[Diagnostic]:
        """Leave out what a file that did not parse would make up: in a file that imports it
        (at any depth), its names are unknown, not missing, so "unknown `Forager`", "not
        visible here" and the like follow only from the syntax error. They come back, checked,
        once that file parses; its syntax error says so."""
        # A file with a syntax error the parser recovered from (a reserved word as a name,
        # E105, is one) did not parse either: a declaration in it may be missing.
        unparsed = {path for path, result in self.loaded.parsed.items()
                    if result.ast is None or any(d.code.startswith("E1") and d.is_error
                                                 for d in result.diagnostics)}
        if not unparsed:
            return diagnostics
        loader = set(map(id, self.loaded.diagnostics))
        blocked = {path for path, visible in self.visible.items()
                   if path not in unparsed and visible & unparsed}
        out, noted = [], set()
        for d in diagnostics:
            if id(d) not in loader and d.path in blocked:
                continue
            importers = sum(1 for path in blocked if d.path in self.visible[path])
            if d.path in unparsed and d.path not in noted and importers and \
                    d.code.startswith("E1"):
                note = f"{importers} file(s) importing it are checked once it parses"
                d = replace(d, hint=f"{d.hint}; {note}" if d.hint else note)
                noted.add(d.path)
            out.append(d)
        return out

    # ---- pass 1: names -----------------------------------------------------------------------

    def _collect(self, path: str, file_ast: ast.FileAst) -> None:
        add = lambda space, name, label, node: self.spaces[space].add(  # noqa: E731
            _Entry(name.text, label, node, path, name.span), self.sink)
        for item in file_ast.items:
            if isinstance(item, ast.FlagDecl):
                for name in item.names:
                    if name.text in m.BUILTIN_FLAGS:
                        self.sink.warning("W202", f"flag `{name.text}` is built in; declaring "
                                          "it again has no effect", path, name.span,
                                          hint="remove it from the flag declaration")
                        continue
                    add("flag", name, "flag", item)
            elif isinstance(item, ast.TargetDecl):
                add("target", item.name, "target", item)
            elif isinstance(item, ast.FeatureDecl):
                add("feature", item.name, "feature", item)
            elif isinstance(item, ast.BehaviorDecl):
                add("behavior", item.name, "behavior", item)
            elif isinstance(item, ast.HfaDecl):
                add("behavior", item.name, "HFA", item)
            elif isinstance(item, ast.AgentDecl):
                add("kind", item.name, "agent kind", item)
            elif isinstance(item, ast.ControllerDecl):
                add("kind", item.name, "controller", item)
            elif isinstance(item, ast.LayoutDecl):
                add("layout", item.name, "layout", item)
            elif isinstance(item, ast.WorldDecl):
                self.worlds.append((item.name.text, path, item.name.span))

    def _lookup(self, space: str, name: ast.Name, scope: _Scope, *, report: bool = True,
                extra: Iterable[str] = (), what: str | None = None) -> _Entry | None:
        """A name of a top-level namespace as seen from ``scope.path``."""
        namespace = self.spaces[space]
        entry = namespace.get(name.text)
        if entry is not None and entry.path in scope.visible:
            return entry
        if not report:
            return None
        label = what or _NAMESPACE_LABEL[space]
        if entry is not None:
            self.sink.error("E202", f"{label} `{name.text}` is not visible here", scope.path,
                            name.span, hint=f"it is defined in {entry.path}; add "
                            f"`import \"{_relative_import(scope.path, entry.path)}\";`")
            return None
        self._unknown(label, name, scope.path,
                      [n for n in namespace.names()
                       if namespace.get(n) and namespace.get(n).path in scope.visible]  # type: ignore[union-attr]
                      + list(extra), namespace.case_variant(name.text))
        return None

    def _unknown(self, label: str, name: ast.Name, path: str, candidates: Iterable[str],
                 case_variant: _Entry | None = None) -> None:
        if case_variant is not None:
            hint = f"names are case-sensitive: did you mean `{case_variant.name}`?"
        else:
            hint = did_you_mean(name.text, candidates)
        self.sink.error("E202", f"unknown {label} `{name.text}`", path, name.span, hint=hint)
        self._unknown_uses.setdefault((label, name.text), []).append(self.sink.items[-1])

    # ---- pass 2: primitives ------------------------------------------------------------------

    def _params(self, params: tuple[ast.Param, ...], path: str) -> list[m.ParamDef]:
        out: list[m.ParamDef] = []
        seen: dict[str, ast.Param] = {}
        for param in params:
            key = param.name.text.lower()
            if key in seen:
                self.sink.error("E201", f"duplicate parameter `{param.name.text}`", path,
                                param.name.span, hint="rename one of them",
                                related=[Related(path, seen[key].name.span, "first defined here")])
                continue
            seen[key] = param
            low = high = None
            if param.type.range is not None:
                low, high = self._range(param.type.range, path)
                if param.type.kind == "int" and not (float(low).is_integer() and
                                                      float(high).is_integer()):
                    self.sink.error("E235", "an int range needs whole-number bounds", path,
                                    param.type.range.span, hint="write e.g. [0, 10]")
            out.append(m.ParamDef(param.name.text, param.type.kind, low, high, param.name.span))
        return out

    def _range(self, rng: ast.Range, path: str) -> tuple[float, float]:
        low, high = rng.low.value, rng.high.value
        if low > high:
            self.sink.error("E235", f"empty range [{rng.low.text}, {rng.high.text}]: the low bound "
                            "is above the high bound", path, rng.span, hint="swap the bounds")
        return low, high

    def _define_primitives(self) -> None:
        lib = self.library
        for entry in self.spaces["flag"].entries.values():
            lib.flags[entry.name] = m.FlagDef(entry.name, entry.path, entry.span)
        for entry in self.spaces["target"].entries.values():
            decl = entry.node
            assert isinstance(decl, ast.TargetDecl)
            if decl.derivation is not None:
                self.sink.error("E231", f"target `{entry.name}` is derived from subordinates, "
                                "which only a controller has", entry.path, decl.derivation.span,
                                hint="move it into a controller, or declare a plain `target "
                                f"{entry.name};` that the world provides")
            lib.targets[entry.name] = m.TargetDef(entry.name, None, entry.path, entry.span)
        for entry in self.spaces["behavior"].entries.values():
            decl = entry.node
            if not isinstance(decl, ast.BehaviorDecl):
                continue
            scope = self._file_scope(entry.path)
            raises = tuple(self._flag(n, scope) for n in decl.raises)
            lib.behaviors[entry.name] = m.BehaviorDef(
                entry.name, self._params(decl.params, entry.path), decl.once,
                tuple(r for r in raises if r), entry.path, entry.span)
        for entry in self.spaces["feature"].entries.values():
            decl = entry.node
            assert isinstance(decl, ast.FeatureDecl)
            feature = self._feature(decl, entry.path, None)
            if feature is not None:
                lib.features[entry.name] = feature
        for entry in self.spaces["kind"].entries.values():
            if isinstance(entry.node, ast.AgentDecl):
                lib.agents[entry.name] = m.AgentKindDef(entry.name, entry.path, entry.span)

    def _file_scope(self, path: str, controller: m.ControllerDef | None = None,
                    params: dict[str, m.ParamDef] | None = None) -> _Scope:
        return _Scope(path, self.visible[path], controller, params)

    def _flag(self, name: ast.Name, scope: _Scope) -> str | None:
        if name.text in m.BUILTIN_FLAGS:
            return name.text
        entry = self._lookup("flag", name, scope, extra=m.BUILTIN_FLAGS)
        return entry.name if entry else None

    def _feature(self, decl: ast.FeatureDecl, path: str,
                 controller: m.ControllerDef | None) -> m.FeatureDef | None:
        params = self._params(decl.params, path)
        scope = self._file_scope(path, controller)
        feature = m.FeatureDef(decl.name.text, params, "continuous", scope=controller.name
                               if controller else None, path=path, span=decl.name.span)
        if decl.type is not None:
            feature.kind = decl.type.kind
            feature.values = tuple(v.text for v in decl.type.values)
            seen: dict[str, ast.Name] = {}
            for value in decl.type.values:
                if value.text.lower() in seen:
                    self.sink.error("E236", f"categorical value `{value.text}` is listed twice",
                                    path, value.span, hint="list each value once",
                                    related=[Related(path, seen[value.text.lower()].span,
                                                     "first listed here")])
                seen.setdefault(value.text.lower(), value)
            if decl.type.range is not None:
                feature.low, feature.high = self._range(decl.type.range, path)
            elif decl.type.kind == "angle":
                feature.low, feature.high = -math.pi, math.pi
        source = decl.source
        if isinstance(source, ast.FlagSource):
            feature.source = "flag"
            feature.flag = self._flag(source.flag, scope)
            if decl.type is None:
                feature.kind = "boolean"
            elif decl.type.kind != "boolean":
                self.sink.error("E214", f"feature `{decl.name.text}` reads a flag, so it is "
                                f"boolean, not {decl.type.kind}", path, decl.type.span,
                                hint="write `: boolean` or leave the type out")
            if params:
                self.sink.error("E210", "a feature that reads a flag takes no parameters", path,
                                decl.name.span, hint="remove the parameter list")
        elif isinstance(source, ast.AggregateSource):
            if controller is None:
                self.sink.error("E229", f"feature `{decl.name.text}` aggregates over "
                                "subordinates, which only a controller has", path, source.span,
                                hint="move it into a controller")
                return feature
            self._aggregate(feature, source, decl, scope)
        elif decl.type is None:
            self.sink.error("E233", f"feature `{decl.name.text}` has no type", path,
                            decl.name.span, hint="add `: boolean`, `: continuous`, `: angle` or "
                            "`: categorical {...}`")
        return feature

    # ---- controllers: aggregates and derived targets -----------------------------------------

    def _subordinate_features(self, controller: m.ControllerDef,
                              scope: _Scope) -> dict[str, m.FeatureDef] | None:
        """Features every subordinate kind exposes (by name), or None if a kind is unknown."""
        common: dict[str, m.FeatureDef] | None = None
        for kind in controller.subordinates:
            features = self._kind_features(kind, scope)
            if features is None:
                return None
            if common is None:
                common = dict(features)
            else:
                common = {k: v for k, v in common.items() if k in features}
        return common or {}

    def _kind_features(self, kind: str, scope: _Scope) -> dict[str, m.FeatureDef] | None:
        if kind in self.library.agents:
            return {n: f for n, f in self.library.features.items() if f.path in scope.visible}
        if kind in self.library.controllers:
            return self.library.controllers[kind].features
        return None

    def _aggregate(self, feature: m.FeatureDef, source: ast.AggregateSource,
                   decl: ast.FeatureDecl, scope: _Scope) -> None:
        assert scope.controller is not None
        function = source.function.text
        feature.source = "aggregate"
        feature.aggregate = function
        feature.argument = source.argument
        if function not in m.AGGREGATES:
            self.sink.error("E228", f"unknown aggregate `{function}`", scope.path,
                            source.function.span, hint=did_you_mean(function, m.AGGREGATES)
                            or "aggregates: " + ", ".join(m.AGGREGATES))
            return
        if source.window is not None:
            window = source.window.value
            if not (window >= 1 and float(window).is_integer()):
                self.sink.error("E234", f"window `{source.window.text}` must be a whole number "
                                "of ticks, at least 1", scope.path, source.window.span,
                                hint="write e.g. `within 100`")
            else:
                feature.window = int(window)
        inferred = self._check_subordinate_expr(source.argument, function, scope)
        kind = {"any": "boolean", "all": "boolean", "count": "continuous",
                "fraction": "continuous"}.get(function, "continuous")
        if function == "count":
            feature.low = 0.0
        if function == "fraction":
            feature.low, feature.high = 0.0, 1.0
        if function in ("mean", "min", "max") and inferred is not None:
            if inferred.kind == "angle":
                kind = "angle"
            feature.low, feature.high = inferred.low, inferred.high
        if decl.type is not None and decl.type.kind != kind:
            self.sink.error("E214", f"`{function}(...)` gives a {kind} value, not "
                            f"{decl.type.kind}", scope.path, decl.type.span,
                            hint="leave the type out; it is inferred from the aggregate")
        feature.kind = kind

    def _check_subordinate_expr(self, expr: ast.Expr, function: str,
                                scope: _Scope) -> m.FeatureDef | None:
        """Check an expression evaluated on each subordinate. Returns the feature for a bare
        numeric reference (what mean/min/max/argmax need)."""
        assert scope.controller is not None
        controller = scope.controller
        features = self._subordinate_features(controller, scope)
        if features is None:
            return None
        kinds = " | ".join(controller.subordinates)
        numeric = function in ("mean", "min", "max", "argmax", "argmin")
        if numeric:
            if not isinstance(expr, ast.FeatureTest):
                self.sink.error("E232", f"`{function}` needs a numeric subordinate feature, "
                                "not a condition", scope.path, _expr_span(expr),
                                hint=f"write e.g. `{function}(DistanceTo(Deposit))`; use any/all/"
                                "count/fraction for conditions")
                return None
            feature = self._subordinate_call(expr.feature, features, kinds, scope)
            if feature is not None and feature.kind not in NUMERIC_KINDS:
                what = "a condition" if feature.kind == "boolean" else "a category"
                self.sink.error("E232", f"`{function}` needs a numeric subordinate feature; "
                                f"`{feature.name}` is {feature.kind} ({what}, not a number)",
                                scope.path, _expr_span(expr),
                                hint=f"write `fraction({expr.feature.name.text})` for the share "
                                "of subordinates where it holds, or any/all/count"
                                if feature.kind == "boolean" else "test its values with "
                                "any/all/count/fraction, e.g. "
                                f"`fraction({expr.feature.name.text} == {(feature.values or ('v',))[0]})`")
                return None
            return feature
        for node in ast.walk_expr(expr):
            if isinstance(node, ast.Raised):
                self._flag(node.flag, scope)
            elif isinstance(node, (ast.FeatureTest, ast.Comparison, ast.Membership)):
                feature = self._subordinate_call(node.feature, features, kinds, scope)
                if feature is not None:
                    self._check_test(node, feature.kind, feature.values, feature.name, scope.path)
        return None

    def _subordinate_call(self, call: ast.Call, features: dict[str, m.FeatureDef], kinds: str,
                          scope: _Scope) -> m.FeatureDef | None:
        feature = features.get(call.name.text)
        if feature is None and scope.controller is not None and \
                scope.controller.name in self._blind_controllers:
            return None  # over a kind that is unknown: said where the kind is named
        if feature is None:
            self.sink.error("E240", f"subordinates ({kinds}) expose no feature "
                            f"`{call.name.text}`", scope.path, call.name.span,
                            hint=did_you_mean(call.name.text, features)
                            or "a controller aggregates features of its subordinate kind")
            return None
        # Subordinate features are bound to world targets or to this controller's targets
        # (a derived target is evaluated for each subordinate).
        self._bind(feature.params, call, _Scope(scope.path, scope.visible, scope.controller),
                   f"feature `{feature.name}`")
        return feature

    def _derived_target(self, decl: ast.TargetDecl, target: m.TargetDef, scope: _Scope) -> None:
        assert decl.derivation is not None
        function = decl.derivation.function.text
        target.derivation = function
        target.argument = decl.derivation.argument
        if function not in m.DERIVATIONS:
            self.sink.error("E230", f"unknown target derivation `{function}`", scope.path,
                            decl.derivation.function.span,
                            hint=did_you_mean(function, m.DERIVATIONS)
                            or "derivations: " + ", ".join(m.DERIVATIONS))
            return
        self._check_subordinate_expr(decl.derivation.argument,
                                     "any" if function == "closest" else function, scope)

    # ---- pass 2: HFAs and controllers --------------------------------------------------------

    def _define_hfas_and_controllers(self) -> None:
        lib = self.library
        # Controllers first get their shells, so kinds can refer to each other in any order.
        controller_decls: list[tuple[ast.ControllerDecl, str]] = []
        for entry in self.spaces["kind"].entries.values():
            if isinstance(entry.node, ast.ControllerDecl):
                decl = entry.node
                scope = self._file_scope(entry.path)
                subordinates: list[str] = []
                for sub in decl.subordinates:
                    found = self._lookup("kind", sub, scope, what="agent kind or controller")
                    if found is not None:
                        subordinates.append(found.name)
                    else:
                        self._blind_controllers.add(entry.name)
                lib.controllers[entry.name] = m.ControllerDef(
                    entry.name, tuple(subordinates), path=entry.path, span=entry.span)
                controller_decls.append((decl, entry.path))
        for entry in self.spaces["behavior"].entries.values():
            if isinstance(entry.node, ast.HfaDecl):
                hfa = self._hfa_shell(entry.node, entry.path, None)
                lib.hfas[entry.name] = hfa
        # Controller features: world-provided ones first, since aggregates of a controller over
        # another controller read the other's features.
        for decl, path in controller_decls:
            controller = lib.controllers[decl.name.text]
            spaces = {k: _Namespace(k) for k in ("feature", "target", "behavior")}
            self.controller_spaces[controller.name] = spaces
            for item in decl.items:
                label = {"FeatureDecl": "feature", "TargetDecl": "target",
                         "HfaDecl": "behavior"}[type(item).__name__]
                spaces[label].add(_Entry(item.name.text, "HFA" if label == "behavior" else label,
                                         item, path, item.name.span), self.sink)
            if not decl.subordinates:
                self.sink.error("E303", f"controller `{decl.name.text}` has no subordinate kind",
                                path, decl.name.span, hint="write `over AgentKind`")
        for decl, path in controller_decls:
            controller = lib.controllers[decl.name.text]
            for item in decl.items:
                if isinstance(item, ast.FeatureDecl) and not isinstance(item.source,
                                                                        ast.AggregateSource):
                    if self.controller_spaces[controller.name]["feature"].get(item.name.text):
                        feature = self._feature(item, path, controller)
                        if feature is not None:
                            controller.features[item.name.text] = feature
        for decl, path in controller_decls:
            controller = lib.controllers[decl.name.text]
            # Aggregates may read other controllers' aggregates; order by dependency would
            # need a fixpoint. Declaring a placeholder first lets names resolve; types settle
            # on a second pass below.
            for item in decl.items:
                if isinstance(item, ast.FeatureDecl) and isinstance(item.source,
                                                                    ast.AggregateSource):
                    if self.controller_spaces[controller.name]["feature"].get(item.name.text):
                        controller.features[item.name.text] = m.FeatureDef(
                            item.name.text, [], "continuous", scope=controller.name, path=path,
                            span=item.name.span, source="aggregate")
        for decl, path in controller_decls:
            controller = lib.controllers[decl.name.text]
            scope = self._file_scope(path, controller)
            for item in decl.items:
                if not self.controller_spaces[controller.name][
                        {"FeatureDecl": "feature", "TargetDecl": "target",
                         "HfaDecl": "behavior"}[type(item).__name__]].get(item.name.text):
                    continue  # a duplicate, already reported
                if isinstance(item, ast.FeatureDecl) and isinstance(item.source,
                                                                    ast.AggregateSource):
                    feature = self._feature(item, path, controller)
                    if feature is not None:
                        controller.features[item.name.text] = feature
                elif isinstance(item, ast.TargetDecl):
                    target = m.TargetDef(item.name.text, controller.name, path, item.name.span)
                    if item.derivation is None:
                        pass  # a world-provided controller target
                    else:
                        self._derived_target(item, target, scope)
                    if item.name.text in lib.targets:
                        self.sink.warning("W224", f"controller target `{item.name.text}` "
                                          "shadows the world target of the same name", path,
                                          item.name.span, hint="rename it to keep both usable",
                                          related=[Related(lib.targets[item.name.text].path,
                                                           lib.targets[item.name.text].span,
                                                           "world target")])
                    controller.targets[item.name.text] = target
                elif isinstance(item, ast.HfaDecl):
                    controller.hfas[item.name.text] = self._hfa_shell(item, path, controller)
        for entry in self.spaces["behavior"].entries.values():
            if isinstance(entry.node, ast.HfaDecl):
                hfa = lib.hfas[entry.name]
                params = {p.name: p for p in hfa.params}
                self._pending_hfas.append((entry.node, hfa, self._file_scope(entry.path,
                                                                             None, params)))
        for decl, path in controller_decls:
            controller = lib.controllers[decl.name.text]
            for item in decl.items:
                if isinstance(item, ast.HfaDecl) and item.name.text in controller.hfas:
                    hfa = controller.hfas[item.name.text]
                    if hfa.span != item.name.span:
                        continue
                    params = {p.name: p for p in hfa.params}
                    self._pending_hfas.append((item, hfa, self._file_scope(path, controller,
                                                                           params)))

    def _hfa_shell(self, decl: ast.HfaDecl, path: str,
                   controller: m.ControllerDef | None) -> m.HfaDef:
        params = self._params(decl.params, path)
        return m.HfaDef(decl.name.text, controller.name if controller else None, params,
                        path=path, span=decl.name.span)

    def _resolve_hfa_body(self, decl: ast.HfaDecl, hfa: m.HfaDef, scope: _Scope) -> None:
        path = scope.path
        self._check_param_shadowing(hfa, scope)
        features_decls = [i for i in decl.items if isinstance(i, ast.FeaturesDecl)]
        for extra in features_decls[1:]:
            self.sink.error("E244", f"hfa `{hfa.name}` has a second `features` line", path,
                            extra.span, hint="list every feature in one `features` line",
                            related=[Related(path, features_decls[0].span, "first one here")])
        if features_decls:
            self._columns(features_decls[0], hfa, scope)
        # States.
        states = _Namespace("state")
        for item in decl.items:
            if isinstance(item, ast.StateDecl):
                if states.add(_Entry(item.name.text, "state", item, path, item.name.span),
                              self.sink):
                    hfa.states[item.name.text] = self._state(item, hfa, scope)
        starts = [i for i in decl.items if isinstance(i, ast.StateDecl) and i.start]
        if not starts:
            self.sink.error("E203", f"hfa `{hfa.name}` has no start state", path, decl.name.span,
                            hint="mark one state `start state ...`" if hfa.states else
                            "add a state, e.g. `start state Go: Forward;`")
        else:
            hfa.start = starts[0].name.text
            for extra in starts[1:]:
                self.sink.error("E204", f"hfa `{hfa.name}` has two start states", path,
                                extra.span, hint="keep `start` on one state only",
                                related=[Related(path, starts[0].span, "first start state")])
        # Transitions.
        seen_blocks: dict[str, Span] = {}
        for item in decl.items:
            if isinstance(item, ast.AnyBlock):
                for rule in item.rules:
                    hfa.any_rules.append(self._rule(rule, hfa, None, scope))
                self._check_shadowed_rules(item.rules, path, hfa)
            elif isinstance(item, (ast.RulesBlock, ast.LearnedBlock, ast.AwaitsTraining)):
                state = item.state.text
                if state not in hfa.states:
                    self._unknown("state", item.state, path, hfa.states,
                                  states.case_variant(state))
                if state in seen_blocks:
                    learned = isinstance(item, ast.LearnedBlock)
                    self.sink.error("E220", f"state `{state}` already has "
                                    f"{'transitions' if not learned else 'a transition block'}; "
                                    "a state has one block: hand-written rules or a learned tree",
                                    path, item.span, hint="merge the blocks into one",
                                    related=[Related(path, seen_blocks[state], "first block")])
                    continue
                seen_blocks[state] = item.span
                if isinstance(item, ast.RulesBlock):
                    hfa.rules[state] = [self._rule(r, hfa, state, scope) for r in item.rules]
                    self._check_shadowed_rules(item.rules, path, hfa)
                elif isinstance(item, ast.AwaitsTraining):
                    hfa.awaiting.add(state)
                else:
                    hfa.learned[state] = self._learned(item, hfa, scope)
        for column in hfa.columns:
            # A state awaiting training will have a tree over these columns.
            if (hfa.qualified, column.index) not in self._used_columns and not hfa.awaiting:
                self.sink.warning("W212", f"feature `{column.key}` is declared but no rule or "
                                  "tree uses it", path, column.span,
                                  hint="remove it from the features line, or use it")

    def _check_param_shadowing(self, hfa: m.HfaDef, scope: _Scope) -> None:
        for param in hfa.params:
            if param.kind == "target" and self._target_names(scope).get(param.name):
                self.sink.warning("W224", f"parameter `{param.name}` shadows the target of the "
                                  "same name", scope.path, param.span,
                                  hint="rename the parameter (X, Y, Target...) so the target "
                                  "stays reachable")

    def _target_names(self, scope: _Scope) -> dict[str, m.TargetDef]:
        out = {n: t for n, t in self.library.targets.items() if t.path in scope.visible}
        if scope.controller is not None:
            out.update(scope.controller.targets)
        return out

    def _columns(self, decl: ast.FeaturesDecl, hfa: m.HfaDef, scope: _Scope) -> None:
        keys: dict[str, Span] = {}
        for use in decl.uses:
            feature = self._feature_ref(use.call.name, scope)
            if feature is None:
                self._broken_columns.add((hfa.qualified, (use.alias or use.call.name).text))
                continue
            arguments = self._bind(feature.params, use.call, scope, f"feature `{feature.name}`")
            column = m.Column(len(hfa.columns), feature.qualified, arguments,
                              use.alias.text if use.alias else None, feature.kind,
                              feature.values, use.span)
            key = column.key
            if key in keys:
                self.sink.error("E201", f"feature `{key}` is listed twice in hfa `{hfa.name}`",
                                scope.path, use.span, hint="list each column once",
                                related=[Related(scope.path, keys[key], "first listed here")])
                continue
            if use.alias is not None and self._feature_ref(use.alias, scope, report=False):
                self.sink.warning("W224", f"alias `{use.alias.text}` shadows the feature of the "
                                  "same name", scope.path, use.alias.span,
                                  hint="choose an alias that is not a feature name")
            keys[key] = use.span
            hfa.columns.append(column)

    def _feature_ref(self, name: ast.Name, scope: _Scope,
                     report: bool = True) -> m.FeatureDef | None:
        if scope.controller is not None:
            feature = scope.controller.features.get(name.text)
            if feature is not None:
                return feature
            if not report:
                return None
            spaces = self.controller_spaces.get(scope.controller.name, {})
            if name.text in self.library.features:
                hint = (f"`{name.text}` is a feature of the agents; a controller observes "
                        f"aggregates, e.g. `feature Any{name.text} = any({name.text});`")
                self.sink.error("E202", f"unknown controller feature `{name.text}`", scope.path,
                                name.span, hint=hint)
                return None
            space = spaces.get("feature")
            self._unknown(f"feature of controller `{scope.controller.name}`", name, scope.path,
                          scope.controller.features, space.case_variant(name.text) if space
                          else None)
            return None
        entry = self._lookup("feature", name, scope, report=report)
        return self.library.features.get(entry.name) if entry else None

    def _state(self, decl: ast.StateDecl, hfa: m.HfaDef, scope: _Scope) -> m.StateDef:
        binding = decl.binding
        call = binding.call
        state = m.StateDef(decl.name.text, call.name.text, "basic", start=decl.start,
                           span=decl.name.span)
        raises: list[str] = []
        params: list[m.ParamDef] = []
        label = f"`{call.name.text}`"
        if binding.direct:
            if scope.controller is None:
                self.sink.error("E226", "`direct` is for controller HFAs: it directs "
                                "subordinates", scope.path, binding.span,
                                hint=f"remove `direct` and bind the state to `{call.name.text}`")
            else:
                found = self._subordinate_behavior(call.name, scope)
                if found is not None:
                    state.behavior_kind = "direct"
                    state.behavior = call.name.text
                    state.directs, params, state.once = found
        elif scope.controller is not None:
            own = scope.controller.hfas.get(call.name.text)
            if own is None:
                sub = self._subordinate_behavior(call.name, scope, report=False)
                hint = (f"`{call.name.text}` is a behavior of the subordinates: write `direct "
                        f"{call.name.text}`" if sub else
                        did_you_mean(call.name.text, scope.controller.hfas))
                self.sink.error("E202", f"controller `{scope.controller.name}` has no HFA "
                                f"`{call.name.text}`", scope.path, call.name.span, hint=hint)
            else:
                state.behavior_kind = "hfa"
                state.behavior = own.qualified
                params = own.params
                label = f"hfa `{own.qualified}`"
        else:
            entry = self._lookup("behavior", call.name, scope)
            if entry is not None:
                if isinstance(entry.node, ast.BehaviorDecl):
                    behavior = self.library.behaviors[entry.name]
                    params = behavior.params
                    raises.extend(behavior.raises)
                    state.once = behavior.once
                    label = f"behavior `{entry.name}`"
                else:
                    state.behavior_kind = "hfa"
                    params = self.library.hfas[entry.name].params
                    label = f"hfa `{entry.name}`"
                state.behavior = entry.name
        if state.behavior_kind != "basic" or state.behavior in self.library.behaviors:
            state.arguments = self._bind(params, call, scope, label)
        for flag in decl.raises:
            name = self._flag(flag, scope)
            if name and name not in raises:
                raises.append(name)
        state.raises = tuple(raises)
        return state

    def _subordinate_behavior(self, name: ast.Name, scope: _Scope, report: bool = True
                              ) -> tuple[dict[str, str], list[m.ParamDef], bool] | None:
        """A behavior every subordinate kind has: ({kind: qualified name}, params, once)."""
        assert scope.controller is not None
        if scope.controller.name in self._blind_controllers:
            report = False  # over a kind that is unknown: said where the kind is named
        found: tuple[str, list[m.ParamDef], bool] | None = None
        directs: dict[str, str] = {}
        for kind in scope.controller.subordinates:
            options = self._kind_behaviors(kind, scope)
            hit = options.get(name.text)
            if hit is None:
                if report:
                    self.sink.error("E227", f"subordinates of kind `{kind}` have no behavior "
                                    f"`{name.text}`", scope.path, name.span,
                                    hint=did_you_mean(name.text, options) or
                                    f"`{kind}` offers: " + ", ".join(sorted(options)[:12]))
                return None
            if found is not None and [p.signature() for p in found[1]] != [
                    p.signature() for p in hit[1]]:
                if report:
                    self.sink.error("E208", f"`{name.text}` takes different parameters in the "
                                    f"subordinate kinds {', '.join(scope.controller.subordinates)}",
                                    scope.path, name.span,
                                    hint="give the behavior the same parameters in every kind")
                return None
            found = found or hit
            directs[kind] = hit[0]
        if found is None:
            return None
        return directs, found[1], found[2]

    def _kind_behaviors(self, kind: str, scope: _Scope) -> dict[str, tuple[str, list[m.ParamDef],
                                                                            bool]]:
        lib = self.library
        if kind in lib.controllers:
            return {n: (h.qualified, h.params, False) for n, h in lib.controllers[kind].hfas.items()}
        out: dict[str, tuple[str, list[m.ParamDef], bool]] = {}
        for name, behavior in lib.behaviors.items():
            out[name] = (name, behavior.params, behavior.once)
        for name, hfa in lib.hfas.items():
            out[name] = (name, hfa.params, False)
        return out

    # ---- argument binding -------------------------------------------------------------------

    def _bind(self, params: list[m.ParamDef], call: ast.Call, scope: _Scope,
              label: str) -> dict[str, m.Bound]:
        bound: dict[str, m.Bound] = {}
        by_name = {p.name: p for p in params}
        positional = [a for a in call.arguments if a.keyword is None]
        if not params and call.arguments:
            self.sink.error("E210", f"{label} takes no arguments", scope.path, call.span,
                            hint=f"write `{call.name.text}` without parentheses")
            return bound
        if len(positional) > len(params):
            self.sink.error("E210", f"{label} takes {len(params)} argument"
                            f"{'s' if len(params) != 1 else ''}, got {len(call.arguments)}",
                            scope.path, positional[len(params)].span,
                            hint=f"{label} has ({', '.join(p.signature() for p in params)})")
        seen_keyword: dict[str, Span] = {}
        for index, argument in enumerate(call.arguments):
            if argument.keyword is None:
                if index >= len(params):
                    continue
                param = params[index]
            else:
                keyword = argument.keyword.text
                param = by_name.get(keyword)  # type: ignore[assignment]
                if param is None:
                    self.sink.error("E210", f"{label} has no parameter `{keyword}`", scope.path,
                                    argument.keyword.span,
                                    hint=did_you_mean(keyword, by_name) or
                                    f"parameters: {', '.join(by_name) or 'none'}")
                    continue
            if param.name in bound or param.name in seen_keyword:
                self.sink.error("E207", f"parameter `{param.name}` of {label} is bound twice",
                                scope.path, argument.span, hint="bind each parameter once")
                continue
            seen_keyword[param.name] = argument.span
            value = self._argument(param, argument, scope, label)
            if value is not None:
                bound[param.name] = value
        for param in params:
            if param.name not in bound and param.name not in seen_keyword:
                self.sink.error("E206", f"parameter `{param.name}` of {label} is not bound",
                                scope.path, call.span,
                                hint=f"write `{call.name.text}({param.name} = ...)`; a "
                                f"{param.kind} parameter" + (" takes a target or a parameter of "
                                                             "the enclosing HFA"
                                                             if param.kind == "target" else ""))
        # Parameters in declaration order, whatever order the call used.
        return {p.name: bound[p.name] for p in params if p.name in bound}

    def _argument(self, param: m.ParamDef, argument: ast.Argument, scope: _Scope,
                  label: str) -> m.Bound | None:
        value = argument.value
        where = f"parameter `{param.name}` of {label}"
        if isinstance(value, ast.NameValue):
            name = value.name.text
            enclosing = (scope.params or {}).get(name)
            if enclosing is not None:
                if enclosing.kind != param.kind:
                    self.sink.error("E208", f"{where} is {param.kind}, but `{name}` is a "
                                    f"{enclosing.kind} parameter", scope.path, value.span,
                                    hint="bind it to a value of the right type")
                    return None
                return m.Bound("param", name, value.span)
            if param.kind in ("int", "float") and name.lower() in _NON_FINITE:
                self.sink.error("E110", f"`{name}` is not a number in .hfa files", scope.path,
                                value.span, hint="write a finite number")
                return None
            if param.kind != "target":
                self.sink.error("E208", f"{where} is {param.kind}; `{name}` is not a "
                                f"{param.kind} parameter of the enclosing HFA", scope.path,
                                value.span, hint=f"write a {param.kind} literal")
                return None
            targets = self._target_names(scope)
            if name in targets:
                return m.Bound("target", targets[name].qualified, value.span)
            candidates = list(targets) + [p for p, d in (scope.params or {}).items()
                                          if d.kind == "target"]
            self._unknown("target", value.name, scope.path, candidates,
                          self.spaces["target"].case_variant(name))
            return None
        if param.kind == "target":
            self.sink.error("E208", f"{where} takes a target, not a "
                            f"{'number' if isinstance(value, ast.NumberValue) else 'boolean'}",
                            scope.path, value.span, hint="bind it to a target name")
            return None
        if param.kind == "bool":
            if not isinstance(value, ast.Constant):
                self.sink.error("E208", f"{where} is bool", scope.path, value.span,
                                hint="write `true` or `false`")
                return None
            return m.Bound("literal", value.value, value.span)
        if not isinstance(value, ast.NumberValue):
            self.sink.error("E208", f"{where} is {param.kind}", scope.path, value.span,
                            hint="write a number")
            return None
        if param.kind == "int" and not float(value.value).is_integer():
            self.sink.error("E208", f"{where} is int, got `{value.text}`", scope.path,
                            value.span, hint="write a whole number")
            return None
        if param.low is not None and not (param.low <= value.value <= param.high):  # type: ignore[operator]
            self.sink.error("E209", f"{value.text} is outside the range of {where} "
                            f"[{m._num(param.low)}, {m._num(param.high)}]", scope.path,
                            value.span, hint="pick a value inside the declared range")
            return None
        return m.Bound("literal", value.value, value.span)

    # ---- rules, conditions, learned trees ----------------------------------------------------

    def _rule(self, rule: ast.Rule, hfa: m.HfaDef, state: str | None,
              scope: _Scope) -> m.RuleDef:
        if rule.target.text not in hfa.states:
            self._unknown("state", rule.target, scope.path, hfa.states)
        self._check_condition(rule.condition, hfa, state, scope)
        return m.RuleDef(rule.condition, rule.target.text, rule.span)

    def _check_condition(self, expr: ast.Expr, hfa: m.HfaDef, state: str | None,
                         scope: _Scope) -> None:
        for node in ast.walk_expr(expr):
            if isinstance(node, ast.Raised):
                flag = self._flag(node.flag, scope)
                if flag is not None:
                    self._check_raisable(flag, node, hfa, state, scope)
            elif isinstance(node, (ast.FeatureTest, ast.Comparison, ast.Membership)):
                column = self._column(node.feature, hfa, scope)
                if column is not None:
                    self._check_test(node, column.kind, column.values, column.key, scope.path)

    def _check_raisable(self, flag: str, node: ast.Raised, hfa: m.HfaDef, state: str | None,
                        scope: _Scope) -> None:
        candidates = [hfa.states[state]] if state in hfa.states else list(hfa.states.values())
        for candidate in candidates:
            if flag in self._flags_of(candidate):
                return
        whom = f"state `{state}` can never raise" if state else \
            f"no state of hfa `{hfa.name}` can raise"
        self.sink.warning("W223", f"{whom} `{flag}`, so `raised({flag})` is "
                          "never true here", scope.path, node.span,
                          hint="check which behavior raises the flag")

    def _flags_of(self, state: m.StateDef) -> tuple[str, ...]:
        """Flags the behavior running in ``state`` can raise for this HFA to read."""
        lib = self.library
        if state.behavior_kind == "basic":
            behavior = lib.behaviors.get(state.behavior)
            return behavior.raises if behavior else ()
        every = lib.all_hfas()
        if state.behavior_kind == "hfa":
            hfa = every.get(state.behavior)
            return _hfa_flags(hfa, lib) if hfa else ()
        # direct: whatever the subordinates' behavior can raise, in any of their kinds.
        flags: dict[str, None] = {}
        for qualified in state.directs.values():
            if qualified in every:
                flags.update(dict.fromkeys(_hfa_flags(every[qualified], lib)))
            elif qualified in lib.behaviors:
                flags.update(dict.fromkeys(lib.behaviors[qualified].raises))
        return tuple(flags)

    def _column(self, call: ast.Call, hfa: m.HfaDef, scope: _Scope) -> m.Column | None:
        column = m.column_of(hfa, call)
        if column is not None:
            self._used_columns.add((hfa.qualified, column.index))
            return column
        if (hfa.qualified, call.name.text) in self._broken_columns:
            return None  # its column's feature is unknown: said in the `features` line
        keys = [c.key for c in hfa.columns] + [c.alias for c in hfa.columns if c.alias]
        exists = self._feature_ref(call.name, scope, report=False)
        same_name = [c for c in hfa.columns if c.feature.split(".")[-1] == call.name.text]
        if same_name and not call.has_parentheses:
            hint = ("several columns use this feature; write the full call, e.g. "
                    f"`{same_name[0].key}`, or give them aliases")
        elif exists is not None:
            hint = f"add `{call.name.text}` to the `features` line of hfa `{hfa.name}`"
        else:
            hint = did_you_mean(call.name.text, keys) or (
                "declared features: " + ", ".join(keys) if keys else
                "this HFA has no `features` line")
        self.sink.error("E211", f"hfa `{hfa.name}` does not observe feature "
                        f"`{_call_text(call)}`", scope.path, call.span, hint=hint)
        if exists is None:
            self._unobserved.append((call.name.text, self.sink.items[-1]))
        return None

    def _check_test(self, node: ast.Expr, kind: str, values: tuple[str, ...], label: str,
                    path: str) -> None:
        if isinstance(node, ast.FeatureTest):
            if kind != "boolean":
                self.sink.error("E214", f"`{label}` is {kind}, not boolean; it cannot stand "
                                "alone as a condition", path, node.span,
                                hint=f"compare it, e.g. `{label} > 0`" if kind != "categorical"
                                else f"compare it, e.g. `{label} == {values[0] if values else 'x'}`")
            return
        if isinstance(node, ast.Membership):
            if kind != "categorical":
                self.sink.error("E214", f"`in {{...}}` needs a categorical feature; `{label}` is "
                                f"{kind}", path, node.span, hint="compare with < > == instead")
                return
            for value in node.values:
                self._check_category(value, values, label, path)
            return
        assert isinstance(node, ast.Comparison)
        value = node.value
        if kind == "categorical":
            if node.operator not in ("==", "!="):
                self.sink.error("E214", f"categorical `{label}` has no order; `{node.operator}` "
                                "cannot compare it", path, node.span, hint="use == != or in {...}")
            if isinstance(value, ast.NameValue):
                self._check_category(value.name, values, label, path)
            else:
                self.sink.error("E214", f"categorical `{label}` is compared with a "
                                "non-category", path, value.span,
                                hint="values: " + ", ".join(values))
        elif kind == "boolean":
            if not isinstance(value, ast.Constant) or node.operator not in ("==", "!="):
                self.sink.error("E214", f"boolean `{label}` can only be compared with == or != "
                                "true/false", path, node.span,
                                hint=f"write `{label}` or `not {label}`")
        else:
            if isinstance(value, ast.NameValue) and value.name.text.lower() in _NON_FINITE:
                self.sink.error("E110", f"`{value.name.text}` is not a number in .hfa files",
                                path, value.span, hint="write a finite number")
            elif not isinstance(value, ast.NumberValue):
                self.sink.error("E214", f"{kind} `{label}` is compared with a non-number", path,
                                value.span, hint="compare it with a number")

    def _check_category(self, value: ast.Name, values: tuple[str, ...], label: str,
                        path: str) -> None:
        if value.text not in values:
            self.sink.error("E213", f"`{value.text}` is not a value of categorical `{label}`",
                            path, value.span,
                            hint=did_you_mean(value.text, values) or "values: " + ", ".join(values))

    def _check_shadowed_rules(self, rules: tuple[ast.Rule, ...], path: str,
                              hfa: m.HfaDef) -> None:
        column_of = functools.partial(m.column_of, hfa)
        for index, rule in enumerate(rules):
            for earlier in rules[:index]:
                if implies(rule.condition, earlier.condition, column_of):
                    self.sink.warning("W219", "this rule can never fire: an earlier rule of the "
                                      "block matches whenever it does", path, rule.span,
                                      hint="rules are tried in order and the first match wins; "
                                      "reorder or remove it",
                                      related=[Related(path, earlier.span, "earlier rule")])
                    break

    def _learned(self, block: ast.LearnedBlock, hfa: m.HfaDef, scope: _Scope) -> m.LearnedTree:
        provenance: dict[str, list[str | float]] = {}
        for entry in block.provenance:
            key = entry.key.text
            values: list[str | float] = []
            for literal in entry.values:
                if isinstance(literal, ast.StringLiteral):
                    values.append(literal.value)
                elif isinstance(literal, ast.NumberValue):
                    values.append(literal.value)
                else:
                    values.append(literal.name.text)
            expected = KNOWN_PROVENANCE.get(key)
            if key in provenance:
                self.sink.error("E242", f"provenance `{key}` is given twice", scope.path,
                                entry.key.span, hint="give each provenance entry once")
            elif expected is None:
                self.sink.warning("W242", f"unknown provenance entry `{key}`", scope.path,
                                  entry.key.span, hint=did_you_mean(key, KNOWN_PROVENANCE)
                                  or "it is kept but not interpreted")
            elif expected == "int" and not all(isinstance(v, float) and v.is_integer()
                                               for v in values):
                self.sink.error("E242", f"provenance `{key}` must be a whole number",
                                scope.path, entry.span, hint=f"write `{key} 0;`")
            elif expected == "string" and not all(isinstance(v, str) for v in values):
                self.sink.error("E242", f"provenance `{key}` must be a string", scope.path,
                                entry.span, hint=f"write `{key} \"...\";`")
            provenance[key] = values
        stack: list[ast.TreeNode] = [block.tree]
        while stack:
            node = stack.pop()
            if isinstance(node, ast.Split):
                self._column(node.feature, hfa, scope)
                stack.extend((node.right, node.left))
                continue
            total = 0.0
            names: set[str] = set()
            for probability in node.distribution:
                state = probability.state.text
                if state not in hfa.states:
                    self._unknown("state", probability.state, scope.path, hfa.states)
                if state in names:
                    self.sink.error("E219", f"state `{state}` appears twice in one leaf",
                                    scope.path, probability.state.span,
                                    hint="give each state one probability")
                names.add(state)
                p = probability.probability.value
                if not 0.0 <= p <= 1.0:
                    self.sink.error("E217", f"probability {probability.probability.text} is "
                                    "outside [0, 1]", scope.path, probability.probability.span,
                                    hint="leaf probabilities are between 0 and 1")
                total += p
            if abs(total - 1.0) > 1e-6:
                self.sink.error("E215", f"leaf probabilities sum to {total:.6g}, not 1",
                                scope.path, node.span,
                                hint="the next-state distribution of a leaf must sum to 1")
        return m.LearnedTree(provenance, block.tree, block.span)

    # ---- whole-HFA checks --------------------------------------------------------------------

    def _check_recursion(self) -> None:
        every = self.library.all_hfas()
        uses = {hfa.qualified: [s.behavior for s in hfa.states.values()
                                if s.behavior_kind == "hfa" and s.behavior in every]
                for hfa in every.values()}
        try:  # the common case, no cycle: the standard library says so without networkx
            graphlib.TopologicalSorter(uses).prepare()
            return
        except graphlib.CycleError:
            pass
        import networkx as nx  # every cycle, to report each one: networkx enumerates them

        graph = nx.DiGraph()
        for hfa in every.values():
            graph.add_node(hfa.qualified)
            for state in hfa.states.values():
                if state.behavior_kind == "hfa" and state.behavior in every:
                    graph.add_edge(hfa.qualified, state.behavior, state=state.name,
                                   span=state.span, path=hfa.path)
        reported: set[frozenset[str]] = set()
        for cycle in sorted(nx.simple_cycles(graph), key=lambda c: (len(c), c)):
            key = frozenset(cycle)
            if key in reported:
                continue
            reported.add(key)
            # Start the printed cycle at the HFA defined first, so the message is stable.
            first = min(cycle, key=lambda n: (every[n].path, every[n].span))
            at = cycle.index(first)
            ordered = cycle[at:] + cycle[:at]
            edge = graph.edges[ordered[0], ordered[1 % len(ordered)]]
            text = " -> ".join(ordered + [ordered[0]])
            self.sink.error("E205", f"recursion: {text}", edge["path"], edge["span"],
                            hint="an HFA may not use itself, directly or through others; "
                            "break the cycle")

    def _check_hfa_structure(self, hfa: m.HfaDef) -> None:
        if hfa.start is None or hfa.start not in hfa.states:
            return
        successors: dict[str, set[str]] = {s: set() for s in hfa.states}
        any_targets = {r.target for r in hfa.any_rules if r.target in hfa.states}
        for state in hfa.states.values():
            out = successors[state.name]
            out |= any_targets
            out |= {r.target for r in hfa.rules.get(state.name, []) if r.target in hfa.states}
            tree = hfa.learned.get(state.name)
            if tree is not None:
                out |= {p.state.text for p in ast.tree_leaves(tree.root)
                        for p in p.distribution if p.state.text in hfa.states}
            if state.is_flag_state:
                out.add(hfa.start)
            if state.name in hfa.awaiting:  # its tree, once learned, may lead anywhere
                out |= set(hfa.states)
        reached = {hfa.start}
        queue = [hfa.start]
        while queue:
            for nxt in sorted(successors[queue.pop()]):
                if nxt not in reached:
                    reached.add(nxt)
                    queue.append(nxt)
        for state in hfa.states.values():
            if state.name not in reached:
                self.sink.warning("W221", f"state `{state.name}` of hfa `{hfa.name}` can never "
                                  "be reached from the start state", hfa.path, state.span,
                                  hint="add a rule leading to it, or remove it")
            elif (len(hfa.states) > 1 and not state.is_flag_state
                  and not (successors[state.name] - {state.name})):
                self.sink.warning("W222", f"state `{state.name}` of hfa `{hfa.name}` has no way "
                                  "out", hfa.path, state.span,
                                  hint="add rules or a learned tree for it, or an `any` rule")

    # ---- layouts -----------------------------------------------------------------------------

    def _define_layouts(self) -> None:
        for entry in self.spaces["layout"].entries.values():
            decl = entry.node
            assert isinstance(decl, ast.LayoutDecl)
            layout = self._layout(decl, entry.path)
            if layout is not None:
                self.library.layouts[entry.name] = layout

    def _layout(self, decl: ast.LayoutDecl, path: str) -> m.LayoutDef | None:
        scope = self._file_scope(path)
        lib = self.library
        roots = [i for i in decl.items if isinstance(i, ast.RootsDecl)]
        levels = [i for i in decl.items if isinstance(i, ast.LevelDecl)]
        counts = {i.kind: i for i in decl.items if isinstance(i, ast.CountDecl)}
        if not roots:
            self.sink.error("E306", f"layout `{decl.name.text}` does not say how many roots it "
                            "has", path, decl.name.span, hint="add e.g. `roots 1;`")
        elif roots[0].count < 1:
            self.sink.error("E306", "a layout needs at least one root", path,
                            roots[0].count_span, hint="write `roots 1;` or more")
        for extra in roots[1:]:
            self.sink.error("E306", "`roots` is given twice", path, extra.span,
                            hint="give it once")
        if not levels:
            self.sink.error("E302", f"layout `{decl.name.text}` has no levels", path,
                            decl.name.span, hint="add `level 0: AgentKind runs Behavior;`")
            return None
        numbers = [lv.level for lv in levels]
        expected = list(range(max(numbers), -1, -1))
        if numbers != expected:
            self.sink.error("E302", "levels must run from the top down to 0, one each: expected "
                            + ", ".join(map(str, expected)) + ", got " + ", ".join(map(str, numbers)),
                            path, levels[0].span, hint="number the levels N, N-1, ..., 0 in order")
        defs: list[m.LevelDef] = []
        for index, level in enumerate(levels):
            kind = self._lookup("kind", level.kind, scope, what="agent kind or controller")
            level_def = m.LevelDef(level.level, level.kind.text, level.runs.name.text,
                                   group=level.group, span=level.span)
            defs.append(level_def)
            if kind is None:
                continue
            is_agent = level.kind.text in lib.agents
            if level.level == 0 and not is_agent:
                self.sink.error("E303", f"level 0 is the agents, but `{level.kind.text}` is a "
                                "controller", path, level.kind.span,
                                hint="put an agent kind at level 0" + (
                                    f" (e.g. `{next(iter(lib.agents))}`)" if lib.agents else ""))
            if level.level > 0 and is_agent:
                self.sink.error("E303", f"level {level.level} needs a controller, but "
                                f"`{level.kind.text}` is an agent kind", path, level.kind.span,
                                hint="agents run only at level 0")
            if level.level > 0 and level.group is None:
                self.sink.error("E305", f"level {level.level} does not say how many subordinates "
                                "each controller heads", path, level.span,
                                hint="add `over 5` (or another group size)")
            if level.group is not None and level.level == 0:
                self.sink.error("E305", "agents at level 0 have no subordinates", path,
                                level.group_span, hint="remove `over N` from level 0")
            if level.group is not None and level.group < 1:
                self.sink.error("E305", "a controller with no subordinates", path,
                                level.group_span, hint="use `over 1` or more")
            below = levels[index + 1] if index + 1 < len(levels) else None
            controller = lib.controllers.get(level.kind.text)
            if controller is not None and below is not None and \
                    controller.name not in self._blind_controllers and \
                    below.kind.text not in controller.subordinates and \
                    (below.kind.text in lib.controllers or below.kind.text in lib.agents):
                self.sink.error("E304", f"controller `{controller.name}` is over "
                                f"{' | '.join(controller.subordinates) or 'nothing'}, but level "
                                f"{below.level} runs `{below.kind.text}`", path, below.kind.span,
                                hint=f"put a kind `{controller.name}` controls at level "
                                f"{below.level}, or add it to `over` of `{controller.name}`")
            self._layout_runs(level, level_def, scope)
        layout = m.LayoutDef(decl.name.text, roots[0].count if roots else 1, defs,
                             path=path, span=decl.name.span)
        total = 0
        for n in layout.units_per_level().values():
            total += n
        if total > MAX_LAYOUT_UNITS:
            self.sink.error("E309", f"layout `{decl.name.text}` holds {total} units, more than "
                            f"the limit of {MAX_LAYOUT_UNITS}", path, decl.name.span,
                            hint="use fewer roots or smaller groups")
            return layout
        for kind, attribute in (("agents", "agents"), ("controllers", "controllers")):
            declared = counts.get(kind)
            if declared is None:
                continue
            actual = getattr(layout, attribute)
            setattr(layout, f"declared_{kind}", declared.count)
            if declared.count != actual:
                shape = " x ".join([str(layout.roots)] + [str(lv.group) for lv in levels
                                                          if lv.group is not None])
                self.sink.error("E307", f"layout `{decl.name.text}` declares {declared.count} "
                                f"{kind} but its levels give {actual} ({shape})", path,
                                declared.count_span,
                                hint=f"write `{kind} {actual};` or change the group sizes/roots")
        return layout

    def _layout_runs(self, level: ast.LevelDecl, level_def: m.LevelDef, scope: _Scope) -> None:
        lib = self.library
        name = level.runs.name
        if level.kind.text in lib.controllers:
            controller = lib.controllers[level.kind.text]
            hfa = controller.hfas.get(name.text)
            if hfa is None:
                self.sink.error("E308", f"controller `{controller.name}` has no HFA "
                                f"`{name.text}` to run", scope.path, name.span,
                                hint=did_you_mean(name.text, controller.hfas) or
                                "a level runs one of its controller's HFAs")
                return
            level_def.runs = hfa.qualified
            level_def.arguments = self._bind(hfa.params, level.runs, _Scope(
                scope.path, scope.visible, controller), f"hfa `{hfa.qualified}`")
        elif level.kind.text in lib.agents:
            owners = [c.name for c in lib.controllers.values() if name.text in c.hfas]
            if owners and name.text not in lib.behaviors and name.text not in lib.hfas:
                self.sink.error("E308", f"agent kind `{level.kind.text}` cannot run "
                                f"`{name.text}`: it is an HFA of controller `{owners[0]}`",
                                scope.path, name.span,
                                hint="an agent level runs one of the library's basic behaviors "
                                "or top-level HFAs; a controller's HFA runs on a controller "
                                "level")
                return
            entry = self._lookup("behavior", name, scope)
            if entry is None:
                return
            params = (lib.behaviors[entry.name].params if entry.name in lib.behaviors
                      else lib.hfas[entry.name].params)
            level_def.arguments = self._bind(params, level.runs, scope, f"`{entry.name}`")

    def _check_world(self) -> None:
        names = {}
        for name, path, span in self.worlds:
            names.setdefault(name, (path, span))
        if len(names) > 1:
            (first, (p1, s1)), *rest = sorted(names.items(), key=lambda kv: kv[1])
            for name, (path, span) in rest:
                self.sink.error("E239", f"the library names two worlds: `{first}` and `{name}`",
                                path, span, hint="a library runs in one world",
                                related=[Related(p1, s1, f"world `{first}` named here")])
        if names:
            self.library.world = sorted(names.items(), key=lambda kv: kv[1])[0][0]


# ---- helpers ------------------------------------------------------------------------------------


def _hfa_flags(hfa: m.HfaDef, lib: m.Library) -> tuple[str, ...]:
    return hfa.flags


def _expr_span(expr: ast.Expr) -> Span:
    return getattr(expr, "span", NOWHERE)


def _call_text(call: ast.Call) -> str:
    if not call.has_parentheses:
        return call.name.text
    parts = []
    for argument in call.arguments:
        text = m._argument_text(argument)
        parts.append(f"{argument.keyword.text} = {text}" if argument.keyword else text)
    return f"{call.name.text}(" + ", ".join(parts) + ")"


def _relative_import(from_path: str, to_path: str) -> str:
    import os
    return os.path.relpath(to_path, os.path.dirname(from_path) or ".")


LibraryCheck = Callable[[m.Library], list[Diagnostic]]
