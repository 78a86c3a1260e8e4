"""Imports inside hitab_dsl go one way, down the pipeline (DESIGN.md section 2).

Every ``import`` in ``hitab_dsl/**/*.py`` is read with :mod:`ast` (module level, inside
functions, under ``TYPE_CHECKING``: a lazy import is still a dependency). A module may import
its own stage or an earlier one. ``viz``, ``notebook``, ``lsp`` and ``cli`` are leaves: no
other stage imports them (``cli`` and ``notebook`` draw with ``viz``, ``cli`` starts ``lsp``).
The exceptions are Jupyter's hooks, which may import a leaf lazily inside their body: a
``_repr_svg_`` method draws with ``viz``, and the package's ``load_ipython_extension`` (``%load_ext
hitab_dsl``) loads the ``%%hfa`` magic of ``notebook``.

A new stage folder must be given its place in ``STAGES`` below; the test says so.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

PACKAGE = "hitab_dsl"
PACKAGE_DIR = Path(__file__).resolve().parents[1] / PACKAGE

# Stage -> rank; a module may import only stages of a rank <= its own. Stages after `bundle`
# are the ones DESIGN.md plans (learning -> runtime -> worlds -> experiments), placed now so
# that adding their folders does not need this file; `api` is the package's own __init__,
# which re-exports the public API (viz's `show` included) and so sits above every stage but
# the CLI.
STAGES: dict[str, int] = {
    "diagnostics": 0,
    "atomic": 0,  # the shared atomic file writer: every stage that saves uses it
    "reading": 0,  # the shared reader of input files: regular files only, capped
    "outputs": 0,  # which existing files an output option may replace
    "language": 10,
    "model": 20,
    "graphs": 30,
    "bundle": 40,
    "learning": 50,
    "runtime": 60,
    "worlds": 70,
    "engine": 72,  # the batched engine: runs worlds (their batch interface), never the CLI
    "demonstrators": 75,  # scripted demonstrators: drive training sessions in worlds
    "experiments": 80,
    "viz": 90,
    "notebook": 92,  # the live panel and the notebooks' studies: draws with viz
    "api": 95,
    "lsp": 98,  # the language server: checks with model and worlds; only the CLI starts it
    "cli": 100,
}
LEAVES = {"viz", "notebook", "lsp", "cli"}
# Functions that may import a leaf lazily, in their body: Jupyter's rich display hooks, and
# IPython's extension hook (`%load_ext hitab_dsl` calls the package's, which loads the magic).
LAZY_LEAF_IMPORTS = {"_repr_svg_": {"viz"}, "load_ipython_extension": {"notebook"}}


@dataclass(frozen=True)
class Import:
    path: Path
    line: int
    text: str  # the import as written, e.g. "from hitab_dsl.viz.render import library_svg"
    target: str  # the hitab_dsl module imported, dotted, e.g. "hitab_dsl.viz.render"
    function: str | None  # innermost enclosing function, None at module level


def stage_of_module(dotted: str) -> str:
    """``hitab_dsl.model.loader`` -> ``model``; ``hitab_dsl`` itself -> ``api``."""
    parts = dotted.split(".")
    assert parts[0] == PACKAGE, dotted
    if len(parts) == 1 or parts[1] == "__init__":
        return "api"
    return parts[1]


def module_name(path: Path) -> str:
    relative = path.relative_to(PACKAGE_DIR.parent).with_suffix("")
    parts = list(relative.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def _resolve_relative(path: Path, level: int, module: str | None) -> str:
    """The absolute module of ``from .{level}module import ...`` written in ``path``."""
    package = module_name(path).split(".")
    if not is_package(path):
        package = package[:-1]
    base = package[: len(package) - (level - 1)] if level > 1 else package
    return ".".join(base + ([module] if module else []))


def _is_submodule(dotted: str) -> bool:
    base = PACKAGE_DIR.parent.joinpath(*dotted.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def imports_in(path: Path, source: str | None = None) -> list[Import]:
    """Every import of a hitab_dsl module in ``path`` (``source`` overrides the file's text)."""
    text = source if source is not None else path.read_text(encoding="utf-8")
    tree = ast.parse(text, filename=str(path))
    lines = text.splitlines()
    found: list[Import] = []

    def visit(node: ast.AST, function: str | None) -> None:
        for child in ast.iter_child_nodes(node):
            inner = function
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                inner = child.name
            if isinstance(child, ast.Import):
                for alias in child.names:
                    if alias.name == PACKAGE or alias.name.startswith(PACKAGE + "."):
                        found.append(Import(path, child.lineno, _line(lines, child.lineno),
                                            alias.name, function))
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    module = _resolve_relative(path, child.level, child.module)
                else:
                    module = child.module or ""
                if module == PACKAGE or module.startswith(PACKAGE + "."):
                    # `from hitab_dsl import model` imports the stage `model`, not the root.
                    targets = [f"{module}.{a.name}" for a in child.names
                               if _is_submodule(f"{module}.{a.name}")]
                    if len(targets) < len(child.names):
                        targets.append(module)
                    for target in targets:
                        found.append(Import(path, child.lineno, _line(lines, child.lineno),
                                            target, function))
            visit(child, inner)

    visit(tree, None)
    return found


def _line(lines: list[str], number: int) -> str:
    return lines[number - 1].strip() if 0 < number <= len(lines) else ""


def violations(path: Path, source: str | None = None) -> list[str]:
    """Messages ``file:line: import ... (a may not import b)`` for one file."""
    own = stage_of_module(module_name(path))
    out: list[str] = []
    where = path.relative_to(PACKAGE_DIR.parent).as_posix()
    if own not in STAGES:
        return [f"{where}:1: stage `{own}` has no place in STAGES of "
                "tests/test_import_direction.py; add it in pipeline order"]
    for item in imports_in(path, source):
        other = stage_of_module(item.target)
        if other not in STAGES:
            out.append(f"{where}:{item.line}: {item.text}  (unknown stage `{other}`)")
            continue
        if other == own:
            continue
        if other in LEAVES and other in LAZY_LEAF_IMPORTS.get(item.function or "", set()):
            continue  # e.g. Library._repr_svg_ drawing itself with viz, lazily
        # The CLI and the notebook panel draw with viz; the package facade re-exports viz's
        # `show`; the CLI starts the language server. Nothing imports the notebook stage or
        # the CLI.
        if other in LEAVES and not (own in ("cli", "api", "notebook") and other == "viz"
                                    or own == "cli" and other == "lsp"):
            out.append(f"{where}:{item.line}: {item.text}  ({own} may not import {other}: "
                       f"{other} is a leaf that nothing imports)")
        elif STAGES[other] > STAGES[own]:
            out.append(f"{where}:{item.line}: {item.text}  ({own} may not import {other}, "
                       "a later stage)")
    return out


def source_files() -> list[Path]:
    return sorted(PACKAGE_DIR.rglob("*.py"))


def test_imports_go_down_the_pipeline() -> None:
    files = source_files()
    assert files, f"no Python files under {PACKAGE_DIR}"
    problems = [message for path in files for message in violations(path)]
    for message in problems:
        print(message)
    assert not problems, ("imports against the pipeline direction "
                          "(diagnostics < language < model < graphs < bundle < viz/cli):\n  "
                          + "\n  ".join(problems))


def test_the_checker_sees_every_kind_of_import() -> None:
    """The checker itself: relative, lazy and `from hitab_dsl import stage` imports count."""
    language_file = PACKAGE_DIR / "language" / "parser.py"
    model_file = PACKAGE_DIR / "model" / "model.py"
    bad = (
        "import hitab_dsl.model\n"
        "from hitab_dsl import graphs\n"
        "from ..bundle import compile\n"
        "def later():\n"
        "    from hitab_dsl.viz import render\n"
    )
    found = violations(language_file, bad)
    assert [m.split(":")[1] for m in found] == ["1", "2", "3", "5"], found
    assert "language may not import viz" in found[-1]
    ok = "from hitab_dsl.diagnostics import Span\nfrom . import ast\n"
    assert violations(language_file, ok) == []
    lazy = "class Library:\n    def _repr_svg_(self):\n        from hitab_dsl.viz import render\n"
    assert violations(model_file, lazy) == []
    eager = "class Library:\n    def show(self):\n        from hitab_dsl.viz import render\n"
    assert len(violations(model_file, eager)) == 1
