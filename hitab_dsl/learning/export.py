"""Fitted trees -> the .hfa language: learned blocks, and the trained HFA saved as a file.

A fitted ``DecisionTreeClassifier`` becomes an ``ast.LearnedBlock``: its splits are
``if Feature <= threshold`` tests (scikit-learn's convention) with the threshold written as
``repr(float(threshold))``, Python's shortest text that parses back to the identical float; its
leaves are next-state distributions in the classifier's ``classes_`` order (zero-probability
states omitted; ``-> S`` when one state has probability 1) with the leaf's training samples.
The probabilities are scikit-learn's own leaf values — exactly what ``predict_proba`` returns —
so a tree loaded back with :func:`hitab_dsl.learning.trees.from_ast` predicts what the fitted
classifier predicted.

:func:`save_trained_hfa` writes the trained HFA. The file holds ``format 1;``, an ``import``
of the file that defines the original HFA (its path relative to the new file) and the trained
HFA under a new name (``<Name>Trained`` by default), because an HFA name is unique in a
library. The import, rather than a standalone copy of what the HFA needs, keeps one definition
of every primitive and sub-HFA: a copy would redeclare them, and two definitions of one name in
a library are an error (``E407``) — the trained file could not sit next to the original. With
``replace=True`` the original file is rewritten instead: its declaration of the HFA is replaced
by the trained one (same name) through the AST and the formatter, which keep the rest of the
file and its comments. HFAs of a controller are saved in their own file (a controller cannot be
reopened in another file): in place, or beside the original under a new name in the same
controller block. ``substitute`` rebinds the trained HFA's states to other HFAs (trained
sub-behaviors), checked by :func:`check_substitute`.

Saving trims, as the paper says: states never reached from the start state by any learned or
hand-written transition and never a training target are dropped, and so are the feature
columns no tree or rule tests (aliases kept). A trained state's learned block takes the place
of its hand-written rules or earlier learned tree; the states that got no examples keep theirs.
The text is checked by loading it before anything is written, and written atomically.
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
from sklearn.tree import DecisionTreeClassifier

from hitab_dsl.atomic import atomic_write
from hitab_dsl.diagnostics import Diagnostic, HitabError, did_you_mean
from hitab_dsl.language import ast
from hitab_dsl.language.parser import MAX_FILE_BYTES
from hitab_dsl.reading import read_text
from hitab_dsl.language.fmt import format_ast
from hitab_dsl.language.parser import MAX_FILE_BYTES, parse_text
from hitab_dsl.language.transformer import RESERVED_WORDS
from hitab_dsl.learning.fit import StateTrees, corrections
from hitab_dsl.model import load_library
from hitab_dsl.model import model as m
from hitab_dsl.outputs import TRAINED_HFA, TRAINED_MARKER, check_output, is_trained_hfa
from hitab_dsl.model.loader import SUPPORTED_FORMAT, display_path

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
LEAF = -1


# ---- one tree -----------------------------------------------------------------------------


def number(value: float) -> ast.NumberValue:
    """A number node whose text parses back to exactly ``value``."""
    value = float(value)
    return ast.NumberValue(repr(value), value)


def _whole(value: int) -> ast.NumberValue:
    return ast.NumberValue(str(int(value)), float(value))


def tree_to_ast(classifier: DecisionTreeClassifier, classes: Sequence[str],
                columns: Sequence[ast.Call]) -> ast.TreeNode:
    """The fitted tree as language nodes. ``classes`` names ``classifier.classes_`` in order;
    ``columns[j]`` is how the tree's feature ``j`` is written (an alias or a feature call)."""
    t = classifier.tree_
    if len(classes) != t.value.shape[2]:
        raise ValueError(f"{len(classes)} class names for a tree of {t.value.shape[2]} classes")
    built: list[ast.TreeNode | None] = [None] * t.node_count
    # scikit-learn numbers nodes depth first, children after their parent: build bottom-up.
    for i in range(t.node_count - 1, -1, -1):
        left, right = int(t.children_left[i]), int(t.children_right[i])
        if left == LEAF:
            built[i] = _leaf(t.value[i, 0], classes, int(t.n_node_samples[i]))
        else:
            built[i] = ast.Split(columns[int(t.feature[i])], number(t.threshold[i]),
                                 built[left], built[right])  # type: ignore[arg-type]
            built[left] = built[right] = None
    root = built[0]
    assert root is not None
    return root


