"""Measures of the junction between the face and the lips of a composition (issue 12, item 4):
does the lip mesh meet the face's hole without crack, overlap or shading step?

Both boundaries are read from the render parts' triangles (their boundary edges), not from how
they were built: the face's hole is the skin part's boundary along the outer contour chain; the
lips' outer rim is the lips part's boundary away from its t = 1 (mouth) end — the lips' t = 0
vertices (P_o of every section) when the face is cut along whole triangles, the face's own
contour chain when the rim strip belongs to the lips (the cut along the smooth contour).

* :func:`junction_gap` — per frame, the largest distance between the two, both ways (every
  vertex of each against the other's edges: a symmetric Hausdorff distance at the vertices), mm.
  Where the seam strip is skin coloured (the old cut), it is the width of the pale rim.
* :func:`junction_normals` — per frame, the angle between the face's and the lips' shading
  normals across the junction, the normals the renderer lights (:func:`shading_normals`: the
  render parts' area-weighted vertex normals, where the face's boundary points and the lips'
  rim share one normal when the parts say so, :func:`liptorch.render.lighting.part_normals`):
  at every vertex of the lips' rim, the lips part's normal against the skin's normal
  interpolated at the nearest point of the hole boundary, degrees; orientation-free (a
  double-sided part is lit from the viewer's side): min(angle, 180° − angle).  The criterion
  reported is the median and the 95th percentile over the junction, and the largest, over the
  whole rim, over its middle (10 % of the width or more from a corner) and at the corners.
* :func:`junction_crease` — the same angle with every part's own normals (its shading keys
  ignored): the angle at which the lip surface meets the face (the geometry).  With shared
  normals the renderer shows it as a bend spread over the triangles on both sides, not as a
  step at the seam.
* :func:`theta_reversal` — how far an outer contour runs back in θ (mm of r_ref·θ, 0 when θ
  never decreases along it), per frame.

Shapes: T frames, K junction points.  All take a :class:`~liptorch.render.compose.Composer`.
"""
from __future__ import annotations

import numpy as np

from .lighting import part_normals

__all__ = ["junction_gap", "junction_normals", "junction_crease", "shading_normals",
           "theta_reversal", "rim_position", "junction_report"]


def _chains(comp):
    """(key, face chain ids, lip t = 0 ids) for the upper and lower lip (combined ids)."""
    top = comp.topology
    return [("outer_upper", top.outer["outer_upper"], top.lip_t0["upper"]),
            ("outer_lower", top.outer["outer_lower"], top.lip_t0["lower"])]


def _boundaries(comp) -> tuple[np.ndarray, np.ndarray]:
    """Boundary edges ``(K, 2)`` (combined ids) of the face's hole (the skin part's boundary
    edges on the outer contour chain) and of the lips' outer rim (the boundary edges of the
    lips part, with the rim strip when it belongs to it, that do not touch the lips' t = 1
    loop), read from the parts' triangles."""
    from .seams import boundary_edges

    top = comp.topology
    chain = set(np.concatenate([top.outer["outer_upper"], top.outer["outer_lower"]]).tolist())
    skin_b = boundary_edges(comp.combined_faces(["skin"]))
    hole = skin_b[np.array([a in chain and b in chain for a, b in skin_b.tolist()], dtype=bool)]
    lips_b = boundary_edges(comp.combined_faces(["lips"]))
    t1 = set(np.concatenate([top.lip_t1["upper"], top.lip_t1["lower"]]).tolist())
    rim = lips_b[np.array([a not in t1 and b not in t1 for a, b in lips_b.tolist()], dtype=bool)]
    return hole, rim


