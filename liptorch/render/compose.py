"""Face + lips per frame: the motion model's face with its own lips cut out and the lip model
stitched in (seed Figures 6-8), as render parts for :class:`liptorch.render.renderer.FaceRenderer`.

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

Render parts (in draw order; see :meth:`Composer.parts`):

``skin``        the face minus the lips: ICT ``face``, ``head_neck`` and the unnamed eye sockets in
                skin colour, the ``mouth_socket`` darker; with a texture (synthetic speakers) the
                texture through cylindrical UVs (θ, z) of the mean face (module
                :mod:`liptorch.speaking.framesfile` gives the mapping).  Along the smooth contour
                it is shaded as the uncut face: its normals come from the face's whole
                triangles (``normal_faces``: the cut-out ones that touch a crossed edge too)
                and each contour point takes the normal interpolated along its edge
                (``normal_blend``, at its place on the mean face).
``lips``        the lip model; visible part (region 0) lip coloured or textured through the fixed
                ``lip_uv``, the inside (region 1) darker and redder; double sided.  Along the
                smooth contour it holds the rim strip too, whose vertices on the face's boundary
                share the skin's shading normal there (``normal_keys``, the skin the only
                source): one normal at the seam, no shading step; the strip blends from it to
                the lips' own normals at their second samples.
``seam``        the zipper strip, skin coloured, double sided (not there when it is the lips'
                rim, the cut along a smooth contour).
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

from ..errors import ConfigError, FrameInputError
from ..geometry.sections import SectionLayout
from ..speaking.framesfile import FramesFile
from .renderer import RenderPart
from .seams import (
    _arc, _loops, _project_arc, _wind, boundary_edges, contour_point_edges, cylindrical_uv,
    densify_paths, edge_slide_bounds, lip_region_triangles, slide_monotone, split_along_contour,
    zipper,
)

log = logging.getLogger(__name__)

__all__ = ["Composer", "CompositionTopology", "Colors", "compose_topology"]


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

    m, layout = _lip_layout(ff)
    up, lo = layout.strips()
    t0 = {"upper": nf + np.asarray(up) * m, "lower": nf + np.asarray(lo) * m}
    t1 = {"upper": nf + np.asarray(up) * m + m - 1, "lower": nf + np.asarray(lo) * m + m - 1}

    # seam: face contour chains and lip t = 0 chains, corner A -> corner B.  Along the smooth
    # contour the strip joins the face's chain to the lips' second samples instead: it replaces
    # the lips' first row (P_o to sample 1), so the lip surface starts on the face's boundary
    # with triangles of the lips' own size (no slivers, whose normals would be noise)
    lip_rim = bool(len(floating)) and not ff.has_texture  # textured lips keep their own UVs
    seam_parts = []
    for key, name in (("outer_upper", "upper"), ("outer_lower", "lower")):
        chain = paths[key]
        poly = face[chain]
        s_face = _arc(poly)
        row = t0[name] + 1 if lip_rim else t0[name]
        pts = lips[t0[name] - nf]  # where each section meets the contour: P_o, on the chain
        s_lip = _project_arc(pts, poly)
        s_lip[0], s_lip[-1] = 0.0, 1.0
        seam_parts.append(_wind(zipper(chain, s_face, row, s_lip), chain, skin))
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
                               strips=(up, lo), lip_t0=t0, lip_t1=t1,
                               cut="contour" if len(floating) else "triangles", lip_rim=lip_rim,
                               slide=slide, contour_edges=contour_edges)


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
        specs: list[tuple[str, np.ndarray, dict]] = []

        # skin
        ids = np.unique(skin_faces)
        kw = self._skin_appearance(ids, masks)
        # along a smooth contour the face's boundary points are drawn in the skin and in the lips
        # (their rim strip): one shading normal each, the face's (no shading step at the seam)
        chain = np.unique(np.concatenate([top.outer["outer_upper"], top.outer["outer_lower"]]))
        if top.lip_rim:
            normal_faces, extra = self._uncut_normal_faces(skin_faces, masks)
            if len(extra):  # vertices of the uncut triangles that no drawn one uses
                ids = np.union1d(ids, extra)
                kw = self._skin_appearance(ids, masks)
            remap = np.full(top.n_combined, -1, dtype=np.int64)
            remap[ids] = np.arange(len(ids))
            pid, pe, pw = top.contour_edges
            kw["normal_faces"] = remap[normal_faces]
            kw["normal_blend"] = np.stack([remap[pid], remap[pe[:, 0]], remap[pe[:, 1]], pw],
                                          1).astype(np.float64)
            kw["normal_keys"] = np.where(np.isin(ids, chain), ids, -1)
        specs.append(("skin", skin_faces, kw | {"ids": ids}))

        # lips (visible + inside), textured through lip_uv when there is a texture
        lip_faces = ff.lip_faces.astype(np.int64) + nf
        lids = np.arange(nf, nf + top.n_lips)
        inside = ff.region == 1
        # along a smooth contour the seam strip is the lips' own rim: lip coloured and lit
        # with the lips (one part, so their normals are shared), reaching the face's boundary
        rim_in_lips = top.lip_rim
        if ff.has_texture:
            lcol = np.ones((top.n_lips, 3), np.float32)
            lcol[inside] = col.lips_inside_textured
            kw = dict(uvs=ff.lip_uv, texture=ff.texture, colors=lcol)
        else:
            lcol = np.tile(np.asarray(col.lips, np.float32), (top.n_lips, 1))
            lcol[inside] = col.lips_inside
            kw = dict(colors=lcol)
        if rim_in_lips:
            lids = np.concatenate([chain, lids])
            # the rim strip takes the face's normal at the boundary (the uncut face's, see the
            # skin) and blends from it to the lips' own at their second samples
            kw["normal_keys"] = np.where(np.isin(lids, chain), lids, -1)
            kw["normal_source"] = False
            first_row = ((lip_faces - nf) % top.samples == 0).any(axis=1)
            lip_faces = np.concatenate([lip_faces[~first_row], top.seam])
            kw["colors"] = np.concatenate(
                [np.tile(np.asarray(col.lips, np.float32), (len(chain), 1)), lcol])
        specs.append(("lips", lip_faces, kw | {"ids": lids, "double_sided": True}))

        if not rim_in_lips:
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

    def _skin_appearance(self, ids: np.ndarray, masks: dict) -> dict:
        """Colours (and UVs + texture) of the skin part's vertices ``ids`` (combined)."""
        ff, col = self.ff, self.colors
        base = np.tile(np.asarray(col.skin, np.float32), (len(ids), 1))
        if "mouth_socket" in masks:
            base[masks["mouth_socket"][ids]] = col.mouth_socket
        if not ff.has_texture:
            return dict(colors=base)
        uv = cylindrical_uv(ff.face_mean.astype(np.float64)[ids], ff.axis, ff.texture_theta_range,
                            ff.texture_z_range)
        tex_base = np.ones_like(base)
        if "mouth_socket" in masks:
            tex_base[masks["mouth_socket"][ids]] = np.asarray(col.mouth_socket) / max(col.skin)
        return dict(uvs=uv, texture=ff.texture, colors=np.clip(tex_base, 0, 1))

    def _uncut_normal_faces(self, skin_faces: np.ndarray, masks: dict) -> tuple[np.ndarray, np.ndarray]:
        """The triangles the skin's shading normals are made from along the smooth contour: the
        face as it was before the cut (its whole triangles, not the split pieces), the cut-out
        face-region triangles that touch an edge the contour crosses included, so that the
        face is shaded around the contour as the uncut face would be; (triangles (G, 3)
        combined ids, the vertices of theirs that no drawn skin triangle uses)."""
        ff, top = self.ff, self.topology
        orig = ff.face_faces.astype(np.int64)
        a_reg, b_reg = ff.face_region
        ends = np.unique(top.contour_edges[1])
        in_face = ((orig >= a_reg) & (orig < b_reg)).all(1)
        keep = ~top.removed | (top.removed & in_face & np.isin(orig, ends).any(1))
        tris = orig[keep]
        for name in ("teeth", "gums_tongue"):  # their own parts, as in _build_parts
            if name in masks:
                tris = tris[~masks[name][tris].all(1)]
        extra = np.setdiff1d(np.unique(tris), np.unique(skin_faces))
        return tris, extra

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
        if top.slide:
            face = face.copy()
            for key, (chain, edges, lo, hi) in top.slide.items():
                left = slide_monotone(face, chain, edges, lo, hi, self.ff.axis)
                if left > 0:
                    log.debug("frame %d: %s runs back in theta by %.3g mm where its points "
                              "cannot slide further", k, key, left)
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
        """``(target_center, target_radius)`` mm for :class:`liptorch.render.renderer.RenderSettings`,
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