def _leaf(row: np.ndarray, classes: Sequence[str], samples: int) -> ast.Leaf:
    total = float(row.sum())
    if abs(total - 1.0) > 1e-9:  # scikit-learn < 1.4 stored counts; predict_proba normalised
        row = row / total
    entries = tuple(ast.Probability(ast.Name(classes[k]), number(row[k]))
                    for k in range(len(classes)) if row[k] > 0.0)
    single = len(entries) == 1 and entries[0].probability.value == 1.0
    if single:  # written `-> S`; the parser reads that as probability "1"
        entries = (ast.Probability(entries[0].state, ast.NumberValue("1", 1.0)),)
    return ast.Leaf(entries, single=single, samples=samples)


def column_calls(hfa: m.HfaDef, decl: ast.HfaDecl) -> list[ast.Call]:
    """How each column is referred to in a tree: its alias, else the feature call as written."""
    uses = [u for i in decl.items if isinstance(i, ast.FeaturesDecl) for u in i.uses]
    if len(uses) != len(hfa.columns):  # only when the library has errors (checked before)
        raise ValueError(f"hfa `{hfa.qualified}`: its features line and columns disagree")
    return [ast.Call(ast.Name(u.alias.text)) if u.alias is not None else u.call for u in uses]


def learned_block(trees: StateTrees, state: str, columns: Sequence[ast.Call], *,
                  traces: Sequence[str] = ()) -> ast.LearnedBlock:
    """``from State learned { provenance {...} tree }`` for one fitted state."""
    classifier = trees.trees_[state]
    classes = trees.classes_of(state)
    examples = trees.examples_[state]
    entries: list[ast.ProvenanceEntry] = []

    def entry(key: str, *values: ast.Literal) -> None:
        entries.append(ast.ProvenanceEntry(ast.Name(key), tuple(values)))

    if traces:
        entry("traces", *(ast.StringLiteral(h) for h in traces))
    entry("examples", _whole(len(examples)))
    fixes = corrections(examples)
    if fixes:
        entry("corrections", _whole(fixes))
    entry("random_state", _whole(trees.random_state))
    entry("sklearn", ast.StringLiteral(trees.sklearn_version_))
    if trees.criterion != "gini":
        entry("criterion", ast.StringLiteral(trees.criterion))
    if trees.max_depth is not None:
        entry("max_depth", _whole(trees.max_depth))
    if trees.min_samples_leaf != 1:
        entry("min_samples_leaf", _whole(trees.min_samples_leaf))
    entry("classes", *(ast.StringLiteral(c) for c in classes))
    return ast.LearnedBlock(ast.Name(state), tuple(entries),
                            tree_to_ast(classifier, classes, columns))


# ---- the trained HFA ----------------------------------------------------------------------


@dataclass(frozen=True)
class TrainedHfa:
    """What :func:`trained_hfa` built and :func:`save_trained_hfa` wrote."""

    name: str
    decl: ast.HfaDecl
    states: tuple[str, ...]  # kept, in declaration order
    columns: tuple[str, ...]  # kept column keys, in order
    dropped_states: tuple[str, ...]
    dropped_columns: tuple[str, ...]
    learned: tuple[str, ...]  # states given a new learned block
    path: Path | None = None
    text: str = ""
    diagnostics: tuple[Diagnostic, ...] = ()  # warnings of the written file, when loaded
    reads_flags: tuple[str, ...] = ()  # flags its kept columns and rules read (raised(...))
    substitute: tuple[tuple[str, str], ...] = ()  # (original, substitute) the states now run

    def __repr__(self) -> str:
        # Short: the text and the declaration are long; they are attributes, not the summary.
        where = f" -> {self.path}" if self.path is not None else ""
        learned = ", ".join(self.learned) or "none"
        return (f"<TrainedHfa {self.name}{where}: {len(self.states)} states, learned "
                f"{learned}" + (f"; {len(self.diagnostics)} warning(s)" if self.diagnostics
                                else "") + ">")


def find_decl(file_ast: ast.FileAst, hfa: m.HfaDef) -> ast.HfaDecl:
    """The declaration of ``hfa`` in the AST of the file that defines it."""
    for item in file_ast.items:
        if hfa.scope is None and isinstance(item, ast.HfaDecl) and item.name.text == hfa.name:
            return item
        if (hfa.scope is not None and isinstance(item, ast.ControllerDecl)
                and item.name.text == hfa.scope):
            for inner in item.items:
                if isinstance(inner, ast.HfaDecl) and inner.name.text == hfa.name:
                    return inner
    raise KeyError(f"`{hfa.qualified}` is not declared in {hfa.path}")


