"""Reading scans and meshes: triangle meshes (PLY/OBJ/STL/OFF) and cylindrical range images (.npz).

Mesh files are checked before and after parsing, so a malformed file is a one-line
:class:`~liptorch.errors.ScanError` naming it, never a traceback or a silent wrap-around:

- before: the suffix (``.ply .obj .stl .off``), the file size (at most :data:`MAX_FILE_BYTES`),
  OBJ/OFF/ASCII-PLY text must be UTF-8, a PLY header's element counts must fit the file's size
  (a header claiming 10^11 vertices in a small file is refused before anything is allocated)
  and stay within :data:`MAX_VERTICES` / :data:`MAX_FACES`;
- after: at least one triangle; vertices (V, 3) finite and within :data:`MAX_COORD_MM` of the
  origin (in mm, i.e. after ``units``; 1e30 coordinates are a units or export mistake);
  face indices within 0..V-1 (a negative index would silently wrap around in numpy); and
  a non-zero total surface area.

Material and texture files an OBJ names are never opened (the file is parsed from memory).
"""
from __future__ import annotations

import io
import logging
import os
import re
import struct
import warnings
from pathlib import Path

import numpy as np
import trimesh

from ..geometry.contours import UNITS
from ..errors import ScanError
from ..io.text import read_bytes

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off")
#: Largest mesh file read (bytes).
MAX_FILE_BYTES = 512 << 20
#: Largest vertex and face counts of a mesh (a head scan has about 10^5).
MAX_VERTICES = 20_000_000
MAX_FACES = 40_000_000
#: Largest |coordinate| (mm) of a mesh vertex.
MAX_COORD_MM = 1.0e6
#: What trimesh's parsers raise on malformed input.
MESH_READ_ERRORS = (ValueError, KeyError, IndexError, TypeError, AttributeError, struct.error, EOFError,
                    OSError, NotImplementedError, ImportError, OverflowError, AssertionError, RecursionError)

_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


#: what ``--units`` of the commands that read a mesh accepts (``auto``: :func:`guess_units`)
MESH_UNITS = ("auto", "mm", "cm", "m")

#: below this largest bounding-box extent (in the file's numbers) a face or mouth mesh is in
#: metres, below :data:`CM_BELOW` in centimetres (a face is 100–300 mm across, a mouth 40–80)
M_BELOW, CM_BELOW = 1.5, 35.0


def guess_units(verts: np.ndarray) -> str:
    """``m``, ``cm`` or ``mm``: the units a face or mouth mesh's vertices ``(V, 3)`` are in,
    from the largest extent of their bounding box (:data:`M_BELOW`, :data:`CM_BELOW`)."""
    extent = float(np.ptp(np.asarray(verts, dtype=np.float64), axis=0).max()) if len(verts) else 0.0
    return "m" if extent < M_BELOW else "cm" if extent < CM_BELOW else "mm"


def _check_units(units) -> None:
    if not isinstance(units, str) or units not in MESH_UNITS:
        raise ScanError(f"units: expected one of {', '.join(MESH_UNITS)}, got {units!r}")


def load_scan(path: str | os.PathLike, units: str = "mm",
              refuse_metres: bool = False) -> trimesh.Trimesh:
    """A scan as a triangle mesh in mm.

    ``.ply``/``.obj``/``.stl``/``.off``: read with :func:`read_mesh` (``units`` says what the
    file's numbers are, ``auto`` guesses; ``refuse_metres`` as there); ``.npz``: a range image
    with ``r`` (Nθ, Nz), ``theta``, ``z``, ``axis`` (its own ``units``), triangulated with cuts
    at depth jumps.
    """
    path = Path(path)
    _check_units(units)
    if path.suffix.lower() == ".npz":
        from ..io.rangeimage import load_range_image

        if not path.exists():
            raise ScanError(f"scan: file not found: {path}")
        mesh = load_range_image(path).to_mesh()
        check_mesh_arrays(np.asarray(mesh.vertices), np.asarray(mesh.faces), f"scan {path.name}")
    else:
        mesh = read_mesh(path, "scan", units, refuse_metres)
    return mesh


