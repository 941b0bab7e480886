"""ICT Face Model: the smooth outer lip contours as points on the face mesh's edges.

The ICT lip contours of :mod:`.lippaths` are shortest paths along mesh edges: a staircase.  Here
each outer path (``outer_upper``, ``outer_lower``) is smoothed once, on the model's neutral face,
into the curve it samples (:func:`liptorch.geometry.contour_smoothing.smooth_curve`, in the
(r_ref·θ, z) plane of :func:`~liptorch.sources.ict.model.scanner_axis`; the mouth corners,
landmarks 48 and 54, kept exactly), and the curve is cut with the edges of the face-region mesh
in that plane.  Every crossing is a **contour point**: a point of an edge (a, b) at a fixed
fraction w, ``p = (1 − w)·v_a + w·v_b``, w clamped to [0.02, 0.98] so that no point sits on a
vertex (it moves at most 2 % of an edge along it).  The smooth contour of any posed face
(any identity, any expression) is then the same fixed sparse combination of its vertices: a
blendshape face moves its mesh as material, so a curve drawn on the mesh stays a curve on it, and
the contour points are computed for every frame for free, exactly where the face's own edges are.
The curve's θ never decreases on the neutral face; a posed face can make consecutive points run
back a little where the curve runs almost along the axis (the lower contour near the corners,
jaw wide open), which the composition mends per frame by sliding them along their edges
(:func:`liptorch.render.seams.slide_monotone`).

The points are appended after the model's vertices as extra vertices (ids ``V .. V + Nc − 1``)
of the faces that :func:`liptorch.motion.postures.ict_postures` and
:func:`liptorch.sources.ict.faces.ict_contours` produce, and the contour paths index them; no
triangle uses them.  The composition (:mod:`liptorch.render.compose`) finds each one's edge again
and splits the face triangles the contour crosses, so that the face's hole boundary IS the smooth
contour, the lips' outer contour.  The inner contours stay the edge paths (they follow the lip
margin smoothly on the ICT mesh and are never cut).

Consecutive contour points lie on one common face triangle (checked): the curve runs from edge to
edge through the triangles of the face region, none of them folded in the (θ, z) plane (the
triangles of the lips' inside, beyond the inner contour, are left out).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch

from ...errors import ScanError
from ...geometry.contour_smoothing import ContourSmoothing, evaluate, smooth_curve
from ...geometry.cylinder import CylinderFrame

log = logging.getLogger(__name__)

__all__ = ["ContourPoints", "contour_points", "W_CLAMP"]

#: contour points keep at least this fraction of an edge from its ends
W_CLAMP = 0.02
OUTER = ("outer_upper", "outer_lower")


@dataclass(frozen=True)
class ContourPoints:
    """Smooth contour points of a model topology.

    n_vertices: V, the model's vertex count (the points get ids V + j); edges: (Nc, 2) int64
    model vertex ids; weights: (Nc,) float64 fractions along the edges; paths: the four contour
    paths as ids into the extended vertices (outer: corner, points, corner; inner: the edge paths).
    """

    n_vertices: int
    edges: np.ndarray
    weights: np.ndarray
    paths: dict

    @property
    def n_points(self) -> int:
        return int(len(self.weights))

    def extend(self, verts):
        """``verts (..., V, 3)`` (numpy or torch) → ``(..., V + Nc, 3)`` with the contour points
        appended (numpy keeps its dtype, computed in float64; torch keeps dtype and device)."""
        if verts.shape[-2] != self.n_vertices:
            raise ScanError(f"verts: expected {self.n_vertices} vertices of the model, got "
                            f"{verts.shape[-2]}")
        a, b = self.edges[:, 0], self.edges[:, 1]
        if isinstance(verts, torch.Tensor):
            w = torch.as_tensor(self.weights, dtype=verts.dtype, device=verts.device)[:, None]
            ia, ib = torch.as_tensor(a, device=verts.device), torch.as_tensor(b, device=verts.device)
            pts = verts[..., ia, :] * (1 - w) + verts[..., ib, :] * w
            return torch.cat([verts, pts], -2)
        v = np.asarray(verts)
        w = self.weights[:, None]
        pts = v[..., a, :].astype(np.float64) * (1 - w) + v[..., b, :].astype(np.float64) * w
        return np.concatenate([v, pts.astype(v.dtype, copy=False)], -2)


def contour_points(model, settings: ContourSmoothing = ContourSmoothing()) -> ContourPoints:
    """The smooth outer contour points of ``model`` (an :class:`~liptorch.sources.ict.ICTModel`),
    computed once per settings on its neutral face (cached).  ScanError when the curve leaves the
    face region's triangles or skips a triangle."""
    return model.derived(("contour_points", settings), lambda: _compute(model, settings))


