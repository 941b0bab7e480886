"""Section direction and thickness correction (the ATR method, section 2.2 (1)).

For every outer division point P_o the corresponding point P_i is the nearest point of the inner
contour in the (θ, z) plane (nearest point on the polyline, not just its vertices, so that a
coarse inner contour does not make P_i jump between sections); the corners take the inner
contour's corners.  The inner contour is noisy mostly in r, so only P_i's (θ, z) is used.

Smoothing (documented window): the P_i are smoothed along each lip with the window
[1/4, 1/2, 1/4] over neighbouring sections, ``smooth_passes`` times (default 1), corners fixed,
and each smoothed point is kept within ``max_shift`` (default 0.15 mm) of its raw P_i.
Smoothing the correspondence points smooths everything derived from them — the plane turn and the
middle control point's height — so neighbouring sections never change abruptly; the cap keeps the
lips on the measured inner contour (the inner contour's (θ, z) noise is about 0.1 mm, so the cap
removes it while a real bend of the contour, e.g. at the corners, is kept).

Then each section plane turns about its radial line (it keeps P_o and P_b) until it contains the
direction toward P_i; the lip height h becomes the in-plane height of P_i; and b2, the middle
control point's height, is solved so the curve's extreme point is at height h.  Because the radial
line at P_o is not radial at P_i's θ, the extreme point's depth moves P_i's image slightly in θ;
a few fixed-point iterations (target radius ← the extreme point's radius) make the extreme point
land on P_i in (θ, z) to far better than 0.01 mm.
"""
from __future__ import annotations

from dataclasses import replace

import torch

from . import curves
from ..errors import ConfigError
from .polyline import nearest_on_polyline
from .sections import SectionGeometry, SectionLayout, q_coords


def correspondences(geo: SectionGeometry, iu: torch.Tensor, il: torch.Tensor, layout: SectionLayout,
                    smooth_passes: int, max_shift: float = 0.15) -> torch.Tensor:
    """P_i in (θ, z) plane coordinates.  iu, il: (B, Ri, 3) inner contours → (B, S, 2) mm."""
    q_o = q_coords(geo.frame.to_cyl(geo.p_o), geo.r_ref)
    q_iu = q_coords(geo.frame.to_cyl(iu), geo.r_ref)
    q_il = q_coords(geo.frame.to_cyl(il), geo.r_ref)
    up = slice(1, layout.n_upper + 1)
    lo = slice(layout.n_upper + 2, layout.n_sections)
    q_i = torch.cat([0.5 * (q_iu[:, :1] + q_il[:, :1]), nearest_on_polyline(q_o[:, up], q_iu),
                     0.5 * (q_iu[:, -1:] + q_il[:, -1:]), nearest_on_polyline(q_o[:, lo], q_il)], 1)
    shift = smooth_sections(q_i, layout, smooth_passes) - q_i
    norm = torch.sqrt((shift * shift).sum(-1, keepdim=True) + 1e-30)
    return q_i + shift * (max_shift / norm).clamp(max=1.0)


def smooth_sections(v: torch.Tensor, layout: SectionLayout, passes: int) -> torch.Tensor:
    """[1/4, 1/2, 1/4] smoothing along each lip, corners fixed.  v: (B, S, D) → (B, S, D)."""
    prev, nxt = (i.to(v.device) for i in layout.neighbours())
    for _ in range(passes):
        v = 0.25 * v[:, prev] + 0.5 * v + 0.25 * v[:, nxt]  # corners: prev = next = self
    return v


def extreme_point(params: torch.Tensor) -> torch.Tensor:
    """Normalised (a, b) of the curve's extreme point.  params: (..., 12) → (..., 2)."""
    t_star = curves.extreme_t(params)
    return curves.curve_points(params, t_star.unsqueeze(-1)).squeeze(-2)


def turn_toward(geo: SectionGeometry, q_i: torch.Tensor, ab_star: torch.Tensor, iters: int = 3) -> SectionGeometry:
    """Turn each section plane toward its P_i.

    q_i: (B, S, 2) target (θ, z) plane coordinates; ab_star: (S, 2) or (B, S, 2) the normalised
    extreme point of the curves that define the planes (with b* = 1 the extreme point reaches P_i:
    exactly in z — e_d is horizontal — and, after the iterations, in θ).  → geometry with turned
    e_h and the lip height h = the in-plane height of P_i.
    """
    if isinstance(iters, bool) or not isinstance(iters, int) or iters < 1:  # a config changed after checking
        raise ConfigError(f"turn_iters: expected an integer ≥ 1, got {iters!r}")
    frame = geo.frame
    n_r = -geo.e_d
    theta = q_i[..., 0] / geo.r_ref[:, None]
    z = q_i[..., 1]
    r_t = frame.to_cyl(geo.p_o)[..., 0]
    a_star, b_star = ab_star[..., 0], ab_star[..., 1]
    for it in range(iters):
        target = frame.from_cyl(torch.stack([r_t, theta, z], -1))  # (B, S, 3)
        v = target - geo.p_o
        perp = v - (v * n_r).sum(-1, keepdim=True) * n_r
        h = torch.sqrt((perp * perp).sum(-1) + 1e-30)
        e_h = perp / h.unsqueeze(-1)
        if it + 1 < iters:
            extreme = geo.p_o + (a_star * geo.depth).unsqueeze(-1) * geo.e_d + (b_star * h).unsqueeze(-1) * e_h
            r_t = frame.to_cyl(extreme)[..., 0]
    return replace(geo, e_h=e_h, height=h)
