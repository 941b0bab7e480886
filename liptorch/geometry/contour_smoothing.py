"""Smoothing of contours taken from a mesh: an edge path (a staircase along mesh edges) → the
smooth curve it samples, in the (r_ref·θ, z) plane of the scanner cylinder.

A contour found as a shortest path along mesh edges (the ICT lip contours, :mod:`liptorch.sources.ict.lippaths`)
zigzags about the curve it follows: on the ICT Face Model its outer contours step by up to
1.7 mm in z between two path vertices, and ``outer_lower`` runs back in θ by up to 0.35 mm.
The lip surface would follow the steps, and the face would be cut along them (issue 12, item 4).

The smooth curve is a **least-squares cubic B-spline** fitted to the path's points, parametric in
the normalised chord length u ∈ [0, 1] of the path in the (r_ref·θ, z) plane (so a contour that
runs steeply in z near a mouth corner is no problem):

* clamped knots, ``spans = ceil(length / knot_spacing_mm)`` uniform spans in u (at least 1);
* the two end points (the mouth corners) are kept exactly: the first and last control points are
  the path's end points, the others solve the least-squares problem, with a small second-
  difference penalty (``ridge``) so that a span without data points stays determined;
* θ never runs back: the θ coordinates of the control points are made non-decreasing (a running
  maximum; a B-spline with a monotone control polygon is monotone), so the curve's θ(u) is
  monotone whatever the path did.

``knot_spacing_mm`` is the setting that decides how much is smoothed (the length over which a
step is spread); ``tolerance_mm`` is the largest distance (in the (r_ref·θ, z) plane) that the
curve may keep from the path's points: a smoothing that has to go farther has removed a feature,
not a zigzag, and is refused (:class:`~liptorch.errors.ContourError`).  The defaults (5 mm,
1.0 mm) remove the ICT staircase (steps of 1.6–1.7 mm become slopes over a span or two) and
keep the Cupid's bow (4 mm keeps an S at every step, 6 mm flattens the bow's dip); on the ICT
identities 0, 3 and 4242 the curve stays within 0.4–0.8 mm of the path points (the steps'
corners).

Shapes: B batch (frames or postures), N path points, K = spans + 3 control points, Q samples.
Everything is batched over B in one pass and differentiable in the points (``torch.autograd``;
the running maximum is piecewise linear).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..errors import ContourError

__all__ = ["ContourSmoothing", "smooth_curve", "bspline_basis", "evaluate"]


@dataclass(frozen=True)
class ContourSmoothing:
    """How contours taken from a mesh are smoothed (see the module docstring).

    enabled: smooth at all (False: the edge paths are used as they are, for comparison);
    knot_spacing_mm: arc length (in the (r_ref·θ, z) plane) per B-spline span, in (0.5, 50];
    tolerance_mm: the largest distance the curve may keep from the path's points, in (0, 5];
    ridge: weight of the second-difference penalty on the control points, in [0, 1].
    """

    enabled: bool = True
    knot_spacing_mm: float = 5.0
    tolerance_mm: float = 1.0
    ridge: float = 1e-3

    def __post_init__(self):
        from ..settings import check_bool, check_float

        object.__setattr__(self, "enabled", check_bool("enabled", self.enabled))
        object.__setattr__(self, "knot_spacing_mm", check_float(
            "knot_spacing_mm", self.knot_spacing_mm, 0.5, 50.0, lo_open=True))
        object.__setattr__(self, "tolerance_mm", check_float(
            "tolerance_mm", self.tolerance_mm, 0.0, 5.0, lo_open=True))
        object.__setattr__(self, "ridge", check_float("ridge", self.ridge, 0.0, 1.0))


def _knots(spans: int, dtype, device) -> torch.Tensor:
    inner = torch.linspace(0.0, 1.0, spans + 1, dtype=dtype, device=device)
    return torch.cat([inner[:1].repeat(3), inner, inner[-1:].repeat(3)])


def bspline_basis(u: torch.Tensor, spans: int) -> torch.Tensor:
    """Clamped cubic B-spline basis on ``spans`` uniform spans of [0, 1] (Cox–de Boor).

    u: (..., Q) in [0, 1] → (..., Q, spans + 3); rows sum to 1.  Differentiable in u.
    """
    if spans < 1:
        raise ContourError(f"spans: expected at least 1, got {spans}")
    t = _knots(spans, u.dtype, u.device)
    n = len(t) - 1
    uu = u.unsqueeze(-1)
    # degree 0; the last non-empty interval is closed so that u = 1 has a basis
    lo, hi = t[:-1], t[1:]
    b = ((uu >= lo) & (uu < hi)).to(u.dtype)
    last = spans + 2  # index of the interval [t_{spans+2}, t_{spans+3}) = [1 - 1/spans, 1]
    b[..., last] = torch.where(u >= 1.0, torch.ones_like(u), b[..., last])
    for p in range(1, 4):
        m = n - p
        ti, tip, ti1, tip1 = t[:m], t[p:p + m], t[1:1 + m], t[p + 1:p + 1 + m]
        d1 = tip - ti
        d2 = tip1 - ti1
        a = torch.where(d1 > 0, (uu - ti) / torch.where(d1 > 0, d1, torch.ones_like(d1)), torch.zeros_like(uu - ti))
        c = torch.where(d2 > 0, (tip1 - uu) / torch.where(d2 > 0, d2, torch.ones_like(d2)), torch.zeros_like(uu - ti))
        b = a * b[..., :m] + c * b[..., 1:m + 1]
    return b


def _second_difference(k: int, dtype, device) -> torch.Tensor:
    d = torch.zeros(max(k - 2, 0), k, dtype=dtype, device=device)
    for i in range(k - 2):
        d[i, i], d[i, i + 1], d[i, i + 2] = 1.0, -2.0, 1.0
    return d


def smooth_curve(q: torch.Tensor, settings: ContourSmoothing = ContourSmoothing(),
                 spans: int | None = None, check: bool = True) -> torch.Tensor:
    """Control points of the smooth curve through the paths ``q (B, N, 2)`` (r_ref·θ, z) mm.

    Returns ``(B, K, 2)`` control points of the clamped cubic B-spline on ``spans`` uniform spans
    (default from the longest path and ``settings.knot_spacing_mm``; K = spans + 3), with the
    first and last control point equal to the path's end points and non-decreasing θ
    coordinates.  ``check``: refuse a curve farther than ``settings.tolerance_mm`` from a path
    point (the distance from the point to the curve, sampled 32 times a span; ContourError
    naming the distance).  Evaluate with :func:`evaluate`.
    """
    if q.ndim != 3 or q.shape[-1] != 2 or q.shape[1] < 2:
        raise ContourError(f"q: expected paths of shape (B, N >= 2, 2), got {tuple(q.shape)}")
    seg = torch.linalg.vector_norm(q[:, 1:] - q[:, :-1], dim=-1)  # (B, N-1)
    s = torch.cat([torch.zeros_like(seg[:, :1]), torch.cumsum(seg, 1)], 1)
    length = s[:, -1:]
    if bool((length <= 1e-9).any()):
        raise ContourError("q: expected paths of non-zero length, got a path of length 0")
    if spans is None:
        spans = max(1, math.ceil(float(length.max()) / settings.knot_spacing_mm))
    u = s / length
    A = bspline_basis(u, spans)  # (B, N, K)
    K = A.shape[-1]
    q0, q1 = q[:, :1], q[:, -1:]
    rhs = q - A[..., :1] * q0 - A[..., -1:] * q1  # (B, N, 2)
    Am = A[..., 1:-1]  # (B, N, K-2)
    D = _second_difference(K, q.dtype, q.device)
    lam = settings.ridge * float(q.shape[1]) / K
    # penalty on the second differences of the whole polygon, the ends fixed
    Dm, Dend = D[:, 1:-1], D[:, [0, -1]]
    normal = Am.transpose(1, 2) @ Am + lam * (Dm.T @ Dm)
    ends = torch.cat([q0, q1], 1)  # (B, 2, 2)
    b = Am.transpose(1, 2) @ rhs - lam * (Dm.T @ (Dend @ ends))
    mid = torch.linalg.solve(normal, b)  # (B, K-2, 2)
    ctrl = torch.cat([q0, mid, q1], 1)
    th = torch.cummax(ctrl[..., 0], dim=1).values
    th = torch.minimum(th, q1[..., 0])  # the last control point stays the corner
    ctrl = torch.stack([th, ctrl[..., 1]], -1)
    if check:
        from .polyline import project_on_polyline

        with torch.no_grad():
            dense = evaluate(ctrl, 32 * spans + 1)
            dev = torch.linalg.vector_norm(project_on_polyline(q, dense)[0] - q, dim=-1)
        worst = float(dev.max())
        if worst > settings.tolerance_mm:
            b_, i_ = divmod(int(dev.argmax()), q.shape[1])
            raise ContourError(f"contour smoothing: expected the curve within {settings.tolerance_mm:g} mm "
                               f"of the path, got {worst:.2f} mm at point {i_} of path {b_} (a feature, "
                               f"not a zigzag: lower knot_spacing_mm)")
    return ctrl


def evaluate(ctrl: torch.Tensor, n: int) -> torch.Tensor:
    """The curve of control points ``ctrl (B, K, 2)`` at ``n`` parameters equally spaced in u:
    ``(B, n, 2)`` (first and last sample: the end points)."""
    spans = ctrl.shape[1] - 3
    u = torch.linspace(0.0, 1.0, n, dtype=ctrl.dtype, device=ctrl.device)
    return bspline_basis(u, spans) @ ctrl
