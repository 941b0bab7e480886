"""The last step of contact: lips that never overlap vertically, slice by slice across the mouth.

The section correction (:meth:`LipAnimator._correct`) makes the lip *margins* meet at the pseudo
inner contour, section by section, in (θ, z).  What a viewer (and a phonetician's measure) sees
is different: in a thin vertical slice across the mouth (a band of the lateral coordinate
x = (v − o)·(up × front)), the upper lip's lowest vertex must not lie below the lower lip's
highest one.  Sections are radial planes, not vertical slices, and the contact line slopes
toward the corners, so margins that meet section by section can still overlap in a slice
(0.1–0.3 mm on a pressed closure in 1 mm slices, more on lips driven into each other).

:func:`separate` removes that overlap with a vertical move of the offending vertices, for
every slice up to ``window_mm`` wide, in one pass:

1. heights h = (v − o)·up and x are binned (``bin_mm``); per bin the upper lip's lowest and the
   lower lip's highest vertex; over a window of ``window_mm`` around each bin, the windowed
   lowest upper E_u and highest lower E_l;
2. where E_l > E_u the lips overlap in some slice through that bin: the contact height there is
   c = (E_u + E_l) / 2;
3. every upper-lip vertex is lifted to at least the highest c within half a window of it, every
   lower-lip vertex lowered to at most the lowest such c.

Then no upper vertex lies below any lower vertex less than a window apart in x (an overlapping
pair after the move overlapped before, so the bin halfway between them has a contact height,
which lies between the two moved heights).  Where the contact line is level (a sealed closure
across the middle of the mouth) nothing moves but the overlap itself; where it slopes by s, the
lips keep a clearance of at most s · window / 2 each (0.1 mm at s = 0.2).  The corner sections
are shared by both lips' meshes (labelled upper), so a move never opens a crack.

Both backends run it on their output, so they agree.  Shapes: B frames, V lip vertices.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

#: the widest vertical slice across the mouth in which the lips never overlap
WINDOW_MM = 1.0
#: lateral bin of the envelopes
BIN_MM = 0.05


def _envelopes(h: torch.Tensor, k: torch.Tensor, upper: torch.Tensor, nb: int):
    """Per bin the upper lip's lowest and the lower lip's highest height: (B, nb) each, ±inf in
    bins without vertices of that lip.  h, k: (B, V) heights and bin indices; upper: (V,)."""
    B = h.shape[0]
    inf = torch.full((B, nb), float("inf"), dtype=h.dtype, device=h.device)
    lo = inf.scatter_reduce(1, k[:, upper], h[:, upper], "amin")
    hi = (-inf).scatter_reduce(1, k[:, ~upper], h[:, ~upper], "amax")
    return lo, hi


def _window_max(x: torch.Tensor, r: int) -> torch.Tensor:
    """(B, nb) → the max over bins j−r..j+r (−inf outside)."""
    return F.max_pool1d(x.unsqueeze(1), 2 * r + 1, stride=1, padding=r).squeeze(1)


def _frame(verts: torch.Tensor, origin, up, front):
    dt = verts.dtype
    o, u, f = (t.to(dt) for t in (origin, up, front))
    side = torch.linalg.cross(u, f, dim=-1)
    side = side / torch.linalg.vector_norm(side)
    rel = verts - o
    return rel @ u, rel @ side, u


def _windowed(verts: torch.Tensor, lip: torch.Tensor, origin, up, front, window_mm: float,
              bin_mm: float):
    """Heights h (B, V), bins k (B, V), the up axis u, the window's half width r in bins and
    the windowed envelopes: the upper lip's lowest E_u and the lower lip's highest E_l (B, nb)
    within r bins of each bin (±inf where a lip has no vertex near)."""
    h, x, u = _frame(verts, origin, up, front)
    with torch.no_grad():
        k = ((x - x.min(1, keepdim=True).values) / bin_mm).floor().long()
        nb = int(k.max()) + 1
    lo, hi = _envelopes(h, k, lip == 0, nb)
    r = max(int(round(0.5 * window_mm / bin_mm)), 0)
    return h, k, u, r, -_window_max(-lo, r), _window_max(hi, r)


def slice_overlap(verts: torch.Tensor, lip: torch.Tensor, origin, up, front,
                  window_mm: float = WINDOW_MM, bin_mm: float = BIN_MM) -> torch.Tensor:
    """verts: (B, V, 3) mm; lip: (V,) 0 = upper → (B,) the largest vertical overlap (mm, ≥ 0)
    of the upper lip's lowest over the lower lip's highest vertex in any lateral slice up to
    ``window_mm`` wide (bins of ``bin_mm``)."""
    with torch.no_grad():
        _, _, _, _, eu, el = _windowed(verts, lip, origin, up, front, window_mm, bin_mm)
        ov = torch.where(torch.isfinite(eu) & torch.isfinite(el), el - eu, torch.zeros_like(eu))
        return ov.max(1).values.clamp_min(0)


def separate(verts: torch.Tensor, lip: torch.Tensor, origin, up, front,
             window_mm: float = WINDOW_MM, bin_mm: float = BIN_MM):
    """Remove the slice overlap of the two lips (module docstring).

    verts: (B, V, 3) float mm; lip: (V,) int 0 = upper, 1 = lower; origin, up, front: (3,) the
    speaker's frame → (verts (B, V, 3), moved (B,) bool: frames with a vertex moved).
    Differentiable in ``verts`` (the moved vertices follow the contact heights)."""
    h, k, u, r, eu, el = _windowed(verts, lip, origin, up, front, window_mm, bin_mm)
    upper = lip == 0
    touch = torch.isfinite(eu) & torch.isfinite(el) & (el > eu)
    if not bool(touch.any()):
        return verts, torch.zeros(verts.shape[0], dtype=torch.bool, device=verts.device)
    zero = torch.zeros_like(eu)
    mid = 0.5 * (torch.where(touch, eu, zero) + torch.where(touch, el, zero))
    inf = torch.full_like(mid, float("inf"))
    c_hi = _window_max(torch.where(touch, mid, -inf), r)     # lift the upper lip to at least this
    c_lo = -_window_max(torch.where(touch, -mid, -inf), r)   # lower the lower lip to at most this
    target_u = torch.gather(c_hi, 1, k)                       # (B, V), −inf: no contact near
    target_l = torch.gather(c_lo, 1, k)                       # +inf: no contact near
    new_h = torch.where(upper, torch.maximum(h, target_u), torch.minimum(h, target_l))
    dh = new_h - h
    moved = (dh != 0).any(1)
    return verts + dh.unsqueeze(-1) * u, moved


__all__ = ["BIN_MM", "WINDOW_MM", "separate", "slice_overlap"]