def hfa_decl(library: m.Library, hfa: m.HfaDef) -> ast.HfaDecl:
    """The declaration of ``hfa`` as the library's text has it."""
    return find_decl(_original(library, hfa), hfa)


def _original(library: m.Library, hfa: m.HfaDef) -> ast.FileAst:
    text = library.files.get(hfa.path)
    if text is None:
        text = read_text(hfa.path, MAX_FILE_BYTES)
    result = parse_text(text, hfa.path)
    if result.ast is None or not result.ok:
        raise HitabError(result.diagnostics)
    return result.ast


def trained_hfa(library: m.Library, hfa_name: str, trees: StateTrees, *, name: str | None = None,
                trim: bool = True, traces: Sequence[str] = (),
                substitute: Mapping[str, str] | None = None) -> TrainedHfa:
    """The trained HFA as a declaration (not written anywhere). ``substitute`` rebinds the
    states that run an HFA to another HFA (``{"Goto": "GotoTrained"}``); it is checked with
    :func:`check_substitute` (HitabError on any problem)."""
    hfa = library.hfa(hfa_name)
    if not hasattr(trees, "trees_"):
        raise ValueError("the StateTrees instance is not fitted yet; call fit() first")
    if trees.hfa_.qualified != hfa.qualified:
        raise ValueError(f"the trees were fitted for `{trees.hfa_.qualified}`, not "
                         f"`{hfa.qualified}`")
    decl = hfa_decl(library, hfa)
    calls = column_calls(hfa, decl)
    new_blocks = {s: learned_block(trees, s, calls, traces=traces) for s in trees.trees_}
    # Transitions as they will be: new trees (replacing rules or earlier trees), then the
    # hand-written rules and earlier learned trees of the states not trained.
    trees_by_state: dict[str, ast.TreeNode] = {s: t.root for s, t in hfa.learned.items()}
    trees_by_state.update({s: b.tree for s, b in new_blocks.items()})
    rules = {s: r for s, r in hfa.rules.items() if s not in new_blocks}
    # A trained state's transitions are its tree alone: the `any` block, which S3 tries first
    # from every state, would otherwise overrule what was learned. Its rules move into the own
    # rule blocks of the states not trained (first, as S3 tries them), and the block goes.
    any_block = next((i for i in decl.items if isinstance(i, ast.AnyBlock)), None)
    moving = any_block is not None and bool(new_blocks)
    if moving:
        stuck = [st for st in hfa.learned if st not in new_blocks]
        if stuck:
            raise HitabError([Diagnostic(
                "L118", f"`{hfa.qualified}` has an `any` block and state `{stuck[0]}` keeps an "
                "earlier learned tree: the block's rules cannot move into that state",
                hfa.path, any_block.span,
                hint=f"train `{stuck[0]}` too (give it examples), or remove the `any` block")])
        for st in hfa.states:
            if st not in new_blocks:
                rules[st] = [*hfa.any_rules, *rules.get(st, [])]
    successors: dict[str, set[str]] = {}
    any_targets = set() if moving else {r.target for r in hfa.any_rules}
    for state in hfa.states.values():
        out = set(any_targets)
        out |= {r.target for r in rules.get(state.name, [])}
        if state.name in trees_by_state:
            out |= {p.state.text for leaf in ast.tree_leaves(trees_by_state[state.name])
                    for p in leaf.distribution}
        if state.is_flag_state and hfa.start:
            out.add(hfa.start)
        successors[state.name] = out & set(hfa.states)
    if trim:
        seeds = [s for s in (hfa.start, *trees.targets_) if s]
        kept = set(seeds)
        queue = list(seeds)
        while queue:
            for nxt in sorted(successors[queue.pop()]):
                if nxt not in kept:
                    kept.add(nxt)
                    queue.append(nxt)
    else:
        kept = set(hfa.states)
    states = tuple(s for s in hfa.states if s in kept)
    # Columns some kept rule or tree tests.
    used: set[int] = set()
    conditions = [] if moving else [r.condition for r in hfa.any_rules]
    conditions += [r.condition for s in states for r in rules.get(s, [])]
    for condition in conditions:
        for node in ast.walk_expr(condition):
            if isinstance(node, (ast.FeatureTest, ast.Comparison, ast.Membership)):
                column = m.column_of(hfa, node.feature)
                if column is not None:
                    used.add(column.index)
    for s in states:
        if s in trees_by_state:
            for split in ast.tree_splits(trees_by_state[s]):
                column = m.column_of(hfa, split.feature)
                if column is not None:
                    used.add(column.index)
    keep_columns = [c.index for c in hfa.columns if c.index in used or not trim]
    items: list[ast.HfaItem] = []
    placed: set[str] = set()
    for item in decl.items:
        if isinstance(item, ast.FeaturesDecl):
            uses = [u for j, u in enumerate(item.uses) if j in keep_columns]
            if uses:
                items.append(ast.FeaturesDecl(tuple(uses), item.span))
        elif isinstance(item, ast.StateDecl):
            if item.name.text in kept:
                items.append(item)
        elif isinstance(item, ast.AnyBlock):
            if not moving:
                items.append(item)
        elif isinstance(item, (ast.RulesBlock, ast.LearnedBlock, ast.AwaitsTraining)):
            state = item.state.text
            if state not in kept:
                continue
            if state in new_blocks:
                items.append(new_blocks[state])
            elif moving and isinstance(item, ast.AwaitsTraining):
                continue  # still untrained: it gets the any block's rules below
            elif moving and isinstance(item, ast.RulesBlock):
                items.append(ast.RulesBlock(item.state, any_block.rules + item.rules, item.span))
            else:
                items.append(item)
            placed.add(state)
    if moving:  # untrained states with no rules of their own get the any block's
        items.extend(ast.RulesBlock(ast.Name(st), any_block.rules) for st in states
                     if st not in new_blocks and st not in placed)
    items.extend(new_blocks[s] for s in states if s in new_blocks and s not in placed)
    reads = flags_read(library, hfa, [hfa.columns[j] for j in keep_columns], conditions)
    pairs: tuple[tuple[str, str], ...] = ()
    if substitute:
        problems = check_substitute(library, hfa, substitute, states=states, reads=reads)
        if problems:
            raise HitabError(problems)
        pairs = tuple(substitute.items())
        items = [_rebound(i, dict(pairs)) if isinstance(i, ast.StateDecl) else i for i in items]
    new_name = name or hfa.name
    new_decl = ast.HfaDecl(ast.Name(new_name), decl.params, tuple(items), decl.span)
    return TrainedHfa(
        new_name, new_decl, states, tuple(hfa.columns[j].key for j in keep_columns),
        tuple(s for s in hfa.states if s not in kept),
        tuple(c.key for c in hfa.columns if c.index not in keep_columns),
        tuple(s for s in states if s in new_blocks), reads_flags=reads, substitute=pairs)


