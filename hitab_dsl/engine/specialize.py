"""The fused agent pass written out for one plan: its rules as comparisons, its trees as
nested tests, its features as straight-line code.

fused.py's pass reads the plan as data on every decision: which columns a node has, which
feature each column is, each rule as postfix code that ``kernels.holds`` interprets, each tree
as node arrays to walk. For one plan all of that is fixed, so this module writes the pass again
with it as code: per node, its columns (each world feature's code a constant, so the compiler
drops the branches of the other features); per (node, state), its ``any`` rules and its own
rules as Python conditions (``x[2] < 4.0``) instead of bytecode; and each learned tree as
nested tests instead of a walk. Leaves, flags, entering, behaviors and records stay as fused.py
has them. The arithmetic is the same: the same float64 comparisons in the same order, the same
float32 cast in a tree test, the same feature code. Measured (benchmarks/engine.py ``--only
specialize``, two runs): ticks 16-26% shorter (exp3 FourLevel625 x0.80-0.84, trained
x0.81-0.84, a batch of 20 Forage runs x0.74-0.75, a batch of 100 exp1 runs x0.78-0.81).

The source holds only numbers from the plan (codes, counts, thresholds written with ``repr``,
which reads back as the same float), never a name from a library, so loading a library still
runs no code of its own. It is written to a cache folder (``HITAB_CACHE_DIR``, else
``$XDG_CACHE_HOME/hitab_dsl`` or ``~/.cache/hitab_dsl``) as ``pass_<digest>.py``, the digest
being its own text's; numba caches its machine code next to it, so a plan compiles once per
machine (10-30 s) and loads in under a second after. Any change to fused.py, and so to
the kernels it copies, or to the plan gives another text and another file.

The written module's ``forage_tick`` is the whole tick's decisions: the controllers' aggregates
written out the same way (per level and feature: the subordinates' reads straight-line, the
condition an expression, the aggregate's loop; kernels.controller_features reads all of that as
data), kernels' controller decisions, then ``forage_agents``. One call a tick, one compile.

Compiling costs more than short runs save, so the engine specializes only when asked
(``BatchedEngine(..., specialize=True)``); :func:`worth_specializing` is the rule the CLI and
the experiment runner use.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import re
import sys
import textwrap
from pathlib import Path
from typing import Callable

import numpy as np

from hitab_dsl.atomic import atomic_write, exclusive_lock
from hitab_dsl.engine import plan as p
from hitab_dsl.reading import PASS_BYTES, UnreadableInput, own_source, read_capped

FUSED = Path(__file__).resolve().parent / "fused.py"
#: Specialize a run (or a treatment's runs, which share the compiled pass) from this many
#: agent-steps: the compile (10-30 s) costs about what 20% of 3e8 agent-steps saves.
SPECIALIZE_FROM = 300_000_000
COMPARISONS = ("<", "<=", ">", ">=", "==", "!=")


class NotSpecialized(RuntimeError):
    """Why a pass could not be written for a plan (the engine then runs fused.py's)."""


def cache_dir() -> Path:
    """Where the written passes and their compiled code live (an absolute path: numba keys its
    cache on the source file's path)."""
    if os.environ.get("HITAB_CACHE_DIR"):
        return Path(os.environ["HITAB_CACHE_DIR"]).absolute()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return (Path(base) / "hitab_dsl").absolute()


def worth_specializing(agent_steps: int, *, cached: bool = False) -> bool:
    """Whether a run of ``agent_steps`` (agents x ticks x runs sharing the pass) should be
    specialized: when the compile is already cached, or when the run is long enough to repay
    it."""
    return cached or agent_steps >= SPECIALIZE_FROM


# ---- the source --------------------------------------------------------------------------------


def _number(value: float) -> str:
    """A float64 as source that reads back as exactly that float."""
    value = float(value)
    if math.isnan(value):
        return "np.nan"
    if math.isinf(value):
        return "np.inf" if value > 0 else "-np.inf"
    return repr(value)


def rule_expression(code_i: np.ndarray, code_f: np.ndarray, start: int, length: int) -> str:
    """The postfix condition ``code[start:start+length]`` (kernels.holds) as one Python
    expression over ``x`` and ``flags``, with holds' results for every input."""
    stack: list[str] = []
    for q in range(start, start + length):
        op, a, b = (int(v) for v in code_i[q])
        if op == p.OP_CONST:
            stack.append("True" if a != 0 else "False")
        elif op == p.OP_RAISED:
            stack.append(f"(((flags >> {a}) & 1) != 0)")
        elif op == p.OP_TEST:
            stack.append(f"(x[{a}] != 0.0)")
        elif op == p.OP_MEMBER:
            stack.append(f"(0 <= int(x[{a}]) < 63 and (({b} >> int(x[{a}])) & 1) != 0)")
        elif op == p.OP_CMP:
            if not 0 <= b < len(COMPARISONS):
                raise NotSpecialized(f"comparison code {b} at {q}")
            stack.append(f"(x[{a}] {COMPARISONS[b]} {_number(code_f[q])})")
        elif op == p.OP_NOT:
            stack[-1] = f"(not {stack[-1]})"
        elif op in (p.OP_AND, p.OP_OR):
            operands = stack[len(stack) - a:] if a else []
            del stack[len(stack) - a:]
            word, empty = (" and ", "True") if op == p.OP_AND else (" or ", "False")
            stack.append(f"({word.join(operands)})" if operands else empty)
        else:
            raise NotSpecialized(f"operation code {op} at {q}")
    if len(stack) != 1:
        raise NotSpecialized(f"a condition at {start} leaves {len(stack)} values")
    return stack[0]


def _rules(tables) -> list[str]:
    """Per (node, state) group with rules: the first that holds names the target (S3)."""
    nodes, states, _, _, rules, code_i, code_f = tables[:7]
    lines = ["target = -1"]
    first = True
    for n in range(nodes.shape[0]):
        any_rules = range(int(nodes[n, p.N_ANY]), int(nodes[n, p.N_ANY] + nodes[n, p.N_NANY]))
        for s in range(int(nodes[n, p.N_NSTATES])):
            g = int(nodes[n, p.N_STATES]) + s
            own = range(int(states[g, p.S_RULES]), int(states[g, p.S_RULES] +
                                                        states[g, p.S_NRULES]))
            conditions = [(rule_expression(code_i, code_f, int(rules[r, 0]), int(rules[r, 1])),
                           int(rules[r, 2])) for r in (*any_rules, *own)]
            if not conditions:
                continue
            lines.append(f"{'if' if first else 'elif'} g == {g}:")
            first = False
            for k, (condition, target) in enumerate(conditions):
                lines.append(f"    {'if' if k == 0 else 'elif'} {condition}:")
                lines.append(f"        target = {target}")
    return lines


#: Trees deeper than this keep fused.py's walk (nested tests that deep would strain Python's
#: parser, and such trees are rare: scikit-learn's for a few demonstrations are shallow).
DEEPEST_TREE = 24


def _tree_tests(tree_nodes, thresholds, at: int, depth: int) -> list[str] | None:
    """Tree node ``at`` as nested tests setting ``lf`` (its leaf's row), or None when deeper
    than DEEPEST_TREE."""
    feature, left, right, leaf = (int(v) for v in tree_nodes[at])
    if left == -1:
        return [f"lf = {leaf}"]
    if depth >= DEEPEST_TREE:
        return None
    below = [_tree_tests(tree_nodes, thresholds, child, depth + 1) for child in (left, right)]
    if below[0] is None or below[1] is None:
        return None
    return [f"if np.float32(x[{feature}]) <= {_number(thresholds[at])}:",
            *("    " + line for line in below[0]), "else:", *("    " + line for line in below[1])]


def _trees(tables, walk: str) -> list[str]:
    """Per tree, its tests (float32 feature against the float64 threshold, as the walk does)
    and its class count ``k``; a tree too deep keeps ``walk``, fused.py's loop."""
    tree_nodes, thresholds, trees = tables[7], tables[8], tables[9]
    lines = []
    for t in range(trees.shape[0]):
        tests = _tree_tests(tree_nodes, thresholds, int(trees[t, 0]), 0)
        if tests is None:
            continue
        lines.append(f"{'if' if not lines else 'elif'} t == {t}:")
        lines.append(f"    k = {int(trees[t, 1])}")
        lines += ["    " + line for line in tests]
    if not lines:
        return walk.splitlines()
    return lines + ["else:", *("    " + line for line in walk.splitlines())]


def _columns(tables, slot_codes: np.ndarray, feature: str) -> list[str]:
    """Per node, its feature columns into ``x`` (S2), each world feature computed where first
    read this tick with its code a constant; then ``n`` and ``nc`` as fused.py has them."""
    nodes, _, _, cols = tables[:4]
    body = [line for line in feature.splitlines() if line.strip() != "feature = slot_feature[j]"]
    if len(body) != len(feature.splitlines()) - 1:
        raise NotSpecialized("forage_kernels.py's feature block does not begin with "
                             "'feature = slot_feature[j]'")
    lines = []
    for n in range(nodes.shape[0]):
        c0, nc = int(nodes[n, p.N_COLS]), int(nodes[n, p.N_NCOLS])
        lines.append(f"{'if' if n == 0 else 'elif'} here == {n}:")
        lines.append(f"    nc = {nc}")
        for k in range(nc):
            kind, ref = int(cols[c0 + k, 0]), int(cols[c0 + k, 1])
            if kind == p.REF_SLOT:
                lines += [f"    if stamp[a, {ref}] != tick:",
                          f"        stamp[a, {ref}] = tick",
                          f"        j = {ref}",
                          f"        feature = {int(slot_codes[ref])}",
                          *("        " + line for line in body),
                          f"        features[a, {ref}] = value",
                          f"    x[{k}] = features[a, {ref}]"]
            else:  # REF_FLAG: raised by the current state's behavior last tick
                lines.append(f"    x[{k}] = 1.0 if ((child_flags[a, d] >> {ref}) & 1) != 0 "
                             "else 0.0")
    lines += ["else:", "    nc = 0", "n = here"]
    return lines


#: The arguments of forage_agents after ``b, tick, draw_base``: the world's feature inputs,
#: which the written tick pass takes after ``b, positions, tick, draw_base`` and hands on.
_SIGNATURE = re.compile(r"def forage_agents\(b, tick, draw_base, ([^)]*)\):")


def _subordinate_reads(refs, r0: int, used: list[int]) -> list[str]:
    """kernels._subordinate_x for the argument indices an expression uses, into ``x<k>``."""
    lines = []
    for k in used:
        kind, ref = int(refs[r0 + k, 0]), int(refs[r0 + k, 1])
        if kind == p.REF_SLOT:
            lines.append(f"x{k} = features[sub, {ref}]")
        elif kind == p.REF_LASTFLAG:
            lines.append(f"x{k} = 1.0 if ((last_flags[sub] >> {ref}) & 1) != 0 else 0.0")
        else:  # REF_CFEAT
            lines.append(f"x{k} = cfeat[sub, {ref}]")
    return lines


def _aggregate(row, refs, code_i, code_f, group: int, bottom: bool) -> list[str]:
    """One controller feature row (kernels.controller_features) as code setting ``value``:
    the subordinates' values in order, any/all stopping at the first that decides."""
    aggregate, start, length = int(row[1]), int(row[2]), int(row[3])
    r0, condition = int(row[4]), int(row[8]) != 0
    if condition:
        test = re.sub(r"\bx\[(\d+)\]", r"x\1", rule_expression(code_i, code_f, start, length))
        each = f"1.0 if {test} else 0.0"
    else:  # the value of a feature, as controller_features reads it
        test = each = f"x{int(code_i[start, 1])}"
        test = f"({each} != 0.0)"
    used = sorted({int(k) for k in re.findall(r"\bx(\d+)\b", test)})
    reads = _subordinate_reads(refs, r0, used)
    if "flags" in test:  # holds' flags: last tick's of an agent, this tick's of a unit
        reads.insert(0, f"flags = {'last_flags' if bottom else 'unit_raised'}[sub]")
    walk = [f"for j in range({group}):", "    sub = sub0 + j", *("    " + r for r in reads)]
    if aggregate == 0:  # any
        return ["value = 0.0", *walk, f"    if {test}:", "        value = 1.0",
                "        break"]
    if aggregate == 1:  # all
        return ["value = 1.0", *walk, f"    if not {test}:", "        value = 0.0",
                "        break"]
    if aggregate in (2, 3, 4):  # count; fraction, mean
        total = f"pairwise_sum(values, {group})"
        value = total if aggregate == 2 else (f"{total} / {group}" if group else "0.0")
        return [*walk, f"    values[j] = {each}", f"value = {value}"]
    if aggregate in (5, 6):  # min, max: the first of equals, as _aggregate
        better = "<" if aggregate == 5 else ">"
        return ["value = 0.0", *walk, f"    v = {each}",
                f"    if j == 0 or v {better} value:", "        value = v"]
    raise NotSpecialized(f"aggregate code {aggregate}")


def _controller_aggregates(plan, window: str) -> list[str]:
    """kernels.controller_features for one plan: level by level from the bottom, each unit's
    features as code (world-provided ones are the world's, already in ``cfeat``), a ``within
    N`` window through the block controller_features has. Levels' unit counts and groups are
    the plan's; where each level's units start (which depends on the batch's runs) is read."""
    code_i, code_f = plan.tables[5], plan.tables[6]
    rows, offsets, refs = plan.controller.features, plan.controller.feature_offsets, \
        plan.controller.refs
    levels = [(int(level.units), int(level.group), len(level.features)) for level in plan.levels]
    depth = len(levels)
    lines = []
    for li in range(depth - 1, -1, -1):
        units, group, n_features = levels[li]
        bottom = li == depth - 1
        lines += [f"first = levels[{li}, 3]"]
        if not bottom:
            lines += [f"below = levels[{li + 1}, 3]"]
        lines += ["for run in range(runs):", f"    for i in range({units}):",
                  f"        u = first + run * {units} + i"]
        if bottom:
            lines.append(f"        sub0 = run * agents_per_run + i * {group}")
        else:
            lines.append(f"        sub0 = below + run * {levels[li + 1][0]} + i * {group}")
        written = False
        for f in range(n_features):
            row = rows[int(offsets[li]) + f]
            if int(row[0]) == p.SOURCE_WORLD:
                continue
            body = _aggregate(row, refs, code_i, code_f, group, bottom)
            slot = int(row[6])
            if slot >= 0:  # within N
                body += [f"slot = {slot}", f"size = {int(row[7])}",
                         f"aggregate = {int(row[1])}", *window.splitlines()]
            body.append(f"cfeat[u, {f}] = value")
            lines += ["        " + line for line in body]
            written = True
        if not written:
            lines.append("        pass")
    return lines or ["pass"]


def _tick_pass(text: str, plan, window: str) -> str:
    """The written pass's whole tick: the controllers (their aggregates as code, then
    kernels' decisions) and then forage_agents, in one call."""
    found = _SIGNATURE.search(text)
    if found is None:
        raise NotSpecialized("fused.py's forage_agents does not take (b, tick, draw_base, ...)")
    inputs = " ".join(found.group(1).split())
    lines = ["", "", "from hitab_dsl.engine.kernels import (  # noqa: E402",
             "    _aggregate_window, decide_controllers, mark_controller_slots, pairwise_sum)",
             "", ""]
    if plan.levels:
        lines += ["@njit(cache=True)",
                  "def _controller_aggregates(levels, runs, agents_per_run, features, "
                  "last_flags, unit_raised,",
                  "                           cfeat, history, history_count, history_next, "
                  "values, window):",
                  *("    " + line for line in _controller_aggregates(plan, window)),
                  "", ""]
        controllers_tick = [
            "    mark_controller_slots(b, tick)",
            "    _controller_aggregates(b.levels, b.runs, b.agents_per_run, b.features, "
            "b.last_flags,",
            "                           b.unit_raised, b.cfeat, b.history, b.history_count,",
            "                           b.history_next, b.values, b.window)",
            "    decide_controllers(b, positions, draw_base)"]
    else:
        controllers_tick = []
    lines += ["@njit(cache=True)",
              f"def forage_tick(b, positions, tick, draw_base, {inputs}):",
              '    """One tick\'s decisions: the controllers\', then the agents\'."""',
              *controllers_tick,
              f"    return forage_agents(b, tick, draw_base, {inputs})", ""]
    return text + "\n".join(lines)


def _between(text: str, begin: str, end: str) -> tuple[int, int, str]:
    """The span of the lines from the one holding ``begin`` to the one before ``end``, and the
    first one's indent."""
    if text.count(begin) != 1 or text.count(end) != 1:
        raise NotSpecialized(f"fused.py has not one '{begin}' and one '{end}'")
    start = text.rindex("\n", 0, text.index(begin)) + 1
    stop = text.rindex("\n", 0, text.index(end)) + 1
    indent = text[start:text.index(begin)]
    if stop <= start:
        raise NotSpecialized(f"fused.py has '{end}' before '{begin}'")
    return start, stop, indent


def render(plan, slot_codes: np.ndarray) -> str:
    """The specialized pass's module source, for a plan (its tables, its controllers') and its
    world's slot codes."""
    tables = plan.tables
    from hitab_dsl.engine.fused_sources import FORAGE_KERNELS, KERNELS
    from hitab_dsl.engine.generate_fused import block

    try:
        text = own_source(FUSED).decode("utf-8")
    except OSError as error:
        raise NotSpecialized(f"cannot read {FUSED}: {error.strerror or error}") from None
    # The pass links the kernels this process imported: it must be written from the fused.py
    # they were generated with, and that fused.py must be current (else its copies are old).
    from hitab_dsl.engine import fused

    if not fused.CURRENT or f'COMPILED_AGAINST = "{fused.COMPILED_AGAINST}"' not in text:
        raise NotSpecialized("fused.py is stale or changed since this process imported it")
    try:
        feature_text = block(own_source(FORAGE_KERNELS).decode("utf-8"), "feature",
                             "hitab_dsl/worlds/forage_kernels.py")
        window_text = block(own_source(KERNELS).decode("utf-8"), "window",
                            "hitab_dsl/engine/kernels.py")
    except (OSError, SystemExit) as error:  # the generator's way to name a marker
        raise NotSpecialized(str(error)) from None
    start, stop, indent = _between(text, "# specialize: begin tree", "# specialize: end tree")
    walk = textwrap.dedent(text[text.index("\n", start) + 1:stop])
    text = text[:start] + textwrap.indent("\n".join(_trees(tables, walk)) + "\n", indent) + \
        text[stop:]
    start, stop, indent = _between(text, "# specialize: begin rules", "# specialize: end rules")
    text = text[:start] + textwrap.indent("\n".join(_rules(tables)) + "\n", indent) + \
        text[stop:]
    start, stop, indent = _between(text, "# specialize: begin columns",
                                   "# specialize: end columns")
    text = text[:start] + textwrap.indent("\n".join(_columns(tables, slot_codes,
                                                             feature_text)) + "\n", indent) + \
        text[stop:]
    if "@njit(cache=CURRENT)" not in text or not text.startswith('"""'):
        raise NotSpecialized("fused.py is not what generate_fused.py writes")
    text = text.replace("@njit(cache=CURRENT)", "@njit(cache=True)")
    text = _tick_pass(text, plan, window_text)
    header = ('"""The fused agent pass for one plan (written by hitab_dsl/engine/specialize.py '
              'from fused.py; a cache file: deleting it costs a compile)."""\n')
    return header + text[text.index('"""', 3) + 3:]


# ---- the cache -----------------------------------------------------------------------------------


_LOADED: dict[str, Callable] = {}


def _holds(path: Path, source: str) -> bool:
    """Whether the cache file ``path`` holds exactly ``source`` (anything unreadable does not,
    and is written again or refused by the writer)."""
    try:
        return read_capped(path, PASS_BYTES) == source.encode("utf-8")
    except (UnreadableInput, OSError):
        return False


def cached_path(source: str, folder: Path | None = None) -> Path:
    digest = hashlib.sha256(source.encode("utf-8")).hexdigest()[:20]
    return (folder or cache_dir()) / f"pass_{digest}.py"


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except OSError:  # a folder that cannot be looked into (a name too long, no access)
        return False


def is_cached(plan, slot_codes: np.ndarray, folder: Path | None = None) -> bool:
    """Whether this plan's pass is already written here. numba's compiled code beside it is
    not checked: after a crash before the first tick, a numba upgrade or another
    ``NUMBA_CACHE_DIR``, the first tick compiles again."""
    try:
        return _is_file(cached_path(render(plan, slot_codes), folder))
    except NotSpecialized:
        return False


def specialized_pass(plan, slot_codes: np.ndarray, folder: Path | None = None, *,
                     only_cached: bool = False) -> Callable | None:
    """The ``forage_tick`` of this plan's pass (the controllers' and the agents' decisions,
    one call a tick), written to the cache if it is not there (or not byte for byte), then
    imported; numba compiles it at its first call, or loads it.
    ``only_cached``: None unless the pass is written already (see :func:`is_cached`)."""
    try:
        source = render(plan, slot_codes)
    except NotSpecialized:
        if only_cached:  # nothing written, nothing to say
            return None
        raise
    path = cached_path(source, folder)
    if only_cached and not _is_file(path):
        return None
    try:  # a file of that name with other bytes (damaged, edited) is written again
        if not _holds(path, source):
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(path, source)
    except (OSError, UnicodeDecodeError) as error:
        raise NotSpecialized(f"cannot write {path}: "
                             f"{getattr(error, 'strerror', None) or error} (set HITAB_CACHE_DIR "
                             "to a folder you can write)") from error
    if path.name in _LOADED:  # this process has it imported (the same source)
        return _LOADED[path.name]
    name = f"hitab_dsl_specialized_{path.stem}"
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            raise ImportError("no loader")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        tick_pass = module.forage_tick
    except Exception as error:  # a plan too large for Python's compiler, numba with nowhere
        sys.modules.pop(name, None)  # to cache, ...: the general pass runs instead
        raise NotSpecialized(f"cannot import {path}: {type(error).__name__}: {error}") from error
    _LOADED[path.name] = tick_pass
    return tick_pass


def pass_path(plan, slot_codes: np.ndarray, folder: Path | None = None) -> Path:
    """Where this plan's pass is written (NotSpecialized when it cannot be)."""
    return cached_path(render(plan, slot_codes), folder)


class FirstCall:
    """A written pass's first call, once per machine: numba compiles at the first call (10-30
    s), and the processes of an experiment's cluster that start the same plan together would
    each compile it. The first call holds an exclusive lock on a file beside the pass
    (``pass_<digest>.lock``, ``fcntl.flock``), so one process compiles and the others wait,
    then load what it cached. ``seconds`` is how long the first call took, ``compiled``
    whether this process compiled (numba missed its cache) rather than loaded."""

    def __init__(self, function: Callable, path: Path) -> None:
        self.function, self.lock_path = function, path.with_suffix(".lock")
        self.seconds, self.compiled = 0.0, False

    def __call__(self, *args):
        import time

        start = time.perf_counter()
        misses = _cache_misses(self.function)
        handle = exclusive_lock(self.lock_path)
        try:
            result = self.function(*args)
        finally:
            if handle is not None:
                handle.close()  # closing lets go of the lock
        self.seconds = time.perf_counter() - start
        self.compiled = _cache_misses(self.function) > misses
        return result


def _cache_misses(function: Callable) -> int:
    stats = getattr(function, "stats", None)  # numba's dispatcher (None with the JIT off)
    return sum(getattr(stats, "cache_misses", {}).values()) if stats is not None else 0


__all__ = ["FirstCall", "NotSpecialized", "SPECIALIZE_FROM", "cache_dir", "is_cached",
           "render", "rule_expression", "specialized_pass", "worth_specializing"]
