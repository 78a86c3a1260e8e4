"""The declared range of each feature column of an HFA: what "far apart", "moved" and "never
shown" are measured against.

A column's feature says what values it takes (docs/language.md): a boolean 0 or 1, a
categorical the index of one of its values, a continuous feature its declared ``[low, high]``,
an angle ``[-pi, pi]``; an aggregate inherits its argument's range (``fraction`` is
``[0, 1]``, ``count`` starts at 0 and has no upper bound). The recording rules
(:mod:`hitab_dsl.learning.recording`) measure how far the features have moved as a share of
these widths, the trace report (:func:`hitab_dsl.learning.traces.analyse`) finds
near-contradictions and uncovered value ranges with them, and the learning-curves benchmark
samples uniformly over them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hitab_dsl.model import model as m


@dataclass(frozen=True)
class ColumnRange:
    """What one column of an HFA's feature vector can read."""

    key: str
    kind: str  # "boolean" | "categorical" | "continuous" | "angle"
    low: float | None  # None: not declared
    high: float | None
    values: tuple[str, ...] = ()  # a categorical's values, in index order

    @property
    def discrete(self) -> bool:
        return self.kind in ("boolean", "categorical")

    @property
    def bounded(self) -> bool:
        return self.low is not None and self.high is not None

    @property
    def width(self) -> float | None:
        """``high - low`` (1 for a boolean, the number of values less one for a categorical);
        None when a bound is not declared."""
        if self.kind == "boolean":
            return 1.0
        if self.kind == "categorical":
            return float(max(len(self.values) - 1, 1))
        if not self.bounded:
            return None
        return float(self.high) - float(self.low)  # type: ignore[arg-type]

    def distance(self, a: float, b: float) -> float:
        """How far apart two values are, as a share of the range (angles the short way round;
        discrete values 0 when equal, 1 otherwise; an undeclared range counts one unit as
        the whole range)."""
        if self.discrete:
            return 0.0 if a == b else 1.0
        d = abs(float(a) - float(b))
        if self.kind == "angle":
            d = d % (2 * math.pi)
            d = min(d, 2 * math.pi - d)
        width = self.width
        return d / width if width else d


def column_ranges(hfa: m.HfaDef, library: m.Library | None = None) -> dict[str, ColumnRange]:
    """Column key -> its :class:`ColumnRange`, in column order. ``library`` defaults to the
    library the HFA was loaded with."""
    library = library if library is not None else hfa.library
    out: dict[str, ColumnRange] = {}
    for column in hfa.columns:
        feature = _feature(library, column.feature) if library is not None else None
        kind = column.kind
        if kind == "boolean":
            low, high = 0.0, 1.0
        elif kind == "categorical":
            low, high = 0.0, float(max(len(column.values) - 1, 0))
        elif feature is not None:
            low, high = feature.low, feature.high
            if kind == "angle" and low is None:
                low, high = -math.pi, math.pi
        elif kind == "angle":
            low, high = -math.pi, math.pi
        else:
            low = high = None
        out[column.key] = ColumnRange(column.key, kind, low, high, tuple(column.values))
    return out


def _feature(library: m.Library, qualified: str) -> m.FeatureDef | None:
    if qualified in library.features:
        return library.features[qualified]
    scope, _, name = qualified.partition(".")
    controller = library.controllers.get(scope)
    if controller is not None and name:
        return controller.features.get(name)
    return None


__all__ = ["ColumnRange", "column_ranges"]