def read_mesh(path: str | os.PathLike, what: str = "mesh", units: str = "mm",
              refuse_metres: bool = False) -> trimesh.Trimesh:
    """Read and check a triangle mesh file (see the module docstring) → Trimesh in mm.

    ``what`` names the file in messages (``scan``, ``mesh``).  ``units``: ``mm``, ``cm``, ``m``
    or ``auto`` (:func:`guess_units`, logged).  ``refuse_metres`` (the CLI, when ``--units``
    was not given): a mesh read as mm that looks like metres is a ScanError saying so and
    how to say its units, instead of a mesh a thousand times too small.
    """
    path = Path(path)
    label = f"{what} {path}"
    _check_units(units)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ScanError(f"{label}: expected a mesh file ending in {' '.join(MESH_SUFFIXES)}, got {path.name!r}")
    data = read_bytes(path, label, ScanError, MAX_FILE_BYTES, kind="mesh file")
    if not data.strip():
        raise ScanError(f"{label}: expected a mesh, got an empty file")
    if suffix == ".ply":
        _check_ply_header(data, label)
    elif suffix in (".obj", ".off") or (suffix == ".stl" and data[:5].lower() == b"solid"):
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScanError(f"{label}: expected UTF-8 text, got bytes that are not "
                            f"(byte {exc.start}: {data[exc.start:exc.start + 1]!r})") from None
    elif suffix == ".stl" and len(data) >= 84:  # binary STL: 80-byte header, count, 50 bytes a triangle
        n = int.from_bytes(data[80:84], "little")
        if n > MAX_FACES or 84 + 50 * n > len(data):
            raise ScanError(f"{label}: its header declares {n} triangles, which a file of {len(data)} bytes "
                            f"cannot hold (or more than {MAX_FACES})")
    try:
        with warnings.catch_warnings():  # numpy's cast warnings on garbage: the checks below report it
            warnings.simplefilter("ignore")
            mesh = trimesh.load(io.BytesIO(data), file_type=suffix[1:], force="mesh", process=False)
    except MESH_READ_ERRORS as exc:
        msg = " ".join(str(exc).split())[:160]
        raise ScanError(f"{label}: could not be read as a mesh ({type(exc).__name__}: {msg})") from None
    if not isinstance(mesh, trimesh.Trimesh):
        raise ScanError(f"{label}: expected a triangle mesh, got {type(mesh).__name__}")
    try:
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces)
    except (ValueError, TypeError) as exc:
        raise ScanError(f"{label}: expected numeric vertices and faces ({exc})") from None
    if units == "auto" or refuse_metres:
        with np.errstate(all="ignore"):
            guess = guess_units(verts) if np.isfinite(verts).all() and len(verts) else "mm"
        if units == "auto":
            units = guess
            log.info("%s: read as %s (its extent; --units says otherwise)", label, units)
        elif units == "mm" and guess == "m":
            extent = float(np.ptp(verts, axis=0).max())
            raise ScanError(f"{label}: looks like metres ({extent:.3g} across, a face is 100-300 "
                            f"mm): say --units m (or --units auto), got --units mm (the default)")
    with np.errstate(all="ignore"):  # overflow to inf is reported by the check
        verts = verts * UNITS[units]
        check_mesh_arrays(verts, faces, label)
    return trimesh.Trimesh(verts, faces.astype(np.int64), process=False)


