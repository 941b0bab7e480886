"""Polyline checks of the curve tests."""
from __future__ import annotations

import numpy as np


def self_intersects(pts: np.ndarray) -> bool:
    """Whether the polyline ``pts`` (N, 2) crosses itself (non-adjacent segments)."""
    segs = np.stack([pts[:-1], pts[1:]], 1)
    for i in range(len(segs)):
        for j in range(i + 2, len(segs)):
            if _cross(segs[i], segs[j]):
                return True
    return False


def _cross(s1, s2) -> bool:
    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    return (orient(s1[0], s1[1], s2[0]) != orient(s1[0], s1[1], s2[1])
            and orient(s2[0], s2[1], s1[0]) != orient(s2[0], s2[1], s1[1]))
