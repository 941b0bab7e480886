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
* :func:`evaluate_articulation`: an animation against its transcript, criterion by criterion
  (:class:`ArticulationCriteria`, :class:`ArticulationResult`).

Shapes: T frames, N_k points of contour k.  Contours are ``{outer_upper, inner_upper,
inner_lower: (T, N_k, 3) or (N_k, 3)}`` (numpy arrays or tensors, mm), e.g. the output of
``MotionModel.contours_from_coeffs``; ``up`` is a (3,) direction (``axis[1]`` of a motion model).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..errors import FrameInputError
from ..settings import check_bool, check_float
from .errors import TranscriptError
from .phonesets import SILENCE, detect_phoneset, normalise_ipa, strip_stress, visemes
from .transcripts import Transcript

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


__all__ = ["MIDDLE", "OVERLAP_BIN_MM", "ArticulationCriteria", "ArticulationResult",
           "PhoneMeasure", "aperture_mm", "evaluate_articulation", "is_rounded_vowel",
           "lateral_height", "lip_metrics", "middle_gap_mm", "mouth_width_mm",
           "overlap_binned_mm", "overlap_interpolated_mm", "surface_gap_mm"]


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


def _lip_arrays(lips, lip, axis, region=None):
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
    a, upper, reg, o, up, side = _lip_arrays(lips, lip, axis, region)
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


def mouth_width_mm(lips, lip, axis, region=None, visible_only: bool = False) -> np.ndarray:
    """(T,) corner to corner: the distance between the lip vertices of least and greatest
    lateral coordinate, mm."""
    a, _, reg, o, _, side = _lip_arrays(lips, lip, axis, region)
    sel = np.flatnonzero(_visible(reg, visible_only, a.shape[1]))
    lat = (a[:, sel] - o) @ side
    t = np.arange(a.shape[0])
    left, right = sel[lat.argmin(axis=1)], sel[lat.argmax(axis=1)]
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
    a, upper, reg, o, up, side = _lip_arrays(lips, lip, axis, region)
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
    a, upper, reg, o, up, side = _lip_arrays(lips, lip, axis, region)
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
    a, upper, reg, o, up, side = _lip_arrays(lips, lip, axis, region)
    sel = _visible(reg, visible_only, a.shape[1])
    e_up, e_low = _lip_edges(faces, upper, sel)
    rel = a - o
    lat, h = rel @ side, rel @ up
    centre = 0.5 * (np.where(sel, lat, np.inf).min(axis=1)
                    + np.where(sel, lat, -np.inf).max(axis=1))[:, None]
    return (_envelope(centre, lat, h, e_up, highest=False)
            - _envelope(centre, lat, h, e_low, highest=True))[:, 0]


# =========================================================================================
# A frames file against its transcript: issue 11's acceptance criteria
# =========================================================================================

@dataclass(frozen=True)
class ArticulationCriteria:
    """The thresholds of :func:`evaluate_articulation` (issue 11's acceptance; s and mm).

    Closures: every /p b m/ of at least ``closure_min_s``, sealed when its middle frame's gap
    is ≤ ``closure_gap_mm``; the criterion passes when ≥ ``closure_share`` of them are.  Open
    vowels of at least ``open_min_s``: ≥ ``open_gap_mm`` apart at their middle, for
    ≥ ``open_share`` of them.  The median mouth width at the middle of the rounded vowels
    (vowels of at least ``width_min_s``) ≤ ``width_ratio_max`` × the open vowels'.  Every
    silence (consecutive silence intervals joined) of at least ``silence_min_s``: gap at its
    middle ≤ ``silence_gap_mm``.  No frame with a vertical overlap > ``overlap_max_mm`` by
    either overlap measure (bins of ``overlap_bin_mm``; visible lip vertices only when
    ``overlap_visible_only``: the folded inside of the corners overlaps itself as seen from the
    front).  The animation lasts the transcript: ``T/fps`` in ``[xmax, xmax + 1/fps)``.
    """

    closure_min_s: float = 0.040
    closure_gap_mm: float = 0.5
    closure_share: float = 0.95
    open_min_s: float = 0.080
    open_gap_mm: float = 3.0
    open_share: float = 0.90
    width_min_s: float = 0.0
    width_ratio_max: float = 0.92
    silence_min_s: float = 0.400
    silence_gap_mm: float = 0.5
    overlap_max_mm: float = 0.1
    overlap_bin_mm: float = OVERLAP_BIN_MM
    overlap_visible_only: bool = True

    def __post_init__(self):
        name = type(self).__name__
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "overlap_visible_only":
                object.__setattr__(self, f.name, check_bool(f"{name}.{f.name}", v))
            elif f.name.endswith("_share"):
                object.__setattr__(self, f.name, check_float(f"{name}.{f.name}", v, 0.0, 1.0))
            elif f.name in ("overlap_bin_mm", "width_ratio_max"):
                object.__setattr__(self, f.name, check_float(f"{name}.{f.name}", v, 0.0,
                                                             lo_open=True))
            else:
                object.__setattr__(self, f.name, check_float(f"{name}.{f.name}", v, 0.0))