# ---- substituting sub-behaviors -----------------------------------------------------------
# A trained HFA's transitions read only its own features, so they stay valid whichever
# implementation of a sub-behavior its states run: `Goto` or the trained `GotoTrained`. A
# substitution rebinds those states, if the substitute can stand in for the original: it is an
# HFA of the library, takes the same kinds of parameters, and raises every flag the original
# raises that the parent reads.


def flags_read(library: m.Library, hfa: m.HfaDef, columns: Iterable[m.Column],
               conditions: Iterable[ast.Expr] = ()) -> tuple[str, ...]:
    """The flags ``hfa`` reads from its sub-behaviors: through its flag feature ``columns``
    (``Done = raised(done)``) and ``raised(flag)`` in ``conditions``; sorted."""
    flags: set[str] = set()
    for column in columns:
        feature = library.features.get(column.feature)
        if feature is not None and feature.source == "flag" and feature.flag:
            flags.add(feature.flag)
    for condition in conditions:
        for node in ast.walk_expr(condition):
            if isinstance(node, ast.Raised):
                flags.add(node.flag.text)
    return tuple(sorted(flags))


def check_substitute(library: m.Library, hfa: m.HfaDef | str, substitute: Mapping[str, str], *,
                     states: Iterable[str] | None = None,
                     reads: Iterable[str] | None = None) -> list[Diagnostic]:
    """What is wrong with rebinding ``hfa``'s ``states`` (default: all) by ``substitute``
    (original HFA name -> substitute HFA name), when the HFA reads the flags ``reads``
    (default: every flag its columns and rules read). Codes L113-L116 (docs/training.md)."""
    if isinstance(hfa, str):
        hfa = library.hfa(hfa)
    kept = list(hfa.states) if states is None else list(states)
    if reads is None:
        conditions = [r.condition for r in hfa.any_rules]
        conditions += [r.condition for rules in hfa.rules.values() for r in rules]
        reads = flags_read(library, hfa, hfa.columns, conditions)
    reads = set(reads)
    every = library.all_hfas()
    runs: dict[str, list[m.StateDef]] = {}  # sub-HFA name as written -> kept states running it
    for state_name in kept:
        state = hfa.states[state_name]
        if state.behavior_kind == "hfa":
            runs.setdefault(state.behavior.split(".")[-1], []).append(state)
    out: list[Diagnostic] = []
    for original, new in substitute.items():
        if original not in runs:
            hint = did_you_mean(original, runs)
            out.append(Diagnostic(
                "L113", f"no state of `{hfa.qualified}` runs an HFA `{original}`; only what its "
                "states run can be substituted", hfa.path, hfa.span,
                hint=hint or ("its states run " + ", ".join(f"`{n}`" for n in sorted(runs))
                              if runs else "its states run basic behaviors only")))
            continue
        first = runs[original][0]
        original_def = every[first.behavior]
        try:
            replacement = library.hfa(new)
        except KeyError as error:
            message = str(error.args[0]) if error.args else new
            hint = message.split("; ", 1)[1] if "; " in message else None
            out.append(Diagnostic("L114", f"the substitute for `{original}` does not exist: "
                                  f"{message.split('; ', 1)[0]}", hfa.path, first.span,
                                  hint=hint or "train and save it first (it must be in the "
                                  "library)"))
            continue
        if replacement.qualified == hfa.qualified or replacement.qualified == original_def.qualified:
            out.append(Diagnostic("L114", f"`{new}` cannot stand in for `{original}` in "
                                  f"`{hfa.qualified}`: it is the same HFA or the HFA itself",
                                  hfa.path, first.span, hint="name another HFA"))
            continue
        mine = [p.kind for p in original_def.params]
        theirs = [p.kind for p in replacement.params]
        if mine != theirs:
            out.append(Diagnostic(
                "L115", f"`{replacement.qualified}` takes ({_signature(replacement)}) but "
                f"`{original_def.qualified}` takes ({_signature(original_def)}): the states "
                f"running `{original}` bind parameters of those kinds", hfa.path, first.span,
                hint="substitute an HFA with the same kinds of parameters, in the same order"))
            continue
        missing = sorted((set(original_def.flags) & reads) - set(replacement.flags))
        if missing:
            out.append(Diagnostic(
                "L116", f"`{replacement.qualified}` never raises "
                + ", ".join(f"`{f}`" for f in missing) + f", which `{original_def.qualified}` "
                f"raises and `{hfa.qualified}` reads", hfa.path, first.span,
                hint="train the substitute with the states that raise "
                + ("it" if len(missing) == 1 else "them") + " (keep them from being trimmed)"))
    return out


