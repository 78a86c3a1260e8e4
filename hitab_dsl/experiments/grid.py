"""Experiment grids: one experiment file over every combination of some world options and
treatment fields (docs/experiments.md, "Grids").

::

    [grid]
    max_cells = 400                   # the cap on cells (default MAX_CELLS); raise it here

    [grid.world]                      # keys of every treatment's world config
    arena = [225.0, 300.0]
    sight = [10.0, 20.0]
    "deposit.radius" = [3.0, 5.0]     # a key inside a table (or deposit.radius = [...])
    boxes = [[{ size = 5, count = 9 }, { size = 25, count = 1 }],
             [{ size = 5, count = 8 }, { size = 25, count = 2 }]]   # a whole array

    [grid.treatments]                 # fields of every treatment
    behaviors = ["hand-coded", "trained"]

    [grid.treatments.four-level-hand] # fields of one treatment
    layout = ["FourLevel625", "FiveRoots625"]

Each key holding a list is a *factor*; its entries are the values. Every *cell* (one value of
each factor) runs every treatment with the experiment's runs and steps. A cell is named by its
values (:attr:`Cell.id` is a digest of them), so a grid can grow — a value added, a factor
added with the old value first is not — and ``--resume`` runs only the cells that are new.
Runs are seeded without the cell (:meth:`~hitab_dsl.experiments.spec.Experiment.seed_of`):
every cell sees the same seeds, so differences between cells are the options', not the draw's.

This module reads the grid table and expands it; spec.py checks each cell's worlds and
treatments the way it checks the file's own (codes ``X115`` for the grid itself, ``X116`` for
a cell whose world or treatment does not check).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from typing import Any

MAX_CELLS = 256
"""Cells a grid may have unless its file raises ``max_cells`` (a typo like an extra factor
multiplies the runs; the cap makes that an error before anything runs)."""
CELL_LIMIT = 100_000
"""The most ``max_cells`` may say."""
TREATMENT_FIELDS = ("world", "layout", "hfa", "arguments", "behaviors", "preset")
"""Treatment fields a grid may vary (``name`` and ``label`` say which treatment it is)."""


@dataclass(frozen=True)
class Factor:
    """One swept key: ``world.<key path>``, ``treatments.<field>`` or
    ``treatments.<treatment>.<field>``, and its values in the file's order."""

    name: str
    values: tuple[Any, ...]
    where: tuple[str, ...]  # the key path in the experiment file, for locating errors

    @property
    def kind(self) -> str:
        return self.name.split(".", 1)[0]

    @property
    def key(self) -> str:
        """World factors: the config's dotted key; treatment factors: the field."""
        return self.name.split(".", 1)[1] if self.kind == "world" else self.name.rsplit(".", 1)[1]

    @property
    def treatment(self) -> str | None:
        """The one treatment a treatment factor applies to (None: every treatment)."""
        parts = self.name.split(".")
        return parts[1] if self.kind == "treatments" and len(parts) == 3 else None


@dataclass(frozen=True)
class Grid:
    factors: tuple[Factor, ...]
    max_cells: int = MAX_CELLS

    @property
    def size(self) -> int:
        return math.prod(len(f.values) for f in self.factors)

    def cells(self) -> list[dict[str, Any]]:
        """Every combination, the first factor slowest: [{factor name: value}]."""
        names = [f.name for f in self.factors]
        return [dict(zip(names, combo))
                for combo in itertools.product(*(f.values for f in self.factors))]


def cell_id(values: dict[str, Any]) -> str:
    """A cell's name on disk and in results: a digest of its values (not its position, so
    adding a value to a grid leaves the other cells' results theirs)."""
    text = json.dumps(sorted((k, canonical(v)) for k, v in values.items()))
    return "c" + hashlib.sha256(text.encode()).hexdigest()[:10]


def canonical(value: Any) -> Any:
    """A value as compared and stored: numbers as floats unless whole-number typed (so 300 and
    300.0 are one value), tables and arrays as sorted JSON text."""
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def value_text(value: Any) -> str:
    """A value as a person reads it in a label or a table."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (int, str)):
        return str(value)
    return json.dumps(value, separators=(", ", "="), sort_keys=True).replace('"', "")


def cell_label(values: dict[str, Any]) -> str:
    return ", ".join(f"{short_name(k)}={value_text(v)}" for k, v in values.items())


def short_name(factor: str) -> str:
    """``world.arena`` -> ``arena``; ``treatments.behaviors`` -> ``behaviors``; a field of one
    treatment keeps the treatment's name."""
    return factor.split(".", 1)[1]


def value_kind(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, dict):
        return "table"
    return "array"


def column_type(factor: Factor):
    """The Parquet type of a factor's column: its values' own type where they share one,
    else their JSON text."""
    import pyarrow as pa

    kinds = {value_kind(v) for v in factor.values}
    if kinds == {"boolean"}:
        return pa.bool_()
    if kinds == {"number"}:
        if all(isinstance(v, int) for v in factor.values):
            return pa.int64()
        return pa.float64()
    return pa.string()


