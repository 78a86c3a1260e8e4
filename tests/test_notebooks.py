"""Every notebook under notebooks/ runs top to bottom (found by glob).

The code cells are executed in order in one namespace, from the notebooks folder, and each
cell's last expression is passed through IPython-style display: if it has ``_repr_svg_``, the
SVG must be produced. (Running them in a Jupyter kernel arrives with the live-demonstrator
notebooks; this keeps the logic of every notebook tested now.)
"""

from __future__ import annotations

import ast
import json
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks() -> None:
    assert NOTEBOOKS


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[n.name for n in NOTEBOOKS])
def test_notebook_runs(notebook: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(notebook.parent)
    cells = json.loads(notebook.read_text(encoding="utf-8"))["cells"]
    namespace: dict[str, object] = {"__name__": "__notebook__"}
    shown = 0
    for index, cell in enumerate(cells):
        if cell["cell_type"] != "code":
            continue
        source = "".join(cell["source"])
        tree = ast.parse(source, filename=f"{notebook.name}[{index}]")
        last = tree.body[-1] if tree.body and isinstance(tree.body[-1], ast.Expr) else None
        if last is not None:
            tree.body = tree.body[:-1]
        exec(compile(tree, f"{notebook.name}[{index}]", "exec"), namespace)
        if last is not None:
            value = eval(compile(ast.Expression(last.value), f"{notebook.name}[{index}]", "eval"),
                         namespace)
            svg = getattr(value, "_repr_svg_", None)
            if svg is not None:
                text = svg()
                assert text and "<svg" in text, f"cell {index} displays no SVG"
                shown += 1
    assert os.getcwd() == str(notebook.parent)
    assert shown >= 1 or "show(" not in notebook.read_text(encoding="utf-8")
