"""ICT Face Model: what is made of a posed face (scanner axis, contours, meshes, masks, files)."""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import trimesh

from ...errors import ConfigError
from ...io.outputs import atomic_path
from .lippaths import lip_vertex_masks, region_faces
from ...geometry.contour_smoothing import ContourSmoothing
from .model import ICTModel, check_verts, scanner_axis
from .smoothpaths import contour_points
from .obj import CONTOUR_FORMAT, CONTOUR_KEYS

log = logging.getLogger(__name__)

__all__ = ["scanner_axis", "ict_contours", "face_mesh", "lip_region_mask", "lip_masks", "write_ict"]


# --------------------------------------------------------------------------------------------
# module functions
# --------------------------------------------------------------------------------------------

def mouth_scan_settings(contours_doc: dict, noise_mm: float = 0.1, seed: int = 0):
    """Virtual-scan settings for the mouth of an ICT face: the contour file's scanner axis,
    θ ±60° and z ±40 mm about it (the lips with margin), 0.7° × 0.6 mm, ``noise_mm`` range noise.
    ``contours_doc``: the dict of :func:`ict_contours`."""
    from ..scanner import ScanSettings

    return ScanSettings(axis_origin=tuple(contours_doc["axis"]["origin"]), noise_mm=noise_mm, seed=seed,
                        theta_range_deg=(-60, 60), z_range_mm=(-40, 40))


def ict_contours(model: ICTModel, verts_mm, smoothing: ContourSmoothing = ContourSmoothing()) -> dict:
    """The lip contours of a posed face in the contour-file format (``liptorch-contours/1``).

    ``verts_mm: (V, 3) float`` in millimetres.  Returns ``{"format", "units": "mm", "axis",
    "outer_upper", "outer_lower", "inner_upper", "inner_lower"}``, each contour a list of
    ``[x, y, z]`` (directions as in :meth:`ICTModel.lip_paths`); JSON-serialisable.  The outer
    contours are the smooth contour points of :mod:`.smoothpaths` (``smoothing.enabled``, the
    default), else the edge paths' vertices.  ``verts_mm`` may also be a face with the contour
    points appended (``(V + Nc, 3)``, the faces of :func:`~liptorch.motion.postures.ict_postures`):
    the points are recomputed from its first V vertices.
    """
    v = np.asarray(verts_mm)
    if smoothing.enabled and v.ndim == 2 and len(v) > model.n_vertices:
        if len(v) == model.n_vertices + contour_points(model, smoothing).n_points:
            v = v[:model.n_vertices]
    v = check_verts(model, v)
    out = {"format": CONTOUR_FORMAT, "units": "mm", "axis": scanner_axis(model, v)}
    if smoothing.enabled:
        cp = contour_points(model, smoothing)
        v, paths = cp.extend(v), cp.paths
    else:
        paths = model.lip_paths()
    for key in CONTOUR_KEYS:
        out[key] = v[paths[key]].tolist()
    return out


def face_mesh(model: ICTModel, verts_mm, regions: Sequence[str] | str = ("face",)
              ) -> trimesh.Trimesh:
    """A trimesh of the chosen regions of a posed face (mm).

    ``verts_mm: (V, 3) float``; ``regions`` a sequence of region names (default ``("face",)``,
    what a laser scanner sees) or ``"all"`` for the whole model (every vertex and triangle,
    including the unnamed eye sockets: the ground truth with the inside of the mouth).
    The mesh holds the vertices of the chosen regions in model order (so for ``("face",)``,
    mesh vertex i is model vertex i) and the triangles whose vertices all lie in them;
    ``mesh.metadata["ict_vertex_ids"]`` maps mesh vertices to model vertices.
    """
    v = check_verts(model, verts_mm)
    if isinstance(regions, str):
        if regions != "all":
            regions = (regions,)
    if regions == "all":
        ids = np.arange(model.n_vertices)
        faces = model.faces
    else:
        names = list(regions)
        if not names:
            raise ConfigError(f"regions: expected 'all' or region names from "
                              f"{sorted(model.regions)}, got none")
        ids = np.unique(np.concatenate([model.region_vertices(n) for n in names]))
        faces = region_faces(model, names)
        remap = np.full(model.n_vertices, -1, dtype=np.int64)
        remap[ids] = np.arange(len(ids))
        faces = remap[faces]
    mesh = trimesh.Trimesh(vertices=v[ids], faces=faces, process=False)
    mesh.metadata["ict_vertex_ids"] = ids
    return mesh


def lip_region_mask(model: ICTModel) -> np.ndarray:
    """``(V,) bool``: face-region vertices of the lips.

    Flood fill on the face-region mesh from the inner contour, bounded by the outer contour
    path (whose vertices are included): the red of the lips plus the part that rolls into the
    mouth up to where the mouth socket starts.
    """
    return lip_vertex_masks(model)["lips"]


def lip_masks(model: ICTModel) -> dict[str, np.ndarray]:
    """Split :func:`lip_region_mask` into ``{"visible": (V,) bool, "inside": (V,) bool}``.

    ``visible``: between the outer and the inner contour, both contours included (what a
    scanner can see of a closed mouth).  ``inside``: beyond the inner contour, into the mouth
    (the side of the inner contour that reaches the face region's boundary with the mouth
    socket).  The two are disjoint and together give the lip region.
    """
    m = lip_vertex_masks(model)
    return {"visible": m["visible"], "inside": m["inside"]}


def write_ict(model: ICTModel, out_dir: str | os.PathLike, seed: int | None = None,
              expressions: Mapping[str, float] | None = None,
              smoothing: ContourSmoothing = ContourSmoothing()) -> dict[str, Path]:
    """Write one posed ICT face to ``out_dir``; returns ``{"face", "gt", "contours"}`` paths.

    ``face.ply``: the face region (the simulated scan), ``gt.ply``: all regions (ground truth
    with the inside of the mouth), ``contours.json``: :func:`ict_contours`.  All in mm, each
    written atomically.  ``seed`` picks the identity (:meth:`ICTModel.identity_weights`),
    ``expressions`` as for :meth:`ICTModel.face`, ``smoothing`` as for :func:`ict_contours`.
    """
    out = Path(out_dir)
    verts = model.face(model.identity_weights(seed), expressions)
    paths = {"face": out / "face.ply", "gt": out / "gt.ply", "contours": out / "contours.json"}
    meshes = {}
    for key, regions in (("face", ("face",)), ("gt", "all")):
        meshes[key] = face_mesh(model, verts, regions)
        meshes[key].metadata.pop("ict_vertex_ids", None)
    contours = ict_contours(model, verts, smoothing)
    from ...geometry.contours import contours_from_dict

    contours_from_dict(contours, source="ICT contours")  # refused before anything is written
    text = json.dumps(contours, indent=1)
    for key, mesh in meshes.items():
        with atomic_path(paths[key]) as tmp:
            mesh.export(tmp)
    with atomic_path(paths["contours"]) as tmp:
        tmp.write_text(text + "\n")
    log.info("wrote ICT face (seed=%s, expressions=%s) to %s", seed, dict(expressions or {}), out)
    return paths
