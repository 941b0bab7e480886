"""The last step of contact: lips that never overlap vertically, slice by slice across the mouth.

The section correction (:meth:`.contact.LipContact._correct`) makes the lip *margins* meet at the pseudo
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

**Along the triangles** (``edges`` given, as the animator does).  The lips are surfaces, and a
lower lip whose sections lie 2–3 mm apart can reach above an upper-lip vertex between two of its
sections although no lower *vertex* does (1.5 mm on a rolled, pressed upper lip).  So every mesh
edge longer laterally than ``step_mm`` carries sample points (spaced less than ``step_mm``),
heights linear along the edge, that join their lip's envelopes in step 1; in step 3 each vertex
also takes the contact heights at the sample points of its edges (an endpoint of a lower-lip edge
is lowered to at most the lowest c within half a window of any of its samples, an upper one lifted
likewise).  A sample point then lies between its moved endpoints' heights, so the pair argument
holds for sample points as for vertices, and with ``step_mm`` below the window no upper vertex
lies below the lower lip's *surface* (linear on its edges) at the same lateral position, nor a
lower vertex above the upper surface.  An upper edge wholly above the lower lip's highest vertex
(or a lower one wholly below the upper lip's lowest) carries no samples in that frame: it lies
above every point of the other lip, and the moves only part the lips further.  The corner
sections are labelled upper and shared: an edge between two upper-labelled vertices is the
upper lip's; the edges from a corner to the lower lip carry no samples (their points next to the
corner are the corner section itself, whose samples span the lip's height at one lateral place,
and would part the lips at every corner of every frame).

Both backends run it on their output, so they agree.  Shapes: B frames, V lip vertices, E edges.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

#: the widest vertical slice across the mouth in which the lips never overlap
WINDOW_MM = 1.0
#: lateral bin of the envelopes
BIN_MM = 0.05
#: the widest lateral spacing of the sample points along the mesh edges
STEP_MM = 0.5


def _envelopes(h: torch.Tensor, k: torch.Tensor, upper: torch.Tensor, nb: int):
    """Per bin the upper lip's lowest and the lower lip's highest height: (B, nb) each, ±inf in
    bins without points of that lip.  h, k: (B, N) heights and bin indices; upper: (N,)."""
    B = h.shape[0]
    inf = torch.full((B, nb), float("inf"), dtype=h.dtype, device=h.device)
    lo = inf.scatter_reduce(1, k[:, upper], h[:, upper], "amin")
    hi = (-inf).scatter_reduce(1, k[:, ~upper], h[:, ~upper], "amax")
    return lo, hi


class _Samples:
    """Sample points along the mesh edges (between two vertices of one lip): endpoints ``a, b``
    (N,), ``upper`` (N,) whether the point is the upper lip's, and per frame the weight ``w``
    (B, N) of b (height (1 − w)·h_a + w·h_b) and ``valid`` (B, N).  Each frame spaces an edge's
    points by its own lateral span (less than ``step_mm`` apart), so a frame's samples do not
    depend on the other frames of its batch; the slots an edge does not need in a frame are
    invalid."""

    def __init__(self, x: torch.Tensor, h: torch.Tensor, lip: torch.Tensor, edges: torch.Tensor,
                 step_mm: float):
        up_v = lip == 0
        e = edges.to(device=x.device, dtype=torch.long)
        e = e[up_v[e[:, 0]] == up_v[e[:, 1]]]  # not from a (shared) corner to the lower lip
        span = (x[:, e[:, 0]] - x[:, e[:, 1]]).abs()                 # (B, E)
        n = torch.ceil(span / step_mm).long().clamp_min(1) - 1        # interior points per edge
        # An upper edge wholly above the lower lip's highest vertex (a lower one wholly below the
        # upper lip's lowest) lies above (below) every point of the other lip, before and after
        # the moves: its samples are not needed in that frame.
        ha, hb = h[:, e[:, 0]], h[:, e[:, 1]]
        top_lower = h[:, ~up_v].amax(1, keepdim=True)
        low_upper = h[:, up_v].amin(1, keepdim=True)
        near = torch.where(up_v[e[:, 0]], torch.minimum(ha, hb) < top_lower,
                           torch.maximum(ha, hb) > low_upper)
        n = torch.where(near, n, 0)
        n_max = n.amax(0)
        keep = n_max > 0
        e, n, n_max = e[keep], n[:, keep], n_max[keep]
        idx = torch.repeat_interleave(torch.arange(len(n_max), device=x.device), n_max)
        first = torch.cumsum(n_max, 0) - n_max
        j = torch.arange(len(idx), device=x.device) - first[idx] + 1  # 1..n_max of its edge
        self.a, self.b = e[idx, 0], e[idx, 1]
        n_f = n[:, idx]                                               # (B, N)
        self.valid = j <= n_f
        self.w = torch.where(self.valid, j.to(x.dtype) / (n_f + 1).to(x.dtype), 0.0)
        self.upper = up_v[self.a]

    def heights(self, v: torch.Tensor) -> torch.Tensor:
        """(B, V) per-vertex values → (B, N) at the sample points (linear along the edges)."""
        return (1 - self.w) * v[:, self.a] + self.w * v[:, self.b]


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
              bin_mm: float, edges=None, step_mm: float = STEP_MM):
    """Heights h (B, V), bins k (B, V), the up axis u, the window's half width r in bins, the
    windowed envelopes: the upper lip's lowest E_u and the lower lip's highest E_l (B, nb)
    within r bins of each bin (±inf where a lip has no point near), and the edge samples with
    their bins (``None, None`` without ``edges``)."""
    h, x, u = _frame(verts, origin, up, front)
    smp = ks = None
    with torch.no_grad():
        x0 = x.min(1, keepdim=True).values
        k = ((x - x0) / bin_mm).floor().long()
        if edges is not None and len(edges):
            smp = _Samples(x, h, lip, edges, step_mm)
            ks = ((smp.heights(x) - x0) / bin_mm).floor().long()
        nb = int(k.max()) + 1
    pts_h, pts_k, pts_up = h, k, lip == 0
    if smp is not None and len(smp.a):  # invalid slots: heights that change no envelope
        hs = torch.where(smp.valid, smp.heights(h), torch.where(
            smp.upper, float("inf"), float("-inf")).to(h.dtype))
        pts_h = torch.cat([h, hs], 1)
        pts_k = torch.cat([k, ks], 1)
        pts_up = torch.cat([pts_up, smp.upper])
    lo, hi = _envelopes(pts_h, pts_k, pts_up, nb)
    r = max(int(round(0.5 * window_mm / bin_mm)), 0)
    return h, k, u, r, -_window_max(-lo, r), _window_max(hi, r), smp, ks


def slice_overlap(verts: torch.Tensor, lip: torch.Tensor, origin, up, front,
                  window_mm: float = WINDOW_MM, bin_mm: float = BIN_MM, edges=None,
                  step_mm: float = STEP_MM) -> torch.Tensor:
    """verts: (B, V, 3) mm; lip: (V,) 0 = upper; edges: (E, 2) long or None → (B,) the largest
    vertical overlap (mm, ≥ 0) of the lower lip's highest over the upper lip's lowest point
    (vertices, and with ``edges`` the edge samples) in any lateral slice up to ``window_mm``
    wide (bins of ``bin_mm``)."""
    with torch.no_grad():
        *_, eu, el, _, _ = _windowed(verts, lip, origin, up, front, window_mm, bin_mm, edges,
                                     step_mm)
        ov = torch.where(torch.isfinite(eu) & torch.isfinite(el), el - eu, torch.zeros_like(eu))
        return ov.max(1).values.clamp_min(0)


def separate(verts: torch.Tensor, lip: torch.Tensor, origin, up, front,
             window_mm: float = WINDOW_MM, bin_mm: float = BIN_MM, edges=None,
             step_mm: float = STEP_MM):
    """Remove the slice overlap of the two lips (module docstring).

    verts: (B, V, 3) float mm; lip: (V,) int 0 = upper, 1 = lower; origin, up, front: (3,) the
    speaker's frame; edges: (E, 2) long, the lip mesh's edges (or None: vertices only) →
    (verts (B, V, 3), moved (B,) bool: frames with a vertex moved).
    Differentiable in ``verts`` (the moved vertices follow the contact heights).

    With ``edges``, only the frames where the lips might touch take the edge samples: a frame in
    which no upper vertex lies below a lower one within (the widest edge's lateral span +
    ``window_mm``) has no overlap of samples either (a sample lies between its endpoints'
    heights), so nothing would move there."""
    if edges is not None and len(edges) and verts.shape[0]:
        need = _may_touch(verts, lip, origin, up, front, edges, window_mm, bin_mm)
        if not bool(need.any()):
            return verts, torch.zeros(verts.shape[0], dtype=torch.bool, device=verts.device)
        if not bool(need.all()):
            sub, moved_sub = _separate(verts[need], lip, origin, up, front, window_mm, bin_mm,
                                       edges, step_mm)  # (the may-touch test is done)
            out = verts.clone()
            out[need] = sub
            moved = torch.zeros(verts.shape[0], dtype=torch.bool, device=verts.device)
            moved[need] = moved_sub
            return out, moved
    return _separate(verts, lip, origin, up, front, window_mm, bin_mm, edges, step_mm)


def _may_touch(verts, lip, origin, up, front, edges, window_mm: float, bin_mm: float):
    """(B,) bool: frames where an upper vertex lies below a lower one less than the widest
    edge's lateral span + ``window_mm`` apart (a sufficient test for "nothing to separate")."""
    with torch.no_grad():
        _, x, _ = _frame(verts, origin, up, front)
        e = edges.to(device=verts.device, dtype=torch.long)
        span = float((x[:, e[:, 0]] - x[:, e[:, 1]]).abs().max())
        # coarse bins (a wider reach only flags more frames): any two points less than
        # span + window apart lie within r bins of each other
        coarse = max(bin_mm, 0.5)
        r = int(math.ceil((span + window_mm) / coarse)) + 1
        *_, eu, el, _, _ = _windowed(verts, lip, origin, up, front, 2 * r * coarse, coarse)
        return (torch.isfinite(eu) & torch.isfinite(el) & (el > eu)).any(1)


def _separate(verts, lip, origin, up, front, window_mm, bin_mm, edges, step_mm):
    """:func:`separate` on every frame given."""
    h, k, u, r, eu, el, smp, ks = _windowed(verts, lip, origin, up, front, window_mm, bin_mm,
                                            edges, step_mm)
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
    if smp is not None and len(smp.a):  # each endpoint also takes its edges' sample points
        su = torch.where(smp.valid, torch.gather(c_hi, 1, ks), float("-inf"))  # (B, N)
        sl = torch.where(smp.valid, torch.gather(c_lo, 1, ks), float("inf"))
        B = verts.shape[0]
        pu, pl = smp.upper, ~smp.upper
        for end in (smp.a, smp.b):
            target_u = target_u.scatter_reduce(1, end[pu].expand(B, -1), su[:, pu], "amax")
            target_l = target_l.scatter_reduce(1, end[pl].expand(B, -1), sl[:, pl], "amin")
    new_h = torch.where(upper, torch.maximum(h, target_u), torch.minimum(h, target_l))
    dh = new_h - h
    moved = (dh != 0).any(1)
    return verts + dh.unsqueeze(-1) * u, moved


__all__ = ["BIN_MM", "STEP_MM", "WINDOW_MM", "separate", "slice_overlap"]
