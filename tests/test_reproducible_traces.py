"""Demonstration traces regenerate byte for byte, on this machine and on others.

The committed patrol traces once regenerated elsewhere with last-digit differences (issue 10):
sin, cos, arctan2 and the like are not correctly rounded, and their last bit depends on the C
library and the CPU (glibc's FMA variants, numpy's AVX-512 routines). Traces now record the
float32 values scikit-learn learns from (hitab_dsl/learning/recorder.py), so those bits do not
reach them. The second test is what catches a regression on any machine: it moves every
transcendental result of the patrol world and its demonstrators by one unit in the last place,
as another machine's math would, and the trace must not change.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from hitab_dsl.demonstrators.patrol import DEMONSTRATIONS
from hitab_dsl.learning.traces import make_header, write_trace
from hitab_dsl.model import load_library

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "library" / "patrol"
SERVO = DEMONSTRATIONS[0]
assert SERVO[1] == "servo"


def demonstrated_lines(tmp_path: Path) -> list[str]:
    """The example lines of the Servo demonstration, as tools/make_trained_patrol.py writes."""
    library = load_library(LIBRARY)
    hfa, stem, demonstrate, seed, _ = SERVO
    demo = demonstrate(library, seed=seed)
    out = tmp_path / f"{stem}.jsonl"
    write_trace(out, make_header(library, hfa), demo.session.examples)
    return out.read_text(encoding="utf-8").splitlines()[1:]


def committed_lines() -> list[str]:
    return (LIBRARY / "traces" / "servo.jsonl").read_text(encoding="utf-8").splitlines()[1:]


class _LastBitOff:
    """A stand-in for a module's ``np`` or ``math`` whose transcendental functions answer one
    ulp up or down (alternately, element by element), as another machine's might."""

    NAMES = ("sin", "cos", "tan", "arctan2", "atan2", "arcsin", "asin", "arccos", "acos",
             "hypot", "exp", "log", "atan", "arctan")

    def __init__(self, module: object):
        self._module = module
        self._turn = itertools.cycle((np.inf, -np.inf))

    def __getattr__(self, name: str) -> object:
        real = getattr(self._module, name)
        if name not in self.NAMES:
            return real

        def off(*args: object) -> object:
            result = np.asarray(real(*args), dtype=np.float64)
            direction = np.where(np.arange(result.size).reshape(result.shape) % 2,
                                 next(self._turn), -next(self._turn))
            moved = np.nextafter(result, direction)
            return float(moved) if np.ndim(moved) == 0 else moved

        return off


def test_the_servo_demonstration_gives_the_committed_trace(tmp_path: Path) -> None:
    assert demonstrated_lines(tmp_path) == committed_lines()


def test_last_bit_differences_of_the_math_do_not_reach_the_trace(tmp_path: Path,
                                                                  monkeypatch) -> None:
    import hitab_dsl.demonstrators.patrol as demonstrator
    import hitab_dsl.worlds.geometry as geometry
    import hitab_dsl.worlds.patrol as world

    for module in (world, geometry, demonstrator):
        if hasattr(module, "np"):
            monkeypatch.setattr(module, "np", _LastBitOff(np))
        if hasattr(module, "math"):
            monkeypatch.setattr(module, "math", _LastBitOff(math))
    lines = demonstrated_lines(tmp_path)
    committed = committed_lines()
    assert len(lines) == len(committed)
    differing = [i for i, (a, b) in enumerate(zip(lines, committed)) if a != b]
    assert not differing, f"{len(differing)} example(s) differ, first:\n{lines[differing[0]]}\n" \
                          f"{committed[differing[0]]}"
