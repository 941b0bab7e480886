"""Speaker-adaptation targets (seed 3.1): the scan's surface curve in every section plane.

For each section, the plane of the thickness correction (through P_o, containing e_d and e_h)
cuts a crop of the scan around the mouth.  All planes are cut at once (vectorised signed
distances, S × F_crop); each crossing triangle contributes one segment between two crossed mesh
edges, so the segments of a section form a graph whose nodes are mesh edges.  The surface curve
is the shortest path in that graph from the node nearest P_o to the node nearest P_i in (θ, z),
cut exactly where it reaches P_i's (θ, z).  Targets are placed at equal arc length along it, as
many as the model has visible samples (P_o and P_i included).

A section whose plane misses the scan near P_o or near P_i, or whose curve is broken by a hole,
is *uncovered*: it keeps its thickness-corrected parameters and is reported.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ..errors import ScanError
from ..geometry.polyline import project_on_polyline, resample_polyline
from ..settings import check_float

log = logging.getLogger(__name__)


@dataclass
class TargetSettings:
    crop_margin_mm: float = 20.0  # crop: within half mouth width + margin of the mouth centre
    start_tol_mm: float = 1.5  # the scan must pass this close to P_o ...
    end_tol_mm: float = 1.5  # ... and to P_i in (θ, z)

    def __post_init__(self):
        self.crop_margin_mm = check_float("crop_margin_mm", self.crop_margin_mm, 0.0, 200.0, unit="mm")
        for k in ("start_tol_mm", "end_tol_mm"):
            setattr(self, k, check_float(k, getattr(self, k), 0.0, 50.0, lo_open=True, unit="mm"))


@dataclass
class Targets:
    """points: (S, M_v, 3) mm; valid: (S,) bool; curves: list of (n_s, 3) scan polylines (or None)."""

    points: np.ndarray
    valid: np.ndarray
    curves: list


def _crop(scan: trimesh.Trimesh, center: np.ndarray, radius: float) -> trimesh.Trimesh:
    keep = np.linalg.norm(scan.vertices - center, axis=1) < radius
    fmask = keep[scan.faces].all(1)
    if not fmask.any():
        raise ScanError(f"scan: expected surface around the mouth (within {radius:.0f} mm of "
                        f"{np.round(center, 1).tolist()}), got none: the scan does not cover the mouth")
    sub = scan.submesh([np.flatnonzero(fmask)], append=True, repair=False)
    return sub


def extract_targets(scan: trimesh.Trimesh, p_o: np.ndarray, e_d: np.ndarray, e_h: np.ndarray,
                    q_inner: np.ndarray, to_q, n_targets: int, settings: TargetSettings | None = None) -> Targets:
    """Targets of every section.

    scan: the scan mesh (mm); p_o, e_d, e_h: (S, 3) section planes; q_inner: (S, 2) P_i in (θ, z)
    mm; to_q: callable (N, 3) → (N, 2) world → (θ, z) mm; n_targets: M_v.
    """
    settings = settings or TargetSettings()
    S = len(p_o)
    center = p_o.mean(0)
    radius = 0.5 * float(np.linalg.norm(p_o.max(0) - p_o.min(0))) + settings.crop_margin_mm
    crop = _crop(scan, center, radius)
    V = np.asarray(crop.vertices)
    edges = np.asarray(crop.edges_unique)  # (E, 2)
    fe = np.asarray(crop.faces_unique_edges)  # (F, 3) edges v0v1, v1v2, v2v0
    normal = np.cross(e_d, e_h)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    sd = np.einsum("svk,sk->sv", V[None] - p_o[:, None], normal)
    sd[sd == 0] = 1e-12
    pos = sd > 0  # (S, V)
    ecross = pos[:, edges[:, 0]] != pos[:, edges[:, 1]]  # (S, E)
    points = np.full((S, n_targets, 3), np.nan)
    valid = np.zeros(S, bool)
    curves: list = [None] * S
    q_all = to_q(V)
    for s in range(S):
        eids = np.flatnonzero(ecross[s])
        if len(eids) < 2:
            continue
        a, b = edges[eids, 0], edges[eids, 1]
        w = sd[s, a] / (sd[s, a] - sd[s, b])
        node_pos = V[a] + w[:, None] * (V[b] - V[a])
        node_of = -np.ones(len(edges), np.int64)
        node_of[eids] = np.arange(len(eids))
        tri_nodes = node_of[fe]  # (F, 3)
        crossing = (tri_nodes >= 0).sum(1) == 2
        tn = np.sort(tri_nodes[crossing], 1)[:, 1:]  # the two crossed edges of each triangle
        if len(tn) == 0:
            continue
        length = np.linalg.norm(node_pos[tn[:, 0]] - node_pos[tn[:, 1]], axis=1) + 1e-9
        n = len(eids)
        graph = coo_matrix((np.r_[length, length], (np.r_[tn[:, 0], tn[:, 1]], np.r_[tn[:, 1], tn[:, 0]])), (n, n)).tocsr()
        d_start = np.linalg.norm(node_pos - p_o[s], axis=1)
        start = int(np.argmin(d_start))
        if d_start[start] > settings.start_tol_mm:
            continue
        dist, pred = dijkstra(graph, indices=start, return_predecessors=True)
        q_nodes = q_all[a] + w[:, None] * (q_all[b] - q_all[a])
        d_end = np.linalg.norm(q_nodes - q_inner[s], axis=1)
        d_end[~np.isfinite(dist)] = np.inf
        end = int(np.argmin(d_end))
        if not np.isfinite(d_end[end]) or d_end[end] > settings.end_tol_mm:
            continue
        chain = [end]
        while chain[-1] != start:
            chain.append(int(pred[chain[-1]]))
        chain = chain[::-1]
        poly = np.vstack([p_o[s], node_pos[chain[1:]] if len(chain) > 1 else node_pos[chain]])
        poly = _cut_at(poly, to_q(poly), q_inner[s])
        curves[s] = poly
        points[s] = _resample(poly, n_targets)
        valid[s] = True
    n_bad = int((~valid).sum())
    if n_bad:
        log.info("%d of %d sections are not covered by the scan: %s", n_bad, S, np.flatnonzero(~valid).tolist())
    return Targets(points, valid, curves)


def _cut_at(poly: np.ndarray, q: np.ndarray, q_target: np.ndarray) -> np.ndarray:
    """Cut the polyline at its point nearest q_target in (θ, z)."""
    _, seg, t = project_on_polyline(torch.from_numpy(np.asarray(q_target, dtype=np.float64)[None]),
                                    torch.from_numpy(np.asarray(q, dtype=np.float64)))
    i, ti = int(seg[0]), float(t[0])
    end = poly[i] + ti * (poly[i + 1] - poly[i])
    return np.vstack([poly[: i + 1], end[None]])


def _resample(poly: np.ndarray, n: int) -> np.ndarray:
    """(N, 3) polyline → (n, 3) equally spaced in arc length (:func:`resample_polyline`)."""
    return resample_polyline(torch.from_numpy(np.asarray(poly, dtype=np.float64)), n).numpy()


def q_function(frame, r_ref: float):
    """World → (θ, z) mm for numpy arrays, using a :class:`~liptorch.geometry.cylinder.CylinderFrame`."""
    def to_q(p: np.ndarray) -> np.ndarray:
        c = frame.to_cyl(torch.as_tensor(p, dtype=torch.float64)).numpy()
        return np.stack([c[:, 1] * r_ref, c[:, 2]], 1)
    return to_q
