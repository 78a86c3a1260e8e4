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


def largest_share_near(positions: np.ndarray, centres: np.ndarray, radii: np.ndarray | float,
                       reach: float) -> float:
    """The largest share of ``positions`` within ``reach`` of the edge of one disc (centres,
    radii): how far a group has gathered at the best-attended of those discs (0 for none)."""
    if not len(centres) or not len(positions):
        return 0.0
    gap = np.linalg.norm(positions[:, None, :] - centres[None], axis=2) - np.asarray(radii)
    return float((gap <= reach).sum(axis=0).max() / len(positions))
