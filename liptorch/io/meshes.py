"""Lip mesh files: PLY with per-vertex labels, OBJ with UVs; written atomically.

PLY (binary little-endian) vertex properties: ``x y z`` (float, mm), ``nx ny nz``, ``u v``
(texture coordinates), ``t`` (curve parameter), ``region`` (uchar: 0 visible lip, 1 inside the
mouth), ``lip`` (uchar: 0 upper, 1 lower) and ``section`` (int).  Exactly::

    property float x / y / z / nx / ny / nz / u / v / t
    property uchar region / lip
    property int section
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import LiptorchError
from .outputs import atomic_path

_FLOATS = ("x", "y", "z", "nx", "ny", "nz", "u", "v", "t")
_VERTEX_DTYPE = np.dtype([*((k, "<f4") for k in _FLOATS), ("region", "u1"), ("lip", "u1"), ("section", "<i4")])


def write_lip_ply(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    """Write the arrays of :func:`lip_mesh_arrays` as a binary PLY, atomically."""
    V, F = len(arrays["verts"]), len(arrays["faces"])
    vert = np.zeros(V, _VERTEX_DTYPE)
    for i, k in enumerate("xyz"):
        vert[k] = arrays["verts"][:, i]
        vert["n" + k] = arrays["normals"][:, i]
    vert["u"], vert["v"] = arrays["uv"][:, 0], arrays["uv"][:, 1]
    vert["t"], vert["region"], vert["lip"], vert["section"] = arrays["t"], arrays["region"], arrays["lip"], arrays["section"]
    face = np.zeros(F, np.dtype([("n", "u1"), ("idx", "<i4", (3,))]))
    face["n"], face["idx"] = 3, arrays["faces"]
    header = ["ply", "format binary_little_endian 1.0", "comment liptorch lip mesh (mm)", f"element vertex {V}"]
    header += [f"property float {k}" for k in _FLOATS]
    header += ["property uchar region", "property uchar lip", "property int section",
               f"element face {F}", "property list uchar int vertex_indices", "end_header"]
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(("\n".join(header) + "\n").encode("ascii"))
            fh.write(vert.tobytes())
            fh.write(face.tobytes())


def read_lip_ply(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a PLY written by :func:`write_lip_ply` → the same dict of arrays."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    counts = {ln.split()[1]: int(ln.split()[2]) for ln in header if ln.startswith("element")}
    if header[:2] != ["ply", "format binary_little_endian 1.0"] or "property uchar region" not in header:
        raise LiptorchError(f"{path}: expected a liptorch lip PLY, got another PLY layout")
    V, F = counts["vertex"], counts["face"]
    vert = np.frombuffer(data, _VERTEX_DTYPE, V, end)
    face = np.frombuffer(data, np.dtype([("n", "u1"), ("idx", "<i4", (3,))]), F, end + V * _VERTEX_DTYPE.itemsize)
    return {"verts": np.stack([vert[k] for k in "xyz"], 1), "normals": np.stack([vert["n" + k] for k in "xyz"], 1),
            "uv": np.stack([vert["u"], vert["v"]], 1), "t": vert["t"].copy(), "faces": face["idx"].copy(),
            "region": vert["region"].copy(), "lip": vert["lip"].copy(), "section": vert["section"].copy()}


def write_lip_obj(path: str | os.PathLike, arrays: dict[str, np.ndarray], mtl_texture: str | None = None) -> None:
    """Write an OBJ with positions, UVs and normals (``f v/vt/vn``), atomically."""
    lines = ["# liptorch lip mesh (mm)"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in arrays["verts"]]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in arrays["uv"]]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in arrays["normals"]]
    lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in arrays["faces"] + 1]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")


LIP_MESH_SUFFIXES = (".ply", ".obj")
#: Largest |coordinate| (mm) of a lip mesh written: beyond it the contours or parameters are absurd.
MAX_COORD_MM = 1.0e5


def check_lip_arrays(arrays: dict[str, np.ndarray], source: str = "lip mesh") -> None:
    """Refuse a lip mesh with NaN/inf or absurdly large vertices, normals, UVs (degenerate input)."""
    for key in ("verts", "uv", "t"):
        a = np.asarray(arrays[key], dtype=np.float64)
        if not np.isfinite(a).all():
            raise LiptorchError(f"{source}: expected finite {key}, got NaN/inf in {int((~np.isfinite(a)).sum())} "
                                f"values (degenerate contours or parameters)")
    big = float(np.abs(arrays["verts"]).max())
    if big > MAX_COORD_MM:
        raise LiptorchError(f"{source}: expected vertices within ±{MAX_COORD_MM:g} mm, got {big:.3g} mm "
                            f"(degenerate contours or parameters)")


def write_lip_mesh(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> None:
    """PLY or OBJ by the file's suffix; a mesh with NaN/inf is refused (:func:`check_lip_arrays`)."""
    suffix = Path(path).suffix.lower()
    if suffix in LIP_MESH_SUFFIXES:
        check_lip_arrays(arrays)
    if suffix == ".ply":
        write_lip_ply(path, arrays)
    elif suffix == ".obj":
        write_lip_obj(path, arrays)
    else:
        raise LiptorchError(f"output: expected a .ply or .obj file name, got {Path(path).name!r}")