def _signature(hfa: m.HfaDef) -> str:
    return ", ".join(p.signature() for p in hfa.params) or "no parameters"


def _rebound(item: ast.StateDecl, substitute: Mapping[str, str]) -> ast.StateDecl:
    call = item.binding.call
    if item.binding.direct or call.name.text not in substitute:
        return item
    new_call = ast.Call(ast.Name(substitute[call.name.text], call.name.span), call.arguments,
                        call.has_parentheses, call.span)
    return ast.StateDecl(item.name, ast.Binding(new_call, item.binding.direct, item.binding.span),
                         item.start, item.raises, item.span)


def save_trained_hfa(library: m.Library, hfa_name: str, trees: StateTrees,
                     out_path: str | Path | None = None, *, new_name: str | None = None,
                     trim: bool = True, replace: bool = False, traces: Sequence[str] = (),
                     substitute: Mapping[str, str] | None = None) -> TrainedHfa:
    """Write the trained HFA (see the module docstring) and return what was written.

    Three ways: ``out_path`` given: a new file that imports the original and declares
    ``new_name`` (default ``<Name>Trained``); ``replace=True``: the HFA rewritten in its own
    file under its own name; an HFA of a controller with neither: the trained HFA saved
    *beside* the original inside the same controller block (``new_name``, default
    ``<Name>Trained``), replacing an earlier declaration of that name there.

    ``traces`` are the content hashes written as each tree's ``traces`` provenance.
    ``substitute`` rebinds states to other HFAs (``{"Goto": "GotoTrained"}``; see
    :func:`check_substitute`), importing their files where needed. Raises HitabError (with
    diagnostics) and writes nothing when the name is taken, a substitution is refused, or the
    text would not load cleanly; ValueError for arguments that contradict each other.
    """
    hfa = library.hfa(hfa_name)
    if not library.ok:
        raise HitabError(library.errors)
    substitute = dict(substitute or {})
    if replace:
        if new_name is not None and new_name != hfa.name:
            raise ValueError("replace=True keeps the HFA's name; do not give new_name")
        target = Path(hfa.path)
        if out_path is not None and Path(out_path).resolve() != target.resolve():
            raise ValueError(f"replace=True rewrites {hfa.path} in place; out_path must be "
                             "that file or None")
        built = trained_hfa(library, hfa.qualified, trees, name=hfa.name, trim=trim,
                            traces=traces, substitute=substitute)
        original = _original(library, hfa)
        text = format_ast(_with_imports(_replace_decl(original, hfa, built.decl), library,
                                        built, target))
    elif out_path is None:
        if hfa.scope is None:
            raise ValueError("out_path is required unless replace=True (or the HFA belongs to a "
                             "controller: then it is saved beside the original)")
        target = Path(hfa.path)
        name = new_name or f"{hfa.name}Trained"
        _check_beside_name(library, hfa, name)
        built = trained_hfa(library, hfa.qualified, trees, name=name, trim=trim, traces=traces,
                            substitute=substitute)
        original = _original(library, hfa)
        text = format_ast(_with_imports(_beside_decl(original, hfa, built.decl), library, built,
                                        target))
    else:
        if hfa.scope is not None:
            raise HitabError([Diagnostic(
                "L110", f"`{hfa.qualified}` belongs to controller `{hfa.scope}`, which cannot be "
                "reopened in another file", hfa.path, hfa.span,
                hint="save it beside the original in its controller (no out_path; "
                "`hitab train` without -o), or in place (replace=True, `--replace`)")])
        target = Path(out_path)
        name = new_name or f"{hfa.name}Trained"
        _check_name(library, name, target, retraining=None if new_name else hfa.name)
        _check_not_a_library_file(library, name, target)
        # Any other existing file there is replaced only when it is an earlier training
        # output; a symlink is written through (its target is checked and written).
        target = check_output(out_path, TRAINED_HFA, reading=library.files)
        built = trained_hfa(library, hfa.qualified, trees, name=name, trim=trim, traces=traces,
                            substitute=substitute)
        imports = [_relative(hfa.path, target)]
        for path in _substitute_files(library, built):
            relative = _relative(path, target)
            if relative not in imports and Path(path).resolve() != target.resolve():
                imports.append(relative)
        file_ast = ast.FileAst((ast.FormatDecl(SUPPORTED_FORMAT),
                                *(ast.Import(i) for i in imports), built.decl))
        rebound = "".join(f"// States running `{old}` run `{new}` (substituted when saved).\n"
                          for old, new in built.substitute)
        text = (f"// {name}: `{hfa.qualified}` with transitions learned from demonstration.\n"
                + rebound + f"{TRAINED_MARKER}; edit with care (provenance "
                "records what it came from).\n\n" + format_ast(file_ast))
    _check_size(text, target, trees)
    diagnostics = _check_loads(text, target)
    atomic_write(target, text)
    return TrainedHfa(built.name, built.decl, built.states, built.columns, built.dropped_states,
                      built.dropped_columns, built.learned, target, text, tuple(diagnostics),
                      built.reads_flags, built.substitute)


