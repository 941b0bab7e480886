"""Mesh helpers of the composition: edges and boundaries, densified lip paths, zipper strips,
boundary loops, the cut along a smooth contour, points sliding on their edges, cylindrical UVs."""
from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import torch
from scipy.sparse.csgraph import connected_components

from ..errors import FrameInputError
from ..geometry.polyline import arc_length, project_on_polyline

log = logging.getLogger(__name__)

__all__ = ["arc_fraction", "boundary_edges", "contour_point_edges", "cylindrical_uv", "densify_paths",
           "edge_loops", "edge_slide_bounds", "lip_region_triangles", "project_arc_fraction",
           "slide_monotone", "split_along_contour", "wind_against", "zipper"]


# --------------------------------------------------------------------------------------------
# mesh helpers
# --------------------------------------------------------------------------------------------

def _edges(faces: np.ndarray) -> np.ndarray:
    """(3F, 2) directed edges a->b, b->c, c->a."""
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def boundary_edges(faces: np.ndarray) -> np.ndarray:
    """Undirected edges ``(K, 2)`` (sorted pairs, sorted) used by exactly one triangle."""
    f = np.asarray(faces, dtype=np.int64)
    if f.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    n = int(f.max()) + 1
    keys, count = np.unique(_edge_keys(_edges(f), n), return_counts=True)
    once = keys[count == 1]
    return np.stack([once // n, once % n], 1)


def _edge_keys(pairs: np.ndarray, n: int) -> np.ndarray:
    p = np.sort(np.asarray(pairs, dtype=np.int64), axis=1)
    return p[:, 0] * n + p[:, 1]


def densify_paths(faces: np.ndarray, face_region: tuple[int, int], verts: np.ndarray,
                  paths: dict[str, np.ndarray], keys=("outer_upper", "outer_lower")
                  ) -> dict[str, np.ndarray]:
    """``paths`` with every consecutive pair of ``keys`` paths that is not a mesh edge joined by
    the shortest path along face-region edges (lengths on ``verts (Vf, 3)``).

    Contour paths of a synthetic speaker take every few mesh columns; ICT paths already follow
    edges and come back unchanged.  A pair with no face-region path between them within
    4 × their distance (+ 5 mm) is a FrameInputError.
    """
    from scipy.sparse.csgraph import dijkstra

    faces = np.asarray(faces, dtype=np.int64)
    n = len(verts)
    lo, hi = face_region
    sub = faces[((faces >= lo) & (faces < hi)).all(axis=1)]
    uk = np.unique(_edge_keys(_edges(sub), n))
    e = np.stack([uk // n, uk % n], 1)
    ekeys = set(uk.tolist())
    out = {k: np.asarray(v, dtype=np.int64) for k, v in paths.items()}
    graph = None
    for key in keys:
        p = out[key]
        pairs = np.sort(np.stack([p[:-1], p[1:]], 1), axis=1)
        missing = [i for i, (a, b) in enumerate(pairs.tolist()) if a * n + b not in ekeys]
        if not missing:
            continue
        if graph is None:
            w = np.maximum(np.linalg.norm(verts[e[:, 0]] - verts[e[:, 1]], axis=1), 1e-9)
            graph = sp.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                                  shape=(n, n)).tocsr()
        pieces = [p[:1]]
        todo = set(missing)
        for i in range(len(p) - 1):
            a, b = int(p[i]), int(p[i + 1])
            if i not in todo:
                pieces.append(np.array([b]))
                continue
            limit = 4.0 * float(np.linalg.norm(verts[a] - verts[b])) + 5.0
            dist, pred = dijkstra(graph, directed=False, indices=a, limit=limit,
                                  return_predecessors=True)
            if not np.isfinite(dist[b]):
                raise FrameInputError(f"{key}: path vertices {a} and {b} must be joined by edges "
                                      f"of the face-region mesh (within {limit:.1f} mm), they "
                                      f"are not")
            seg = [b]
            while seg[-1] != a:
                seg.append(int(pred[seg[-1]]))
            pieces.append(np.asarray(seg[::-1][1:], dtype=np.int64))
        out[key] = np.concatenate(pieces)
        log.debug("%s: %d path vertices densified to %d along mesh edges", key, len(p),
                  len(out[key]))
    return out


def lip_region_triangles(faces: np.ndarray, face_region: tuple[int, int],
                         paths: dict[str, np.ndarray], n_vertices: int,
                         in_region: np.ndarray | None = None) -> np.ndarray:
    """``(Ff,) bool``: the face-region triangles inside the outer lip contour.

    Flood fill over triangles of the face region (all three corners in ``face_region``, or
    the triangles ``in_region (Ff,) bool`` says) that
    share an edge, never crossing an edge of ``outer_upper`` / ``outer_lower``, from the
    triangles that touch ``inner_upper`` / ``inner_lower``.  Raises FrameInputError when the
    outer paths do not follow mesh edges or when the fill leaks past the outer contour.
    """
    faces = np.asarray(faces, dtype=np.int64)
    lo, hi = face_region
    in_face = ((faces >= lo) & (faces < hi)).all(axis=1) if in_region is None else in_region
    fidx = np.flatnonzero(in_face)
    sub = faces[fidx]
    n = n_vertices
    keys = _edge_keys(_edges(sub), n)                       # (3F',) per triangle side
    tri_of = np.tile(np.arange(len(sub)), 3)
    outer = np.concatenate([np.stack([p[:-1], p[1:]], 1)
                            for p in (paths["outer_upper"], paths["outer_lower"])])
    okeys = _edge_keys(outer, n)
    present = np.isin(okeys, keys)
    if not present.all():
        a, b = outer[np.flatnonzero(~present)[0]]
        raise FrameInputError(f"outer contour paths: consecutive vertices {int(a)} and {int(b)} "
                              f"must be joined by an edge of the face-region mesh, they are not")
    blocked = np.isin(keys, okeys)
    order = np.argsort(keys, kind="stable")
    ks, ts, bs = keys[order], tri_of[order], blocked[order]
    same = (ks[1:] == ks[:-1]) & ~bs[1:]
    rows, cols = ts[:-1][same], ts[1:][same]
    adj = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(sub), len(sub)))
    _, label = connected_components(adj, directed=False)
    inner = np.zeros(n, dtype=bool)
    inner[np.concatenate([paths["inner_upper"], paths["inner_lower"]])] = True
    seeds = inner[sub].any(axis=1)
    if not seeds.any():
        raise FrameInputError("inner contour paths: expected them on triangles of the face "
                              "region, found none")
    inside = np.isin(label, np.unique(label[seeds]))
    if inside.sum() > 0.5 * len(sub):
        raise FrameInputError(f"lip region: the flood fill from the inner contour leaked past the "
                              f"outer contour ({int(inside.sum())} of {len(sub)} face triangles); "
                              f"expected the outer paths to close around the mouth")
    out = np.zeros(len(faces), dtype=bool)
    out[fidx[inside]] = True
    return out


def arc_fraction(points: np.ndarray) -> np.ndarray:
    """(N, 3) polyline -> (N,) normalised arc length in [0, 1] (:func:`arc_length`)."""
    s = arc_length(torch.from_numpy(np.ascontiguousarray(points))).numpy()
    return s / max(float(s[-1]), 1e-12)


def project_arc_fraction(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Normalised arc-length position along ``poly (N, 3)`` of the closest point to each of
    ``points (K, 3)``; monotone-repaired (a running maximum) so the order follows the input."""
    p = torch.from_numpy(np.ascontiguousarray(poly))
    _, seg, t = project_on_polyline(torch.from_numpy(np.ascontiguousarray(points)).to(p.dtype), p)
    seg, t = seg.numpy(), t.numpy()
    cum = arc_length(p).numpy()
    s = (cum[seg] + t * np.diff(cum)[seg]) / max(float(cum[-1]), 1e-12)
    return np.maximum.accumulate(s)


def zipper(a_ids: np.ndarray, a_s: np.ndarray, b_ids: np.ndarray, b_s: np.ndarray) -> np.ndarray:
    """Triangles ``(len(a) + len(b) - 2, 3)`` of a strip between two chains.

    ``a_ids``/``b_ids``: vertex ids of the chains, both running the same way; ``a_s``/``b_s``:
    their increasing parameters (e.g. normalised arc length).  Each triangle is ``(a_i, a_i+1,
    b_j)`` or ``(a_i, b_j+1, b_j)`` (consistently wound), advancing the chain whose next
    parameter is smaller.
    """
    na, nb = len(a_ids), len(b_ids)
    out = []
    i = j = 0
    while i < na - 1 or j < nb - 1:
        if j == nb - 1 or (i < na - 1 and a_s[i + 1] <= b_s[j + 1]):
            out.append((a_ids[i], a_ids[i + 1], b_ids[j]))
            i += 1
        else:
            out.append((a_ids[i], b_ids[j + 1], b_ids[j]))
            j += 1
    return np.asarray(out, dtype=np.int64).reshape(-1, 3)


def wind_against(strip: np.ndarray, chain: np.ndarray, mesh: np.ndarray) -> np.ndarray:
    """``strip`` (from :func:`zipper` with ``chain`` as its first chain) wound so that it
    traverses the chain's edges opposite to ``mesh`` (a consistently oriented join)."""
    a, b = int(chain[0]), int(chain[1])
    e = _edges(mesh)
    if ((e[:, 0] == a) & (e[:, 1] == b)).any():  # the mesh runs a -> b: the strip must not
        return strip[:, [1, 0, 2]]
    return strip


def edge_loops(edges: np.ndarray) -> list[np.ndarray]:
    """Chain undirected edges ``(K, 2)`` into closed loops of vertex ids (degree-2 vertices
    only; anything else raises FrameInputError)."""
    nbrs: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        nbrs.setdefault(a, []).append(b)
        nbrs.setdefault(b, []).append(a)
    bad = [v for v, n in nbrs.items() if len(n) != 2]
    if bad:
        raise FrameInputError(f"mouth rim: expected simple boundary loops, got vertex {bad[0]} "
                              f"with {len(nbrs[bad[0]])} boundary edges")
    seen: set[int] = set()
    loops = []
    for start in nbrs:
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        prev, cur = start, nbrs[start][0]
        while cur != start:
            loop.append(cur)
            seen.add(cur)
            a, b = nbrs[cur]
            prev, cur = cur, (b if a == prev else a)
        loops.append(np.asarray(loop, dtype=np.int64))
    return loops


def cylindrical_uv(points: np.ndarray, axis: np.ndarray, theta_range: tuple[float, float],
                   z_range: tuple[float, float]) -> np.ndarray:
    """Texture coordinates ``(N, 2) float32`` of ``points (N, 3)`` mm: ``u = (θ − lo)/(hi − lo)``,
    ``v = (z − lo)/(hi − lo)``; ``axis (3, 3)`` rows origin, direction, front (as in the frames
    file)."""
    o, up, front = (np.asarray(axis[i], dtype=np.float64) for i in range(3))
    side = np.cross(up, front)
    d = np.asarray(points, dtype=np.float64) - o
    theta = np.arctan2(d @ side, d @ front)
    z = d @ up
    (tlo, thi), (zlo, zhi) = theta_range, z_range
    return np.stack([(theta - tlo) / (thi - tlo), (z - zlo) / (zhi - zlo)], 1).astype(np.float32)


# --------------------------------------------------------------------------------------------
# the face cut along a smooth contour (contour points on edges)
# --------------------------------------------------------------------------------------------

def contour_point_edges(points: np.ndarray, verts: np.ndarray, faces: np.ndarray,
                        tol_mm: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """The mesh edge each of ``points (K, 3)`` lies on: ``(edges (K, 2), w (K,))`` with
    ``point = (1 − w)·verts[a] + w·verts[b]`` (the least-squares w on the nearest edge of
    ``faces``).  A point farther than ``tol_mm`` from every edge is a FrameInputError."""
    e = np.unique(np.sort(_edges(np.asarray(faces, dtype=np.int64)), 1), axis=0)
    a, b = verts[e[:, 0]].astype(np.float64), verts[e[:, 1]].astype(np.float64)
    ab = b - a
    ll = np.maximum((ab * ab).sum(1), 1e-18)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    out_e = np.zeros((len(points), 2), dtype=np.int64)
    out_w = np.zeros(len(points))
    for k, p in enumerate(np.asarray(points, dtype=np.float64)):
        cand = np.flatnonzero(((p >= lo - 0.01) & (p <= hi + 0.01)).all(1))
        if not len(cand):
            raise FrameInputError(f"contour point {k}: expected it on an edge of the face mesh, "
                                  f"got none within 0.01 mm")
        t = np.clip(((p - a[cand]) * ab[cand]).sum(1) / ll[cand], 0, 1)
        d = np.linalg.norm(a[cand] + t[:, None] * ab[cand] - p, axis=1)
        j = int(np.argmin(d))
        if d[j] > tol_mm:
            raise FrameInputError(f"contour point {k}: expected it on an edge of the face mesh "
                                  f"(within {tol_mm:g} mm), got {d[j]:.3g} mm from the nearest")
        out_e[k], out_w[k] = e[cand[j]], t[j]
    return out_e, out_w


def split_along_contour(faces: np.ndarray, verts: np.ndarray, loops: list[np.ndarray],
                        on_edge: dict[int, tuple[int, int, float]]
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split the triangles that contour chains cross, so that every chain step is a mesh edge.

    ``faces (F, 3)``; ``verts (V', 3)`` positions (of every id, the contour points included;
    used to pick non-degenerate triangulations); ``loops``: chains of vertex ids (mesh vertices
    or contour points); ``on_edge``: contour point id → (a, b, w), the edge it lies on and where.
    Returns ``(new_faces (F', 3), replaced (F,) bool, parent (F' − (~replaced).sum(),) int64)``:
    the triangles of ``faces`` that were not split followed by the pieces of the split ones (each
    piece keeps its parent's winding), which of ``faces`` were split, and each piece's parent.  A chain step whose two ends share no triangle is a
    FrameInputError.
    """
    faces = np.asarray(faces, dtype=np.int64)
    edge_tris: dict[tuple[int, int], list[int]] = {}
    vert_tris: dict[int, list[int]] = {}
    for f, (a, b, c) in enumerate(faces.tolist()):
        for u, v in ((a, b), (b, c), (c, a)):
            edge_tris.setdefault((min(u, v), max(u, v)), []).append(f)
        for u in (a, b, c):
            vert_tris.setdefault(u, []).append(f)
    # points on each edge, sorted by w from the smaller id
    by_edge: dict[tuple[int, int], list[tuple[float, int]]] = {}
    for pid, (a, b, w) in on_edge.items():
        key = (min(a, b), max(a, b))
        if key not in edge_tris:
            raise FrameInputError(f"contour point {pid}: expected its edge ({a}, {b}) in the face "
                                  f"mesh, got no triangle with it")
        by_edge.setdefault(key, []).append((w if a < b else 1.0 - w, pid))
    for v in by_edge.values():
        v.sort()

    def tris_of(pid: int) -> set[int]:
        if pid in on_edge:
            a, b, _ = on_edge[pid]
            return set(edge_tris[(min(a, b), max(a, b))])
        return set(vert_tris.get(pid, []))

    def same_edge(x: int, y: int) -> bool:
        ex = {on_edge[x][0], on_edge[x][1]} if x in on_edge else {x}
        ey = {on_edge[y][0], on_edge[y][1]} if y in on_edge else {y}
        return (len(ex) == 2 and ey <= ex) or (len(ey) == 2 and ex <= ey)

    chords: dict[int, list[tuple[int, int]]] = {}
    for loop in loops:
        for x, y in zip(loop[:-1].tolist(), loop[1:].tolist()):
            if same_edge(x, y):
                continue  # runs along an edge: that edge is split at both, nothing to cut
            common = tris_of(x) & tris_of(y)
            if not common:
                raise FrameInputError(f"contour: expected consecutive points {x} and {y} on one "
                                      f"triangle of the face mesh, got none shared")
            chords.setdefault(min(common), []).append((x, y))
    touched = set(chords)
    for key in by_edge:
        touched.update(edge_tris[key])
    replaced = np.zeros(len(faces), dtype=bool)
    pieces: list[tuple[int, int, int]] = []
    parent: list[int] = []
    for f in sorted(touched):
        a, b, c = faces[f].tolist()
        poly: list[int] = []
        for u, v in ((a, b), (b, c), (c, a)):
            poly.append(u)
            pts = [pid for _, pid in by_edge.get((min(u, v), max(u, v)), [])]
            poly.extend(pts if u < v else pts[::-1])
        replaced[f] = True
        for pg in _cut_polygon(poly, chords.get(f, []), f):
            tri = _fan(pg, verts)
            pieces.extend(tri)
            parent.extend([f] * len(tri))
    new = np.concatenate([faces[~replaced], np.asarray(pieces, dtype=np.int64).reshape(-1, 3)])
    return new, replaced, np.asarray(parent, dtype=np.int64)


def _cut_polygon(poly: list[int], chords: list[tuple[int, int]], f: int) -> list[list[int]]:
    """Triangle ``f``'s polygon (its corners and the contour points on its edges) cut by each
    chord (x, y) in turn into convex pieces."""
    polys = [poly]
    for x, y in chords:
        found = False
        for i, pg in enumerate(polys):
            if x in pg and y in pg:
                found = True
                ix, iy = sorted((pg.index(x), pg.index(y)))
                if iy - ix in (1, len(pg) - 1):
                    continue  # already an edge of this piece
                polys[i:i + 1] = [pg[ix:iy + 1], pg[iy:] + pg[:ix + 1]]
                break
        if not found:
            raise FrameInputError(f"contour: chord {x}-{y} does not split triangle {f}")
    return polys


def _fan(poly: list[int], verts: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangulate a convex polygon (vertex ids in order) as a fan from the apex that makes its
    smallest triangle largest (no zero-area triangles where points are collinear)."""
    n = len(poly)
    if n == 3:
        return [tuple(poly)]
    p = verts[poly].astype(np.float64)
    best, best_i = -1.0, 0
    for i in range(n):
        o = p[i]
        areas = [np.linalg.norm(np.cross(p[(i + j) % n] - o, p[(i + j + 1) % n] - o))
                 for j in range(1, n - 1)]
        if min(areas) > best:
            best, best_i = min(areas), i
    r = poly[best_i:] + poly[:best_i]
    return [(r[0], r[j], r[j + 1]) for j in range(1, n - 1)]


# --------------------------------------------------------------------------------------------
# θ never runs back along the smooth contour, in every frame
# --------------------------------------------------------------------------------------------

#: the smallest step in r·θ (mm) that :func:`slide_monotone` leaves between consecutive chain
#: points (well above float32 rounding of millimetre coordinates, 4e-6 mm at 50 mm)
MIN_STEP_MM = 1e-4


def _isotonic(y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Weighted least-squares non-decreasing fit to ``y (N,)`` (pool adjacent violators)."""
    vals: list[float] = []
    wts: list[float] = []
    cnt: list[int] = []
    for yi, wi in zip(y.tolist(), w.tolist()):
        vals.append(yi)
        wts.append(wi)
        cnt.append(1)
        while len(vals) > 1 and vals[-2] >= vals[-1]:
            wsum = wts[-2] + wts[-1]
            v = (vals[-2] * wts[-2] + vals[-1] * wts[-1]) / wsum
            c = cnt[-2] + cnt[-1]
            del vals[-1], wts[-1], cnt[-1]
            vals[-1], wts[-1], cnt[-1] = v, wsum, c
    return np.repeat(np.asarray(vals), cnt)


def edge_slide_bounds(edges: np.ndarray, w: np.ndarray, margin: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """How far each point on a mesh edge may slide along it: ``(lo (K,), hi (K,))`` in the edge's
    fraction w (``edges (K, 2)``, ``w (K,)`` from ``edges[:, 0]``): ``margin`` from the edge's
    ends and never past half-way to the next point on the same edge (so the points keep their
    order along it and the triangles split along them stay valid)."""
    w = np.asarray(w, dtype=np.float64)
    lo = np.full(len(w), margin)
    hi = np.full(len(w), 1.0 - margin)
    key = np.sort(edges, 1)
    flip = edges[:, 0] > edges[:, 1]
    ws = np.where(flip, 1.0 - w, w)  # fraction from the smaller id
    groups: dict[tuple[int, int], list[int]] = {}
    for i, (a, b) in enumerate(key.tolist()):
        groups.setdefault((a, b), []).append(i)
    los, his = lo.copy(), hi.copy()
    for ids in groups.values():
        if len(ids) < 2:
            continue
        ids = sorted(ids, key=lambda i: ws[i])
        for j in range(1, len(ids)):
            mid = 0.5 * (ws[ids[j - 1]] + ws[ids[j]])
            his[ids[j - 1]] = min(his[ids[j - 1]], mid)
            los[ids[j]] = max(los[ids[j]], mid)
    # back to the fraction from edges[:, 0]
    lo = np.where(flip, 1.0 - his, los)
    hi = np.where(flip, 1.0 - los, his)
    return np.minimum(lo, w), np.maximum(hi, w)


def slide_monotone(verts: np.ndarray, chain: np.ndarray, edges: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray, axis: np.ndarray, min_step_mm: float = MIN_STEP_MM) -> float:
    """Make θ non-decreasing along ``chain`` in one frame, sliding its points along their edges.

    verts: (V', 3) one frame's face vertices (float, modified in place); chain: (N,) ids, the
    two ends (mouth corners, mesh vertices) fixed, the N − 2 others points on the edges
    ``edges (N − 2, 2)`` of ``verts`` (each where the frame put it); lo, hi: (N − 2,) how far
    each may slide (:func:`edge_slide_bounds`); axis: (3, 3) origin, direction, front.

    θ is the angle about the axis (as in :func:`cylindrical_uv`).  When consecutive points run
    back in θ (a posed face stretches the mesh under a contour that runs almost along the axis
    at a mouth corner), the least-squares non-decreasing θ sequence with steps of at least
    ``min_step_mm`` (of r·θ) is found (pool adjacent violators, the corners pinned), and each
    point moves along its own edge to that θ (the exact crossing of the edge with the plane of
    that θ), clamped to its bounds; a clamped point is pinned and the rest solved again.  A
    point never leaves its edge, so the face's split triangles, the lips' rim strip and the
    junction stay exact.  Returns the run-back left (mm of r·θ; 0 unless the bounds forbid it).
    """
    o, up, front = (np.asarray(axis[i], dtype=np.float64) for i in range(3))
    side = np.cross(up, front)
    a, b = verts[edges[:, 0]].astype(np.float64), verts[edges[:, 1]].astype(np.float64)

    def plane(p):
        d = p - o
        return d @ side, d @ front

    pc = verts[chain].astype(np.float64)
    x, y = plane(pc)
    th = np.arctan2(x, y)
    r = float(np.sqrt(x * x + y * y).mean())
    step = min_step_mm / r
    ramp = step * np.arange(len(chain))
    if (np.diff(th) >= 0).all():
        return 0.0  # never runs back: untouched
    ab = b - a
    w = np.clip(((pc[1:-1] - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-18), lo, hi)
    xa, ya = plane(a)
    xb, yb = plane(b)
    wt = np.ones(len(chain))
    wt[[0, -1]] = 1e12
    for _ in range(8):
        t = _isotonic(th - ramp, wt) + ramp
        tt = t[1:-1]
        c, s = np.cos(tt), np.sin(tt)
        fa, fb = xa * c - ya * s, xb * c - yb * s
        den = fa - fb
        ok = np.abs(den) > 1e-12
        w_new = np.where(ok, fa / np.where(ok, den, 1.0), w)
        w_new = np.where(wt[1:-1] > 1.0, w, w_new)  # pinned points stay
        clamped = (w_new < lo) | (w_new > hi)
        w = np.clip(w_new, lo, hi)
        p = a + w[:, None] * ab
        xp, yp = plane(p)
        th[1:-1] = np.arctan2(xp, yp)
        if not clamped.any():
            break
        wt[1:-1][clamped] = 1e12
    verts[chain[1:-1]] = p
    q = np.arctan2(*plane(verts[chain].astype(np.float64))) * r
    return float((np.maximum.accumulate(q) - q).max())
