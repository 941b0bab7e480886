"""Reading scans: triangle meshes (PLY/OBJ) and cylindrical range images (.npz)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from .contours import UNITS
from .errors import ScanError


def load_scan(path: str | os.PathLike, units: str = "mm") -> trimesh.Trimesh:
    """A scan as a triangle mesh in mm.

    ``.ply``/``.obj``/``.stl``: read with trimesh (``units`` says what the file's numbers are);
    ``.npz``: a range image with ``r`` (Nθ, Nz), ``theta``, ``z``, ``axis`` (its own ``units``),
    triangulated with cuts at depth jumps.
    """
    path = Path(path)
    if units not in UNITS:
        raise ScanError(f"units: expected one of {sorted(UNITS)}, got {units!r}")
    if not path.exists():
        raise ScanError(f"scan: file not found: {path}")
    if path.suffix.lower() == ".npz":
        from .scanner import load_range_image

        mesh = load_range_image(path).to_mesh()
    else:
        try:
            mesh = trimesh.load(path, force="mesh", process=False)
        except (ValueError, OSError, KeyError, IndexError) as exc:
            raise ScanError(f"scan: could not read {path.name} as a mesh ({exc})") from None
        mesh = trimesh.Trimesh(np.asarray(mesh.vertices, float) * UNITS[units], np.asarray(mesh.faces), process=False)
    check_scan(mesh, path.name)
    return mesh


def check_scan(mesh: trimesh.Trimesh, name: str = "scan") -> None:
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise ScanError(f"{name}: expected a mesh with triangles, got {len(mesh.vertices)} vertices and "
                        f"{len(mesh.faces)} triangles")
    bad = ~np.isfinite(mesh.vertices).all(1)
    if bad.any():
        raise ScanError(f"{name}: expected finite vertex coordinates, got NaN/inf in {int(bad.sum())} vertices "
                        f"(first: {int(np.flatnonzero(bad)[0])})")