def _relative(path: str, target: Path) -> str:
    return Path(os.path.relpath(Path(path).resolve(), target.resolve().parent)).as_posix()


def _substitute_files(library: m.Library, built: TrainedHfa) -> list[str]:
    """The files defining the substitutes the trained HFA's states now run, in order."""
    out: list[str] = []
    for _, new in built.substitute:
        path = library.hfa(new).path
        if path not in out:
            out.append(path)
    return out


def _with_imports(file_ast: ast.FileAst, library: m.Library, built: TrainedHfa,
                  target: Path) -> ast.FileAst:
    """``file_ast`` (rewritten in place at ``target``) importing the substitutes' files it
    does not import yet, after its last import."""
    have = {(target.resolve().parent / i.path).resolve()
            for i in file_ast.items if isinstance(i, ast.Import)}
    extra = [ast.Import(_relative(path, target)) for path in _substitute_files(library, built)
             if Path(path).resolve() not in have and Path(path).resolve() != target.resolve()]
    if not extra:
        return file_ast
    items = list(file_ast.items)
    last = max((k for k, i in enumerate(items) if isinstance(i, (ast.Import, ast.FormatDecl))),
               default=-1)
    items[last + 1:last + 1] = extra
    return ast.FileAst(tuple(items), file_ast.comments)


