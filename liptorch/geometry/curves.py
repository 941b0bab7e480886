"""Section curves in their planes: control polygons, the extreme point, sampling.

A section's curve lives in normalised in-plane coordinates (a, b): a along ``e_d`` in units of
the section depth d, b along ``e_h`` in units of the lip height h.  Its five control points are

    P_o = (0, 0),  C1 = (a1, b1),  C2 = (a2, b2),  C3 = (a3, b3),  P_b = (1, 0)

so the six numbers ``params = (a1, b1, a2, b2, a3, b3)`` are section-local and transfer to any
speaker and any frame.  The *extreme point* is the point of greatest height b (nearest the mouth
opening): the lip margin, where the scanner's view of the lip ends and the inner contour lies.
"""
from __future__ import annotations

import torch

from . import bspline

# Default control points, (a, b) in units of (depth, lip height).  Drawn after mid-sagittal MRI
# lip profiles (the seed's Fig. 2; e.g. the profiles of Reveret & Benoit's ICP lip model): the
# vermilion bulges forward (a < 0) by about a quarter of the depth, the lip margin lies a fifth of
# the depth behind the vermilion border, and the mucosa returns up along the teeth to the
# vestibule.  C2 is set above the lip height (b > 1) because a B-spline stays below its control
# polygon — the seed's "empirically higher" middle control point; with these numbers the curve's
# extreme height is 1.00 h.  The lower lip is slightly fuller and more everted.
DEFAULT_UPPER = (-0.25, 0.45, 0.12, 1.344, 0.80, 0.80)
DEFAULT_LOWER = (-0.32, 0.50, 0.10, 1.339, 0.80, 0.78)


def control_polygon(params: torch.Tensor) -> torch.Tensor:
    """params: (..., 6) → (..., 5, 2) normalised control points (a, b)."""
    z = torch.zeros_like(params[..., :1])
    o = torch.ones_like(params[..., :1])
    return torch.cat([z, z, params, o, z], -1).reshape(*params.shape[:-1], 5, 2)


def extreme_t(params: torch.Tensor, grid: int = 33, newton: int = 4) -> torch.Tensor:
    """Parameter t* of the curve's greatest height.  params: (..., 6) → (..., ).

    A grid search picks the basin; Newton steps on b'(t) = 0 refine it (differentiable).  The
    steps evaluate b' and b'' from the height's monomial coefficients on each span (the basis
    table times the heights, once), not from the basis functions at every step.
    """
    b_ctrl = control_polygon(params)[..., 1]  # (..., 5)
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


def solve_middle_height(params: torch.Tensor, target: float | torch.Tensor = 1.0, iters: int = 6) -> torch.Tensor:
    """Set b2 (the middle control point's height) so the curve's extreme height equals target.

    params: (..., 6) → (..., 6).  The extreme height max_t Σ N_j(t) b_j is convex and increasing in
    b2 (a max of affine functions), so Newton's method with slope N_2(t*) converges in a few steps.
    """
    for _ in range(iters):
        t = extreme_t(params)
        bmax = (bspline.basis(t) * control_polygon(params)[..., 1]).sum(-1)
        slope = bspline.basis(t)[..., 2].clamp_min(0.05)
        b2 = params[..., 3] - (bmax - target) / slope
        params = torch.cat([params[..., :3], b2.unsqueeze(-1), params[..., 4:]], -1)
    return params


def sample_t(t_star: torch.Tensor, n_samples: int, n_visible: int) -> torch.Tensor:
    """Curve parameters of the M samples of each section.

    The first ``n_visible`` samples cover [0, t*] (the last of them exactly at the extreme point),
    the remaining M − n_visible cover (t*, 1].  t_star: (...,) → (..., M).
    """
    dt, dev = t_star.dtype, t_star.device
    u = torch.linspace(0, 1, n_visible, dtype=dt, device=dev)
    n_in = n_samples - n_visible
    w = torch.arange(1, n_in + 1, dtype=dt, device=dev) / n_in
    ts = t_star.unsqueeze(-1)
    return torch.cat([ts * u, ts + (1 - ts) * w], -1)


def curve_points(params: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Normalised (a, b) curve points.  params: (..., 6), t: (..., M) → (..., M, 2)."""
    return bspline.evaluate(control_polygon(params), t)
