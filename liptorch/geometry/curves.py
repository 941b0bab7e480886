"""Section curves in their planes: control polygons, the lip margin, sampling.

A section's curve lives in normalised in-plane coordinates (a, b): a along ``e_d`` in units of
the section depth d, b along ``e_h`` in units of the lip height h.

**Version 2** (liptorch's curve): a clamped cubic B-spline with a triple knot at the lip margin
t = τ, nine control points

    P_o = (0, 0),  C1, C2, C3 (visible side),  M = C4 (the margin point, on the curve at τ),
    C5, C6, C7 (hidden side),  P_b = (1, 0)

and the knots ``(0, 0, 0, 0, κ, τ, τ, τ, η, 1, 1, 1, 1)`` (κ = 0.5 < τ and η = (1 + τ)/2, or
κ = τ/2 and η = 0.5 when τ < 0.5: :func:`knots`).  ``params`` (..., 15) = (a1, b1, …, a7, b7, τ):
section-local, so they transfer to any speaker and any frame.  The visible lip (the scanner's
view, t ∈ [0, τ]) is C1–M alone and the hidden half (t ∈ [τ, 1], the inside of the mouth) M–C7
alone (B-spline locality across the triple knot): the hidden half has control points of its own
(:data:`HIDDEN`), and moving them never moves the visible lip.  τ is the curve's *lip margin*
(:func:`extreme_t`), the highest point of the curves the model makes, where the scanner's view
ends and the inner contour lies; it is fixed per section when a curve is made (not fitted).

**Version 1** (the ATR method's curve: five control points P_o, C1, C2, C3, P_b on the knots
``(0, 0, 0, 0, 0.5, 1, 1, 1, 1)``, ``params`` (..., 6)) is read everywhere params are:
:func:`upgrade` maps it to the very same curve by knot insertion (τ = its extreme point t*, where
b′(t*) = 0, inserted three times), so old speaker files and settings keep their lips exactly.
"""
from __future__ import annotations

import torch

from . import bspline
from ..errors import ConfigError

DEGREE = 3
N_CTRL = 9
N_FREE = N_CTRL - 2  # C1..C7
N_COORDS = 2 * N_FREE  # 14 control coordinates
TAU = N_COORDS  # index of τ in params
N_PARAMS = N_COORDS + 1  # 15
LEGACY_N_PARAMS = 2 * (bspline.N_CTRL - 2)  # 6
#: indices into params of the visible side's control points (C1, C2, C3, M) and of the hidden half's (C5–C7)
VISIBLE = tuple(range(0, 8))
HIDDEN = tuple(range(8, 14))
MARGIN = 3  # M = C4 is free control point 3 (0-based), params 6 and 7

# Default control points of the ATR method's five-point curve, (a, b) in units of (depth, lip height)
# (version 1; :func:`upgrade` refines them).  Drawn after mid-sagittal MRI
# lip profiles (the ATR method's Fig. 2; e.g. the profiles of Reveret & Benoit's ICP lip model): the
# vermilion bulges forward (a < 0) by about a quarter of the depth, the lip margin lies a fifth of
# the depth behind the vermilion border, and the mucosa returns up along the teeth to the
# vestibule.  C2 is set above the lip height (b > 1) because a B-spline stays below its control
# polygon — the ATR method's "empirically higher" middle control point; with these numbers the curve's
# extreme height is 1.00 h.  The lower lip is slightly fuller and more everted.
DEFAULT_UPPER = (-0.25, 0.45, 0.12, 1.344, 0.80, 0.80)
DEFAULT_LOWER = (-0.32, 0.50, 0.10, 1.339, 0.80, 0.78)


def check_width(params: torch.Tensor, name: str = "params") -> int:
    w = params.shape[-1] if params.dim() else 0
    if w not in (N_PARAMS, LEGACY_N_PARAMS):
        raise ConfigError(f"{name}: expected (..., {N_PARAMS}) control parameters (or the ATR method's (..., "
                          f"{LEGACY_N_PARAMS})), got shape {tuple(params.shape)}")
    return w


