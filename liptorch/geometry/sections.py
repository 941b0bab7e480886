"""Cross-sections of the lips: where they are, and their planes (the ATR method, section 2.1 b–c).

Layout (S = n_upper + n_lower + 2 sections, default 40 + 20 + 2 = 62)::

    0                 corner A  (x = 0, smaller θ: the speaker's right corner)
    1 .. n_upper      upper lip, increasing x
    n_upper + 1       corner B  (x = 1)
    n_upper + 2 ..    lower lip, increasing x

Distribution: section k of a lip with n sections sits at u = k / (n + 1) and
x = u + a·sin(2πu)/(2π).  The upper lip uses a = 0.5, so sections in the middle (Cupid's bow,
philtrum) are 3× denser than next to the corners (dx/du = 1 − a·cos 2πu); the lower lip, whose
outline is smooth, is uniform (a = 0).  Both corners are shared by the two lips.

Planes: the section plane of a point P_o of the outer contour contains the radial line through
P_o (so it holds P_o and its interior point P_b = P_o − d(x)·r̂) and is perpendicular to the
outer contour.  Its in-plane axes are ``e_d = −r̂`` (depth, toward the axis) and ``e_h``
(height, toward the mouth opening: down for the upper lip, up for the lower).  At the corners the
upper and lower contours meet at an angle; the corner plane is the one halfway between the two
lips' planes (``e_h`` the normalised sum), and over the sections within ``blend_x`` of a corner
``e_h`` blends from the corner's direction to the section's own with a smoothstep in x.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .contours import interp_monotone
from .cylinder import CylinderFrame

UPPER, LOWER, CORNER = 0, 1, 2


@dataclass(frozen=True)
class SectionLayout:
    n_upper: int = 40
    n_lower: int = 20
    upper_density: float = 0.5  # a in x = u + a sin(2πu)/(2π); 0 = uniform
    lower_density: float = 0.0

    @property
    def n_sections(self) -> int:
        return self.n_upper + self.n_lower + 2

    @property
    def corner_b(self) -> int:
        return self.n_upper + 1

    def _xs(self, n: int, a: float) -> list[float]:
        return [u + a * math.sin(2 * math.pi * u) / (2 * math.pi) for u in (k / (n + 1) for k in range(1, n + 1))]

    def x(self) -> torch.Tensor:
        """(S,) float64 normalised θ position of every section."""
        return torch.tensor([0.0, *self._xs(self.n_upper, self.upper_density), 1.0,
                             *self._xs(self.n_lower, self.lower_density)], dtype=torch.float64)

    def kind(self) -> torch.Tensor:
        """(S,) int64: UPPER, LOWER or CORNER."""
        return torch.tensor([CORNER] + [UPPER] * self.n_upper + [CORNER] + [LOWER] * self.n_lower)

    def strips(self) -> tuple[list[int], list[int]]:
        """Section indices along the upper and the lower lip, corner to corner."""
        up = [0, *range(1, self.n_upper + 1), self.corner_b]
        lo = [0, *range(self.n_upper + 2, self.n_sections), self.corner_b]
        return up, lo

    def neighbours(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(S,) previous and next section along its lip; corners are their own neighbours."""
        prev, nxt = list(range(self.n_sections)), list(range(self.n_sections))
        for strip in self.strips():
            for i in range(1, len(strip) - 1):
                prev[strip[i]], nxt[strip[i]] = strip[i - 1], strip[i + 1]
        return torch.tensor(prev), torch.tensor(nxt)


@dataclass
class SectionGeometry:
    """Per-section geometry of B faces (leading dims flattened to B).

    p_o: (B, S, 3) outer point; e_d, e_h: (B, S, 3) unit in-plane axes; depth, height: (B, S) mm;
    x: (S,); r_ref: (B,) mean outer radius (mm) for (θ, z) distances.
    """

    p_o: torch.Tensor
    e_d: torch.Tensor
    e_h: torch.Tensor
    depth: torch.Tensor
    height: torch.Tensor
    x: torch.Tensor
    r_ref: torch.Tensor
    frame: CylinderFrame

    @property
    def p_b(self) -> torch.Tensor:
        """(B, S, 3) mouth-interior boundary point P_b = P_o + d · e_d."""
        return self.p_o + self.depth.unsqueeze(-1) * self.e_d


def depth_profile(x: torch.Tensor, depth_c: float) -> torch.Tensor:
    """Seed eq. (1): d(x) = d_c − 20 (x − 0.5)² mm.  x: (...,) → (...,)."""
    return depth_c - 20.0 * (x - 0.5) ** 2


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / torch.sqrt((v * v).sum(-1, keepdim=True) + 1e-30)


def _tangents(p: torch.Tensor) -> torch.Tensor:
    """p: (B, R, 3) → (B, R, 3) unit tangents (central differences, one-sided at the ends)."""
    d = torch.cat([p[:, 1:2] - p[:, 0:1], p[:, 2:] - p[:, :-2], p[:, -1:] - p[:, -2:-1]], 1)
    return _unit(d)


def q_coords(cyl: torch.Tensor, r_ref: torch.Tensor) -> torch.Tensor:
    """(θ, z) plane coordinates in mm.  cyl: (B, N, 3) as (r, θ, z); r_ref: (B,) → (B, N, 2)."""
    return torch.stack([cyl[..., 1] * r_ref[:, None], cyl[..., 2]], -1)


