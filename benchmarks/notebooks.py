"""How long each notebook takes to run top to bottom in a Jupyter kernel, against its budget.

Runs every notebook under notebooks/ with nbclient (as tests/test_notebooks.py does: outputs
to a temporary folder, notebook 04 at ``--size``, default ``smoke`` like the test suite) and
prints the whole run and its slowest cells.

    .venv/bin/python benchmarks/notebooks.py
    .venv/bin/python benchmarks/notebooks.py --size small notebooks/04-experiments.ipynb
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _seconds(cell) -> float | None:
    execution = cell.metadata.get("execution", {})
    start, end = execution.get("iopub.execute_input"), execution.get("shell.execute_reply")
    if not (start and end):
        return None
    parse = lambda text: datetime.fromisoformat(text.replace("Z", "+00:00"))  # noqa: E731
    return (parse(end) - parse(start)).total_seconds()


def main(argv: list[str] | None = None) -> int:
    import nbformat
    from nbclient import NotebookClient

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("notebooks", nargs="*", type=Path)
    parser.add_argument("--size", default="smoke", help="notebook 04's size (HITAB_NOTEBOOK_SIZE)")
    args = parser.parse_args(argv)
    paths = args.notebooks or sorted((ROOT / "notebooks").glob("*.ipynb"))
    with tempfile.TemporaryDirectory() as out:
        os.environ.update(HITAB_NOTEBOOK_OUT=out, HITAB_NOTEBOOK_SIZE=args.size,
                          MPLBACKEND="Agg")
        total = 0.0
        for path in paths:
            budget = json.loads(path.read_text())["metadata"]["hitab"]["time_budget_seconds"]
            nb = nbformat.read(path, as_version=4)
            start = time.perf_counter()
            NotebookClient(nb, timeout=3600, kernel_name="python3",
                           resources={"metadata": {"path": str(path.parent)}}).execute()
            took = time.perf_counter() - start
            total += took
            cells = sorted(((s, i) for i, c in enumerate(nb.cells) if c.cell_type == "code"
                            and (s := _seconds(c)) is not None), reverse=True)[:3]
            slowest = ", ".join(f"cell {i} {s:.1f} s" for s, i in cells)
            print(f"{path.name}: {took:.1f} s of a {budget} s budget (slowest: {slowest})",
                  flush=True)
        print(f"all {len(paths)} notebooks: {total:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
