"""ICT Face Model: its constants (names, regions, landmarks) and the OBJ parser."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ...errors import ScanError

__all__ = ["ICT_EXPRESSION_NAMES", "ICT_LIGHT_LANDMARKS68", "ICT_LIGHT_REGIONS", "LIP_LANDMARK_SEQUENCES", "CONTOUR_FORMAT", "read_obj"]


CM_TO_MM = 10.0


CONTOUR_FORMAT = "liptorch-contours/1"


CONTOUR_KEYS = ("outer_upper", "outer_lower", "inner_upper", "inner_lower")


#: Landmark order of each lip contour path (Multi-PIE numbering).
LIP_LANDMARK_SEQUENCES: dict[str, tuple[int, ...]] = {
    "outer_upper": (48, 49, 50, 51, 52, 53, 54),
    "outer_lower": (48, 59, 58, 57, 56, 55, 54),
    "inner_upper": (60, 61, 62, 63, 64),
    "inner_lower": (60, 67, 66, 65, 64),
}


#: The 53 ARKit blendshape names of ICT-FaceKit, in the order of its ``vertex_indices.json``.
ICT_EXPRESSION_NAMES: tuple[str, ...] = (
    "browDown_L", "browDown_R", "browInnerUp_L", "browInnerUp_R", "browOuterUp_L",
    "browOuterUp_R", "cheekPuff_L", "cheekPuff_R", "cheekSquint_L", "cheekSquint_R",
    "eyeBlink_L", "eyeBlink_R", "eyeLookDown_L", "eyeLookDown_R", "eyeLookIn_L",
    "eyeLookIn_R", "eyeLookOut_L", "eyeLookOut_R", "eyeLookUp_L", "eyeLookUp_R",
    "eyeSquint_L", "eyeSquint_R", "eyeWide_L", "eyeWide_R", "jawForward", "jawLeft",
    "jawOpen", "jawRight", "mouthClose", "mouthDimple_L", "mouthDimple_R", "mouthFrown_L",
    "mouthFrown_R", "mouthFunnel", "mouthLeft", "mouthLowerDown_L", "mouthLowerDown_R",
    "mouthPress_L", "mouthPress_R", "mouthPucker", "mouthRight", "mouthRollLower",
    "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthSmile_L", "mouthSmile_R",
    "mouthStretch_L", "mouthStretch_R", "mouthUpperUp_L", "mouthUpperUp_R", "noseSneer_L",
    "noseSneer_R",
)


#: Multi-PIE 68 landmark vertex indices of the packed ICT Face Model Light (21,451 vertices).
ICT_LIGHT_LANDMARKS68: tuple[int, ...] = (
    1225, 1888, 1052, 367, 1719, 1722, 2199, 1447, 966, 3661, 4390, 3927, 3924, 2608, 3272,
    4088, 3443, 268, 493, 1914, 2044, 1401, 3615, 4240, 4114, 2734, 2509, 978, 4527, 4942,
    4857, 1140, 2075, 1147, 4269, 3360, 1507, 1542, 1537, 1528, 1518, 1511, 3742, 3751, 3756,
    3721, 3725, 3732, 5708, 5695, 2081, 0, 4275, 6200, 6213, 6346, 6461, 5518, 5957, 5841,
    5702, 5711, 5533, 6216, 6207, 6470, 5517, 5966,
)


#: [start, stop) vertex ranges of the ICT Face Model Light regions (vertices 13294..14061
#: are the eye sockets, which have no region name here).
ICT_LIGHT_REGIONS: dict[str, tuple[int, int]] = {
    "face": (0, 9409),
    "head_neck": (9409, 11248),
    "mouth_socket": (11248, 13294),
    "gums_tongue": (14062, 17039),
    "teeth": (17039, 21451),
}


# --------------------------------------------------------------------------------------------
# OBJ reading
# --------------------------------------------------------------------------------------------

def read_obj(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read the geometry of a Wavefront OBJ file, keeping the vertex order of its ``v`` lines.

    Returns ``(verts, faces)``: ``verts (V, 3) float32`` as written in the file and
    ``faces (F, 3) int64``; polygons (the ICT quads) are split into a triangle fan
    ``(a, b, c), (a, c, d)``.  Texture and normal indices are ignored.

    trimesh's OBJ loader is not used on purpose: with ``process=False`` it still re-orders and
    duplicates vertices when faces carry texture coordinates (and returns a Scene for files with
    several ``o`` objects), which would break the one-topology correspondence of the shapes.
    """
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise ScanError(f"OBJ file {path}: cannot be read ({exc.strerror or exc})") from exc
    verts: list[list[float]] = []
    tris: list[tuple[int, int, int]] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        if line.startswith("v "):
            parts = line.split()
            if len(parts) < 4:
                raise ScanError(f"OBJ file {path} line {lineno}: expected 'v x y z', got {line!r}")
            try:
                verts.append([float(parts[1]), float(parts[2]), float(parts[3])])
            except ValueError as exc:
                raise ScanError(
                    f"OBJ file {path} line {lineno}: expected 3 numbers, got {line!r}") from exc
        elif line.startswith("f "):
            parts = line.split()[1:]
            if len(parts) < 3:
                raise ScanError(
                    f"OBJ file {path} line {lineno}: expected a face of >= 3 vertices, got {line!r}")
            try:
                idx = [int(p.split("/", 1)[0]) for p in parts]
            except ValueError as exc:
                raise ScanError(
                    f"OBJ file {path} line {lineno}: bad vertex index in {line!r}") from exc
            nv = len(verts)
            idx = [i - 1 if i > 0 else nv + i for i in idx]  # 1-based; negative = relative
            for k in range(1, len(idx) - 1):
                tris.append((idx[0], idx[k], idx[k + 1]))
    if not verts:
        raise ScanError(f"OBJ file {path}: expected vertices ('v' lines), found none")
    v = np.asarray(verts, dtype=np.float32)
    f = np.asarray(tris, dtype=np.int64).reshape(-1, 3)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ScanError(
            f"OBJ file {path}: face vertex indices must lie in 1..{len(v)}, "
            f"found {int(f.min()) + 1}..{int(f.max()) + 1}")
    return v, f
