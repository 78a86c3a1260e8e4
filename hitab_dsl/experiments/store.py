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

Every file is read through :mod:`hitab_dsl.reading` (regular files only, capped). A part that
cannot be read as one of ours — truncated, empty, other bytes, another schema, as a full disk
or a killed copy leaves it — raises :class:`DamagedPart` naming it; ``--resume`` moves such
parts aside into ``damaged/`` (never deleting them) and runs their runs again, and ``hitab
report`` refuses them unless told to report from the rest (``skip_damaged``).
"""

from __future__ import annotations

import io
import json
import os
import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from hitab_dsl.atomic import atomic_write
from hitab_dsl.reading import MANIFEST_BYTES, PART_BYTES, UnreadableInput, read_capped, read_text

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


class DamagedPart(RuntimeError):
    """A results file that is not what this package wrote: ``path``, and ``why`` in words."""

    def __init__(self, path: Path, why: str):
        super().__init__(f"{path}: {why}")
        self.path, self.why = path, why


def read_part(path: Path) -> list[dict[str, Any]]:
    """One part's rows, or DamagedPart: unreadable, not Parquet, or without the columns
    (and types) every part has."""
    try:
        data = read_capped(path, PART_BYTES)
    except UnreadableInput as error:
        raise DamagedPart(path, f"cannot be read: it {error.reason}") from None
    except OSError as error:
        raise DamagedPart(path, f"cannot be read: {error.strerror or error}") from None
    if not data:
        raise DamagedPart(path, "is empty (0 bytes)")
    try:
        table = pq.read_table(pa.BufferReader(data))
    except (pa.ArrowException, OSError, ValueError) as error:
        kind = "truncated or not Parquet" if data[:4] == b"PAR1" else "not a Parquet file"
        raise DamagedPart(path, f"is {kind} ({type(error).__name__}: "
                          f"{str(error).splitlines()[0][:120]})") from None
    try:
        names = table.schema.names
        for expected in SCHEMA:
            if expected.name not in names:
                raise DamagedPart(path, f"has another schema: no column `{expected.name}`")
            found = table.schema.field(expected.name).type
            if found != expected.type:
                raise DamagedPart(path, f"has another schema: column `{expected.name}` is "
                                  f"{found}, not {expected.type}")
        return table.to_pylist()
    except (pa.ArrowException, ValueError) as error:  # names or values that are not text
        raise DamagedPart(path, f"holds columns or values that cannot be read "
                          f"({type(error).__name__})") from None


class Store:
    """The results folder of one experiment (see the module doc)."""

    def __init__(self, folder: str | Path, schema: pa.Schema = SCHEMA):
        self.folder = Path(folder)
        self.schema = schema  # SCHEMA, or with a grid's columns (run.result_schema)
        self.parts = self.folder / "parts"
        self.failed = self.folder / "failed"
        self.manifest_path = self.folder / "experiment.json"
        self.damaged_folder = self.folder / "damaged"

    # ---- the manifest --------------------------------------------------------------------------

    def manifest(self) -> dict[str, Any] | None:
        """What the results belong to; None when there is no experiment.json; DamagedPart
        when it is not one."""
        if not os.path.lexists(self.manifest_path):
            return None
        try:
            data = json.loads(read_text(self.manifest_path, MANIFEST_BYTES))
        except UnreadableInput as error:
            raise DamagedPart(self.manifest_path, f"cannot be read: it {error.reason}") from None
        except OSError as error:
            raise DamagedPart(self.manifest_path, f"cannot be read: "
                              f"{error.strerror or error}") from None
        except json.JSONDecodeError as error:
            raise DamagedPart(self.manifest_path, f"is not JSON ({error.msg} at line "
                              f"{error.lineno})") from None
        if not isinstance(data, dict) or "experiment" not in data:
            raise DamagedPart(self.manifest_path, "is not an experiment's manifest")
        return data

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

    def part_files(self, include_failed: bool = True) -> list[Path]:
        folders = [self.parts] + ([self.failed] if include_failed else [])
        return [path for folder in folders for path in sorted(folder.rglob("*.parquet"))]

    def rows(self, include_failed: bool = True,
             skip_damaged: bool = False) -> list[dict[str, Any]]:
        """Every stored run (ok ones first), as dicts. A damaged part raises DamagedPart,
        unless ``skip_damaged``: then it is left out (:meth:`damaged` names them)."""
        out: list[dict[str, Any]] = []
        for path in self.part_files(include_failed):
            try:
                out.extend(read_part(path))
            except DamagedPart:
                if not skip_damaged:
                    raise
        return out

    def damaged(self) -> list[DamagedPart]:
        """Every part that cannot be read as one of ours."""
        found = []
        for path in self.part_files():
            try:
                read_part(path)
            except DamagedPart as error:
                found.append(error)
        return found

    def move_aside(self, path: Path) -> Path:
        """Move a damaged file into ``damaged/`` (its place below the folder kept; a number
        added when one of that name is there already). Nothing is deleted."""
        relative = path.relative_to(self.folder)
        target = self.damaged_folder / relative
        number = 0
        while os.path.lexists(target):
            number += 1
            target = self.damaged_folder / relative.with_name(f"{relative.name}.{number}")
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(path, target)
        return target

    def done(self, skip_damaged: bool = False) -> set[tuple[str, str, int]]:
        """(cell id, treatment, run) of every run stored as finished (cell "" without a
        grid)."""
        return {(r.get("cell") or "", r["treatment"], r["run"])
                for r in self.rows(include_failed=False, skip_damaged=skip_damaged)}


__all__ = ["DamagedPart", "FORMAT", "SCHEMA", "Store", "read_part"]