def _to_segments(pts: np.ndarray, v: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Distance of every point ``(N, 3)`` to the nearest of the segments ``v[edges]``."""
    a, b = v[edges[:, 0]], v[edges[:, 1]]
    ab = b - a
    t = np.clip(((pts[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18), 0, 1)
    return np.linalg.norm(pts[:, None] - (a + t[..., None] * ab), axis=-1).min(1)


def junction_gap(comp, frames=None) -> np.ndarray:
    """``(T,)`` mm: per frame (default all), the largest distance between the lips' outer rim
    and the face's hole boundary, both ways, every vertex of each against the other's edges
    (both read from the render parts' boundary edges)."""
    frames = range(comp.ff.n_frames) if frames is None else frames
    hole, rim = _boundaries(comp)
    hv, rv = np.unique(hole), np.unique(rim)
    out = []
    for k in frames:
        v = comp.combined_verts(int(k)).astype(np.float64)
        out.append(max(float(_to_segments(v[rv], v, hole).max()),
                       float(_to_segments(v[hv], v, rim).max())))
    return np.asarray(out)


def shading_normals(comp, k: int, shared: bool = True) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The normals the renderer lights frame ``k`` with: per part name, (combined ids (V_i,),
    unit normals (V_i, 3)) — :func:`liptorch.render.lighting.part_normals` of the composer's
    render parts (their triangles and shading keys), as :class:`~liptorch.render.renderer.FaceRenderer`
    computes them (before a double-sided part's flip towards the viewer).  ``shared=False``:
    every part's own area-weighted normals (its shading keys ignored: the surfaces' geometry)."""
    parts = comp.parts()
    verts = comp.frame_verts(int(k))
    normals = part_normals(
        verts, [np.asarray(p.faces if p.normal_faces is None or not shared else p.normal_faces)
                for p in parts],
        [p.normal_keys if shared else None for p in parts], [bool(p.normal_source) for p in parts],
        [_blend(p) if shared else None for p in parts])
    return {p.name: (ids, n) for p, ids, n in zip(parts, comp.part_vertex_ids, normals)}


def _blend(part):
    if part.normal_blend is None:
        return None
    bl = np.asarray(part.normal_blend)
    idx = bl[:, :3].astype(np.int64)
    return idx[:, 0], idx[:, 1], idx[:, 2], bl[:, 3].astype(np.float64)


def _angles(comp, frames, shared: bool) -> np.ndarray:
    frames = range(comp.ff.n_frames) if frames is None else frames
    hole, rim = _boundaries(comp)
    rv = np.unique(rim)
    out = []
    for k in frames:
        sn = shading_normals(comp, int(k), shared)
        v = comp.combined_verts(int(k)).astype(np.float64)
        n_skin = np.zeros((len(v), 3))
        n_lips = np.zeros((len(v), 3))
        n_skin[sn["skin"][0]] = sn["skin"][1]
        n_lips[sn["lips"][0]] = sn["lips"][1]
        a, b = v[hole[:, 0]], v[hole[:, 1]]
        ab = b - a
        p = v[rv]
        t = np.clip(((p[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18), 0, 1)
        d = np.linalg.norm(p[:, None] - (a + t[..., None] * ab), axis=-1)
        j = d.argmin(1)
        tj = t[np.arange(len(rv)), j][:, None]
        nf = n_skin[hole[j, 0]] * (1 - tj) + n_skin[hole[j, 1]] * tj
        nf /= np.maximum(np.linalg.norm(nf, axis=1, keepdims=True), 1e-12)
        c = np.abs(np.clip((nf * n_lips[rv]).sum(1), -1, 1))
        out.append(np.degrees(np.arccos(c)))
    return np.asarray(out)


def junction_normals(comp, frames=None) -> np.ndarray:
    """``(T, K)`` degrees: per frame, at every vertex of the lips' outer rim, the angle between
    the lips part's shading normal and the skin's at the nearest point of the face's hole
    boundary (interpolated along its edge; module docstring): the shading step a viewer sees
    at the junction."""
    return _angles(comp, frames, True)


def junction_crease(comp, frames=None) -> np.ndarray:
    """``(T, K)`` degrees: as :func:`junction_normals`, but with every part's own area-weighted
    normals (shading keys ignored): the angle at which the lip surface meets the face, the
    geometry that shared shading normals render as a smooth bend instead of a step."""
    return _angles(comp, frames, False)


def theta_reversal(comp, frames=None) -> dict[str, np.ndarray]:
    """``{outer_upper, outer_lower: (T,)}`` mm: how far each face outer contour chain (the lips'
    outer contour) runs back in r_ref·θ along the mouth per frame (0: θ never decreases)."""
    ff = comp.ff
    frames = range(ff.n_frames) if frames is None else frames
    o, up, front = (np.asarray(ff.axis[i], dtype=np.float64) for i in range(3))
    side = np.cross(up, front)
    out: dict[str, list[float]] = {"outer_upper": [], "outer_lower": []}
    for k in frames:
        v = comp.combined_verts(int(k)).astype(np.float64)
        for key, face_ids, _ in _chains(comp):
            d = v[face_ids] - o
            th = np.arctan2(d @ side, d @ front)
            r = float(np.sqrt((d @ side) ** 2 + (d @ front) ** 2).mean())
            q = th * r
            out[key].append(float((np.maximum.accumulate(q) - q).max()))
    return {k: np.asarray(x) for k, x in out.items()}


def rim_position(comp, ids=None) -> np.ndarray:
    """``(K,)`` the normalised θ in [0, 1] (corner to corner, on the mean face) of the lips' rim
    vertices, in the order of :func:`junction_normals`' columns (or of the combined ``ids``)."""
    ff = comp.ff
    if ids is None:
        _, rim = _boundaries(comp)
        ids = np.unique(rim)
    o, up, front = (np.asarray(ff.axis[i], dtype=np.float64) for i in range(3))
    side = np.cross(up, front)
    # face vertices from the mean face, lip vertices from the mean lips (combined ids)
    mean = np.concatenate([ff.face_mean.astype(np.float64), ff.lips.mean(0).astype(np.float64)])
    d = mean[ids] - o
    th = np.arctan2(d @ side, d @ front)
    ou = comp.topology.outer["outer_upper"]
    ends = mean[[ou[0], ou[-1]]] - o
    t0, t1 = np.arctan2(ends @ side, ends @ front)
    return (th - t0) / (t1 - t0)


def junction_report(comp, frames=None) -> dict:
    """The three measures summarised (JSON-serialisable): ``gap_mm`` max / median over frames,
    ``normal_deg`` median / p95 / max over frames and junction points (``all``, and ``middle``:
    the rim vertices 10 % of the mouth's width or more from a corner, where the lips' corner
    sections, a few tenths of a mm long, make the rim's triangles slivers), ``theta_reversal_mm``
    max per contour."""
    gap = junction_gap(comp, frames)
    ang = junction_normals(comp, frames)
    x = rim_position(comp)
    crease = junction_crease(comp, frames)
    rev = theta_reversal(comp, frames)

    def summary(a):
        return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
                "max": float(a.max())}

    return {"frames": int(len(gap)),
            "gap_mm": {"max": float(gap.max()), "median": float(np.median(gap))},
            "normal_deg": {"all": summary(ang), "middle": summary(ang[:, (x > 0.1) & (x < 0.9)]),
                           "corners": summary(ang[:, (x <= 0.1) | (x >= 0.9)])},
            "crease_deg": {"all": summary(crease),
                           "middle": summary(crease[:, (x > 0.1) & (x < 0.9)]),
                           "corners": summary(crease[:, (x <= 0.1) | (x >= 0.9)])},
            "theta_reversal_mm": {k: float(v.max()) for k, v in rev.items()}}
