"""Face + lips per frame: the motion model's face with its own lips cut out and the lip model
stitched in (the ATR method's Figures 6-8), as render parts for :class:`liptorch.render.renderer.FaceRenderer`.

Shapes: T frames, V lip vertices, M samples per lip section, S sections, Vf face vertices,
Ff face triangles.

The fixed topology (the cut, the seam, the mouth interior) is built once per
:class:`Composer` by :func:`liptorch.render.topology.compose_topology` (its module docstring
describes it).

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
from ..speaking.framesfile import FramesFile
from .renderer import RenderPart
from .seams import cylindrical_uv, slide_monotone
from .topology import CompositionTopology, compose_topology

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

        specs.append(self._lips_spec(chain))

        if not top.lip_rim:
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

    def _lips_spec(self, chain: np.ndarray) -> tuple[str, np.ndarray, dict]:
        """The lips part (visible + inside), textured through lip_uv when there is a texture;
        ``chain``: the face's contour vertices (the lips' rim along a smooth contour)."""
        ff, top, col = self.ff, self.topology, self.colors
        nf = top.n_face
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
        return ("lips", lip_faces, kw | {"ids": lids, "double_sided": True})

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
