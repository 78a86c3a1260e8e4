"""Plane geometry the worlds share."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def relative_bearing(points: np.ndarray, positions: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """The direction of each point as seen by an agent at ``positions`` facing ``headings``:
    0 dead ahead, positive to the left (counter-clockwise), in [-pi, pi)."""
    delta = points - positions
    return wrap_angle(np.arctan2(delta[:, 1], delta[:, 0]) - headings)