@dataclass(frozen=True)
class PhoneMeasure:
    """One phone (or joined silence) measured at its middle frame: ``gap_mm`` (acceptance gap),
    ``aperture_mm`` (at the mouth's centre), ``width_mm``, and ``ok`` against its criterion
    (None for phones that only enter the width ratio)."""

    label: str
    start_s: float
    end_s: float
    line: int
    frame: int
    gap_mm: float
    aperture_mm: float
    width_mm: float
    ok: bool | None


@dataclass(frozen=True)
class ArticulationResult:
    """:func:`evaluate_articulation`'s result.  ``passes[criterion]`` is True / False, or None
    where the transcript has nothing the criterion applies to; criteria: ``closures``,
    ``open_vowels``, ``width_ratio``, ``silences``, ``overlap``, ``duration``."""

    closures: tuple[PhoneMeasure, ...]
    open_vowels: tuple[PhoneMeasure, ...]
    rounded_vowels: tuple[PhoneMeasure, ...]
    width_open_vowels: tuple[PhoneMeasure, ...]
    silences: tuple[PhoneMeasure, ...]
    width_ratio: float | None
    overlap_binned_mm: float
    overlap_interpolated_mm: float
    duration_s: float
    xmax_s: float
    passes: dict[str, bool | None]
    criteria: ArticulationCriteria

    @property
    def closure_seal_rate(self) -> float | None:
        return _share(self.closures)

    @property
    def open_vowel_rate(self) -> float | None:
        return _share(self.open_vowels)

    @property
    def all_pass(self) -> bool:
        return all(v is not False for v in self.passes.values())


def _share(items) -> float | None:
    return None if not items else sum(bool(m.ok) for m in items) / len(items)


#: ARPAbet / SAMPA glides of the rounded class (not vowels); IPA rounded vowels are told by
#: their first symbol (a labialised consonant or a glide is not a vowel)
_ROUNDED_GLIDES = {"arpabet": {"w", "wh"}, "sampa": {"w", "H"}}
_IPA_ROUNDED_VOWELS = set("uʊoɔɒyøœɵʉʏɞ")


def is_rounded_vowel(label: str, phoneset: str) -> bool:
    """Whether a phone of the rounded class is a vowel (not /w/ nor a labialised consonant)."""
    if phoneset == "arpabet":
        return strip_stress(label) not in _ROUNDED_GLIDES["arpabet"]
    if phoneset == "ipa":
        return normalise_ipa(label)[0][:1] in _IPA_ROUNDED_VOWELS
    return label.strip() not in _ROUNDED_GLIDES["sampa"] and not label.strip().endswith(
        ("_w", "^w"))


def _joined_silences(transcript: Transcript, classes) -> list[tuple[str, float, float, int]]:
    out, i, ph = [], 0, transcript.phones
    while i < len(ph):
        if classes[i] != SILENCE:
            i += 1
            continue
        j = i
        while j + 1 < len(ph) and classes[j + 1] == SILENCE:
            j += 1
        out.append((" ".join(repr(p.label) for p in ph[i:j + 1]), ph[i].start_s, ph[j].end_s,
                    ph[i].line))
        i = j + 1
    return out


