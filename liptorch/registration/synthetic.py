"""ICT faces as held-out scans with known lip contours: random identity, expression, pose,
units, range noise and holes (for the accuracy experiment and the tests).

:func:`posed_ict_scan` poses one ICT face, scans it with the virtual cylindrical scanner
(:func:`liptorch.sources.scanner.scan_mesh`: the surface is resampled, so no scan vertex is a
model vertex), punches holes, moves it into a random frame and units, and returns the scan with
the face's true lip contours (mm, in the scan's frame), computed as ``liptorch ict`` does.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import trimesh

from ..geometry.contours import UNITS
from ..sources.ict import face_mesh, ict_contours
from ..sources.scanner import ScanSettings, scan_mesh
from .rigid import Pose, rotation

log = logging.getLogger(__name__)

__all__ = ["HeldOutScan", "posed_ict_scan", "contour_distances"]


@dataclass
class HeldOutScan:
    """``mesh``: the scan in ``units``; ``truth``: the true contours ``{key: (N, 3)}`` mm in the
    scan's frame; ``pose``: model mm → scan mm; ``identity``, ``expressions``: what was drawn."""

    mesh: trimesh.Trimesh
    units: str
    truth: dict
    pose: Pose
    identity: np.ndarray
    expressions: dict


def posed_ict_scan(model, rng: np.random.Generator, units: str | None = None,
                   noise_mm: float = 0.15, holes: int = 3, neck: bool = True,
                   yaw_deg=(-30, 30), pitch_deg=(-15, 15), expression: bool = True) -> HeldOutScan:
    """One held-out scan of ``model`` (an :class:`~liptorch.sources.ict.ICTModel`) drawn from
    ``rng``: identity ~ N(0, 1); with ``expression`` a mild mouth expression; yaw and pitch
    uniform in the ranges, roll ±5°, translation ±300 mm; ``units`` (None: drawn from mm, cm,
    m); ``holes`` holes of 4..10 mm radius anywhere on the scan; ``neck``: the head and neck
    region scanned too when the model has it."""
    w = rng.standard_normal(model.n_identity)
    expr = {}
    if expression:
        names = [n for n in ("jawOpen", "mouthSmile_L", "mouthSmile_R", "mouthFunnel", "mouthPucker",
                             "mouthLowerDown_L", "mouthLowerDown_R") if n in model.expression_names]
        for n in rng.choice(names, size=min(2, len(names)), replace=False):
            expr[str(n)] = float(rng.uniform(0.0, 0.4))
    verts = model.face(w, expr)
    truth_doc = ict_contours(model, verts)
    regions = ["face"] + (["head_neck"] if neck and "head_neck" in model.regions else [])
    mouth_y = float(truth_doc["axis"]["origin"][1])
    settings = ScanSettings(axis_origin=(0.0, mouth_y, 0.0), noise_mm=noise_mm,
                            seed=int(rng.integers(1 << 31)), theta_range_deg=(-100, 100))
    scan = scan_mesh(face_mesh(model, verts, regions), settings)
    scan = _punch_holes(scan, rng, holes)
    pose = Pose(R=rotation(rng.uniform(*yaw_deg), rng.uniform(*pitch_deg), rng.uniform(-5, 5)),
                t=rng.uniform(-300, 300, 3), scale=1.0)
    units = units or str(rng.choice(list(UNITS)))
    mesh = trimesh.Trimesh(pose.apply(np.asarray(scan.vertices)) / UNITS[units], scan.faces,
                           process=False)
    truth = {k: pose.apply(np.asarray(truth_doc[k])) for k in
             ("outer_upper", "outer_lower", "inner_upper", "inner_lower")}
    return HeldOutScan(mesh=mesh, units=units, truth=truth, pose=pose, identity=w, expressions=expr)


def _punch_holes(mesh: trimesh.Trimesh, rng, holes: int) -> trimesh.Trimesh:
    if holes <= 0:
        return mesh
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    centre = v[f].mean(1)
    keep = np.ones(len(f), dtype=bool)
    for c in v[rng.choice(len(v), size=holes, replace=False)]:
        keep &= np.linalg.norm(centre - c, axis=1) > rng.uniform(4.0, 10.0)
    out = trimesh.Trimesh(v, f[keep], process=False)
    out.remove_unreferenced_vertices()
    return out


def _point_to_polyline(p: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of points ``p (N, 3)`` to the polyline ``line (M, 3)``."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.einsum("nmk,mk->nm", p[:, None] - a[None], ab) / np.maximum((ab ** 2).sum(1), 1e-300)
    q = a[None] + np.clip(t, 0, 1)[..., None] * ab[None]
    return np.linalg.norm(p[:, None] - q, axis=2).min(1)


def contour_distances(found: dict, truth: dict) -> np.ndarray:
    """Distances (mm) of every found contour point to the true contour of its key, and of every
    true point to the found contour (both ways, so a short or a shifted contour counts);
    ``found``, ``truth``: ``{key: (N, 3)}`` mm in one frame."""
    out = []
    for k, tr in truth.items():
        f = np.asarray(found[k], dtype=np.float64)
        tr = np.asarray(tr, dtype=np.float64)
        out += [_point_to_polyline(f, tr), _point_to_polyline(tr, f)]
    return np.concatenate(out)
