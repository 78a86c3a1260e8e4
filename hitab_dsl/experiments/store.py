"""An experiment's results on disk: one Parquet dataset per experiment.

::

    out/exp1/
        experiment.json              # what the results belong to (hashes, sizes, seeds)
        parts/groups-trained-000-024.parquet    # one file per finished task, runs 0..24
        failed/...                   # runs that raised, with their error (retried on --resume)

    out/sweep/                       # an experiment with a grid: a folder per cell
        parts/c1a2b3c4d5e/swarm-hand-0000-0019.parquet

Each part holds one row per run: the experiment and treatment, the run's index and seed
(entropy and spawn key), ``status`` ("ok" or "failed") and ``error``, the sampled ticks and the
metric at each (``ticks``, ``values``; the last tick always), ``final``, the engine, the
config, library and experiment-file hashes, the package versions and the run's share of the
task's wall time; in a grid also the cell's id (``cell``) and one column per factor
(``world.arena``), so ``pandas.read_parquet("out/sweep/parts")`` is the whole table. Every file is written to a temporary name in its folder and moved into place
(:func:`hitab_dsl.atomic.atomic_write`), so a crash loses at most the tasks in flight, and a
reader never sees half a file.
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from hitab_dsl.atomic import atomic_write

FORMAT = 1
SCHEMA = pa.schema([
    ("experiment", pa.string()), ("treatment", pa.string()), ("run", pa.int64()),
    ("status", pa.string()), ("error", pa.string()),
    ("seed_entropy", pa.string()), ("spawn_key", pa.list_(pa.int64())),
    ("ticks", pa.list_(pa.int64())), ("values", pa.list_(pa.int64())), ("final", pa.int64()),
    ("engine", pa.string()), ("steps", pa.int64()), ("config_hash", pa.string()),
    ("library_hash", pa.string()), ("experiment_hash", pa.string()),
    ("versions", pa.string()), ("seconds", pa.float64()),
])


class Store:
    """The results folder of one experiment (see the module doc)."""

    def __init__(self, folder: str | Path, schema: pa.Schema = SCHEMA):
        self.folder = Path(folder)
        self.schema = schema  # SCHEMA, or with a grid's columns (run.result_schema)
        self.parts = self.folder / "parts"
        self.failed = self.folder / "failed"
        self.manifest_path = self.folder / "experiment.json"

    # ---- the manifest --------------------------------------------------------------------------

    def manifest(self) -> dict[str, Any] | None:
        if not self.manifest_path.exists():
            return None
        return json.loads(self.manifest_path.read_text(encoding="utf-8"))

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        text = json.dumps({"format": FORMAT, **manifest}, indent=2, sort_keys=True) + "\n"
        atomic_write(self.manifest_path, text.encode("utf-8"))

    def holds_results(self) -> bool:
        return self.manifest_path.exists() or any(self.parts.rglob("*.parquet"))

    def clear(self) -> None:
        """Forget every result (``--fresh``)."""
        for folder in (self.parts, self.failed):
            if folder.exists():
                shutil.rmtree(folder)
        if self.manifest_path.exists():
            self.manifest_path.unlink()

    def clear_treatment(self, treatment: str) -> None:
        """Forget one treatment's runs (``--redo``)."""
        for folder in (self.parts, self.failed):
            for path in folder.rglob("*.parquet"):
                if path.name.rsplit("-", 2)[0] == treatment:
                    path.unlink()

    def clear_failed(self) -> None:
        """Failed runs are run again on resume: their records go."""
        if self.failed.exists():
            shutil.rmtree(self.failed)

    # ---- parts ---------------------------------------------------------------------------------

    def write(self, name: str, rows: list[dict[str, Any]]) -> Path:
        """One task's rows, as ``parts/<name>.parquet`` (failed runs: ``failed/<name>``);
        ``name`` may hold a cell's folder (``c1a2b3c4d5e/swarm-0000-0001``)."""
        ok = [r for r in rows if r["status"] == "ok"]
        bad = [r for r in rows if r["status"] != "ok"]
        written = self.parts / f"{name}.parquet"
        for folder, chosen in ((self.parts, ok), (self.failed, bad)):
            if not chosen:
                continue
            table = pa.Table.from_pylist(chosen, schema=self.schema)
            buffer = io.BytesIO()
            pq.write_table(table, buffer, compression="zstd")
            atomic_write(folder / f"{name}.parquet", buffer.getvalue(), make_parents=True)
        return written

    def rows(self, include_failed: bool = True) -> list[dict[str, Any]]:
        """Every stored run (ok ones first), as dicts."""
        out: list[dict[str, Any]] = []
        folders = [self.parts] + ([self.failed] if include_failed else [])
        for folder in folders:
            for path in sorted(folder.rglob("*.parquet")):
                out.extend(pq.read_table(path).to_pylist())
        return out

    def done(self) -> set[tuple[str, str, int]]:
        """(cell id, treatment, run) of every run stored as finished (cell "" without a
        grid)."""
        return {(r.get("cell") or "", r["treatment"], r["run"])
                for r in self.rows(include_failed=False)}


__all__ = ["FORMAT", "SCHEMA", "Store"]