def knots(tau: torch.Tensor) -> torch.Tensor:
    """(...,) margin parameters τ in (0, 1) → (..., 13) knot vectors of the version-2 curve."""
    z, o = torch.zeros_like(tau), torch.ones_like(tau)
    above = tau > 0.5
    kappa = torch.where(above, 0.5 * o, 0.5 * tau)
    eta = torch.where(tau < 0.5, 0.5 * o, 0.5 * (1 + tau))
    return torch.stack([z, z, z, z, kappa, tau, tau, tau, eta, o, o, o, o], -1)


def atr_control_polygon(params: torch.Tensor) -> torch.Tensor:
    """(..., 6) → (..., 5, 2): the ATR method's control polygon (the six parameters as the three
    middle points between the fixed end points (0, 0) and (1, 0))."""
    z = torch.zeros_like(params[..., :1])
    o = torch.ones_like(params[..., :1])
    return torch.cat([z, z, params, o, z], -1).reshape(*params.shape[:-1], 5, 2)


def legacy_extreme_t(params: torch.Tensor, grid: int = 33, newton: int = 4) -> torch.Tensor:
    """t* of the ATR method's five-point curve's greatest height.  params: (..., 6) → (...,).

    A grid search picks the basin; Newton steps on b'(t) = 0 refine it (differentiable), from the
    height's monomial coefficients on each span."""
    b_ctrl = atr_control_polygon(params)[..., 1]  # (..., 5)
    tg, basis_grid = bspline.grid_basis(grid, params.dtype, params.device)
    with torch.no_grad():
        bg = basis_grid @ b_ctrl.unsqueeze(-1)  # (..., grid, 1)
        t = tg[bg.squeeze(-1).argmax(-1)]
    lo, hi = 1.0 / (grid - 1), 1 - 1.0 / (grid - 1)
    t = t.clamp(lo, hi)
    poly = bspline.span_polynomials(b_ctrl)  # (..., 2, 4): b(t) = Σ_j poly[span, j] t^j
    for _ in range(newton):
        c = torch.where((t >= 0.5).unsqueeze(-1), poly[..., 1, :], poly[..., 0, :])  # (..., 4)
        c1, c2, c3 = c[..., 1], c[..., 2], c[..., 3]
        d1 = c1 + t * (2 * c2 + 3 * c3 * t)
        d2 = 2 * c2 + 6 * c3 * t
        step = d1 / torch.where(d2 < -1e-9, d2, torch.full_like(d2, -1e-9))
        t = (t - step).clamp(1e-4, 1 - 1e-4)
    return t


def legacy_solve_middle_height(params: torch.Tensor, target: float | torch.Tensor = 1.0, iters: int = 6) -> torch.Tensor:
    """The ATR method's thickness solve: b2 (its middle control point's height) set so the five-point
    curve's extreme height equals target.  params: (..., 6) → (..., 6).  The extreme height is
    convex and increasing in b2 (a max of affine functions): Newton with slope N_2(t*)."""
    for _ in range(iters):
        t = legacy_extreme_t(params)
        bmax = (bspline.basis(t) * atr_control_polygon(params)[..., 1]).sum(-1)
        slope = bspline.basis(t)[..., 2].clamp_min(0.05)
        b2 = params[..., 3] - (bmax - target) / slope
        params = torch.cat([params[..., :3], b2.unsqueeze(-1), params[..., 4:]], -1)
    return params


def upgrade(params: torch.Tensor) -> torch.Tensor:
    """Control parameters in the current representation (version 2).

    params: (..., 15) (returned as is) or (..., 6), the ATR method's five-point curve → (..., 15), the
    same curve: τ = its extreme point t*, the control points by knot insertion (the least-squares
    solve on 33 points of the curve, which the refined spline interpolates exactly).  Any other
    width is a one-line ``ConfigError``.
    """
    if check_width(params) == N_PARAMS:
        return params
    tau = legacy_extreme_t(params)  # differentiable: the samples t = τ·u follow the extreme point
    t = torch.linspace(0, 1, 33, dtype=params.dtype, device=params.device)
    t = t.expand(*params.shape[:-1], 33)
    old = bspline.basis(t) @ atr_control_polygon(params)  # (..., 33, 2)
    # (..., 33, 9), differentiable in τ too (the refined curve does not move with τ; the samples do)
    B = bspline.knot_basis(t, knots(tau))
    rhs = old - B[..., -1:] * torch.tensor([1.0, 0.0], dtype=params.dtype, device=params.device)  # P_o = 0, P_b = (1, 0)
    A = B[..., 1:-1]
    inner = torch.linalg.solve(A.transpose(-1, -2) @ A, A.transpose(-1, -2) @ rhs)  # (..., 7, 2)
    return torch.cat([inner.reshape(*params.shape[:-1], N_COORDS), tau.unsqueeze(-1)], -1)


