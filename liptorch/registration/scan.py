"""The scan as registration sees it: points in mm with normals, boundary flags and a k-d tree.

A scan of a face is an open triangle mesh in its own frame and units.  :func:`detect_units`
reads the units from its size (a face or head is 100..400 mm across); :class:`ScanCloud` keeps
its vertices (mm) with area-weighted vertex normals, the vertices on or next to the mesh's
boundary (holes, the cut at the neck and forehead: correspondences there are rejected) and a
k-d tree for closest points.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..errors import ScanError
from ..geometry.contours import UNITS

log = logging.getLogger(__name__)

__all__ = ["ScanCloud", "detect_units", "MIN_SCAN_VERTICES", "FACE_SIZE_MM"]

#: fewest scan vertices registration accepts (a face at 2 mm spacing has about 5 000)
MIN_SCAN_VERTICES = 500
#: the largest extent (mm) of a face or head scan, from a face mask to a head with shoulders
FACE_SIZE_MM = (90.0, 600.0)


def detect_units(verts: np.ndarray) -> str:
    """The units (``mm``, ``cm`` or ``m``) in which the scan's largest extent is that of a face.

    ``verts: (V, 3)`` in the file's numbers.  ScanError when no unit gives a face-sized scan.
    """
    v = np.asarray(verts, dtype=np.float64)
    lo, hi = np.percentile(v, [0.5, 99.5], axis=0)
    extent = float((hi - lo).max())
    for name in ("mm", "cm", "m"):
        size = extent * UNITS[name]
        if FACE_SIZE_MM[0] <= size <= FACE_SIZE_MM[1]:
            return name
    raise ScanError(f"--units auto: expected a scan whose largest extent is a face's "
                    f"({FACE_SIZE_MM[0]:g}..{FACE_SIZE_MM[1]:g} mm) in mm, cm or m, got "
                    f"{extent:.4g} in the file's units; pass --units")


@dataclass
class ScanCloud:
    """Scan vertices ``points (N, 3)`` mm, unit ``normals (N, 3)``, ``boundary (N,) bool`` and
    their k-d ``tree``; ``spacing`` the median edge length (mm)."""

    points: np.ndarray
    normals: np.ndarray
    boundary: np.ndarray
    tree: cKDTree
    spacing: float
    mesh: trimesh.Trimesh

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, boundary_rings: int = 0) -> "ScanCloud":
        """Build from a mesh in mm; vertices of no triangle are dropped, and the vertices within
        ``boundary_rings`` edges of a boundary edge are flagged."""
        faces = np.asarray(mesh.faces, dtype=np.int64)
        used = np.unique(faces)
        if len(used) < MIN_SCAN_VERTICES:
            raise ScanError(f"scan: expected at least {MIN_SCAN_VERTICES} vertices in triangles "
                            f"(a face), got {len(used)}")
        remap = np.full(len(mesh.vertices), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        verts = np.asarray(mesh.vertices, dtype=np.float64)[used]
        faces = remap[faces]
        clean = trimesh.Trimesh(verts, faces, process=False)
        normals = _vertex_normals(verts, faces)
        edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
        uniq, count = np.unique(edges, axis=0, return_counts=True)
        boundary = np.zeros(len(verts), dtype=bool)
        boundary[uniq[count == 1].ravel()] = True
        for _ in range(boundary_rings):
            grow = boundary[uniq].any(1)
            boundary[uniq[grow].ravel()] = True
        spacing = float(np.median(np.linalg.norm(verts[uniq[:, 0]] - verts[uniq[:, 1]], axis=1)))
        log.info("scan: %d vertices, %d triangles, %.2f mm spacing, %d near the boundary",
                 len(verts), len(faces), spacing, int(boundary.sum()))
        return cls(points=verts, normals=normals, boundary=boundary, tree=cKDTree(verts),
                   spacing=spacing, mesh=clean)

    def orient_outward(self, view_dir: np.ndarray) -> None:
        """Flip all normals when most of them face away from ``view_dir (3,)`` (the direction
        the face looks): a scan whose triangles wind the other way."""
        if float(np.median(self.normals @ np.asarray(view_dir, dtype=np.float64))) < 0:
            self.normals = -self.normals
            log.info("scan: triangles wind inward; normals flipped")

    def closest(self, x: np.ndarray, k: int = 1):
        """Nearest scan vertices of ``x (M, 3)``: ``(dist (M,), index (M,))``."""
        d, i = self.tree.query(np.asarray(x, dtype=np.float64), k=k)
        return d, i


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals ``(V, 3)`` (zero-area neighbourhoods: +z)."""
    tri = verts[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(verts)
    for j in range(3):
        np.add.at(vn, faces[:, j], fn)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    out = np.where(norm > 0, vn / np.maximum(norm, 1e-300), np.array([0.0, 0.0, 1.0]))
    return out


def mesh_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals ``(V, 3)`` of a model mesh (public helper)."""
    return _vertex_normals(np.asarray(verts, dtype=np.float64), np.asarray(faces, dtype=np.int64))