def _beside_decl(file_ast: ast.FileAst, hfa: m.HfaDef, decl: ast.HfaDecl) -> ast.FileAst:
    """The controller block of ``hfa`` with ``decl`` right after the original, or in place of
    an earlier declaration of the same name in that block."""
    original = find_decl(file_ast, hfa)
    name = decl.name.text
    items: list[ast.Item] = []
    for item in file_ast.items:
        if isinstance(item, ast.ControllerDecl) and item.name.text == hfa.scope:
            earlier = [i for i in item.items if isinstance(i, ast.HfaDecl) and i.name.text == name]
            inner: list[ast.ControllerItem] = []
            for i in item.items:
                if earlier and i is earlier[0]:
                    inner.append(decl)
                elif i in earlier:
                    continue
                else:
                    inner.append(i)
                    if i is original and not earlier:
                        inner.append(decl)
            items.append(ast.ControllerDecl(item.name, item.subordinates, tuple(inner), item.span))
        else:
            items.append(item)
    return ast.FileAst(tuple(items), file_ast.comments)


def _check_beside_name(library: m.Library, hfa: m.HfaDef, name: str) -> None:
    """A trained controller HFA saved beside the original needs a name nothing else has,
    except an earlier declaration of that name in the same controller (it is replaced)."""
    if not _NAME.match(name) or name in RESERVED_WORDS:
        raise HitabError([Diagnostic("L111", f"`{name}` cannot name an HFA", hfa.path, hfa.span,
                                     hint="a name is letters, digits and _, not starting with a "
                                     "digit, and not a reserved word")])
    controller = library.controllers[hfa.scope or ""]
    mine = controller.hfas.get(name)
    if mine is not None and mine.name == hfa.name:
        raise HitabError([Diagnostic(
            "L117", f"`{name}` is the HFA being trained; the trained HFA saved beside it needs "
            "a name of its own", hfa.path, hfa.span,
            hint=f"give another name (`--name {hfa.name}Trained`), or --replace")])
    earlier = controller.hfas.get(name)
    # An earlier training of this HFA (a subset of its states, and learned) is replaced;
    # anything else of that name in the block is not ours to overwrite.
    ours = (earlier is not None and bool(earlier.learned)
            and set(earlier.states) <= set(hfa.states))
    spaces: list[tuple[str, dict]] = [
        (f"controller `{controller.name}`'s HFA", {k: v for k, v in controller.hfas.items()
                                                  if not (k == name and ours)}),
        (f"controller `{controller.name}`'s feature", controller.features),
        (f"controller `{controller.name}`'s target", controller.targets),
        ("HFA", library.hfas), ("behavior", library.behaviors), ("feature", library.features),
        ("target", library.targets), ("controller", library.controllers),
        ("agent kind", library.agents), ("layout", library.layouts), ("flag", library.flags)]
    for what, space in spaces:
        for other, definition in space.items():
            plain = other.split(".")[-1]
            if plain.lower() != name.lower():
                continue
            raise HitabError([Diagnostic(
                "L117", f"`{name}` would clash with the {what} `{plain}`: the trained HFA saved "
                f"beside `{hfa.qualified}` needs a name nothing else in the library has",
                getattr(definition, "path", hfa.path) or hfa.path,
                getattr(definition, "span", hfa.span),
                hint="give another name (`--name`)")])


def _replace_decl(file_ast: ast.FileAst, hfa: m.HfaDef, decl: ast.HfaDecl) -> ast.FileAst:
    original = find_decl(file_ast, hfa)
    items: list[ast.Item] = []
    for item in file_ast.items:
        if item is original:
            items.append(decl)
        elif isinstance(item, ast.ControllerDecl) and hfa.scope == item.name.text:
            inner = tuple(decl if i is original else i for i in item.items)
            items.append(ast.ControllerDecl(item.name, item.subordinates, inner, item.span))
        else:
            items.append(item)
    return ast.FileAst(tuple(items), file_ast.comments)


