"""ICT Face Model: the lip-path graph search over the face-region mesh (shortest paths between
the lip landmarks) and the lip-region vertex masks (flood fills bounded by those paths).

Functions of an :class:`~liptorch.sources.ict.model.ICTModel` (results cached on the model).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from ...errors import ScanError
from .obj import LIP_LANDMARK_SEQUENCES

__all__ = ["lip_paths", "lip_vertex_masks", "region_faces", "face_edges"]


def region_faces(model, names: Sequence[str]) -> np.ndarray:
    """Triangles ``(F', 3)`` whose three vertices all lie in the union of regions ``names``."""
    mask = np.zeros(model.n_vertices, dtype=bool)
    for n in names:
        mask[model.region_vertices(n)] = True
    return model.faces[mask[model.faces].all(axis=1)]


def face_edges(model) -> np.ndarray:
    """Unique edges ``(K, 2)`` of the face-region triangles."""
    return model.derived("face_edges", lambda: _face_edges(model))


def _face_edges(model):
    f = region_faces(model, ["face"])
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _adjacency(n: int, edges: np.ndarray, weights: np.ndarray | None = None) -> sp.csr_matrix:
    """Symmetric (n, n) adjacency of ``edges (K, 2)`` with edge weights (default 1)."""
    w = np.ones(len(edges)) if weights is None else weights
    return sp.coo_matrix((np.r_[w, w], (np.r_[edges[:, 0], edges[:, 1]],
                                        np.r_[edges[:, 1], edges[:, 0]])),
                         shape=(n, n)).tocsr()


def lip_paths(model) -> dict[str, np.ndarray]:
    """Lip contour vertex index paths ``{key: (n,) int64}`` (computed once, cached).

    Keys and directions as in the docstring of :mod:`liptorch.sources.ict`: ``outer_upper``/``outer_lower`` from
    landmark 48 (speaker's right corner, -x) to 54; ``inner_upper``/``inner_lower`` from 60
    to 64.  Consecutive entries are joined by an edge of the face-region mesh.
    """
    return {k: v.copy() for k, v in model.derived("lip_paths", lambda: _compute_lip_paths(model)).items()}


def _compute_lip_paths(model):
    edges = face_edges(model)
    length = np.linalg.norm(model.neutral[edges[:, 0]].astype(np.float64)
                            - model.neutral[edges[:, 1]], axis=1)
    graph = _adjacency(model.n_vertices, edges, np.maximum(length, 1e-9))
    lm = model.landmarks68
    face_start, face_stop = model.regions["face"]
    used = sorted({int(lm[i]) for seq in LIP_LANDMARK_SEQUENCES.values() for i in seq})
    for v in used:
        if not face_start <= v < face_stop:
            raise ScanError(f"{model.source}: lip landmark vertex {v} must lie in the "
                            f"face region [{face_start}, {face_stop})")
    row = {v: k for k, v in enumerate(used)}
    dist, pred = dijkstra(graph, directed=False, indices=used, return_predecessors=True)
    paths = {}
    for key, seq in LIP_LANDMARK_SEQUENCES.items():
        out = [int(lm[seq[0]])]
        for a, b in zip(seq[:-1], seq[1:]):
            u, v = int(lm[a]), int(lm[b])
            if not np.isfinite(dist[row[u], v]):
                raise ScanError(f"{model.source}: lip landmarks {a} and {b} are not "
                                f"connected in the face region mesh")
            seg = [v]
            while seg[-1] != u:
                seg.append(int(pred[row[u], seg[-1]]))
            out.extend(seg[::-1][1:])
        paths[key] = np.asarray(out, dtype=np.int64)
    return paths


def lip_vertex_masks(model) -> dict[str, np.ndarray]:
    """``{lips, visible, inside}: (V,) bool`` vertex masks of the lip region (computed once, cached)."""
    return {k: v.copy() for k, v in model.derived("lip_masks", lambda: _compute_lip_masks(model)).items()}


def _compute_lip_masks(model):
    paths = lip_paths(model)
    n = model.n_vertices
    edges = face_edges(model)
    outer = np.zeros(n, dtype=bool)
    outer[np.r_[paths["outer_upper"], paths["outer_lower"]]] = True
    inner = np.zeros(n, dtype=bool)
    inner[np.r_[paths["inner_upper"], paths["inner_lower"]]] = True
    if (outer & inner).any():
        raise ScanError(f"{model.source}: the inner and outer lip contours share "
                        f"vertices {np.flatnonzero(outer & inner)[:5].tolist()}")

    def components(blocked: np.ndarray) -> np.ndarray:
        keep = ~blocked[edges].any(axis=1)
        _, lab = connected_components(_adjacency(model.n_vertices, edges[keep]), directed=False)
        return lab

    # 1. everything reachable from the inner contour without crossing the outer contour
    lab = components(outer)
    seeds = np.flatnonzero(inner)
    lips = np.isin(lab, np.unique(lab[seeds]))
    lips[~_face_region_mask(model)] = False
    lips |= outer
    for lm_id in (8, 30):  # chin, nose tip: a leak would reach them
        if lips[model.landmarks68[lm_id]]:
            raise ScanError(f"{model.source}: the lip flood fill leaked past the outer "
                            f"lip contour (reached landmark {lm_id})")
    # 2. split by the inner contour: the side that reaches the face region's own
    #    boundary at the mouth (where the mouth socket starts) is the inside.
    lab2 = components(outer | inner | ~lips)
    boundary = _face_boundary_mask(model) & lips & ~outer & ~inner
    inside = lips & ~outer & ~inner & np.isin(lab2, np.unique(lab2[boundary]))
    visible = lips & ~inside
    return {"lips": lips, "visible": visible, "inside": inside}


def _face_region_mask(model) -> np.ndarray:
    m = np.zeros(model.n_vertices, dtype=bool)
    m[model.region_vertices("face")] = True
    return m


def _face_boundary_mask(model) -> np.ndarray:
    """Vertices on a boundary edge (used by one triangle) of the face-region mesh."""
    f = region_faces(model, ["face"])
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    m = np.zeros(model.n_vertices, dtype=bool)
    m[uniq[count == 1].ravel()] = True
    return m