def _compute(model, settings: ContourSmoothing) -> ContourPoints:
    from .model import scanner_axis
    from .lippaths import lip_paths, lip_vertex_masks, region_faces

    v = model.face(None)  # (V, 3) mm
    ax = scanner_axis(model, v)
    t = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    frame = CylinderFrame.make(t(ax["origin"]), t(ax["direction"]), t(ax["front"]))
    cyl = frame.to_cyl(t(v)).numpy()
    paths = lip_paths(model)
    outer_ids = np.concatenate([paths[k] for k in OUTER])
    r_ref = float(cyl[outer_ids, 0].mean())
    q_all = np.stack([cyl[:, 1] * r_ref, cyl[:, 2]], 1)  # (V, 2)

    inside = lip_vertex_masks(model)["inside"]
    tris = region_faces(model, ["face"])
    tris = tris[~inside[tris].any(1)]
    # keep the triangles near the outer contour that are not folded in the (θ, z) plane
    lo, hi = q_all[outer_ids].min(0) - 4.0, q_all[outer_ids].max(0) + 4.0
    tq = q_all[tris]  # (F, 3, 2)
    near = ((tq >= lo) & (tq <= hi)).all((1, 2)) & (cyl[tris, 0].min(1) > 0.5 * r_ref)
    tris, tq = tris[near], tq[near]
    area = ((tq[:, 1, 0] - tq[:, 0, 0]) * (tq[:, 2, 1] - tq[:, 0, 1])
            - (tq[:, 1, 1] - tq[:, 0, 1]) * (tq[:, 2, 0] - tq[:, 0, 0]))
    sign = np.sign(np.median(area))
    tris = tris[area * sign > 0]
    e = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), 1)
    edges = np.unique(e, axis=0)
    tri_sets = {}
    for f, tri in enumerate(tris.tolist()):
        for i, j in ((0, 1), (1, 2), (0, 2)):
            tri_sets.setdefault(tuple(sorted((tri[i], tri[j]))), set()).add(f)

    all_edges, all_w, new_paths = [], [], {}
    base = model.n_vertices
    for key in OUTER:
        path = paths[key]
        q = torch.as_tensor(q_all[path][None])
        ctrl = smooth_curve(q, settings)
        dense = evaluate(ctrl, 64 * (ctrl.shape[1] - 3) + 1)[0].numpy()
        hits = _crossings(dense, q_all, edges, path[0], path[-1])
        ids = [int(path[0])]
        for k, (s, a, b, w) in enumerate(hits):
            ids.append(base + len(all_w))
            all_edges.append((a, b))
            all_w.append(min(max(w, W_CLAMP), 1 - W_CLAMP))
        ids.append(int(path[-1]))
        # consecutive points must share a triangle
        faces_of = []
        for a, b, w in [(int(path[0]), int(path[0]), 0.0)] + [(h[1], h[2], h[3]) for h in hits] + \
                [(int(path[-1]), int(path[-1]), 0.0)]:
            if a == b:
                faces_of.append({f for ek, fs in tri_sets.items() if a in ek for f in fs})
            else:
                faces_of.append(tri_sets[(a, b)])
        for i in range(len(faces_of) - 1):
            if not faces_of[i] & faces_of[i + 1]:
                raise ScanError(f"{model.source}: {key}: the smooth contour skips a triangle "
                                f"between its points {i} and {i + 1}; expected it to run from "
                                f"edge to edge of the face region")
        new_paths[key] = np.asarray(ids, dtype=np.int64)
        log.debug("%s: %d path vertices -> %d smooth contour points (%d spans)", key, len(path),
                  len(ids), ctrl.shape[1] - 3)
    for key in ("inner_upper", "inner_lower"):
        new_paths[key] = paths[key].astype(np.int64)
    return ContourPoints(n_vertices=base, edges=np.asarray(all_edges, dtype=np.int64).reshape(-1, 2),
                         weights=np.asarray(all_w, dtype=np.float64), paths=new_paths)


def _crossings(curve: np.ndarray, q: np.ndarray, edges: np.ndarray, start: int, stop: int):
    """Crossings of the polyline ``curve (Q, 2)`` with the mesh ``edges (E, 2)`` (vertex positions
    ``q (V, 2)``), in order along the curve: a list of (s, a, b, w); edges at the curve's two
    end vertices are skipped there."""
    p0, p1 = curve[:-1], curve[1:]  # (S, 2)
    a, b = q[edges[:, 0]], q[edges[:, 1]]  # (E, 2)
    # bounding-box prefilter
    lo = np.minimum(a, b) - 1e-9
    hi = np.maximum(a, b) + 1e-9
    slo, shi = np.minimum(p0, p1), np.maximum(p0, p1)
    out = []
    d = p1 - p0
    for j0 in range(0, len(p0), 256):
        sl = slice(j0, j0 + 256)
        ov = ((slo[sl, None] <= hi[None]) & (shi[sl, None] >= lo[None])).all(-1)  # (s, E)
        si, ei = np.nonzero(ov)
        if not len(si):
            continue
        si_g = si + j0
        r, s_ = d[si_g], b[ei] - a[ei]
        den = r[:, 0] * s_[:, 1] - r[:, 1] * s_[:, 0]
        ok = np.abs(den) > 1e-15
        qp = a[ei] - p0[si_g]
        t = np.where(ok, (qp[:, 0] * s_[:, 1] - qp[:, 1] * s_[:, 0]) / np.where(ok, den, 1), -1)
        u = np.where(ok, (qp[:, 0] * r[:, 1] - qp[:, 1] * r[:, 0]) / np.where(ok, den, 1), -1)
        hit = ok & (t >= 0) & (t < 1) & (u >= 0) & (u <= 1)
        for k in np.flatnonzero(hit):
            ea, eb = int(edges[ei[k], 0]), int(edges[ei[k], 1])
            w = float(u[k])
            if (ea in (start, stop) and w < 1e-6) or (eb in (start, stop) and w > 1 - 1e-6):
                continue  # the curve's own end vertex
            out.append((float(si_g[k]) + float(t[k]), ea, eb, w))
    out.sort()
    return out
