"""Lip surface: sampled section curves → vertices, triangles, labels and UVs (the ATR method, section 2.1 d).

Vertex ``s·M + m`` is sample m of section s.  Samples 0 … n_visible−1 run from P_o (t = 0) to
the extreme point (the last ``region`` 0 vertex: after thickness correction it is on P_i); the
others run inside the mouth to P_b (``region`` 1).  Quads between neighbouring sections of each
lip (corner sections are shared by both lips, so the lips meet there with no gap) are split into
two triangles wound so that normals point out of the lip (away from the axis on the visible
part).

UVs index the scan's cylindrical texture.  A visible vertex maps to its own (θ, z).  An inside
vertex at fraction s ∈ (0, 1] of the way from the extreme point to P_b maps to the visible
curve's texture at fraction ``1 − fold·s`` of the way from P_o to the extreme point: the lip
texture folds back at the inner contour and is stretched over the inside (``fold`` = 0.5 means the
inner half of the visible lip texture covers the whole inside).  The map is continuous at the
inner contour (s = 0 gives the extreme point's own UV).
"""
from __future__ import annotations

import torch

from .contours import TextureMap
from .cylinder import CylinderFrame
from .sections import LOWER, SectionLayout


def build_faces(layout: SectionLayout, n_samples: int) -> torch.Tensor:
    """(F, 3) int64 triangles.  Upper-lip quads are wound opposite to lower-lip quads because the
    upper lip's height axis points down and the lower lip's up."""
    tris = []
    M = n_samples
    up, lo = layout.strips()
    for strip, flip in ((up, True), (lo, False)):
        for s0, s1 in zip(strip[:-1], strip[1:]):
            for m in range(M - 1):
                a, b, c, d = s0 * M + m, s1 * M + m, s1 * M + m + 1, s0 * M + m + 1
                if flip:
                    tris += [(a, c, b), (a, d, c)]
                else:
                    tris += [(a, b, c), (a, c, d)]
    return torch.tensor(tris, dtype=torch.int64)


def vertex_labels(layout: SectionLayout, n_samples: int, n_visible: int) -> dict[str, torch.Tensor]:
    """Per-vertex ``region`` (0 visible, 1 inside), ``lip`` (0 upper — corners included —, 1 lower)
    and ``section``; each (V,) int64."""
    S, M = layout.n_sections, n_samples
    section = torch.arange(S).repeat_interleave(M)
    region = (torch.arange(M) >= n_visible).long().repeat(S)
    lip = (layout.kind() == LOWER).long().repeat_interleave(M)
    return {"region": region, "lip": lip, "section": section}


def vertices(p_o: torch.Tensor, e_d: torch.Tensor, e_h: torch.Tensor, depth: torch.Tensor,
             height: torch.Tensor, ab: torch.Tensor) -> torch.Tensor:
    """3-D curve samples P_o + a·d·e_d + b·h·e_h.  p_o, e_d, e_h: (B, S, 3); depth, height: (B, S);
    ab: (B, S, M, 2), or (S, M, 2) shared by the batch, normalised curve points → (B, S·M, 3)."""
    a_axis = e_d * depth.unsqueeze(-1)  # (B, S, 3)
    b_axis = e_h * height.unsqueeze(-1)
    B, S = p_o.shape[:2]
    if ab.dim() == 3:  # shared samples: one (M, 3) @ (3, B·3) product per section
        M = ab.shape[1]
        w = torch.cat([torch.ones_like(ab[..., :1]), ab], -1)  # (S, M, 3)
        x = torch.stack([p_o, a_axis, b_axis], 2).permute(1, 2, 0, 3).reshape(S, 3, B * 3)  # (S, 3, B·3)
        pts = torch.bmm(w, x).reshape(S, M, B, 3).permute(2, 0, 1, 3)  # (B, S, M, 3)
        return pts.reshape(B, S * M, 3)
    pts = torch.addcmul(torch.addcmul(p_o.unsqueeze(2), ab[..., :1], a_axis.unsqueeze(2)), ab[..., 1:],
                        b_axis.unsqueeze(2))
    return pts.reshape(B, -1, 3)


def uvs(verts: torch.Tensor, frame: CylinderFrame, texture: TextureMap, n_samples: int, n_visible: int,
        fold: float) -> torch.Tensor:
    """verts: (B, S·M, 3) → (B, S·M, 2) texture coordinates (u right, v up, in [0, 1] on the image)."""
    B = verts.shape[0]
    cyl = frame.to_cyl(verts).reshape(B, -1, n_samples, 3)
    (tlo, thi), (zlo, zhi) = texture.theta_range, texture.z_range
    uv = torch.stack([(cyl[..., 1] - tlo) / (thi - tlo), (cyl[..., 2] - zlo) / (zhi - zlo)], -1)  # (B,S,M,2)
    vis = uv[:, :, :n_visible]
    n_in = n_samples - n_visible
    s = torch.arange(1, n_in + 1, dtype=verts.dtype, device=verts.device) / n_in
    pos = (n_visible - 1) * (1 - fold * s)  # fractional index into the visible samples
    i0 = pos.floor().long().clamp(0, n_visible - 2)
    w = (pos - i0.to(pos.dtype))[None, None, :, None]
    inside = vis[:, :, i0] * (1 - w) + vis[:, :, i0 + 1] * w
    return torch.cat([vis, inside], 2).reshape(B, -1, 2)


def vertex_normal_sums(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Per vertex, the sum of its triangles' normals of length 2 × area (unnormalised area-
    weighted normals, to be summed across meshes that share vertices).  verts: (B, V, 3),
    faces: (F, 3) → (B, V, 3)."""
    idx = [faces[:, k].contiguous() for k in range(3)]  # contiguous indices: index_add is much faster
    v0, v1, v2 = (verts.index_select(1, i) for i in idx)
    a, b = v1 - v0, v2 - v0
    ax, ay, az = a.unbind(-1)
    bx, by, bz = b.unbind(-1)
    fn = torch.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], -1)  # (B, F, 3), |fn| = 2 area
    # summed over the vertex dim as dim 0 of (V, B, 3): index_add along dim 1 is ~3x slower
    fn_t = fn.transpose(0, 1).contiguous()  # (F, B, 3)
    n = verts.new_zeros(verts.shape[1], verts.shape[0], 3)
    for i in idx:
        n.index_add_(0, i, fn_t)
    return n.transpose(0, 1)  # (B, V, 3)


def vertex_normals(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted vertex normals.  verts: (B, V, 3), faces: (F, 3) → (B, V, 3) unit."""
    n = vertex_normal_sums(verts, faces)
    return n / torch.sqrt((n * n).sum(-1, keepdim=True) + 1e-30)
