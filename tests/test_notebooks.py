"""Every notebook under notebooks/ runs top to bottom in a Jupyter kernel (found by glob).

Each notebook is executed with nbclient in a fresh ``python3`` kernel of this venv, from the
notebooks folder, within the time budget its metadata states (``hitab.time_budget_seconds``,
also written in its first cell): a notebook over its budget fails, naming the time. Outputs go
to a temporary folder (``HITAB_NOTEBOOK_OUT``); notebook 04 runs its experiments at the
``smoke`` size (``HITAB_NOTEBOOK_SIZE``). Every cell that shows a diagram must produce SVG, and
every panel must come out as a widget. Notebooks are stored without outputs.
"""

from __future__ import annotations

import ast
import json
import time
from pathlib import Path

import nbformat
import pytest
from IPython.core.inputtransformer2 import TransformerManager
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
WIDGET = "application/vnd.jupyter.widget-view+json"


def budget_of(notebook: Path) -> int:
    meta = json.loads(notebook.read_text(encoding="utf-8")).get("metadata", {})
    budget = meta.get("hitab", {}).get("time_budget_seconds")
    assert isinstance(budget, int) and budget > 0, (
        f"{notebook.name}: state a time budget in its metadata (hitab.time_budget_seconds)")
    return budget


def test_there_are_notebooks_numbered_in_order() -> None:
    assert [n.name[:3] for n in NOTEBOOKS] == ["01-", "02-", "03-", "04-", "05-"]


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[n.name for n in NOTEBOOKS])
def test_notebook_is_stored_without_outputs_and_states_its_budget(notebook: Path) -> None:
    nb = nbformat.read(notebook, as_version=4)
    nbformat.validate(nb)
    for index, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, (
                f"{notebook.name} cell {index} is stored with outputs; clear them")
    budget = budget_of(notebook)
    assert f"Time budget: {budget} s" in nb.cells[0].source, (
        f"{notebook.name}: its first cell must state the budget of its metadata ({budget} s)")


@pytest.mark.slow
@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[n.name for n in NOTEBOOKS])
def test_notebook_runs_top_to_bottom_within_its_budget(notebook: Path, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    budget = budget_of(notebook)
    monkeypatch.setenv("HITAB_NOTEBOOK_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("HITAB_NOTEBOOK_SIZE", "smoke")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(notebook, as_version=4)
    client = NotebookClient(nb, timeout=budget, kernel_name="python3",
                            resources={"metadata": {"path": str(notebook.parent)}},
                            startup_timeout=60)
    start = time.perf_counter()
    client.execute()
    took = time.perf_counter() - start
    assert took <= budget, (f"{notebook.name} ran in {took:.0f} s, over its stated budget of "
                            f"{budget} s")
    shown = widgets = 0
    for index, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        for output in cell.outputs:
            assert output.output_type != "error", f"{notebook.name} cell {index}: {output}"
            data = output.get("data", {})
            shown += "image/svg+xml" in data
            widgets += WIDGET in data
        # Magics (`%load_ext`, `%%hfa`) read as the Python IPython runs for them.
        tree = ast.parse(TransformerManager().transform_cell(cell.source))
        if cell.source.startswith("%%hfa"):
            text = "".join(o.get("text", "") for o in cell.outputs)
            assert "nothing bound" in text or any(
                "image/svg+xml" in o.get("data", {}) for o in cell.outputs), (
                f"{notebook.name} cell {index}: a %%hfa cell without errors shows no diagram")
        shown_last = tree.body[-1] if tree.body and isinstance(tree.body[-1], ast.Expr) \
            else None
        last = ast.unparse(shown_last) if shown_last is not None else ""
        if any(last.startswith(call) for call in ("Figure(", "show(")):
            assert any("image/svg+xml" in o.get("data", {}) for o in cell.outputs), (
                f"{notebook.name} cell {index} shows no diagram")
        if "Demonstrator(" in cell.source and (last.isidentifier()
                                                or last.startswith("Demonstrator(")):
            assert any(WIDGET in o.get("data", {}) for o in cell.outputs), (
                f"{notebook.name} cell {index} shows no panel")
    source = notebook.read_text(encoding="utf-8")
    assert shown >= 1 or "Figure(" not in source
    assert widgets >= 1 or "Demonstrator(" not in source
    print(f"{notebook.name}: {took:.1f} s (budget {budget} s)")