def column_value(factor: Factor, value: Any) -> Any:
    kinds = {value_kind(v) for v in factor.values}
    if kinds == {"number"} and not all(isinstance(v, int) for v in factor.values):
        return float(value)
    if kinds in ({"boolean"}, {"number"}, {"string"}):
        return value
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def read_grid(raw: Any, checker, treatments: list[str]) -> Grid | None:
    """The ``[grid]`` table of an experiment file, its structure checked (X115 on
    ``checker``): known keys, lists of values that are not empty, of one kind and without
    repeats, and a cell count within the cap. Whether each value suits its world or treatment
    is spec.py's check of every cell."""
    where = ("grid",)
    if not isinstance(raw, dict):
        checker.error("X102", where, "must be a table: [grid]")
        return None
    checker.unknown(raw, ("world", "treatments", "max_cells"), where)
    max_cells = raw.get("max_cells", MAX_CELLS)
    if isinstance(max_cells, bool) or not isinstance(max_cells, int) or \
            not 1 <= max_cells <= CELL_LIMIT:
        checker.error("X115", (*where, "max_cells"), f"must be a whole number from 1 to "
                      f"{CELL_LIMIT:,}, not {max_cells!r}")
        max_cells = MAX_CELLS
    factors: list[Factor] = []
    world = raw.get("world", {})
    if not isinstance(world, dict):
        checker.error("X102", (*where, "world"), "must be a table of world keys, each a list "
                      "of values: [grid.world] arena = [225.0, 300.0]")
        world = {}
    for path, values in _leaves(world, ()):
        factors.append(Factor("world." + ".".join(path), values, (*where, "world", *path)))
    chosen = raw.get("treatments", {})
    if not isinstance(chosen, dict):
        checker.error("X102", (*where, "treatments"), "must be a table of treatment fields, "
                      "each a list of values: [grid.treatments] behaviors = [...]")
        chosen = {}
    for key, value in chosen.items():
        if key in TREATMENT_FIELDS:
            factors.append(Factor(f"treatments.{key}", value, (*where, "treatments", key)))
        elif key in treatments and isinstance(value, dict):
            for field, values in value.items():
                at = (*where, "treatments", key, field)
                if field not in TREATMENT_FIELDS:
                    checker.error("X115", at, f"`{field}` is not a field a grid can vary",
                                  _hint(field, TREATMENT_FIELDS))
                    continue
                factors.append(Factor(f"treatments.{key}.{field}", values, at))
        else:
            known = (*TREATMENT_FIELDS, *treatments)
            checker.error("X115", (*where, "treatments", key), f"`{key}` is neither a field a "
                          "grid can vary nor a treatment of this file", _hint(key, known))
    good = [Factor(f.name, tuple(f.values), f.where) for f in factors
            if _values_ok(f, checker)]
    if len(good) < len(factors):
        return None
    if not good:
        checker.error("X115", where, "the grid has no factor: a key whose value is a list",
                      "[grid.world] arena = [225.0, 300.0]")
        return None
    grid = Grid(tuple(good), max_cells)
    if grid.size > max_cells:
        sizes = " x ".join(str(len(f.values)) for f in good)
        checker.error("X115", where, f"the grid has {grid.size:,} cells ({sizes}), more than "
                      f"the cap of {max_cells:,}",
                      f"fewer values, or raise the cap: max_cells = {grid.size}"
                      if grid.size <= CELL_LIMIT else f"at most {CELL_LIMIT:,} cells")
        return None
    return grid


def _leaves(table: dict, prefix: tuple[str, ...]):
    """(key path, value) of every non-table value below ``table``: a table of world keys may
    nest (deposit.radius = [...] is {deposit: {radius: [...]}})."""
    for key, value in table.items():
        if isinstance(value, dict):
            yield from _leaves(value, (*prefix, key))
        else:
            yield (*prefix, key), value


def _values_ok(factor: Factor, checker) -> bool:
    values = factor.values
    if not isinstance(values, list):
        checker.error("X115", factor.where, f"`{factor.name}` must list its values, not be "
                      f"{value_text(values)}",
                      f"{factor.where[-1]} = [{value_text(values)}, ...]")
        return False
    if not values:
        checker.error("X115", factor.where, f"`{factor.name}` lists no value",
                      "give at least one value, or leave the key out")
        return False
    kinds = [value_kind(v) for v in values]
    if len(set(kinds)) > 1:
        checker.error("X115", factor.where, f"`{factor.name}` mixes values of different kinds "
                      f"({', '.join(sorted(set(kinds)))})", "the values of a factor are all "
                      "numbers, all strings, all booleans, all tables or all arrays")
        return False
    seen: dict[Any, int] = {}
    for index, value in enumerate(values):
        key = canonical(value)
        if key in seen:
            checker.error("X115", factor.where, f"`{factor.name}` lists {value_text(value)} "
                          f"twice (entries {seen[key] + 1} and {index + 1})",
                          "each value once: every cell is run once")
            return False
        seen[key] = index
    return True


def _hint(name: str, known) -> str:
    from hitab_dsl.diagnostics import did_you_mean

    return did_you_mean(name, tuple(known)) or "known: " + ", ".join(known)


__all__ = ["CELL_LIMIT", "Factor", "Grid", "MAX_CELLS", "TREATMENT_FIELDS", "canonical",
           "cell_id", "cell_label", "column_type", "column_value", "read_grid", "short_name",
           "value_text"]