def control_polygon(params: torch.Tensor) -> torch.Tensor:
    """params: (..., 15) (or the ATR method's (..., 6)) → (..., 9, 2) normalised control points (a, b)."""
    p = upgrade(params)
    z = torch.zeros_like(p[..., :1])
    o = torch.ones_like(p[..., :1])
    return torch.cat([z, z, p[..., :N_COORDS], o, z], -1).reshape(*p.shape[:-1], N_CTRL, 2)


def basis(params: torch.Tensor, t: torch.Tensor, derivative: int = 0) -> torch.Tensor:
    """Basis functions of the curves at t.  params: (..., 15); t: (..., M) → (..., M, 9).

    Differentiable in t and in τ (the knots; the fit holds τ fixed per section, but a model's
    ``params`` carry τ, so its gradient is the whole one)."""
    return bspline.knot_basis(t, knots(upgrade(params)[..., TAU]), derivative=derivative)


def extreme_t(params: torch.Tensor) -> torch.Tensor:
    """The lip margin's parameter.  params: (..., 15) → (...,): τ (for the ATR method's (..., 6) its
    extreme point t*, which is the τ of its upgrade)."""
    if check_width(params) == LEGACY_N_PARAMS:
        return legacy_extreme_t(params)
    return params[..., TAU]


def margin_point(params: torch.Tensor) -> torch.Tensor:
    """(..., 15) → (..., 2): the margin point M = C(τ) (the curve passes through it)."""
    p = upgrade(params)
    return p[..., 2 * MARGIN:2 * MARGIN + 2]


def solve_middle_height(params: torch.Tensor, target: float | torch.Tensor = 1.0, iters: int = 6) -> torch.Tensor:
    """Raise the curve at its margin so the margin has height ``target`` (the thickness correction).

    params: (..., 6) → the ATR method's solve (:func:`legacy_solve_middle_height`), upgraded; (..., 15)
    → (..., 15): M and its two neighbours C3, C5 raised together by target − b_M (the margin
    height b(τ) = b_M exactly; both tangents at the margin kept).  ``iters`` serves the ATR method's solve.
    """
    if check_width(params) == LEGACY_N_PARAMS:
        return upgrade(legacy_solve_middle_height(params, target, iters))
    delta = (target - params[..., 2 * MARGIN + 1]).unsqueeze(-1)
    shift = torch.zeros(N_PARAMS, dtype=params.dtype, device=params.device)
    shift[[2 * (MARGIN - 1) + 1, 2 * MARGIN + 1, 2 * (MARGIN + 1) + 1]] = 1.0
    return params + delta * shift


def sample_t(t_star: torch.Tensor, n_samples: int, n_visible: int) -> torch.Tensor:
    """Curve parameters of the M samples of each section.

    The first ``n_visible`` samples cover [0, t*] (the last of them exactly at the margin),
    the remaining M − n_visible cover (t*, 1].  t_star: (...,) → (..., M).
    """
    dt, dev = t_star.dtype, t_star.device
    u = torch.linspace(0, 1, n_visible, dtype=dt, device=dev)
    n_in = n_samples - n_visible
    w = torch.arange(1, n_in + 1, dtype=dt, device=dev) / n_in
    ts = t_star.unsqueeze(-1)
    return torch.cat([ts * u, ts + (1 - ts) * w], -1)


def curve_points(params: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Normalised (a, b) curve points.  params: (..., 15) (or (..., 6)), t: (..., M) → (..., M, 2)."""
    p = upgrade(params)
    return basis(p, t) @ control_polygon(p)
