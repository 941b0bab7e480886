"""Lip measurements from contour vertices: the gap at the middle of the mouth and the mouth width.

These are the numbers a phonetician reads off a lip track, and what the acceptance of the
speech stage is stated in (``experiments/articulation.py`` and the ``speak`` report use them):

* **gap** (mm): over the *middle third* of the mouth, the lowest point of the upper lip's inner
  contour minus the highest point of the lower lip's inner contour, heights measured along the
  scanner axis direction (ICT and the synthetic speaker: y up).  "The middle third" is the part
  of each inner contour whose projection on the corner-to-corner line (the first and last point
  of ``outer_upper``) lies between 1/3 and 2/3 of the way.  Sealed lips give ≈ 0, overlapping
  (penetrating) lips a negative gap;
* **width** (mm): the distance between the mouth corners (the first and last point of
  ``outer_upper``).

Shapes: T frames, N_k points of contour k.  Contours are ``{outer_upper, inner_upper,
inner_lower: (T, N_k, 3) or (N_k, 3)}`` (numpy arrays or tensors, mm), e.g. the output of
``MotionModel.contours_from_coeffs``; ``up`` is a (3,) direction (``axis[1]`` of a motion model).
"""
from __future__ import annotations

import numpy as np

from .errors import TranscriptError

#: the middle of the mouth: this part of the corner-to-corner line
MIDDLE = (1.0 / 3.0, 2.0 / 3.0)


def _array(x, name: str) -> np.ndarray:
    a = x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[-1] != 3 or a.shape[1] < 2:
        raise TranscriptError(f"contours[{name!r}]: expected shape (T, N, 3) or (N, 3) with "
                              f"N ≥ 2, found {a.shape}")
    if not np.isfinite(a).all():
        raise TranscriptError(f"contours[{name!r}]: expected finite coordinates, found NaN or inf")
    return a


def lip_metrics(contours, up) -> dict[str, np.ndarray]:
    """``{"gap_mm": (T,), "width_mm": (T,)}`` float64 (see the module docstring).

    ``contours`` needs ``outer_upper``, ``inner_upper`` and ``inner_lower``; ``up`` (3,) is the
    direction heights are measured along (normalised here).
    """
    for key in ("outer_upper", "inner_upper", "inner_lower"):
        if key not in contours:
            raise TranscriptError(f"contours: expected the key {key!r}, found "
                                  f"{sorted(contours)}")
    ou = _array(contours["outer_upper"], "outer_upper")
    iu = _array(contours["inner_upper"], "inner_upper")
    il = _array(contours["inner_lower"], "inner_lower")
    if not ou.shape[0] == iu.shape[0] == il.shape[0]:
        raise TranscriptError(f"contours: expected the same frame count T for every contour, "
                              f"found {ou.shape[0]}, {iu.shape[0]}, {il.shape[0]}")
    u = np.asarray(up.detach().cpu().numpy() if hasattr(up, "detach") else up,
                   dtype=np.float64).reshape(-1)
    if u.shape != (3,) or not np.isfinite(u).all() or np.linalg.norm(u) == 0:
        raise TranscriptError(f"up: expected a finite non-zero (3,) direction, found {u!r}")
    u = u / np.linalg.norm(u)
    a, b = ou[:, 0], ou[:, -1]                             # (T, 3) the corners
    width = np.linalg.norm(b - a, axis=-1)
    if (width <= 0).any():
        raise TranscriptError("contours['outer_upper']: expected distinct mouth corners, found a "
                              "frame whose first and last points coincide")
    d = (b - a) / width[:, None]

    def middle_heights(p):
        s = np.einsum("tnc,tc->tn", p - a[:, None], d) / width[:, None]
        inside = (s >= MIDDLE[0]) & (s <= MIDDLE[1])
        h = p @ u
        return inside, h

    in_u, h_u = middle_heights(iu)
    in_l, h_l = middle_heights(il)
    if not (in_u.any(axis=1).all() and in_l.any(axis=1).all()):
        raise TranscriptError("contours: expected inner contour points over the middle third of "
                              "the mouth, found a frame with none")
    lowest_upper = np.where(in_u, h_u, np.inf).min(axis=1)
    highest_lower = np.where(in_l, h_l, -np.inf).max(axis=1)
    return {"gap_mm": lowest_upper - highest_lower, "width_mm": width}


__all__ = ["MIDDLE", "lip_metrics"]


def surface_gap_mm(lips, region, lip, origin, up, front, frames) -> list[float]:
    """The gap of the animated lip *surface* (rather than of the contours): over the middle third
    of the mouth in θ about the axis, the upper lip's lowest visible vertex minus the lower lip's
    highest, mm along ``up``, at each of ``frames``.

    lips: (T, V, 3) mm; region: (V,) 0 = visible lip; lip: (V,) 0 = upper lip; origin, up, front:
    (3,) the speaker's cylinder axis and the direction toward the face.  ≤ 0: sealed or pressed.
    """
    o, u, fr = (np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x,
                           dtype=np.float64).reshape(3) for x in (origin, up, front))
    vis = np.asarray(region).reshape(-1) == 0
    upper = np.asarray(lip).reshape(-1) == 0
    side = np.cross(u, fr)
    out = []
    for f in frames:
        rel = np.asarray(lips[f], dtype=np.float64) - o
        z, th = rel @ u, np.arctan2(rel @ side, rel @ fr)
        lo, hi = th[vis].min(), th[vis].max()
        mid = vis & (th > lo + (hi - lo) * MIDDLE[0]) & (th < lo + (hi - lo) * MIDDLE[1])
        out.append(float(z[mid & upper].min() - z[mid & ~upper].max()))
    return out
