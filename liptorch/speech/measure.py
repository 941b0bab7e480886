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

**Measures of a frames file alone** (``liptorch-frames/1``: ``lips (T, V, 3)``, ``lip (V,)``,
``region (V,)``, ``lip_faces (F, 3)``, ``axis (3, 3)``; what issue 11's acceptance is checked on),
in the axis frame: height along ``up``, lateral coordinate along ``up × front``:

* :func:`middle_gap_mm`: over the middle third of the lip vertices' lateral extent, the upper
  lip's lowest vertex minus the lower lip's highest (the acceptance's gap);
* :func:`mouth_width_mm`: corner to corner, the extreme lateral lip vertices;
* :func:`aperture_mm`: at the lateral centre, the upper lip surface's lowest height minus the
  lower lip surface's highest (linear on the triangles);
* two independent vertical overlap measures: :func:`overlap_binned_mm` (lateral bins of 0.25 mm,
  lower highest − upper lowest in each) and :func:`overlap_interpolated_mm` (every vertex of one
  lip against the other lip's surface at the same lateral position);
* :func:`contact_line_gap_mm`: the gap along the contact line (each lip's margin linear
  between its sections) over the middle two thirds of the mouth: a slit between two sections'
  samples shows here, not in :func:`middle_gap_mm`.

An animation against its transcript, criterion by criterion, is :mod:`.articulation`.

**Argument order**, the same in every frames-file measure: ``lips, lip[, faces], axis[,
region[, section]]``, then options.

Shapes: T frames, N_k points of contour k.  Contours are ``{outer_upper, inner_upper,
inner_lower: (T, N_k, 3) or (N_k, 3)}`` (numpy arrays or tensors, mm), e.g. the output of
``MotionModel.contours_from_coeffs``; ``up`` is a (3,) direction (``axis[1]`` of a motion model).
"""
from __future__ import annotations

import numpy as np

from ..errors import FrameInputError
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


__all__ = ["CONTACT_MIDDLE", "MIDDLE", "OVERLAP_BIN_MM", "aperture_mm", "contact_line_gap_mm",
           "lateral_height", "lip_arrays", "lip_margins", "lip_metrics", "middle_gap_mm",
           "mouth_width_mm", "overlap_binned_mm", "overlap_interpolated_mm", "surface_gap_mm"]


def surface_gap_mm(lips, lip, axis, region, frames) -> list[float]:
    """The gap of the animated lip *surface* (rather than of the contours): over the middle third
    of the mouth in θ about the axis, the upper lip's lowest visible vertex minus the lower lip's
    highest, mm along ``up``, at each of ``frames``.

    lips: (T, V, 3) mm; lip: (V,) 0 = upper lip; axis: (3, 3) rows origin, up, front (the
    speaker's cylinder axis and the direction toward the face; tensors or arrays); region: (V,)
    0 = visible lip.  ≤ 0: sealed or pressed.
    """
    o, u, fr = (np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x,
                           dtype=np.float64).reshape(3) for x in axis)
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


# =========================================================================================
# Measures of a frames file's lip vertices alone (``liptorch-frames/1``: lips, lip, region,
# lip_faces, axis, time), the terms issue 11's acceptance is stated in.
# =========================================================================================
#
# Shapes: T frames, V lip vertices, F lip triangles.  Every function takes ``lips (T, V, 3)`` mm
# (or one frame ``(V, 3)``), ``lip (V,)`` (0 upper lip, corners included; 1 lower lip) and
# ``axis (3, 3)`` (rows: origin, up, front), and measures in the axis frame: the **height** of
# a point p is ``(p − origin)·up`` and its **lateral** coordinate ``(p − origin)·side`` with
# ``side = up × front`` (both normalised).  The extent of the mouth is the lateral range of the
# lip vertices measured (all of them, or the visible ones with ``visible_only``).

#: default lateral bin width of :func:`overlap_binned_mm`, mm
OVERLAP_BIN_MM = 0.25


def _lips_axis(lips, axis):
    """float64 ``lips (T, V, 3)`` and the unit ``origin, up, side`` of ``axis``."""
    a = lips.detach().cpu().numpy() if hasattr(lips, "detach") else np.asarray(lips)
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[-1] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
        raise FrameInputError(f"lips: expected shape (T, V, 3) or (V, 3), found {a.shape}")
    if not np.isfinite(a).all():
        raise FrameInputError("lips: expected finite coordinates, found NaN or inf")
    ax = np.asarray(axis, dtype=np.float64)
    if ax.shape != (3, 3) or not np.isfinite(ax).all():
        raise FrameInputError(f"axis: expected finite (3, 3) rows origin, up, front, found "
                              f"shape {ax.shape}")
    origin, up, front = ax
    side = np.cross(up, front)
    if np.linalg.norm(up) == 0 or np.linalg.norm(side) == 0:
        raise FrameInputError("axis: expected a non-zero up direction and a front not parallel "
                              "to it")
    return a, origin, up / np.linalg.norm(up), side / np.linalg.norm(side)


def lip_arrays(lips, lip, axis, region=None):
    """float64 ``lips (T, V, 3)``, bool ``upper (V,)``, ``region (V,)`` or None, and the unit
    ``origin, up, side`` of ``axis``; one-line :class:`FrameInputError` s naming the argument."""
    a, origin, up, side = _lips_axis(lips, axis)
    n = a.shape[1]
    lab = np.asarray(lip).reshape(-1)
    if lab.shape != (n,) or not np.isin(lab, (0, 1)).all():
        raise FrameInputError(f"lip: expected ({n},) labels 0 (upper) / 1 (lower), found shape "
                              f"{np.asarray(lip).shape} with values "
                              f"{np.unique(lab)[:5].tolist()}")
    upper = lab == 0
    if upper.all() or not upper.any():
        raise FrameInputError(f"lip: expected vertices of both lips, found "
                              f"{int(upper.sum())} upper and {int((~upper).sum())} lower")
    reg = None
    if region is not None:
        reg = np.asarray(region).reshape(-1)
        if reg.shape != (n,):
            raise FrameInputError(f"region: expected shape ({n},), found "
                                  f"{np.asarray(region).shape}")
    return a, upper, reg, origin, up, side


def _visible(reg, visible_only: bool, n: int) -> np.ndarray:
    if not visible_only:
        return np.ones(n, dtype=bool)
    if reg is None:
        raise FrameInputError("region: expected the (V,) labels (0 = visible lip) with "
                              "visible_only=True, found None")
    return reg == 0


def lateral_height(lips, axis) -> tuple[np.ndarray, np.ndarray]:
    """``(lateral (T, V), height (T, V))`` mm of ``lips (T, V, 3)`` in the frame of ``axis``."""
    a, origin, up, side = _lips_axis(lips, axis)
    rel = a - origin
    return rel @ side, rel @ up


def middle_gap_mm(lips, lip, axis, region=None, visible_only: bool = False) -> np.ndarray:
    """(T,) the acceptance's gap: over the middle third of the mouth (lateral coordinate between
    1/3 and 2/3 of the lip vertices' lateral extent, per frame), the upper lip's lowest vertex
    height minus the lower lip's highest, mm.  ≤ 0: the lips meet (or cross) somewhere there.

    ``visible_only`` measures the visible lip vertices only (``region (V,)``, 0 = visible).
    """
    a, upper, reg, o, up, side = lip_arrays(lips, lip, axis, region)
    sel = _visible(reg, visible_only, a.shape[1])
    rel = a - o
    lat, h = rel @ side, rel @ up
    lo = np.where(sel, lat, np.inf).min(axis=1, keepdims=True)
    hi = np.where(sel, lat, -np.inf).max(axis=1, keepdims=True)
    mid = sel & (lat >= lo + (hi - lo) * MIDDLE[0]) & (lat <= lo + (hi - lo) * MIDDLE[1])
    mu, ml = mid & upper, mid & ~upper
    if not (mu.any(axis=1).all() and ml.any(axis=1).all()):
        raise FrameInputError("lips: expected vertices of both lips over the middle third of "
                              "the mouth, found a frame with none")
    return np.where(mu, h, np.inf).min(axis=1) - np.where(ml, h, -np.inf).max(axis=1)


#: the contact line's middle two thirds: this part of the lip margins' lateral extent
CONTACT_MIDDLE = (1.0 / 6.0, 5.0 / 6.0)


def lip_margins(lips, lip, axis, region, section) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each section's lip margin, the last visible vertex of its samples (``region`` 0,
    ``section (V,)`` the section of each vertex, samples in vertex order from the outside in):
    ``(lateral (T, S), height (T, S), upper (S,) bool)`` mm in the frame of ``axis``; the
    corner sections (labelled upper in ``lip``) are in both lips' margin lines."""
    a, upper, reg, o, up, side = lip_arrays(lips, lip, axis, region)
    if reg is None:
        raise FrameInputError("region: expected the (V,) labels (0 = visible lip), found None")
    sec = np.asarray(section).reshape(-1)
    if sec.shape != (a.shape[1],):
        raise FrameInputError(f"section: expected shape ({a.shape[1]},), found "
                              f"{np.asarray(section).shape}")
    vis = np.flatnonzero(reg == 0)
    ids, last = np.unique(sec[vis][::-1], return_index=True)  # the last visible vertex of each
    margin = vis[::-1][last]
    if len(ids) < 3:
        raise FrameInputError(f"section: expected at least 3 sections with visible vertices, "
                              f"found {len(ids)}")
    rel = a[:, margin] - o
    return rel @ side, rel @ up, upper[margin]


def contact_line_gap_mm(lips, lip, axis, region, section,
                        middle: tuple[float, float] = CONTACT_MIDDLE) -> np.ndarray:
    """(T,) the gap along the contact line: each lip's margin line (its sections' margins,
    :func:`lip_margins`, linear in the lateral coordinate between them; the two corner sections
    in both lines) and over ``middle`` of the margins' lateral extent (default the middle two
    thirds) the largest height of the upper margin line above the lower one, mm.  Unlike
    :func:`middle_gap_mm` it sees a slit between two sections' samples: 0 only where the
    margins meet along the whole span (< 0: the upper line lies below the lower one
    everywhere there)."""
    lo_s, hi_s = (float(m) for m in middle)
    if not 0.0 <= lo_s < hi_s <= 1.0:
        raise FrameInputError(f"middle: expected 0 ≤ start < stop ≤ 1, found {middle!r}")
    lat, h, upper = lip_margins(lips, lip, axis, region, section)
    corners = np.zeros_like(upper)
    out = np.empty(lat.shape[0])
    for t in range(lat.shape[0]):
        x = lat[t]
        corners[:] = False
        corners[[int(np.argmin(x)), int(np.argmax(x))]] = True
        iu, il = np.flatnonzero(upper), np.flatnonzero(~upper | corners)
        a, b = x.min() + (x.max() - x.min()) * lo_s, x.min() + (x.max() - x.min()) * hi_s
        # both lines are piecewise linear: the largest difference lies at a knot or an end
        q = np.concatenate([[a, b], x[(x > a) & (x < b)]])
        zu = np.interp(q, x[iu][np.argsort(x[iu])], h[t, iu][np.argsort(x[iu])])
        zl = np.interp(q, x[il][np.argsort(x[il])], h[t, il][np.argsort(x[il])])
        out[t] = float((zu - zl).max())
    return out


#: lateral coordinates (mm) or times (s) this close to an extreme count as tied with it
TIE_TOLERANCE = 1e-9


def first_within(values: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``(T,)`` per row of ``values (T, M)`` the lowest column whose value is within
    :data:`TIE_TOLERANCE` of ``target (T,)`` (each row's extreme): the tie rule of the
    measures, so that which of two equal extremes wins never depends on the last bit of a
    rotation's rounding (which differs between CPUs and BLAS builds)."""
    return np.argmax(np.abs(values - target[:, None]) <= TIE_TOLERANCE, axis=1)


def mouth_width_mm(lips, lip, axis, region=None, visible_only: bool = False) -> np.ndarray:
    """(T,) corner to corner: the distance between the lip vertices of least and greatest
    lateral coordinate, mm.

    Ties (a corner section holds several vertices of the same lateral coordinate): on each
    side the vertex of the **lowest index** among those within :data:`TIE_TOLERANCE` (1e-9 mm)
    of the extreme is the corner (:func:`first_within`), on every CPU."""
    a, _, reg, o, _, side = lip_arrays(lips, lip, axis, region)
    sel = np.flatnonzero(_visible(reg, visible_only, a.shape[1]))
    lat = (a[:, sel] - o) @ side
    t = np.arange(a.shape[0])
    left = sel[first_within(lat, lat.min(axis=1))]
    right = sel[first_within(lat, lat.max(axis=1))]
    return np.linalg.norm(a[t, right] - a[t, left], axis=-1)


def overlap_binned_mm(lips, lip, axis, bin_mm: float = OVERLAP_BIN_MM, region=None,
                      visible_only: bool = False) -> np.ndarray:
    """(T,) vertical overlap of the lips in slices across the mouth: the lateral extent cut into
    bins of ``bin_mm`` (from the least lateral coordinate of each frame); in every bin holding
    vertices of both lips, the lower lip's highest vertex minus the upper lip's lowest; the
    greatest over the bins, mm (> 0: the lower lip reaches above the upper one there; NaN for a
    frame where no bin holds both lips).  The corner vertices count as upper lip (``lip``)."""
    if isinstance(bin_mm, bool) or not isinstance(bin_mm, (int, float)) or \
            not np.isfinite(bin_mm) or bin_mm <= 0:
        raise FrameInputError(f"bin_mm: expected a finite width > 0 mm, found {bin_mm!r}")
    a, upper, reg, o, up, side = lip_arrays(lips, lip, axis, region)
    sel = _visible(reg, visible_only, a.shape[1])
    rel = a[:, sel] - o
    lat, h, up_sel = rel @ side, rel @ up, upper[sel]
    out = np.full(a.shape[0], np.nan)
    for t in range(a.shape[0]):
        b = np.floor((lat[t] - lat[t].min()) / bin_mm).astype(np.int64)
        n = int(b.max()) + 1
        top_lower = np.full(n, -np.inf)
        np.maximum.at(top_lower, b[~up_sel], h[t][~up_sel])
        low_upper = np.full(n, np.inf)
        np.minimum.at(low_upper, b[up_sel], h[t][up_sel])
        both = np.isfinite(top_lower) & np.isfinite(low_upper)
        if both.any():
            out[t] = float((top_lower[both] - low_upper[both]).max())
    return out


def _lip_edges(faces, upper: np.ndarray, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The unique edges ``(E, 2)`` of the upper lip's and of the lower lip's triangles among the
    selected vertices: a triangle with a lower-lip vertex is the lower lip's, the others the
    upper lip's.  The corner sections are labelled upper but shared by both lips' triangles, so
    the lower lip's edges are those between two lower-lip vertices: an edge of a corner section,
    or one from a corner to the lower lip, would compare the upper lip with its own corner
    (where the upper lip's last sections fold under the corner section, 0.5–1 mm on lips
    pressed and rolled)."""
    f = np.asarray(faces)
    n = upper.shape[0]
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 1 or not np.issubdtype(f.dtype, np.integer):
        raise FrameInputError(f"faces: expected (F, 3) integer triangles, found shape {f.shape} "
                              f"{f.dtype}")
    if f.min() < 0 or f.max() >= n:
        raise FrameInputError(f"faces: expected vertex indices in [0, {n}), found "
                              f"[{int(f.min())}, {int(f.max())}]")
    f = f[sel[f].all(axis=1)]
    lower_tri = (~upper[f]).any(axis=1)
    out = []
    for lower, tris in ((False, f[~lower_tri]), (True, f[lower_tri])):
        e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
        e = np.unique(np.sort(e, axis=1), axis=0)
        if lower:  # only edges between two lower-lip vertices (see the docstring)
            e = e[(~upper[e]).all(axis=1)]
        if e.shape[0] == 0:
            raise FrameInputError("faces: expected triangles of both lips, found none of one")
        out.append(e)
    return out[0], out[1]


def _envelope(xq: np.ndarray, lat: np.ndarray, h: np.ndarray, edges: np.ndarray,
              highest: bool) -> np.ndarray:
    """The highest (or lowest) height of a piecewise-linear surface at lateral positions:
    ``xq (T, Q)`` queries, ``lat, h (T, V)`` its vertices, ``edges (E, 2)``.  The plane
    ``lateral = x`` cuts each triangle in a segment whose extreme heights lie on the triangle's
    edges, so the envelope is the extreme of the edges' linear interpolations at x.  NaN where
    no edge spans x.  Returns ``(T, Q)``.

    Per frame, the queries are sorted and each edge meets only those within its lateral span
    (found by bisection), so the work is the number of (edge, query) pairs that overlap."""
    T, Q = xq.shape
    fill = -np.inf if highest else np.inf
    reduce = np.maximum if highest else np.minimum
    out = np.full((T, Q), fill)
    for t in range(T):
        la, lb = lat[t, edges[:, 0]], lat[t, edges[:, 1]]
        ha, hb = h[t, edges[:, 0]], h[t, edges[:, 1]]
        order = np.argsort(xq[t], kind="stable")
        xs = xq[t, order]
        first = np.searchsorted(xs, np.minimum(la, lb), side="left")
        stop = np.searchsorted(xs, np.maximum(la, lb), side="right")
        count = stop - first
        if not count.any():
            continue
        e = np.repeat(np.arange(edges.shape[0]), count)
        offset = np.arange(e.shape[0]) - np.repeat(np.cumsum(count) - count, count)
        q = first[e] + offset                                   # index into xs
        span = (lb - la)[e]
        flat = span == 0
        w = (xs[q] - la[e]) / np.where(flat, 1.0, span)
        val = np.where(flat, (np.maximum(ha, hb) if highest else np.minimum(ha, hb))[e],
                       ha[e] + w * (hb - ha)[e])
        row = np.full(Q, fill)
        reduce.at(row, order[q], val)
        out[t] = row
    out[~np.isfinite(out)] = np.nan
    return out


def overlap_interpolated_mm(lips, lip, faces, axis, region=None,
                            visible_only: bool = False) -> np.ndarray:
    """(T,) vertical overlap of the lip *surfaces* (``faces (F, 3)``, the triangles of
    ``lip_faces``): for every upper-lip vertex, the lower lip surface's highest height at the
    same lateral position (linear on the triangles) minus the vertex's height, and for every
    lower-lip vertex its height minus the upper lip surface's lowest there; the greatest, mm.
    ≈ 0 where the lips touch, < 0 where they are apart everywhere (the shared corner sections
    count as the upper lip's: see :func:`_lip_edges`), > 0 where one crosses the other
    as seen from the front."""
    a, upper, reg, o, up, side = lip_arrays(lips, lip, axis, region)
    sel = _visible(reg, visible_only, a.shape[1])
    e_up, e_low = _lip_edges(faces, upper, sel)
    rel = a - o
    lat, h = rel @ side, rel @ up
    qu, ql = np.flatnonzero(sel & upper), np.flatnonzero(sel & ~upper)
    low_top = _envelope(lat[:, qu], lat, h, e_low, highest=True)     # lower surface at upper vx
    up_bottom = _envelope(lat[:, ql], lat, h, e_up, highest=False)  # upper surface at lower vx
    d = np.concatenate([low_top - h[:, qu], h[:, ql] - up_bottom], axis=1)
    return np.where(np.isnan(d), -np.inf, d).max(axis=1)


def aperture_mm(lips, lip, faces, axis, region=None, visible_only: bool = False) -> np.ndarray:
    """(T,) lip aperture at the middle of the mouth: at the lateral centre of the lip vertices'
    extent, the upper lip surface's lowest height minus the lower lip surface's highest (linear
    on the triangles ``faces (F, 3)``), mm; ≤ 0 where the lips meet there."""
    a, upper, reg, o, up, side = lip_arrays(lips, lip, axis, region)
    sel = _visible(reg, visible_only, a.shape[1])
    e_up, e_low = _lip_edges(faces, upper, sel)
    rel = a - o
    lat, h = rel @ side, rel @ up
    centre = 0.5 * (np.where(sel, lat, np.inf).min(axis=1)
                    + np.where(sel, lat, -np.inf).max(axis=1))[:, None]
    return (_envelope(centre, lat, h, e_up, highest=False)
            - _envelope(centre, lat, h, e_low, highest=True))[:, 0]