def section_geometry(ou: torch.Tensor, ol: torch.Tensor, frame: CylinderFrame, layout: SectionLayout,
                     depth_c: float, blend_x: float, lip_height: tuple[tuple[float, float], tuple[float, float]],
                     min_height: float, basic_height: bool = True) -> SectionGeometry:
    """Basic (outer-contour-only) section planes.

    ou, ol: (B, R, 3) outer contours resampled, canonical orientation; frame tensors (B, 3) or
    (1, 3).  lip_height: ((κ, φ) upper, (κ, φ) lower): basic lip height h = min(κ·d(x), φ·gap(x)),
    gap(x) the (θ, z) distance between the two outer contours, floored at ``min_height`` mm.
    ``basic_height=False`` skips it (height = d(x)) when the thickness correction replaces it.
    """
    dt = ou.dtype
    x_all = layout.x().to(device=ou.device, dtype=dt)
    kind = layout.kind().to(ou.device)
    cu, cl = frame.to_cyl(ou), frame.to_cyl(ol)  # (B, R, 3)
    th0 = 0.5 * (cu[:, 0, 1] + cl[:, 0, 1])
    th1 = 0.5 * (cu[:, -1, 1] + cl[:, -1, 1])
    span = (th1 - th0)[:, None]
    xu = torch.cummax((cu[..., 1] - th0[:, None]) / span, -1).values
    xl = torch.cummax((cl[..., 1] - th0[:, None]) / span, -1).values
    r_ref = 0.5 * (cu[..., 0].mean(-1) + cl[..., 0].mean(-1))
    tu, tl = _tangents(ou), _tangents(ol)
    B, S = ou.shape[0], layout.n_sections
    iu = torch.arange(1, layout.n_upper + 1, device=ou.device)
    il = torch.arange(layout.n_upper + 2, S, device=ou.device)
    xq_u = x_all[iu].expand(B, -1)
    xq_l = x_all[il].expand(B, -1)
    pu = interp_monotone(xq_u, xu, torch.cat([ou, tu], -1))  # (B, Nu, 6)
    pl = interp_monotone(xq_l, xl, torch.cat([ol, tl], -1))
    corner_a = 0.5 * (ou[:, 0] + ol[:, 0])
    corner_b = 0.5 * (ou[:, -1] + ol[:, -1])

    p_o = ou.new_zeros(B, S, 3)
    p_o[:, 0], p_o[:, layout.corner_b] = corner_a, corner_b
    p_o[:, iu], p_o[:, il] = pu[..., :3], pl[..., :3]
    n_r = frame.radial(p_o)
    e_d = -n_r

    # in-plane height direction toward the opening: −(r̂ × t) for the upper lip, +(r̂ × t) lower
    h_u = -torch.linalg.cross(n_r[:, iu], pu[..., 3:], dim=-1)
    h_l = torch.linalg.cross(n_r[:, il], pl[..., 3:], dim=-1)
    ca = _unit(-torch.linalg.cross(n_r[:, 0], tu[:, 0], dim=-1) + torch.linalg.cross(n_r[:, 0], tl[:, 0], dim=-1))
    cb_ = layout.corner_b
    cb = _unit(-torch.linalg.cross(n_r[:, cb_], tu[:, -1], dim=-1) + torch.linalg.cross(n_r[:, cb_], tl[:, -1], dim=-1))
    e_h = ou.new_zeros(B, S, 3)
    e_h[:, 0], e_h[:, cb_] = ca, cb
    e_h[:, iu], e_h[:, il] = _unit(h_u), _unit(h_l)
    # smooth blend toward the corner plane next to the corners
    near_a = (x_all <= 0.5)
    corner_dir = torch.where(near_a[None, :, None], ca[:, None], cb[:, None])
    s = (torch.minimum(x_all, 1 - x_all) / blend_x).clamp(0, 1)
    w = (s * s * (3 - 2 * s))[None, :, None]
    e_h = w * e_h + (1 - w) * corner_dir
    e_h = _unit(e_h - (e_h * n_r).sum(-1, keepdim=True) * n_r)

    depth = depth_profile(x_all, depth_c).expand(B, S)
    if not basic_height:
        return SectionGeometry(p_o, e_d, e_h, depth, depth, x_all, r_ref, frame)
    # basic lip height from the outer contours only
    other = torch.empty_like(p_o)
    other[:, iu] = interp_monotone(xq_u, xl, ol)
    other[:, il] = interp_monotone(xq_l, xu, ou)
    other[:, 0], other[:, cb_] = corner_a, corner_b
    q_self = q_coords(frame.to_cyl(p_o), r_ref)
    q_other = q_coords(frame.to_cyl(other), r_ref)
    gap = torch.linalg.vector_norm(q_self - q_other, dim=-1)
    (ku, fu), (kl, fl) = lip_height
    kappa = torch.where(kind == LOWER, kl, ku).to(dt)
    phi = torch.where(kind == LOWER, fl, fu).to(dt)
    height = torch.minimum(kappa * depth, phi * gap).clamp_min(min_height)
    return SectionGeometry(p_o, e_d, e_h, depth, height, x_all, r_ref, frame)