def _check_ply_header(data: bytes, label: str) -> None:
    end = data.find(b"end_header", 0, 1 << 16)
    if not data.startswith(b"ply") or end < 0:
        raise ScanError(f"{label}: expected a PLY header ('ply' ... 'end_header' within 64 KiB)")
    try:
        header = data[:end].decode("ascii")
    except UnicodeDecodeError:
        raise ScanError(f"{label}: expected an ASCII PLY header, got other bytes") from None
    body = len(data) - end - len(b"end_header")
    fmt = re.search(r"^format\s+(\S+)", header, re.M)
    if fmt is None or fmt.group(1) not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ScanError(f"{label}: expected 'format ascii|binary_little_endian|binary_big_endian 1.0' in "
                        f"its header, got {fmt.group(1) if fmt else 'none'!r}")
    binary = fmt.group(1) != "ascii"
    need = 0
    counts: dict[str, int] = {}
    current = None
    for line in header.splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "element":
            if len(parts) != 3 or not parts[2].isdigit():
                raise ScanError(f"{label}: expected 'element NAME COUNT' in its header, got {line.strip()[:60]!r}")
            current = parts[1]
            counts[current] = int(parts[2])
            need += counts[current] * (0 if binary else 2)  # an ASCII row is at least 2 bytes
        elif parts[0] == "property" and current is not None and binary:
            if len(parts) >= 2 and parts[1] == "list":
                size = _PLY_SIZES.get(parts[2] if len(parts) > 2 else "", 1)  # the count, at least
            else:
                size = _PLY_SIZES.get(parts[1] if len(parts) > 1 else "", 1)
            need += counts[current] * size
    if not binary:
        try:
            data[end:].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScanError(f"{label}: expected an ASCII PLY body, got bytes that are not text "
                            f"(byte {end + exc.start})") from None
    nv, nf = counts.get("vertex", 0), counts.get("face", 0)
    if nv > MAX_VERTICES or nf > MAX_FACES:
        raise ScanError(f"{label}: its header declares {nv} vertices and {nf} faces, more than the limits "
                        f"of {MAX_VERTICES} and {MAX_FACES}")
    if need > body:
        raise ScanError(f"{label}: its header declares {nv} vertices and {nf} faces, which the "
                        f"{body} bytes after the header cannot hold (truncated, or a corrupt header)")


def check_mesh_arrays(verts: np.ndarray, faces: np.ndarray, label: str = "mesh") -> None:
    """Check vertices (V, 3) mm and triangles (F, 3) of a mesh (see the module docstring)."""
    if verts.ndim != 2 or verts.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ScanError(f"{label}: expected vertices (V, 3) and triangles (F, 3), got {verts.shape} and {faces.shape}")
    if len(verts) == 0 or len(faces) == 0:
        raise ScanError(f"{label}: expected a mesh with triangles, got {len(verts)} vertices and "
                        f"{len(faces)} triangles")
    if len(verts) > MAX_VERTICES or len(faces) > MAX_FACES:
        raise ScanError(f"{label}: expected at most {MAX_VERTICES} vertices and {MAX_FACES} triangles, "
                        f"got {len(verts)} and {len(faces)}")
    bad = ~np.isfinite(verts).all(1)
    if bad.any():
        raise ScanError(f"{label}: expected finite vertex coordinates, got NaN/inf in {int(bad.sum())} vertices "
                        f"(first: {int(np.flatnonzero(bad)[0])})")
    big = float(np.abs(verts).max())
    if big > MAX_COORD_MM:
        raise ScanError(f"{label}: expected vertex coordinates within ±{MAX_COORD_MM:g} mm, got {big:.3g} "
                        f"(wrong units?)")
    if not np.issubdtype(faces.dtype, np.integer):
        raise ScanError(f"{label}: expected integer face indices, got dtype {faces.dtype}")
    lo, hi = int(faces.min()), int(faces.max())
    if lo < 0 or hi >= len(verts):
        raise ScanError(f"{label}: expected face vertex indices in 0..{len(verts) - 1}, got {lo}..{hi}")
    if not (_any_area(verts, faces[:1024]) or _any_area(verts, faces)):  # the first triangles decide, as a rule
        raise ScanError(f"{label}: expected triangles with a surface, got {len(faces)} triangles of zero area")


def _any_area(verts: np.ndarray, faces: np.ndarray) -> bool:
    """Whether any of the triangles (F, 3) over verts (V, 3) has a non-zero area."""
    tri = verts[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return float(area.sum()) > 0


def check_scan(mesh: trimesh.Trimesh, name: str = "scan") -> None:
    """Check a scan mesh in memory (:func:`check_mesh_arrays`)."""
    if not isinstance(mesh, trimesh.Trimesh):
        raise ScanError(f"{name}: expected a trimesh.Trimesh, got {type(mesh).__name__}")
    check_mesh_arrays(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), name)