def _check_name(library: m.Library, name: str, target: Path,
                retraining: str | None = None) -> None:
    """Refuse a name the library has already, unless it is the file being overwritten, or
    (``retraining`` names the source HFA and the default name is kept) the library's own
    earlier training of that HFA while the new one is written outside the library's folder:
    a retrained version beside the shipped one, which imports the library and is not one of
    its files."""
    if not _NAME.match(name) or name in RESERVED_WORDS:
        raise HitabError([Diagnostic("L111", f"`{name}` cannot name an HFA", str(target),
                                     hint="a name is letters, digits and _, not starting with a "
                                     "digit, and not a reserved word")])
    here = target.resolve()
    for space in (library.hfas, library.behaviors):
        for other, definition in space.items():
            if other.lower() != name.lower():
                continue
            if Path(definition.path).resolve() == here:
                continue  # the file being overwritten (an earlier training)
            if retraining is not None and other == f"{retraining}Trained" and \
                    _outside_library(library, here) and is_trained_hfa(Path(definition.path)):
                continue
            raise HitabError([Diagnostic(
                "L111", f"the library already defines `{other}`; the trained HFA needs a name "
                "of its own", definition.path, definition.span,
                hint="give another name (`--name`), or replace the original (`--replace`)")])


def _outside_library(library: m.Library, target: Path) -> bool:
    folders = {Path(path).resolve().parent for path in library.files}
    return not any(target.is_relative_to(folder) for folder in folders)


def _check_not_a_library_file(library: m.Library, name: str, target: Path) -> None:
    """Saving may overwrite an earlier training output of the same HFA, never a library file
    that holds anything else: nothing already saved is lost."""
    here = target.resolve()
    for path in library.files:
        if Path(path).resolve() != here:
            continue
        result = parse_text(library.files[path], path)
        decls = [i for i in (result.ast.items if result.ast else ())
                 if not isinstance(i, (ast.FormatDecl, ast.Import))]
        if len(decls) == 1 and isinstance(decls[0], ast.HfaDecl) and decls[0].name.text == name:
            return  # an earlier `hitab train` of this HFA: regenerate it
        raise HitabError([Diagnostic(
            "L112", f"{path} is a file of the library; saving the trained HFA there would "
            "overwrite what it holds", path, hint="write to a new file (e.g. "
            f"`{Path(path).with_name(name.lower() + '.hfa').as_posix()}`), or use --replace to "
            "rewrite the HFA in its own file")])


def _check_size(text: str, target: Path, trees: StateTrees) -> None:
    """A trained file too large to load again (E108) is refused before it is written, with
    what to change: the trees of many contradictory examples grow with the examples."""
    size = len(text.encode("utf-8"))
    if size <= MAX_FILE_BYTES:
        return
    nodes = sum(t.tree_.node_count for t in trees.trees_.values())
    # Leaves, and so the text, shrink about in proportion to the examples a leaf must hold.
    suggested = int(trees.min_samples_leaf * size / MAX_FILE_BYTES * 1.6) + 1
    raise HitabError([Diagnostic(
        "L119", f"the trained HFA would be {size / 2**20:.1f} MiB, more than a .hfa file may hold "
        f"({MAX_FILE_BYTES / 2**20:.0f} MiB): its trees have {nodes:,} nodes", str(target),
        hint=f"learn smaller trees: --min-samples-leaf {suggested} (min_samples_leaf="
        f"{suggested}) or a smaller --max-depth")])


def _check_loads(text: str, target: Path) -> list[Diagnostic]:
    """Load the text as it will be (at ``target``, so imports resolve); raise on errors. The
    text is read from memory: no temporary file is made, so an interrupted save leaves nothing
    behind that a library would load."""
    if not target.parent.is_dir():  # a mistyped -o is an error, not a new directory tree
        raise FileNotFoundError(2, "no such directory", str(target.parent))
    loaded = load_library(target, unsaved={target: text})
    shown = display_path(target)
    mine = [d for d in loaded.diagnostics if d.path == shown]
    if not loaded.ok:
        raise HitabError([Diagnostic(d.code, d.message, str(target) if d in mine else d.path,
                                     d.span, d.hint, d.related) for d in loaded.errors])
    return [Diagnostic(d.code, d.message, str(target), d.span, d.hint, d.related) for d in mine]


def trace_hash(data: bytes) -> str:
    """How a trace is named in provenance: ``sha256:<hex>`` of its bytes."""
    return "sha256:" + hashlib.sha256(data).hexdigest()


# ---- walking ------------------------------------------------------------------------------




__all__ = ["TrainedHfa", "check_substitute", "column_calls", "find_decl", "flags_read", "hfa_decl",
           "learned_block", "number", "save_trained_hfa", "trace_hash", "trained_hfa",
           "tree_to_ast"]
