"""The files fused.py is made of, and their digest: numba's cache for fused.py watches only
fused.py, so fused.py caches only while these are the files it was generated from."""

from __future__ import annotations

import hashlib
from pathlib import Path

from hitab_dsl.reading import own_source

HERE = Path(__file__).resolve().parent
KERNELS = HERE / "kernels.py"
PLAN = HERE / "plan.py"
FORAGE_KERNELS = HERE.parent / "worlds" / "forage_kernels.py"
SOURCES = (KERNELS, PLAN, FORAGE_KERNELS)


def sources_digest(paths=SOURCES) -> str:
    """The digest of the files fused.py's compiled code is made of (its cache holds their code,
    inlined or linked in)."""
    digest = hashlib.sha256()
    try:
        for path in paths:
            digest.update(own_source(path))
    except OSError:  # no sources to compare (an install without them): never current
        return "unreadable"
    return digest.hexdigest()[:16]


def kernels_compiled() -> bool:
    """Whether numba has this machine's code for the fused pass already (its cache index beside
    fused.py, newer than fused.py), so a first run can say it compiles (15-30 s) instead of
    staying silent. A guess for messages only: numba decides for itself."""
    import os

    fused = HERE / "fused.py"
    folders = [HERE / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        folders.append(Path(os.environ["NUMBA_CACHE_DIR"]))
    try:
        built = fused.stat().st_mtime
        return any(index.stat().st_mtime >= built for folder in folders if folder.is_dir()
                   for index in folder.rglob("fused.forage_agents-*.nbi"))
    except OSError:
        return True  # nothing to go by: say nothing
