"""The fixed topology of a frames file's face with its lips stitched in (combined vertex indices).

Computed once per :class:`~liptorch.render.compose.Composer` by :func:`compose_topology`:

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
* **Cut along a smooth contour.**  When the outer paths run through vertices that no face
  triangle uses (the smooth contour points of :mod:`liptorch.sources.ict.smoothpaths`: points on
  face edges, appended after the model's vertices), each is matched to the face edge it lies on
  (:func:`~liptorch.render.seams.contour_point_edges`, on the mean face) and the face triangles
  the contour crosses are split along it (:func:`~liptorch.render.seams.split_along_contour`: each
  crossed triangle's polygon, with the points on its edges, cut by the contour's chords into
  convex pieces, each fanned): the hole's boundary is then the smooth contour itself, every
  frame, since the points are fixed combinations of two face vertices.  The lip region flood
  fill runs on the split mesh.  Otherwise (edge paths) the cut is along whole triangles.
* **θ never runs back.**  The smooth curve is monotone in θ on the model's neutral face, but a
  posed face can make consecutive contour points run back where the curve runs almost along the
  axis (the lower contour near the corners with the jaw wide open: up to 0.06 mm on ICT 4242).
  Per frame, :meth:`Composer.combined_verts` slides such points along their own edges to the
  least-squares non-decreasing θ (:func:`~liptorch.render.seams.slide_monotone`; untouched where
  θ never decreases): they stay on their edges, so the split triangles and the junction stay
  exact.
* **Seam.**  Sample 0 (t = 0, the point P_o on the outer contour) of every lip section lies on
  the face's outer contour polyline (the lip model resamples exactly that polyline).  A zipper
  strip joins the face's contour loop and the lips' t = 0 loop (sections in the order of
  :meth:`liptorch.geometry.sections.SectionLayout.strips`, upper lip then lower lip, corner to corner),
  both ordered by arc length along the contour; it is triangulated once, from the first frame's
  face and lips.  Its triangles have zero width (up to the few hundredths of a mm, at most a few
  tenths where the lips' arc-length resampling cuts a corner of the zigzag edge path of the
  contour), and the strip is topologically closed on both sides, so there is never a gap,
  whatever the frame.  Along a smooth contour (untextured lips) the strip joins the face's
  contour chain to the lips' *second* samples instead and belongs to the lips part, lip
  coloured: it replaces the lips' first row, so the lip surface starts exactly on the face's
  boundary (no skin-coloured sliver where the lips' sparse P_o chords cut the curve: up to
  0.75 mm at the corners of a 20-section lower lip) and its triangles are of the lips' size.
* **Mouth interior.**  Where removing the lips exposed an edge of another surface (ICT: the rim
  of the mouth socket), a second zipper strip joins the lips' t = 1 loop (their inner end, P_b)
  to that rim, rendered dark.  Without such a rim (e.g. a synthetic face whose whole mouth lies
  inside the outer contour) the t = 1 loop is closed by a dark pouch: a fan to one point
  ``pouch_depth_mm`` behind the loop's centroid (along −front), recomputed per frame.

Vertex indices of the combined mesh: face vertices ``0..Vf-1``, lip vertices ``Vf..Vf+V-1``,
then the pouch point ``Vf+V`` when there is one.  Each render part holds the vertices it uses
(``part_vertex_ids``), in increasing combined index.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..errors import FrameInputError
from ..geometry.sections import SectionLayout
from ..speaking.framesfile import FramesFile
from .seams import (
    arc_fraction, boundary_edges, contour_point_edges, densify_paths, edge_loops, edge_slide_bounds,
    lip_region_triangles, project_arc_fraction, split_along_contour, wind_against, zipper,
)

log = logging.getLogger(__name__)

__all__ = ["CompositionTopology", "compose_topology", "lip_layout"]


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
    #: "contour": the face split along smooth contour points; "triangles": cut along whole
    #: triangles of edge paths
    cut: str = "triangles"
    #: the seam strip joins the face's chain to the lips' second samples and belongs to the lips
    #: part, replacing their first row (the contour cut of untextured lips)
    lip_rim: bool = False
    #: the contour cut: per outer path, (chain (N,), edges (N − 2, 2), lo, hi (N − 2,)): its
    #: points' edges and how far each may slide along it (:func:`~liptorch.render.seams.slide_monotone`,
    #: applied per frame so that θ never runs back)
    slide: dict | None = None
    #: the contour cut: (ids (Nc,), edges (Nc, 2), w (Nc,)) of the contour points, each on the
    #: mean face's edge (a, b) at (1 − w)·a + w·b
    contour_edges: tuple | None = None

    @property
    def n_combined(self) -> int:
        return self.n_face + self.n_lips + (1 if self.pouch else 0)


def lip_layout(ff: FramesFile) -> tuple[int, SectionLayout]:
    """Samples per section M and the section layout implied by a frames file's lip labels
    (vertex s·M + m; FrameInputError when the labels do not follow the section layout)."""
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
    cut = _cut_face(ff, faces, face)
    paths, skin = cut["paths"], cut["skin"]
    smooth = cut["smooth"]

    m, layout = lip_layout(ff)
    up, lo = layout.strips()
    t0 = {"upper": nf + np.asarray(up) * m, "lower": nf + np.asarray(lo) * m}
    t1 = {"upper": nf + np.asarray(up) * m + m - 1, "lower": nf + np.asarray(lo) * m + m - 1}
    lip_rim = smooth and not ff.has_texture  # textured lips keep their own UVs
    seam = _seam(paths, face, lips, t0, nf, skin, lip_rim)
    interior, rim, pouch = _interior(ff, faces, skin, paths, face, lips, t1)
    log.debug("composition: %d face triangles cut, %d seam, %d interior triangles (%s)",
              int(cut["removed"].sum()), len(seam), len(interior), "pouch" if pouch else "rim")
    return CompositionTopology(n_face=nf, n_lips=nl, removed=cut["removed"],
                               outer={k: paths[k] for k in ("outer_upper", "outer_lower")},
                               skin_faces=skin, seam=seam,
                               interior=interior, rim=rim, pouch=pouch, samples=m,
                               strips=(up, lo), lip_t0=t0, lip_t1=t1,
                               cut="contour" if smooth else "triangles", lip_rim=lip_rim,
                               slide=cut["slide"], contour_edges=cut["contour_edges"])


def _cut_face(ff: FramesFile, faces: np.ndarray, face: np.ndarray) -> dict:
    """The lip region cut out of the face: ``paths`` (the outer paths along which it was cut),
    ``skin`` (Fs, 3) the remaining triangles, ``removed`` (Ff,) bool, ``smooth`` (cut along smooth
    contour points), ``slide`` and ``contour_edges`` (see :class:`CompositionTopology`)."""
    nf = ff.n_face_vertices
    raw = {k: v.astype(np.int64) for k, v in ff.paths.items()}
    outer_ids = np.concatenate([raw["outer_upper"], raw["outer_lower"]])
    in_mesh = np.zeros(nf, dtype=bool)
    in_mesh[faces.ravel()] = True
    floating = np.unique(outer_ids[~in_mesh[outer_ids]])
    a_reg, b_reg = ff.face_region
    if len(floating):
        # the smooth contour (contour points on edges): split the triangles it crosses
        mean = ff.face_mean.astype(np.float64)
        in_face = ((faces >= a_reg) & (faces < b_reg)).all(axis=1)
        e, w = contour_point_edges(mean[floating], mean, faces[in_face])
        on_edge = {int(p): (int(a), int(b), float(x)) for p, (a, b), x in zip(floating, e, w)}
        cut, replaced, parent = split_along_contour(
            faces, mean, [raw["outer_upper"], raw["outer_lower"]], on_edge)
        in_region = np.concatenate([in_face[~replaced], in_face[parent]])
        paths = raw
        slide = _slide_data(raw, on_edge)
        contour_edges = (floating.astype(np.int64), e.astype(np.int64), np.asarray(w, dtype=np.float64))
    else:
        paths = densify_paths(faces, ff.face_region, face, raw)
        cut, replaced, in_region = faces, np.zeros(len(faces), dtype=bool), None
        slide = None
        contour_edges = None

    lip_tri = lip_region_triangles(cut, ff.face_region, paths, nf, in_region)
    outer_v = np.zeros(nf, dtype=bool)
    outer_v[np.concatenate([paths["outer_upper"], paths["outer_lower"]])] = True
    used = np.zeros(nf, dtype=bool)
    used[cut[lip_tri].ravel()] = True
    interior_v = used & ~outer_v
    removed_cut = lip_tri | interior_v[cut].any(axis=1)
    skin = cut[~removed_cut]
    removed = replaced.copy()
    removed[~replaced] = removed_cut[:int((~replaced).sum())]
    return {"paths": paths, "skin": skin, "removed": removed, "smooth": bool(len(floating)),
            "slide": slide, "contour_edges": contour_edges}


def _seam(paths: dict, face: np.ndarray, lips: np.ndarray, t0: dict, nf: int, skin: np.ndarray,
          lip_rim: bool) -> np.ndarray:
    """The seam strip (Fz, 3): face contour chains and lip t = 0 chains, corner A -> corner B.

    Along the smooth contour (``lip_rim``) the strip joins the face's chain to the lips' second
    samples instead: it replaces the lips' first row (P_o to sample 1), so the lip surface starts
    on the face's boundary with triangles of the lips' own size (no slivers, whose normals would
    be noise)."""
    seam_parts = []
    for key, name in (("outer_upper", "upper"), ("outer_lower", "lower")):
        chain = paths[key]
        poly = face[chain]
        s_face = arc_fraction(poly)
        row = t0[name] + 1 if lip_rim else t0[name]
        pts = lips[t0[name] - nf]  # where each section meets the contour: P_o, on the chain
        s_lip = project_arc_fraction(pts, poly)
        s_lip[0], s_lip[-1] = 0.0, 1.0
        seam_parts.append(wind_against(zipper(chain, s_face, row, s_lip), chain, skin))
    return np.concatenate(seam_parts)


def _interior(ff: FramesFile, faces: np.ndarray, skin: np.ndarray, paths: dict, face: np.ndarray,
              lips: np.ndarray, t1: dict) -> tuple[np.ndarray, np.ndarray | None, bool]:
    """The mouth interior: ``(triangles (Fi, 3), rim or None, pouch)``: a strip to the rim the cut
    exposed, else a pouch (a fan to the extra vertex Vf + V)."""
    nf, nl = ff.n_face_vertices, ff.n_lip_vertices
    before = {tuple(e) for e in boundary_edges(faces).tolist()}
    outer_pairs = np.sort(np.concatenate([np.stack([p[:-1], p[1:]], 1) for p in
                                          (paths["outer_upper"], paths["outer_lower"])]), 1)
    outer_set = {tuple(e) for e in outer_pairs.tolist()}
    exposed = np.array([e for e in boundary_edges(skin).tolist()
                        if tuple(e) not in before and tuple(e) not in outer_set],
                       dtype=np.int64).reshape(-1, 2)
    if len(exposed) >= 3:
        loops = edge_loops(exposed)
        rim = max(loops, key=len)
        if len(loops) > 1:
            log.warning("mouth rim: %d boundary loops exposed by the cut; bridging the lips to "
                        "the longest (%d vertices)", len(loops), len(rim))
        return _bridge(rim, face, lips, t1, nf, ff.axis, skin), rim, False
    back = nf + nl
    ring = np.concatenate([t1["upper"], t1["lower"][::-1][1:-1]])
    fan = np.stack([ring, np.roll(ring, -1), np.full(len(ring), back)], 1)
    return wind_against(fan, ring, ff.lip_faces.astype(np.int64) + nf), None, True


def _slide_data(paths: dict, on_edge: dict) -> dict | None:
    """Per outer path whose points between the corners all lie on edges: (chain, edges, lo, hi)
    of :func:`~liptorch.render.seams.slide_monotone` (None when no path qualifies)."""
    ids = np.asarray(sorted(on_edge), dtype=np.int64)
    e = np.asarray([on_edge[i][:2] for i in ids.tolist()], dtype=np.int64).reshape(-1, 2)
    w = np.asarray([on_edge[i][2] for i in ids.tolist()])
    lo, hi = edge_slide_bounds(e, w)
    row = {int(p): j for j, p in enumerate(ids.tolist())}
    out = {}
    for key in ("outer_upper", "outer_lower"):
        chain = paths[key].astype(np.int64)
        inner = chain[1:-1].tolist()
        if not inner or not all(p in row for p in inner):
            continue
        j = np.asarray([row[p] for p in inner])
        out[key] = (chain, e[j], lo[j], hi[j])
    return out or None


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
        strip = zipper(chain, arc_fraction(face[chain]), t1[name], arc_fraction(lips[t1[name] - nf]))
        tris.append(wind_against(strip, chain, skin))
    return np.concatenate(tris)
