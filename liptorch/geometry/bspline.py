"""Clamped cubic B-splines with five control points, evaluated from a precomputed basis.

The section curve of the ATR method (its Fig. 2b) is a clamped cubic B-spline from the outer contour
point P_o to the mouth-interior point P_b with three interior control points.  Five control
points and degree 3 give the knot vector ``(0, 0, 0, 0, 0.5, 1, 1, 1, 1)``: two polynomial spans.

Instead of running de Boor's recursion per point, the basis functions are expanded once into
monomial coefficients per span (a (2, 4, K) table): ``N(t) = [1, t, t², t³] @ COEF[span]``.
Evaluation is then a gather and two small matmuls, batched over any leading dims and
differentiable in both the control points and t.  :func:`de_boor` is the textbook recursion,
kept as the reference the tests compare against (and against ``scipy.interpolate.BSpline``).
"""
from __future__ import annotations

import functools

import numpy as np
import torch

DEGREE = 3
N_CTRL = 5
KNOTS = (0.0, 0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 1.0)


def _cox_de_boor(i: int, p: int, t: float, knots=KNOTS) -> float:
    if p == 0:
        last = knots[i + 1] == knots[-1] and knots[i] < knots[i + 1]
        return 1.0 if (knots[i] <= t < knots[i + 1]) or (last and t == knots[-1]) else 0.0
    out = 0.0
    if knots[i + p] > knots[i]:
        out += (t - knots[i]) / (knots[i + p] - knots[i]) * _cox_de_boor(i, p - 1, t, knots)
    if knots[i + p + 1] > knots[i + 1]:
        out += (knots[i + p + 1] - t) / (knots[i + p + 1] - knots[i + 1]) * _cox_de_boor(i + 1, p - 1, t, knots)
    return out


@functools.lru_cache(maxsize=1)
def _coef_table() -> np.ndarray:
    """(2, 4, K) monomial coefficients of the K basis functions on the spans [0, .5) and [.5, 1]."""
    table = np.zeros((2, 4, N_CTRL))
    for span, (lo, hi) in enumerate(((0.0, 0.5), (0.5, 1.0))):
        ts = np.linspace(lo, hi, 6)[1:-1]  # interior points: no knot ambiguity
        vander = np.vander(ts, 4, increasing=True)  # (4, 4)
        vals = np.array([[_cox_de_boor(k, DEGREE, t) for k in range(N_CTRL)] for t in ts])
        table[span] = np.linalg.solve(vander, vals)
    return table