def evaluate_articulation(transcript: Transcript, lips, lip, region, faces, axis, time, fps,
                          criteria: ArticulationCriteria | None = None, classes=None,
                          phoneset: str | None = None) -> ArticulationResult:
    """Measure an animation (a frames file's arrays) against its transcript.

    ``lips (T, V, 3)`` mm, ``lip (V,)``, ``region (V,)``, ``faces (F, 3)`` (``lip_faces``),
    ``axis (3, 3)``, ``time (T,)`` s of every frame, ``fps`` frames/s (a number or Fraction);
    ``classes`` the viseme class of every phone (default :func:`~.phonesets.visemes`, the
    phone set detected unless ``phoneset``).  A phone's middle frame is the frame whose time
    is nearest the phone's centre.  See :class:`ArticulationCriteria` for the criteria.
    """
    crit = ArticulationCriteria() if criteria is None else criteria
    if not isinstance(crit, ArticulationCriteria):
        raise TranscriptError(f"criteria: expected an ArticulationCriteria, found "
                              f"{type(crit).__name__}")
    a, upper, reg, *_ = _lip_arrays(lips, lip, axis, region)
    if reg is None:
        raise FrameInputError("region: expected the (V,) labels (0 = visible lip), found None")
    T = a.shape[0]
    tt = np.asarray(time, dtype=np.float64).reshape(-1)
    if tt.shape != (T,) or not np.isfinite(tt).all() or (T > 1 and not (np.diff(tt) > 0).all()):
        raise FrameInputError(f"time: expected ({T},) increasing finite seconds, found shape "
                              f"{tt.shape}")
    rate = float(fps)
    if not np.isfinite(rate) or rate <= 0:
        raise FrameInputError(f"fps: expected a frame rate > 0, found {fps!r}")
    if phoneset is None:
        phoneset = detect_phoneset(transcript)
    if classes is None:
        classes = visemes(transcript, phoneset)
    classes = list(classes)
    if len(classes) != len(transcript.phones):
        raise TranscriptError(f"classes: expected one class per phone "
                              f"({len(transcript.phones)}), found {len(classes)}")

    gap = middle_gap_mm(a, lip, axis)
    width = mouth_width_mm(a, lip, axis)
    ap = aperture_mm(a, lip, faces, axis)
    vis = crit.overlap_visible_only
    ob = overlap_binned_mm(a, lip, axis, crit.overlap_bin_mm, reg, vis)
    oi = overlap_interpolated_mm(a, lip, faces, axis, reg, vis)

    def at(label, start, end, line, ok):
        k = int(np.argmin(np.abs(tt - 0.5 * (start + end))))
        g = float(gap[k])
        return PhoneMeasure(label, start, end, line, k, g, float(ap[k]), float(width[k]),
                            ok(g) if ok else None)

    closures, opens, rounded, width_opens = [], [], [], []
    for p, c in zip(transcript.phones, classes):
        d = p.duration_s
        if c == "bilabial" and d >= crit.closure_min_s - 1e-9:
            closures.append(at(p.label, p.start_s, p.end_s, p.line,
                               lambda g: g <= crit.closure_gap_mm))
        if c == "open" and d >= crit.open_min_s - 1e-9:
            opens.append(at(p.label, p.start_s, p.end_s, p.line, lambda g: g >= crit.open_gap_mm))
        if c == "open" and d >= crit.width_min_s - 1e-9:
            width_opens.append(at(p.label, p.start_s, p.end_s, p.line, None))
        if c == "rounded" and d >= crit.width_min_s - 1e-9 and is_rounded_vowel(p.label,
                                                                                 phoneset):
            rounded.append(at(p.label, p.start_s, p.end_s, p.line, None))
    silences = [at(lab, s, e, line, lambda g: g <= crit.silence_gap_mm)
                for lab, s, e, line in _joined_silences(transcript, classes)
                if e - s >= crit.silence_min_s - 1e-9]
    ratio = None
    if rounded and width_opens:
        ratio = float(np.median([m.width_mm for m in rounded])
                      / np.median([m.width_mm for m in width_opens]))
    ob_max = float(np.nanmax(ob)) if np.isfinite(ob).any() else float("nan")
    oi_max = float(np.max(oi))
    duration = T / rate
    passes = {
        "closures": None if not closures else _share(closures) >= crit.closure_share,
        "open_vowels": None if not opens else _share(opens) >= crit.open_share,
        "width_ratio": None if ratio is None else ratio <= crit.width_ratio_max,
        "silences": None if not silences else all(m.ok for m in silences),
        "overlap": bool(np.nan_to_num(ob_max, nan=-np.inf) <= crit.overlap_max_mm
                        and oi_max <= crit.overlap_max_mm),
        "duration": bool(transcript.xmax - 1e-9 <= duration < transcript.xmax + 1.0 / rate
                         - 1e-9),
    }
    return ArticulationResult(tuple(closures), tuple(opens), tuple(rounded), tuple(width_opens),
                              tuple(silences), ratio, ob_max, oi_max, duration,
                              float(transcript.xmax), passes, crit)
