"""Posture sets: one speaker's face in P postures, the training data of the motion model.

A data type several stages exchange (the ICT and synthetic sources make it, the motion model
reads it), so it lives in the bottom layer; the ICT posture sampling is
:mod:`liptorch.motion.postures`.

In this module (and in the ``liptorch-postures/1`` file) **P counts postures**; V is the number of
vertices of the face mesh, E the number of expression blendshapes, F the number of triangles.
(In :mod:`liptorch.motion.pca` P counts PCA components.)

File format ``liptorch-postures/1`` (``.npz``, written with :func:`numpy.savez`, no pickles):

=====================  ==================  =====================================================
key                    shape, dtype        meaning
=====================  ==================  =====================================================
``format``             () str              ``"liptorch-postures/1"``
``verts``              (P, V, 3) float32   the face in each posture, mm (all mesh regions)
``faces``              (F, 3) int32        triangles over vertices 0..V-1
``axis``               (3, 3) float64      rows: scanner axis origin, direction, front (mm)
``outer_upper``        (n,) int32          lip contour vertex paths, conventions of
``outer_lower``        (n,) int32          :meth:`liptorch.sources.ict.ICTModel.lip_paths`: the outer
``inner_upper``        (n,) int32          ones run from the speaker's right corner to the left
``inner_lower``        (n,) int32          one and share their first and last vertex
``expr_weights``       (P, E) float32      expression weights of each posture ((P, 0): unknown)
``face_region``        (2,) int64          [start, stop) vertex range of the scanned face
``regions``            (R, 2) int64        [start, stop) vertex ranges of ``region_names``
``region_names``       (R,) str            e.g. face, head_neck, mouth_socket, gums_tongue, teeth
``neutral``            (V, 3) float32      ICT speakers only: the speaker's neutral face, mm
``expression_modes``   (E, V, 3) float32   ICT speakers only: blendshape deltas, mm
``expression_names``   (E,) str            ICT speakers only: ARKit names (``jawOpen``, ...)
``posture_names``      (P,) str            optional: a name per posture, ``""`` for a random
                                           one, ``viseme:<key>`` for a viseme target
                                           (``liptorch postures --visemes``)
``posture_weights``    (P,) float64        optional: the weight of each posture in the motion
                                           PCA (> 0; absent: all 1)
=====================  ==================  =====================================================

ICT posture sets made with the smooth outer contours (the default of ``liptorch postures``;
:mod:`liptorch.sources.ict.smoothpaths`) hold more vertices than the mesh's triangles use: after
the model's vertices come the smooth contour points, each on a mesh edge, which no triangle
uses; ``outer_upper``/``outer_lower`` index them (corner vertex, points, corner vertex), and
``verts``, ``neutral`` and ``expression_modes`` have their rows.  ``--raw-contours`` sets hold
the edge paths of the mesh instead.

``neutral``, ``expression_modes`` and ``expression_names`` come together or not at all; with
them an ARKit weight vector ``e: (E,)`` gives the face ``neutral + Σ e_j expression_modes[j]``
(:func:`liptorch.motion.sequences.arkit_to_coeffs`).  The full mesh is kept (teeth and tongue are needed
by the renderer); select the scanned face with ``verts[:, face_region[0]:face_region[1]]``.
Files written before ``posture_names`` / ``posture_weights`` existed load with every posture
unnamed and of weight 1.

Size: 200 postures of the 21,451-vertex ICT mesh are 51 MB of ``verts`` plus 14 MB of
``expression_modes``; the file is not compressed (loading speed matters more).
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from ..errors import FrameInputError
from .outputs import atomic_path
from .npzsafe import check_array, check_format, check_index_range, check_keys, open_npz

log = logging.getLogger(__name__)

__all__ = ["POSTURES_FORMAT", "PATH_KEYS", "VISEME_PREFIX", "PostureSet", "validate_postures", "save_postures", "load_postures"]

POSTURES_FORMAT = "liptorch-postures/1"
#: Largest ``verts`` array of a posture set (float32): 2 GiB, e.g. 8342 postures of the
#: 21,451-vertex ICT face (a posture file must stay readable within the npz cap of
#: :mod:`liptorch.io.npzsafe`).
MAX_POSTURES_BYTES = 2 << 30
PATH_KEYS = ("outer_upper", "outer_lower", "inner_upper", "inner_lower")
ICT_EXTRA_KEYS = ("neutral", "expression_modes", "expression_names")
#: the name prefix of a viseme target posture (``viseme:bilabial``, ``viseme:phone:UW1``)
VISEME_PREFIX = "viseme:"
#: largest posture weight accepted (a weight is a posture's multiplicity in the PCA)
MAX_POSTURE_WEIGHT = 1e6


# --------------------------------------------------------------------------------------------
# the posture set
# --------------------------------------------------------------------------------------------

@dataclass
class PostureSet:
    """One speaker's face in P postures (fields as the file keys, see the module docstring).

    * ``verts: (P, V, 3) float32`` mm; ``faces: (F, 3) int32``;
    * ``axis: (3, 3) float64`` rows origin, direction, front;
    * ``outer_upper``, ``outer_lower``, ``inner_upper``, ``inner_lower``: ``(n,) int32`` vertex
      index paths (:attr:`paths` gives them as a dict);
    * ``expr_weights: (P, E) float32`` (``(P, 0)`` if unknown);
    * ``face_region: (start, stop)``; ``regions: {name: (start, stop)}``;
    * ICT speakers: ``neutral: (V, 3) float32`` mm, ``expression_modes: (E, V, 3) float32`` mm
      deltas, ``expression_names: list[str]`` (length E); otherwise None / None / [];
    * ``posture_names: list[str]`` (length P, ``""`` unnamed; ``[]``: all unnamed) and
      ``posture_weights: (P,) float64`` PCA weights (None: all 1).
    """

    verts: np.ndarray
    faces: np.ndarray
    axis: np.ndarray
    outer_upper: np.ndarray
    outer_lower: np.ndarray
    inner_upper: np.ndarray
    inner_lower: np.ndarray
    expr_weights: np.ndarray
    face_region: tuple[int, int]
    regions: dict[str, tuple[int, int]] = field(default_factory=dict)
    neutral: np.ndarray | None = None
    expression_modes: np.ndarray | None = None
    expression_names: list[str] = field(default_factory=list)
    posture_names: list[str] = field(default_factory=list)
    posture_weights: np.ndarray | None = None

    @property
    def n_postures(self) -> int:
        return int(self.verts.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.verts.shape[1])

    @property
    def paths(self) -> dict[str, np.ndarray]:
        """The four contour vertex paths ``{key: (n,) int32}``."""
        return {k: getattr(self, k) for k in PATH_KEYS}

    @property
    def has_expression_modes(self) -> bool:
        return self.expression_modes is not None

    @property
    def names(self) -> list[str]:
        """``posture_names``, ``""`` for every posture when there are none."""
        return list(self.posture_names) if self.posture_names else [""] * self.n_postures

    @property
    def weights(self) -> np.ndarray:
        """``(P,) float64`` PCA weights (all 1 when the set has none)."""
        if self.posture_weights is None:
            return np.ones(self.n_postures)
        return np.asarray(self.posture_weights, dtype=np.float64)

    def viseme_indices(self) -> np.ndarray:
        """``(C,) int64`` indices of the viseme postures (names ``viseme:...``)."""
        return np.array([i for i, n in enumerate(self.names) if n.startswith(VISEME_PREFIX)],
                        dtype=np.int64)

    def contour_vertices(self) -> np.ndarray:
        """Sorted unique vertex indices ``(n,) int64`` of the four contour paths."""
        return np.unique(np.concatenate([np.asarray(p, dtype=np.int64) for p in self.paths.values()]))


# --------------------------------------------------------------------------------------------
# validation helpers of the posture paths and regions (shared with liptorch.motion.pca and the frames file);
# the generic npz validators are in liptorch.io.npzsafe
# --------------------------------------------------------------------------------------------

def check_paths(source: str, paths: Mapping[str, np.ndarray], n_vertices: int) -> dict:
    """Validate the four contour paths; returns them as ``{key: (n,) int64}``."""
    out = {}
    for k in PATH_KEYS:
        p = check_array(source, k, paths[k], (None,), "int")
        if len(p) < 2:
            raise FrameInputError(f"{source}: {k} must have at least 2 vertices, got {len(p)}")
        check_index_range(source, k, p, n_vertices)
        out[k] = p.astype(np.int64)
    ou, ol = out["outer_upper"], out["outer_lower"]
    if ou[0] != ol[0] or ou[-1] != ol[-1]:
        raise FrameInputError(f"{source}: outer_upper and outer_lower must share their first and "
                              f"last vertex, got {int(ou[0])}..{int(ou[-1])} and "
                              f"{int(ol[0])}..{int(ol[-1])}")
    return out


def check_regions(source: str, face_region, regions: Mapping, n_vertices: int) -> None:
    fr = check_array(source, "face_region", np.asarray(face_region), (2,), "int")
    if not 0 <= int(fr[0]) < int(fr[1]) <= n_vertices:
        raise FrameInputError(f"{source}: face_region must be [start, stop) within 0..{n_vertices}, "
                              f"got [{int(fr[0])}, {int(fr[1])})")
    for name, (a, b) in regions.items():
        if not 0 <= int(a) < int(b) <= n_vertices:
            raise FrameInputError(f"{source}: regions[{name!r}] must be [start, stop) within "
                                  f"0..{n_vertices}, got [{int(a)}, {int(b)})")


def check_ict_extras(source: str, values: Mapping, n_vertices: int):
    """Validate neutral / expression_modes / expression_names (all or none present).

    Returns ``(neutral (V, 3) float32 | None, expression_modes (E, V, 3) float32 | None,
    expression_names list[str])``.
    """
    present = [k for k in ICT_EXTRA_KEYS if values.get(k) is not None
               and not (k == "expression_names" and np.asarray(values[k]).size == 0)]
    if not present:
        return None, None, []
    if len(present) != len(ICT_EXTRA_KEYS):
        raise FrameInputError(f"{source}: {list(ICT_EXTRA_KEYS)} must come together, got only "
                              f"{present}")
    neutral = check_array(source, "neutral", values["neutral"], (n_vertices, 3))
    modes = check_array(source, "expression_modes", values["expression_modes"],
                        (None, n_vertices, 3))
    names = [str(s) for s in np.asarray(values["expression_names"]).reshape(-1)]
    if len(names) != modes.shape[0] or len(set(names)) != len(names):
        raise FrameInputError(f"{source}: expression_names must be {modes.shape[0]} distinct "
                              f"names, got {len(names)} ({len(set(names))} distinct)")
    return neutral.astype(np.float32), modes.astype(np.float32), names


#: Mouth widths (distance of the two mouth corners) a face in millimetres has.
MOUTH_WIDTH_MM = (10.0, 150.0)


def check_mouth_width(source: str, name: str, verts: np.ndarray, outer_upper: np.ndarray) -> None:
    """Units sanity: the mouth width of every face ``verts: (P, V, 3)`` or ``(V, 3)`` mm (the
    distance of the corner vertices, the ends of ``outer_upper``) must lie in
    :data:`MOUTH_WIDTH_MM`; a face in metres or centimetres, or scaled, is refused."""
    v = verts[None] if verts.ndim == 2 else verts
    a, b = int(outer_upper[0]), int(outer_upper[-1])
    width = np.linalg.norm(v[:, a].astype(np.float64) - v[:, b].astype(np.float64), axis=-1)
    lo, hi = MOUTH_WIDTH_MM
    bad = ~((width >= lo) & (width <= hi))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        where = f" of posture {i}" if verts.ndim == 3 else ""
        raise FrameInputError(f"{source}: {name}{where} has a mouth {width[i]:.6g} mm wide "
                              f"(corner vertices {a} and {b}), expected {lo:g} to {hi:g} mm: "
                              f"not in millimetres?")


def regions_arrays(regions: Mapping[str, tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    names = list(regions)
    ranges = np.array([regions[n] for n in names], dtype=np.int64).reshape(-1, 2)
    return ranges, np.array(names, dtype=np.str_)


def regions_from_arrays(source: str, ranges, names) -> dict[str, tuple[int, int]]:
    r = check_array(source, "regions", ranges, (None, 2), "int")
    n = [str(s) for s in np.asarray(names).reshape(-1)]
    if len(n) != len(r):
        raise FrameInputError(f"{source}: region_names must have {len(r)} entries, got {len(n)}")
    return {name: (int(a), int(b)) for name, (a, b) in zip(n, r)}


# --------------------------------------------------------------------------------------------
# validation, saving, loading
# --------------------------------------------------------------------------------------------

def validate_postures(ps: PostureSet, source: str = "postures") -> PostureSet:
    """Check a :class:`PostureSet`; returns it with canonical dtypes.  FrameInputError on error."""
    verts = check_array(source, "verts", ps.verts, (None, None, 3))
    n_p, n_v = verts.shape[:2]
    if n_p < 1 or n_v < 1:
        raise FrameInputError(f"{source}: verts must hold at least 1 posture of at least 1 vertex, "
                              f"got shape {verts.shape}")
    faces = check_array(source, "faces", ps.faces, (None, 3), "int")
    check_index_range(source, "faces", faces, n_v)
    axis = check_array(source, "axis", ps.axis, (3, 3))
    paths = check_paths(source, ps.paths, n_v)
    check_mouth_width(source, "verts", verts, paths["outer_upper"])
    ew = check_array(source, "expr_weights", ps.expr_weights, (n_p, None))
    check_regions(source, ps.face_region, ps.regions, n_v)
    neutral, modes, expr_names = check_ict_extras(
        source, {"neutral": ps.neutral, "expression_modes": ps.expression_modes,
                 "expression_names": ps.expression_names}, n_v)
    if neutral is not None:
        check_mouth_width(source, "neutral", neutral, paths["outer_upper"])
    if modes is not None and ew.shape[1] not in (0, modes.shape[0]):
        raise FrameInputError(f"{source}: expr_weights must have {modes.shape[0]} columns (one per "
                              f"expression name) or 0, got {ew.shape[1]}")
    posture_names, weights = check_posture_labels(source, ps.posture_names, ps.posture_weights,
                                                  n_p)
    return PostureSet(
        verts=verts.astype(np.float32, copy=False), faces=faces.astype(np.int32, copy=False),
        axis=axis.astype(np.float64), **{k: paths[k].astype(np.int32) for k in PATH_KEYS},
        expr_weights=ew.astype(np.float32, copy=False),
        face_region=(int(ps.face_region[0]), int(ps.face_region[1])),
        regions={str(k): (int(a), int(b)) for k, (a, b) in ps.regions.items()},
        neutral=neutral, expression_modes=modes, expression_names=expr_names,
        posture_names=posture_names, posture_weights=weights)


def check_posture_labels(source: str, names, weights, n_postures: int):
    """Validate ``posture_names`` (P names or none) and ``posture_weights`` ((P,) or None);
    returns ``(list[str], (P,) float64 | None)``."""
    out_names: list[str] = []
    a = np.asarray([] if names is None else names)
    if a.size or a.ndim != 1:
        if a.dtype.kind not in "US":
            raise FrameInputError(f"{source}: posture_names must be strings, got dtype {a.dtype}")
        out_names = [str(s) for s in a.reshape(-1)]
        if a.ndim != 1 or len(out_names) != n_postures:
            raise FrameInputError(f"{source}: posture_names must have one name per posture "
                                  f"({n_postures}), got shape {a.shape}")
        named = [n for n in out_names if n]
        if len(set(named)) != len(named):
            dup = next(n for n in named if named.count(n) > 1)
            raise FrameInputError(f"{source}: posture_names must be distinct, got {dup!r} twice")
    out_w = None
    if weights is not None:
        w = check_array(source, "posture_weights", weights, (n_postures,))
        bad = ~((w > 0) & (w <= MAX_POSTURE_WEIGHT))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise FrameInputError(f"{source}: posture_weights[{i}] must be in (0, "
                                  f"{MAX_POSTURE_WEIGHT:g}], got {float(w[i]):.6g}")
        out_w = w.astype(np.float64)
    return out_names, out_w


def save_postures(ps: PostureSet, path: str | os.PathLike) -> Path:
    """Write ``ps`` as a ``liptorch-postures/1`` npz file (atomically); returns the path."""
    path = Path(path)
    ps = validate_postures(ps, "postures")
    ranges, names = regions_arrays(ps.regions)
    arrays = dict(
        format=np.array(POSTURES_FORMAT), verts=ps.verts, faces=ps.faces, axis=ps.axis,
        **ps.paths, expr_weights=ps.expr_weights,
        face_region=np.asarray(ps.face_region, dtype=np.int64), regions=ranges,
        region_names=names)
    if ps.has_expression_modes:
        arrays.update(neutral=ps.neutral, expression_modes=ps.expression_modes,
                      expression_names=np.array(ps.expression_names, dtype=np.str_))
    if ps.posture_names:
        arrays["posture_names"] = np.array(ps.posture_names, dtype=np.str_)
    if ps.posture_weights is not None:
        arrays["posture_weights"] = ps.posture_weights
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)
    log.info("wrote %s: %d postures of %d vertices", path, ps.n_postures, ps.n_vertices)
    return path


POSTURE_KEYS = ("format", "verts", "faces", "axis", *PATH_KEYS, "expr_weights", "face_region",
                "regions", "region_names")


def load_postures(path: str | os.PathLike) -> PostureSet:
    """Read and validate a ``liptorch-postures/1`` file (one-line FrameInputError on error)."""
    source = f"postures file {Path(path)}"
    with open_npz(path, "postures") as data:
        check_format(source, data, POSTURES_FORMAT)
        check_keys(source, data.files, POSTURE_KEYS)
        values = {k: data[k] for k in data.files}
    regions = regions_from_arrays(source, values["regions"], values["region_names"])
    fr = check_array(source, "face_region", values["face_region"], (2,), "int")
    ps = PostureSet(
        verts=values["verts"], faces=values["faces"], axis=values["axis"],
        **{k: values[k] for k in PATH_KEYS}, expr_weights=values["expr_weights"],
        face_region=(int(fr[0]), int(fr[1])), regions=regions,
        neutral=values.get("neutral"), expression_modes=values.get("expression_modes"),
        expression_names=[str(s) for s in np.asarray(values["expression_names"]).reshape(-1)]
        if "expression_names" in values else [],
        posture_names=values.get("posture_names"), posture_weights=values.get("posture_weights"))
    return validate_postures(ps, source)
