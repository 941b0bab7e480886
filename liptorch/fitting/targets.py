"""Speaker-adaptation targets (seed 3.1): the scan's surface curve in every section plane.

For each section, the plane of the thickness correction (through P_o, containing e_d and e_h)
cuts a crop of the scan around the mouth; each crossing triangle contributes one segment between
two crossed mesh edges, so the segments of a section form a graph whose nodes are mesh edges.
The surface curve is the shortest path in that graph from the node nearest P_o to the node
nearest P_i in (θ, z), begun at P_o itself and cut exactly where it reaches P_i's (θ, z).
Targets are placed at equal arc length along it, as many as the model has visible samples
(P_o and P_i included).

The default ``batched`` pass does every plane at once: the crop (the sphere of
``crop_margin_mm``, narrowed to the box of the P_o points grown by ``box_margin_mm``, the lips'
region; on ICT faces a 1.5 mm margin already gives the same targets, 1 mm not always) is kept as
arrays, the signed distances to all planes are one (V_c, S) array, the (section, triangle) pairs
that cross come from one sign test, the nodes of all sections are one ``np.unique`` of
(section, edge) keys, and one Dijkstra runs over the block-diagonal graph of all sections from
all starts at once (``min_only``: the sections' graphs are disjoint).  The paths' cuts and resampling are batched
over padded polylines.  ``per-section`` is the reference loop it replaced (one graph and one
Dijkstra per plane); both give the same targets (tests/test_fit_targets.py checks them against a
per-plane ``trimesh.intersections.mesh_plane`` oracle).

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
from ..settings import check_choice, check_float

log = logging.getLogger(__name__)
TARGET_METHODS = ("batched", "per-section")


@dataclass
class TargetSettings:
    crop_margin_mm: float = 20.0  # crop: within half mouth width + margin of the mouth centre
    box_margin_mm: float = 8.0  # batched crop: also within this margin of the P_o's bounding box
    start_tol_mm: float = 1.5  # the scan must pass this close to P_o ...
    end_tol_mm: float = 1.5  # ... and to P_i in (θ, z)
    method: str = "batched"  # "batched": all planes in one pass; "per-section": the reference loop

    def __post_init__(self):
        self.method = check_choice("method", self.method, TARGET_METHODS)
        self.crop_margin_mm = check_float("crop_margin_mm", self.crop_margin_mm, 0.0, 200.0, unit="mm")
        self.box_margin_mm = check_float("box_margin_mm", self.box_margin_mm, 0.0, 200.0, unit="mm")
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
    ``settings.method`` picks the batched pass (default) or the per-section reference loop.
    """
    settings = settings or TargetSettings()
    if settings.method == "per-section":
        return _extract_per_section(scan, p_o, e_d, e_h, q_inner, to_q, n_targets, settings)
    S = len(p_o)
    V, F = _crop_arrays(scan, p_o, settings)  # (V_c, 3), (F_c, 3) over the crop's own vertices
    normal = np.cross(e_d, e_h)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # (V_c, S) signed distances to every plane (by components: a BLAS product of this shape is slower)
    sd = V[:, :1] * normal[:, 0] + V[:, 1:2] * normal[:, 1] + V[:, 2:] * normal[:, 2] - (p_o * normal).sum(1)
    sd[sd == 0] = 1e-12
    pos = sd > 0
    # crossing triangles of every plane: (pair) = (section, triangle) with a vertex on each side
    side = pos[F]  # (F_c, 3, S)
    n_pos = side.sum(1, dtype=np.int8)  # (F_c, S)
    f_idx, s_idx = np.nonzero((n_pos == 1) | (n_pos == 2))
    tri = F[f_idx]  # (P, 3)
    sp = side[f_idx, :, s_idx]  # (P, 3) the triangle's vertex sides for its plane
    # the lone vertex (alone on its side) and the two edges from it, the triangle's crossed edges
    lone = np.where(n_pos[f_idx, s_idx] == 1, sp.argmax(1), (~sp).argmax(1))
    rows = np.arange(len(tri))
    v0 = tri[rows, lone]
    v1 = tri[rows, (lone + 1) % 3]
    v2 = tri[rows, (lone + 2) % 3]
    nv = np.int64(len(V))
    key1 = (s_idx * nv + np.minimum(v0, v1)) * nv + np.maximum(v0, v1)
    key2 = (s_idx * nv + np.minimum(v0, v2)) * nv + np.maximum(v0, v2)
    keys, inv = np.unique(np.r_[key1, key2], return_inverse=True)  # nodes: (section, crossed edge)
    n_nodes = len(keys)
    node_s = keys // (nv * nv)
    na = (keys // nv) % nv
    nb = keys % nv
    sa, sb = sd[na, node_s], sd[nb, node_s]
    w = sa / (sa - sb)
    node_pos = V[na] + w[:, None] * (V[nb] - V[na])  # (N, 3)
    u, t = inv[: len(tri)], inv[len(tri):]
    length = np.linalg.norm(node_pos[u] - node_pos[t], axis=1) + 1e-9
    graph = coo_matrix((np.r_[length, length], (np.r_[u, t], np.r_[t, u])), (n_nodes, n_nodes)).tocsr()
    first = np.searchsorted(node_s, np.arange(S + 1))  # nodes of section s: first[s]:first[s+1]
    has = first[1:] > first[:-1]
    d_start = np.linalg.norm(node_pos - p_o[node_s], axis=1)
    start = _group_argmin(d_start, node_s, first, has)
    ok = has.copy()
    ok[has] = d_start[start[has]] <= settings.start_tol_mm
    points = np.full((S, n_targets, 3), np.nan)
    valid = np.zeros(S, bool)
    curves: list = [None] * S
    if ok.any():
        dist, pred, _ = dijkstra(graph, indices=start[ok], return_predecessors=True, min_only=True)
        # the sections' graphs are disjoint: a node reached at all is reached from its own start
        ends_v = np.unique(np.r_[na, nb])
        q_v = np.zeros((len(V), 2))
        q_v[ends_v] = to_q(V[ends_v])
        q_nodes = q_v[na] + w[:, None] * (q_v[nb] - q_v[na])
        d_end = np.linalg.norm(q_nodes - q_inner[node_s], axis=1)
        d_end[~np.isfinite(dist)] = np.inf
        end = _group_argmin(d_end, node_s, first, has)
        ok[has] &= np.isfinite(d_end[end[has]]) & (d_end[end[has]] <= settings.end_tol_mm)
        sec = np.flatnonzero(ok)
        if len(sec):
            polys = _chains(pred.tolist(), start, end, sec, node_pos, p_o)
            cut = _cut_all(polys, to_q, q_inner[sec])
            pts = _resample_all(cut, n_targets)
            for k, s in enumerate(sec):
                curves[s] = cut[k]
                points[s] = pts[k]
            valid[sec] = True
    n_bad = int((~valid).sum())
    if n_bad:
        log.info("%d of %d sections are not covered by the scan: %s", n_bad, S, np.flatnonzero(~valid).tolist())
    return Targets(points, valid, curves)


def _crop_arrays(scan: trimesh.Trimesh, p_o: np.ndarray, settings: TargetSettings) -> tuple[np.ndarray, np.ndarray]:
    """The crop of :func:`_crop` as arrays: (V_c, 3) vertices (those of the kept triangles, in
    scan order) and (F_c, 3) triangles over them, without building a mesh."""
    center = p_o.mean(0)
    radius = 0.5 * float(np.linalg.norm(p_o.max(0) - p_o.min(0))) + settings.crop_margin_mm
    verts = np.asarray(scan.vertices)
    faces = np.asarray(scan.faces)
    lo, hi = p_o.min(0) - settings.box_margin_mm, p_o.max(0) + settings.box_margin_mm
    box = np.flatnonzero((verts[:, 0] > lo[0]) & (verts[:, 0] < hi[0]) & (verts[:, 1] > lo[1])
                         & (verts[:, 1] < hi[1]) & (verts[:, 2] > lo[2]) & (verts[:, 2] < hi[2]))
    d = verts[box] - center
    keep = np.zeros(len(verts), bool)
    keep[box[np.einsum("vk,vk->v", d, d) < radius * radius]] = True
    fmask = keep[faces[:, 0]] & keep[faces[:, 1]] & keep[faces[:, 2]]
    if not fmask.any():
        raise ScanError(f"scan: expected surface around the mouth (within {radius:.0f} mm of "
                        f"{np.round(center, 1).tolist()} and {settings.box_margin_mm:g} mm of the outer lip "
                        f"contour's bounding box), got none: the scan does not cover the mouth")
    used, F = np.unique(faces[fmask], return_inverse=True)
    return verts[used], F.reshape(-1, 3)


def _group_argmin(values: np.ndarray, group: np.ndarray, first: np.ndarray, has: np.ndarray) -> np.ndarray:
    """Per group (nodes sorted by group; group g is first[g]:first[g+1]) the index of its smallest
    value (ties: the first); -1 for empty groups.  → (G,) int64."""
    order = np.lexsort((np.arange(len(values)), values, group))  # by group, then value, then index
    out = np.full(len(first) - 1, -1, np.int64)
    out[has] = order[first[:-1][has]]
    return out


def _chains(pred: list, start: np.ndarray, end: np.ndarray, sec: np.ndarray, node_pos: np.ndarray,
            p_o: np.ndarray) -> list:
    """The shortest path of each section in ``sec`` from its start to its end node (Dijkstra's
    predecessors), as a polyline that begins at P_o instead of the start node."""
    polys = []
    for s in sec:
        a, node = int(start[s]), int(end[s])
        chain = [node]
        while node != a:
            node = pred[node]
            chain.append(node)
        chain.reverse()
        polys.append(np.vstack([p_o[s], node_pos[chain[1:]] if len(chain) > 1 else node_pos[chain]]))
    return polys


def _pad(polys: list) -> tuple[np.ndarray, np.ndarray]:
    """Polylines of different lengths → (K, L, D) padded with each one's last point, (K,) lengths."""
    n = np.array([len(p) for p in polys])
    L = int(n.max())
    out = np.empty((len(polys), L, polys[0].shape[1]))
    for k, p in enumerate(polys):
        out[k, : len(p)] = p
        out[k, len(p):] = p[-1]
    return out, n


def _cut_all(polys: list, to_q, q_target: np.ndarray) -> list:
    """:func:`_cut_at` for K polylines at once (one nearest-point search over the padded batch)."""
    pad, n = _pad(polys)
    K, L, _ = pad.shape
    q = to_q(pad.reshape(-1, 3)).reshape(K, L, 2)
    _, seg, t = project_on_polyline(torch.from_numpy(np.asarray(q_target, dtype=np.float64))[:, None],
                                    torch.from_numpy(q))
    seg, t = seg[:, 0].numpy(), t[:, 0].numpy()
    past = seg > n - 2  # a padding segment (zero length, at the last point) won a tie: the last point
    seg = np.where(past, n - 2, seg)
    t = np.where(past, 1.0, t)
    rows = np.arange(K)
    end = pad[rows, seg] + t[:, None] * (pad[rows, seg + 1] - pad[rows, seg])
    return [np.vstack([polys[k][: seg[k] + 1], end[k][None]]) for k in range(K)]


def _resample_all(polys: list, n: int) -> np.ndarray:
    """(K,) polylines → (K, n, 3) each equally spaced in arc length (one batched call; the
    padding repeats the last point, which adds no arc length)."""
    pad, _ = _pad(polys)
    return resample_polyline(torch.from_numpy(pad), n).numpy()


def _extract_per_section(scan: trimesh.Trimesh, p_o: np.ndarray, e_d: np.ndarray, e_h: np.ndarray,
                    q_inner: np.ndarray, to_q, n_targets: int, settings: TargetSettings | None = None) -> Targets:
    """The per-section reference loop (the pre-batching path): one graph and one Dijkstra per plane."""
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
