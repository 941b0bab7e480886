"""Face + lips per frame: the motion model's face with its own lips cut out and the lip model
stitched in (seed Figures 6-8), as render parts for :class:`liptorch.media.renderer.FaceRenderer`.

Shapes: T frames, V lip vertices, M samples per lip section, S sections, Vf face vertices,
Ff face triangles.

Topology (computed once per :class:`Composer`, see :func:`compose_topology`):

* **Lip region.**  The face-region triangles inside the outer lip contour: a flood fill over
  the triangles of the scanned face region (``face_region``), starting at the triangles that
  touch the inner contour paths and never crossing an edge of the outer contour paths (the idea
  of :func:`liptorch.sources.ict.lip_region_mask`, on triangles so that a triangle with all three
  corners on the contour is still put on the right side).  Every other triangle (any region)
  that uses a vertex strictly inside this region is removed as well (ICT: the triangles that
  join the face's inner lip edge to the mouth socket).  The hole left behind has the outer
  contour loop (``outer_upper`` then ``outer_lower`` reversed) as its boundary.  Outer paths
  whose consecutive vertices are not mesh edges (a synthetic speaker's contours take every
  third mesh column) are first joined up along the shortest face-region edge paths
  (:func:`densify_paths`).
* **Seam.**  Sample 0 (t = 0, the point P_o on the outer contour) of every lip section lies on
  the face's outer contour polyline (the lip model resamples exactly that polyline).  A zipper
  strip joins the face's contour loop and the lips' t = 0 loop (sections in the order of
  :meth:`liptorch.geometry.sections.SectionLayout.strips`, upper lip then lower lip, corner to corner),
  both ordered by arc length along the contour; it is triangulated once, from the first frame's
  face and lips.  Its triangles have zero width (up to the few hundredths of a mm, at most a few
  tenths where the lips' arc-length resampling cuts a corner of the zigzag edge path of the
  contour), and the strip is topologically closed on both sides, so there is never a gap,
  whatever the frame.
* **Mouth interior.**  Where removing the lips exposed an edge of another surface (ICT: the rim
  of the mouth socket), a second zipper strip joins the lips' t = 1 loop (their inner end, P_b)
  to that rim, rendered dark.  Without such a rim (e.g. a synthetic face whose whole mouth lies
  inside the outer contour) the t = 1 loop is closed by a dark pouch: a fan to one point
  ``pouch_depth_mm`` behind the loop's centroid (along −front), recomputed per frame.

Vertex indices of the combined mesh: face vertices ``0..Vf-1``, lip vertices ``Vf..Vf+V-1``,
then the pouch point ``Vf+V`` when there is one.  Each render part holds the vertices it uses
(``part_vertex_ids``), in increasing combined index.

Render parts (in draw order; see :meth:`Composer.parts`):

``skin``        the face minus the lips: ICT ``face``, ``head_neck`` and the unnamed eye sockets in
                skin colour, the ``mouth_socket`` darker; with a texture (synthetic speakers) the
                texture through cylindrical UVs (θ, z) of the mean face (module
                :mod:`liptorch.media.framesfile` gives the mapping).
``lips``        the lip model; visible part (region 0) lip coloured or textured through the fixed
                ``lip_uv``, the inside (region 1) darker and redder; double sided.
``seam``        the zipper strip, skin coloured, double sided.
``mouth``       the mouth interior strip or pouch, dark, double sided.
``teeth``       ICT ``teeth`` (ivory), when present.
``gums_tongue`` ICT ``gums_tongue`` (pink), when present.

Per frame, :meth:`Composer.frame_verts` rebuilds the face from the coefficients
(``face_mean + coeffs[k] @ face_components``, batched over ``chunk`` frames in one matrix
product) and gathers every part's vertices.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import ConfigError, FrameInputError
from .framesfile import FramesFile
from .renderer import RenderPart
from ..geometry.sections import SectionLayout

log = logging.getLogger(__name__)

__all__ = ["Composer", "CompositionTopology", "Colors", "compose_topology", "densify_paths",
           "lip_region_triangles", "zipper", "boundary_edges", "cylindrical_uv"]


@dataclass(frozen=True)
class Colors:
    """Base colours (RGB in [0, 1]) of the render parts."""

    skin: tuple[float, float, float] = (0.86, 0.66, 0.57)
    mouth_socket: tuple[float, float, float] = (0.42, 0.16, 0.16)
    lips: tuple[float, float, float] = (0.74, 0.40, 0.40)
    lips_inside: tuple[float, float, float] = (0.56, 0.20, 0.22)
    #: multiplies the texture on the inside of textured lips (darker, redder)
    lips_inside_textured: tuple[float, float, float] = (0.80, 0.50, 0.52)
    mouth: tuple[float, float, float] = (0.16, 0.05, 0.06)
    teeth: tuple[float, float, float] = (0.93, 0.90, 0.80)
    gums_tongue: tuple[float, float, float] = (0.80, 0.42, 0.45)

    def __post_init__(self):
        from dataclasses import fields

        from ..settings import check_floats

        for f in fields(self):
            object.__setattr__(self, f.name, check_floats(f.name, getattr(self, f.name), 3, 0.0, 1.0))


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
                         paths: dict[str, np.ndarray], n_vertices: int) -> np.ndarray:
    """``(Ff,) bool``: the face-region triangles inside the outer lip contour.

    Flood fill over triangles of the face region (all three corners in ``face_region``) that
    share an edge, never crossing an edge of ``outer_upper`` / ``outer_lower``, from the
    triangles that touch ``inner_upper`` / ``inner_lower``.  Raises FrameInputError when the
    outer paths do not follow mesh edges or when the fill leaks past the outer contour.
    """
    faces = np.asarray(faces, dtype=np.int64)
    lo, hi = face_region
    in_face = ((faces >= lo) & (faces < hi)).all(axis=1)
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


def _arc(points: np.ndarray) -> np.ndarray:
    """(N, 3) polyline -> (N,) normalised arc length in [0, 1]."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    return s / max(s[-1], 1e-12)