@functools.lru_cache(maxsize=16)
def _coef_tensor(dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """:func:`_coef_table` as a tensor, made once per dtype and device (read only)."""
    return torch.as_tensor(_coef_table(), dtype=dtype, device=device)


def basis(t: torch.Tensor, derivative: int = 0) -> torch.Tensor:
    """Basis functions (or their derivatives) at parameters t.

    t: (...,) float in [0, 1] → (..., K) with K = 5.  Differentiable in t.
    """
    coef = _coef_tensor(t.dtype, t.device)  # (2, 4, K)
    span = (t >= 0.5).long()
    c = coef[span]  # (..., 4, K)
    if derivative == 0:
        mono = torch.stack([torch.ones_like(t), t, t * t, t * t * t], -1)
    elif derivative == 1:
        mono = torch.stack([torch.zeros_like(t), torch.ones_like(t), 2 * t, 3 * t * t], -1)
    elif derivative == 2:
        z = torch.zeros_like(t)
        mono = torch.stack([z, z, 2 * torch.ones_like(t), 6 * t], -1)
    else:
        raise ValueError(f"derivative: expected 0, 1 or 2, got {derivative}")
    return (mono.unsqueeze(-2) @ c).squeeze(-2)


@functools.lru_cache(maxsize=16)
def grid_basis(n: int, dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """n equally spaced parameters on [0, 1] and their basis, (n,) and (n, K); made once per
    n, dtype and device (read only)."""
    t = torch.linspace(0, 1, n, dtype=dtype, device=device)
    return t, basis(t)


def span_polynomials(values: torch.Tensor) -> torch.Tensor:
    """Monomial coefficients of the curve of scalar control values on each span.

    values: (..., K) → (..., 2, 4): on span s (t < 0.5: 0, else 1) the curve is
    ``Σ_j out[..., s, j] t^j``.  Differentiable in values.
    """
    coef = _coef_tensor(values.dtype, values.device)  # (2, 4, K)
    return (coef @ values.unsqueeze(-1).unsqueeze(-3)).squeeze(-1)


def evaluate(ctrl: torch.Tensor, t: torch.Tensor, derivative: int = 0) -> torch.Tensor:
    """Curve points.

    ctrl: (..., K, D) control points; t: (..., M) parameters (broadcast against ctrl's leading
    dims) → (..., M, D).
    """
    return basis(t, derivative) @ ctrl


def de_boor(ctrl: np.ndarray, t: float, knots=KNOTS, p: int = DEGREE) -> np.ndarray:
    """Reference: de Boor's algorithm for one parameter.  ctrl: (K, D) → (D,)."""
    knots = np.asarray(knots, dtype=float)
    k = int(np.searchsorted(knots, t, side="right") - 1)
    k = min(max(k, p), len(knots) - p - 2)
    d = [np.asarray(ctrl[j + k - p], dtype=float).copy() for j in range(p + 1)]
    for r in range(1, p + 1):
        for j in range(p, r - 1, -1):
            denom = knots[j + 1 + k - r] - knots[j + k - p]
            alpha = 0.0 if denom == 0 else (t - knots[j + k - p]) / denom
            d[j] = (1.0 - alpha) * d[j - 1] + alpha * d[j]
    return d[p]


def knot_basis(t: torch.Tensor, knots: torch.Tensor, p: int = DEGREE, derivative: int = 0) -> torch.Tensor:
    """Basis functions of degree p on per-curve knot vectors (Cox–de Boor, vectorised).

    t: (..., M) parameters in [knots[0], knots[-1]]; knots: (..., n_knots) non-decreasing, clamped
    (the first and last p + 1 equal), broadcast against t's leading dims → (..., M, K),
    K = n_knots − p − 1.  Each t lies in the half-open knot interval [k_i, k_{i+1}) (the last
    non-empty one closed at the end).  Differentiable in t; ``derivative`` 0, 1 or 2.
    """
    if derivative not in (0, 1, 2):
        raise ValueError(f"derivative: expected 0, 1 or 2, got {derivative}")
    kn = knots.unsqueeze(-2)  # (..., 1, n)
    tt = t.unsqueeze(-1)  # (..., M, 1)
    n = knots.shape[-1]
    lo, hi = kn[..., :-1], kn[..., 1:]  # (..., 1, n − 1)
    inside = (tt >= lo) & (tt < hi)
    last = (hi == kn[..., -1:]) & (lo < hi) & (tt >= kn[..., -1:])  # t at the end: the last non-empty interval
    N = (inside | last).to(t.dtype)  # (..., M, n − 1): degree 0

    def ratio(num, den):
        return torch.where(den > 0, num / torch.where(den > 0, den, torch.ones_like(den)), torch.zeros_like(num))

    def raise_degree(N, q, deriv):
        """degree q − 1 → q (of the function, or of its derivative when deriv)."""
        k_i, k_iq = kn[..., :n - q - 1], kn[..., q:n - 1]
        k_i1, k_iq1 = kn[..., 1:n - q], kn[..., q + 1:n]
        left, right = N[..., :-1], N[..., 1:]
        if deriv:
            return q * (ratio(left, k_iq - k_i) - ratio(right, k_iq1 - k_i1))
        return ratio((tt - k_i) * left, k_iq - k_i) + ratio((k_iq1 - tt) * right, k_iq1 - k_i1)

    levels = [N]
    for q in range(1, p + 1):
        levels.append(raise_degree(levels[-1], q, False))
    if derivative == 0:
        return levels[p]
    # derivatives: N'_{i,p} from the degree p − 1 basis; N'' from N' of degree p − 1
    if derivative == 1:
        return raise_degree(levels[p - 1], p, True)
    d1 = raise_degree(levels[p - 2], p - 1, True)  # first derivative of the degree p − 1 basis
    return raise_degree(d1, p, True)
