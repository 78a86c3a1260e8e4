"""Where a notebook finds the repository's libraries and where it writes.

A notebook runs from ``notebooks/`` (JupyterLab started by ``bash tools/bootstrap.sh lab``),
from the repository root, or from a copy made by a test; :func:`repository` finds the folder
that holds ``library/`` from the working directory up, and :func:`output_folder` gives each
notebook its own folder under ``out/notebooks/`` (``$HITAB_NOTEBOOK_OUT`` instead, when set:
the test suite points it at a temporary folder so a test run writes nothing in the checkout).
"""

from __future__ import annotations

import os
from pathlib import Path

OUT_VARIABLE = "HITAB_NOTEBOOK_OUT"
REPOSITORY_VARIABLE = "HITAB_REPOSITORY"


def repository(start: str | Path | None = None) -> Path:
    """The folder holding ``library/``: ``$HITAB_REPOSITORY``, else the working directory (or
    ``start``) or the nearest parent that has one."""
    forced = os.environ.get(REPOSITORY_VARIABLE)
    if forced:
        return Path(forced).resolve()
    here = Path(start or Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if (folder / "library").is_dir():
            return folder
    raise FileNotFoundError(f"no library/ folder in {here} or above it; start Jupyter in the "
                            f"repository (bash tools/bootstrap.sh lab), or set "
                            f"{REPOSITORY_VARIABLE}")


def library_folder(name: str) -> Path:
    """``library/<name>`` of the repository (``"forage"``, ``"patrol"``)."""
    return repository() / "library" / name


def output_folder(name: str) -> Path:
    """A notebook's own output folder (created): ``$HITAB_NOTEBOOK_OUT/<name>`` or
    ``<repository>/out/notebooks/<name>``."""
    base = os.environ.get(OUT_VARIABLE)
    folder = Path(base) / name if base else repository() / "out" / "notebooks" / name
    folder.mkdir(parents=True, exist_ok=True)
    return folder


__all__ = ["OUT_VARIABLE", "REPOSITORY_VARIABLE", "library_folder", "output_folder",
           "repository"]