def _project_arc(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Normalised arc-length position along ``poly (N, 3)`` of the closest point to each of
    ``points (K, 3)``; monotone-repaired (a running maximum) so the order follows the input."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    ll = np.maximum((ab * ab).sum(-1), 1e-24)
    t = np.clip(((points[:, None] - a[None]) * ab[None]).sum(-1) / ll[None], 0, 1)
    d = np.linalg.norm(points[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1)
    seg = np.argmin(d, axis=1)
    seglen = np.sqrt(ll)
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    s = (cum[seg] + t[np.arange(len(points)), seg] * seglen[seg]) / max(cum[-1], 1e-12)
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


def _wind(strip: np.ndarray, chain: np.ndarray, mesh: np.ndarray) -> np.ndarray:
    """``strip`` (from :func:`zipper` with ``chain`` as its first chain) wound so that it
    traverses the chain's edges opposite to ``mesh`` (a consistently oriented join)."""
    a, b = int(chain[0]), int(chain[1])
    e = _edges(mesh)
    if ((e[:, 0] == a) & (e[:, 1] == b)).any():  # the mesh runs a -> b: the strip must not
        return strip[:, [1, 0, 2]]
    return strip


def _loops(edges: np.ndarray) -> list[np.ndarray]:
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
# topology
# --------------------------------------------------------------------------------------------

@dataclass
class CompositionTopology:
    """The fixed topology of face + lips (combined vertex indices, see the module docstring).

    removed: (Ff,) bool face triangles cut out (the lip region); outer: the outer contour paths
    along mesh edges (:func:`densify_paths`), the face side of the seam; skin_faces: (Fs, 3) remaining
    face triangles; seam: (Fz, 3); interior: (Fi, 3) the mouth strip / pouch; rim: (n,) face
    vertex loop of the exposed mouth rim or None; pouch: whether vertex Vf + V is the pouch point;
    samples: M; strips: the upper and lower section strips; lip_t0, lip_t1: (S_strip,) combined
    ids of the upper and lower strips' t = 0 and t = 1 vertices, as dicts {"upper", "lower"}.
    """

    n_face: int
    n_lips: int
    removed: np.ndarray
    outer: dict[str, np.ndarray]
    skin_faces: np.ndarray
    seam: np.ndarray
    interior: np.ndarray
    rim: np.ndarray | None
    pouch: bool
    samples: int
    strips: tuple[list[int], list[int]]
    lip_t0: dict[str, np.ndarray]
    lip_t1: dict[str, np.ndarray]

    @property
    def n_combined(self) -> int:
        return self.n_face + self.n_lips + (1 if self.pouch else 0)


def _lip_layout(ff: FramesFile) -> tuple[int, SectionLayout]:
    """Samples per section M and the section layout implied by the lip labels."""
    v = ff.n_lip_vertices
    n_sec = int(ff.section.max()) + 1
    if v % n_sec:
        raise FrameInputError(f"{ff.source}: section labels must split the {v} lip vertices into "
                              f"equal sections, got {n_sec} sections")
    m = v // n_sec
    if not np.array_equal(ff.section, np.repeat(np.arange(n_sec), m)):
        raise FrameInputError(f"{ff.source}: section must be vertex // {m} (vertex s·M + m), got "
                              f"another labelling")
    lower = ff.lip.reshape(n_sec, m)[:, 0] == 1
    n_lower = int(lower.sum())
    n_upper = n_sec - n_lower - 2
    if n_upper < 2 or n_lower < 2:
        raise FrameInputError(f"{ff.source}: lip labels must give >= 2 upper and lower sections, "
                              f"got {n_upper} upper and {n_lower} lower")
    layout = SectionLayout(n_upper, n_lower)
    expect = layout.kind().numpy() == 1  # LOWER
    if not np.array_equal(lower, expect):
        raise FrameInputError(f"{ff.source}: lip labels must follow the section layout (corner, "
                              f"{n_upper} upper, corner, {n_lower} lower), got another order")
    return m, layout


def compose_topology(ff: FramesFile, frame: int = 0) -> CompositionTopology:
    """Cut the lip region out of the face and build the seam and mouth-interior strips,
    from frame ``frame``'s face and lips (see the module docstring)."""
    nf, nl = ff.n_face_vertices, ff.n_lip_vertices
    faces = ff.face_faces.astype(np.int64)
    face = ff.face_verts(frame, frame + 1)[0].astype(np.float64)
    lips = ff.lips[frame].astype(np.float64)
    paths = densify_paths(faces, ff.face_region, face,
                          {k: v.astype(np.int64) for k, v in ff.paths.items()})

    lip_tri = lip_region_triangles(faces, ff.face_region, paths, nf)
    outer_v = np.zeros(nf, dtype=bool)
    outer_v[np.concatenate([paths["outer_upper"], paths["outer_lower"]])] = True
    used = np.zeros(nf, dtype=bool)
    used[faces[lip_tri].ravel()] = True
    interior_v = used & ~outer_v
    removed = lip_tri | interior_v[faces].any(axis=1)
    skin = faces[~removed]

    m, layout = _lip_layout(ff)
    up, lo = layout.strips()
    t0 = {"upper": nf + np.asarray(up) * m, "lower": nf + np.asarray(lo) * m}
    t1 = {"upper": nf + np.asarray(up) * m + m - 1, "lower": nf + np.asarray(lo) * m + m - 1}

    # seam: face contour chains and lip t = 0 chains, corner A -> corner B
    seam_parts = []
    for key, name in (("outer_upper", "upper"), ("outer_lower", "lower")):
        chain = paths[key]
        poly = face[chain]
        s_face = _arc(poly)
        pts = lips[t0[name] - nf]
        s_lip = _project_arc(pts, poly)
        s_lip[0], s_lip[-1] = 0.0, 1.0
        seam_parts.append(_wind(zipper(chain, s_face, t0[name], s_lip), chain, skin))
    seam = np.concatenate(seam_parts)

    # mouth interior: the rim exposed by the cut, else a pouch
    before = {tuple(e) for e in boundary_edges(faces).tolist()}
    outer_pairs = np.sort(np.concatenate([np.stack([p[:-1], p[1:]], 1) for p in
                                          (paths["outer_upper"], paths["outer_lower"])]), 1)
    outer_set = {tuple(e) for e in outer_pairs.tolist()}
    exposed = np.array([e for e in boundary_edges(skin).tolist()
                        if tuple(e) not in before and tuple(e) not in outer_set],
                       dtype=np.int64).reshape(-1, 2)
    rim = None
    pouch = False
    if len(exposed) >= 3:
        loops = _loops(exposed)
        rim = max(loops, key=len)
        if len(loops) > 1:
            log.warning("mouth rim: %d boundary loops exposed by the cut; bridging the lips to "
                        "the longest (%d vertices)", len(loops), len(rim))
        interior = _bridge(rim, face, lips, t1, nf, ff.axis, skin)
    else:
        pouch = True
        back = nf + nl
        ring = np.concatenate([t1["upper"], t1["lower"][::-1][1:-1]])
        fan = np.stack([ring, np.roll(ring, -1), np.full(len(ring), back)], 1)
        interior = _wind(fan, ring, ff.lip_faces.astype(np.int64) + nf)
    log.debug("composition: %d face triangles cut, %d seam, %d interior triangles (%s)",
              int(removed.sum()), len(seam), len(interior), "pouch" if pouch else "rim")
    return CompositionTopology(n_face=nf, n_lips=nl, removed=removed,
                               outer={k: paths[k] for k in ("outer_upper", "outer_lower")},
                               skin_faces=skin, seam=seam,
                               interior=interior, rim=rim, pouch=pouch, samples=m,
                               strips=(up, lo), lip_t0=t0, lip_t1=t1)


def _bridge(rim: np.ndarray, face: np.ndarray, lips: np.ndarray, t1: dict, nf: int,
            axis: np.ndarray, skin: np.ndarray) -> np.ndarray:
    """Zipper between the rim loop (face ids) and the lips' t = 1 loop, split at the rim
    vertices nearest to the two lip corners; the rim half nearer the upper lip goes with it."""
    up_dir = np.asarray(axis[1], dtype=np.float64)
    ca = lips[t1["upper"][0] - nf]
    cb = lips[t1["upper"][-1] - nf]
    rp = face[rim]
    ia = int(np.argmin(np.linalg.norm(rp - ca, axis=1)))
    ib = int(np.argmin(np.linalg.norm(rp - cb, axis=1)))
    if ia == ib:
        raise FrameInputError("mouth rim: both lip corners are nearest to the same rim vertex; "
                              "cannot bridge the lips to the mouth interior")
    loop = np.roll(rim, -ia)
    jb = (ib - ia) % len(rim)
    half1 = loop[:jb + 1]                       # corner A -> corner B one way round
    half2 = np.concatenate([loop[jb:], loop[:1]])[::-1]  # corner A -> corner B the other way
    h1 = float((face[half1] @ up_dir).mean())
    h2 = float((face[half2] @ up_dir).mean())
    upper, lower = (half1, half2) if h1 >= h2 else (half2, half1)
    tris = []
    for chain, name in ((upper, "upper"), (lower, "lower")):
        strip = zipper(chain, _arc(face[chain]), t1[name], _arc(lips[t1[name] - nf]))
        tris.append(_wind(strip, chain, skin))
    return np.concatenate(tris)


# --------------------------------------------------------------------------------------------
# the composer
# --------------------------------------------------------------------------------------------

class Composer:
    """Render parts and per-frame vertices of a frames file's face with its lips stitched in.

    ``Composer(frames_file)``; :meth:`parts` -> ``list[RenderPart]``; :meth:`frame_verts(k)
    <frame_verts>` -> one ``(V_i, 3) float32`` array per part.  ``chunk``: frames whose faces
    are computed together (one ``(chunk, P) @ (P, 3·Vf)`` product).
    """

    def __init__(self, frames_file: FramesFile, chunk: int = 32, colors: Colors | None = None,
                 pouch_depth_mm: float = 20.0):
        if not isinstance(frames_file, FramesFile):
            raise ConfigError(f"frames_file: expected a FramesFile, got "
                              f"{type(frames_file).__name__}")
        if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
            raise ConfigError(f"chunk: expected an integer >= 1, got {chunk!r}")
        if not (isinstance(pouch_depth_mm, (int, float)) and 0 < pouch_depth_mm < 200):
            raise ConfigError(f"pouch_depth_mm: expected a number in (0, 200), "
                              f"got {pouch_depth_mm!r}")
        self.ff = frames_file
        self.chunk = chunk
        self.colors = colors or Colors()
        self.pouch_depth_mm = float(pouch_depth_mm)
        self.topology = compose_topology(frames_file, 0)
        self._cache_start = -1
        self._cache = None
        self._front = np.asarray(frames_file.axis[2], dtype=np.float32)
        self._build_parts()

    # ---- parts ---------------------------------------------------------------------------------

    def _region_masks(self) -> dict[str, np.ndarray]:
        nf = self.ff.n_face_vertices
        out = {}
        for name, (a, b) in self.ff.regions.items():
            m = np.zeros(nf, dtype=bool)
            m[a:b] = True
            out[name] = m
        return out

    def _build_parts(self) -> None:
        ff, top, col = self.ff, self.topology, self.colors
        nf = top.n_face
        masks = self._region_masks()
        skin_faces = top.skin_faces
        groups: list[tuple[str, np.ndarray]] = []
        for name in ("teeth", "gums_tongue"):
            if name in masks:
                sel = masks[name][skin_faces].all(axis=1)
                if sel.any():
                    groups.append((name, skin_faces[sel]))
                    skin_faces = skin_faces[~sel]
        mean = ff.face_mean.astype(np.float64)
        specs: list[tuple[str, np.ndarray, dict]] = []

        # skin
        ids = np.unique(skin_faces)
        base = np.tile(np.asarray(col.skin, np.float32), (len(ids), 1))
        if "mouth_socket" in masks:
            base[masks["mouth_socket"][ids]] = col.mouth_socket
        kw: dict = {}
        if ff.has_texture:
            uv = cylindrical_uv(mean[ids], ff.axis, ff.texture_theta_range, ff.texture_z_range)
            tex_base = np.ones_like(base)
            if "mouth_socket" in masks:
                tex_base[masks["mouth_socket"][ids]] = np.asarray(col.mouth_socket) / max(col.skin)
            kw = dict(uvs=uv, texture=ff.texture, colors=np.clip(tex_base, 0, 1))
        else:
            kw = dict(colors=base)
        specs.append(("skin", skin_faces, kw | {"ids": ids}))

        # lips (visible + inside), textured through lip_uv when there is a texture
        lip_faces = ff.lip_faces.astype(np.int64) + nf
        lids = np.arange(nf, nf + top.n_lips)
        inside = ff.region == 1
        if ff.has_texture:
            lcol = np.ones((top.n_lips, 3), np.float32)
            lcol[inside] = col.lips_inside_textured
            kw = dict(uvs=ff.lip_uv, texture=ff.texture, colors=lcol)
        else:
            lcol = np.tile(np.asarray(col.lips, np.float32), (top.n_lips, 1))
            lcol[inside] = col.lips_inside
            kw = dict(colors=lcol)
        specs.append(("lips", lip_faces, kw | {"ids": lids, "double_sided": True}))

        specs.append(("seam", top.seam, {"colors": col.skin, "double_sided": True}))
        specs.append(("mouth", top.interior, {"colors": col.mouth, "double_sided": True}))
        for name, f in groups:
            specs.append((name, f, {"colors": getattr(col, name)}))

        parts, part_ids = [], []
        for name, faces, kw in specs:
            ids = kw.pop("ids", None)
            if ids is None:
                ids = np.unique(faces)
            remap = np.full(top.n_combined, -1, dtype=np.int64)
            remap[ids] = np.arange(len(ids))
            local = remap[faces]
            if (local < 0).any():
                raise FrameInputError(f"{ff.source}: part {name} uses vertices outside its set "
                                      f"(internal error in the composition)")
            colors = kw.pop("colors")
            parts.append(RenderPart(faces=local.astype(np.int64), colors=colors,
                                    n_verts=len(ids), name=name, **kw))
            part_ids.append(np.ascontiguousarray(ids, dtype=np.intp))
        self._parts = parts
        self.part_vertex_ids = part_ids
        self.part_names = [p.name for p in parts]

    def parts(self) -> list[RenderPart]:
        """The render parts (static topology and appearance), in draw order."""
        return list(self._parts)

    # ---- per frame -----------------------------------------------------------------------------

    def _faces(self, k: int) -> np.ndarray:
        start = (k // self.chunk) * self.chunk
        if start != self._cache_start:
            stop = min(start + self.chunk, self.ff.n_frames)
            self._cache = self.ff.face_verts(start, stop)
            self._cache_start = start
        return self._cache[k - start]

    def combined_verts(self, k: int) -> np.ndarray:
        """All vertices of frame ``k`` in the combined index: ``(Vf + V (+ 1), 3) float32``."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) \
                or not 0 <= k < self.ff.n_frames:
            raise FrameInputError(f"frame: expected an index in 0..{self.ff.n_frames - 1}, "
                                  f"got {k!r}")
        k = int(k)
        face = self._faces(k)
        lips = self.ff.lips[k]
        top = self.topology
        pieces = [face, lips]
        if top.pouch:
            ring = lips[np.concatenate([top.lip_t1["upper"], top.lip_t1["lower"]]) - top.n_face]
            pieces.append((ring.mean(axis=0) - self.pouch_depth_mm * self._front)[None])
        return np.concatenate(pieces).astype(np.float32, copy=False)

    def frame_verts(self, k: int) -> list[np.ndarray]:
        """Vertices of frame ``k`` for every part: a list of ``(V_i, 3) float32`` arrays, in the
        order of :meth:`parts`."""
        allv = self.combined_verts(k)
        return [np.take(allv, ids, axis=0) for ids in self.part_vertex_ids]

    # ---- framing -------------------------------------------------------------------------------

    def framing(self, kind: str = "face") -> tuple[tuple[float, float, float], float]:
        """``(target_center, target_radius)`` mm for :class:`liptorch.media.renderer.RenderSettings`,
        from the mean face (so the view never moves): ``"face"`` 0.85 × the bounding sphere of
        the scanned face region (about the face, forehead to chin), ``"mouth"`` a close-up:
        centred on the outer lip contour's vertices, radius 0.9 × the corner-to-corner width."""
        mean = self.ff.face_mean.astype(np.float64)
        if kind == "face":
            a, b = self.ff.face_region
            v = mean[a:b]
            c = 0.5 * (v.min(0) + v.max(0))
            r = float(np.sqrt(((v - c) ** 2).sum(1).max())) * 0.85
            return tuple(float(x) for x in c), r
        if kind == "mouth":
            ou, ol = self.ff.paths["outer_upper"], self.ff.paths["outer_lower"]
            c = mean[np.concatenate([ou, ol])].mean(0)
            width = float(np.linalg.norm(mean[ou[-1]] - mean[ou[0]]))
            return tuple(float(x) for x in c), 0.9 * width
        raise ConfigError(f"framing: expected 'face' or 'mouth', got {kind!r}")

    def combined_faces(self, names: Sequence[str] | None = None) -> np.ndarray:
        """Triangles ``(F, 3)`` of the chosen parts (default all) in the combined vertex index."""
        out = []
        for p, ids in zip(self._parts, self.part_vertex_ids):
            if names is None or p.name in names:
                out.append(ids[np.asarray(p.faces)])
        return np.concatenate(out).astype(np.int64)
