"""Polyline primitives, one definition each (torch): arc length, arc-length resampling, and the
nearest point on a polyline.

Every caller uses these (the thickness correspondences, the fit's curve distance, the fit
targets, the composition's seams); numpy callers convert with ``torch.from_numpy`` (float64
stays float64).  The C kernel (``animation/csrc/lipanim.c``) has its own copy of the
nearest-point search, the one other language.

Shapes: a polyline is ``(..., N, D)`` (N >= 2 points in D dimensions, D = 2 or 3), query points
``(..., S, D)`` with the same leading dims (or broadcastable ones).
"""
from __future__ import annotations

import torch

__all__ = ["arc_length", "resample_polyline", "project_on_polyline", "nearest_on_polyline"]


def arc_length(p: torch.Tensor) -> torch.Tensor:
    """Cumulative arc length of a polyline: p (..., N, D) → s (..., N), s[..., 0] = 0."""
    seg = torch.linalg.vector_norm(p[..., 1:, :] - p[..., :-1, :], dim=-1)  # (..., N-1)
    return torch.cat([torch.zeros_like(seg[..., :1]), torch.cumsum(seg, -1)], -1)


def resample_polyline(p: torch.Tensor, n: int) -> torch.Tensor:
    """Resample a polyline at n points equally spaced in arc length (end points kept).

    p: (..., N, D) float → (..., n, D).  Differentiable in p.
    """
    s = arc_length(p)  # (..., N)
    total = s[..., -1:].clamp_min(1e-12)
    u = torch.linspace(0, 1, n, dtype=p.dtype, device=p.device).expand(*s.shape[:-1], n) * total
    idx = torch.searchsorted(s.detach().contiguous(), u.detach().contiguous(), right=True) - 1
    idx = idx.clamp(0, p.shape[-2] - 2)
    s0 = torch.gather(s, -1, idx)
    s1 = torch.gather(s, -1, idx + 1)
    w = ((u - s0) / (s1 - s0).clamp_min(1e-12)).clamp(0, 1).unsqueeze(-1)
    gi = idx.unsqueeze(-1).expand(*idx.shape, p.shape[-1])
    return torch.gather(p, -2, gi) * (1 - w) + torch.gather(p, -2, gi + 1) * w


def project_on_polyline(q: torch.Tensor, poly: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """THE nearest-point search: the point of a polyline nearest each query point.

    Every segment is searched (exact, folds included).  q: (..., S, D), poly: (..., N, D) →
    (point (..., S, D), seg (..., S) int64, t (..., S)): the nearest point is
    ``poly[seg] + t · (poly[seg + 1] - poly[seg])`` with t in [0, 1] (ties: the first segment).
    Differentiable in q and poly (through t and the picked segment).  Works on the components
    one by one: reductions over a trailing dim of 2 or 3 are slow in PyTorch.
    """
    dim = poly.shape[-1]
    a = [poly[..., None, :-1, k] for k in range(dim)]  # each (..., 1, N-1)
    d = [poly[..., None, 1:, k] - a[k] for k in range(dim)]
    dd = d[0] * d[0]
    for k in range(1, dim):
        dd = dd + d[k] * d[k]
    iv = 1.0 / dd.clamp_min(1e-18)
    r = [q[..., k:k + 1] - a[k] for k in range(dim)]  # each (..., S, N-1)
    rd = r[0] * d[0]
    for k in range(1, dim):
        rd = rd + r[k] * d[k]
    t = (rd * iv).clamp(0, 1)
    e2 = None
    for k in range(dim):
        e = r[k] - t * d[k]
        e2 = e * e if e2 is None else e2 + e * e
    best = e2.argmin(-1, keepdim=True)  # (..., S, 1)
    pick = lambda v: torch.gather(v.expand(*t.shape), -1, best).squeeze(-1)  # noqa: E731
    tb = pick(t)
    point = torch.stack([pick(a[k]) + tb * pick(d[k]) for k in range(dim)], -1)
    return point, best.squeeze(-1), tb


def nearest_on_polyline(q: torch.Tensor, poly: torch.Tensor) -> torch.Tensor:
    """The nearest point of the polyline ``poly (..., N, D)`` to each of ``q (..., S, D)`` →
    ``(..., S, D)`` (:func:`project_on_polyline`'s point)."""
    return project_on_polyline(q, poly)[0]
