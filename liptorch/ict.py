"""The ICT Face Model Light as a source of real lip geometry with a known inside of the mouth.

A laser range scanner sees only the outside of the lips.  The ICT face model (USC ICT-FaceKit,
MIT licence) has a full mouth: the lips roll into a mouth socket with gums, tongue and teeth, so
a posed ICT face gives both a realistic "scan" (the ``face`` region) and the ground truth of the
inner lip surface that a scanner cannot see.

Loading
-------
* :meth:`ICTModel.from_npz` reads the packed ``ict_face_dev.npz`` of this project
  (see ``shared/data/ict/README.md``).
* :meth:`ICTModel.from_facekit` reads an original ICT-FaceKit checkout (its ``FaceXModel/``
  OBJ files).  The OBJ files carry geometry only; landmarks and region ranges come from, in
  order: a ``template=`` packed npz (or :class:`ICTModel`), the checkout's own
  ``FaceXModel/vertex_indices.json`` (``idx_to_landmark_verts``; it has no region ranges), and
  finally the conventions of the packed npz (:data:`ICT_LIGHT_LANDMARKS68`,
  :data:`ICT_LIGHT_REGIONS`), used only when the vertex count fits them.  Note: the public
  ``vertex_indices.json`` describes the full 26,719-vertex model and its landmark numbers do not
  land on the lips of the packed 21,451-vertex geometry, so pass ``template=`` whenever the
  topology is the one of the packed npz.

Units: the model keeps its arrays as loaded (float32, centimetres, ``units == "cm"``); every
function that returns a posed face returns **millimetres** (float64), the unit of liptorch.
The face looks along +z, y is up, x is the speaker's left.

Lip contours
------------
The Multi-PIE landmarks 48..67 are joined by shortest paths along edges of the ``face``
region of the *neutral* mesh (Dijkstra, edge length weights).  The vertex index paths are
computed once per model and evaluated on any posed face:

* ``outer_upper``: 48 -> 49..53 -> 54, ``outer_lower``: 48 -> 59..55 -> 54 (both from the
  speaker's right corner, -x, to the left corner; they share their first and last vertex);
* ``inner_upper``: 60 -> 61..63 -> 64, ``inner_lower``: 60 -> 67..65 -> 64.

In the ICT mesh the inner landmarks sit on the lip margin where the upper and lower lips meet
(the front of the mouth slit, about 0.8 mm apart at the middle of the neutral face).
"""
from __future__ import annotations

import difflib
import json
import logging
import math
import numbers
import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components, dijkstra

from .errors import ConfigError, ScanError
from .fileio import atomic_path

log = logging.getLogger(__name__)

__all__ = [
    "ICTModel",
    "ICT_EXPRESSION_NAMES",
    "ICT_LIGHT_LANDMARKS68",
    "ICT_LIGHT_REGIONS",
    "LIP_LANDMARK_SEQUENCES",
    "CONTOUR_FORMAT",
    "read_obj",
    "scanner_axis",
    "ict_contours",
    "face_mesh",
    "lip_region_mask",
    "lip_masks",
    "write_ict",
]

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


# --------------------------------------------------------------------------------------------
# the model
# --------------------------------------------------------------------------------------------

def _check_array(name: str, arr, shape: tuple, source: str) -> np.ndarray:
    """Check ``arr`` against ``shape`` (None = any size); raise ScanError naming ``name``."""
    a = np.asarray(arr)
    ok = a.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, a.shape))
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ScanError(f"{source}: {name} must have shape {want}, got {a.shape}")
    return a


class ICTModel:
    """A linear ICT face model: neutral + identity modes + expression blendshapes.

    Attributes (as loaded: float32, centimetres):

    * ``faces: (F, 3) int64`` triangles;
    * ``neutral: (V, 3) float32`` the generic neutral face;
    * ``identity_modes: (I, V, 3) float32`` identity PCA modes (deltas), weights ~ N(0, 1);
    * ``expression_modes: (E, V, 3) float32`` ARKit blendshapes (deltas), weights in [0, 1];
    * ``expression_names: list[str]`` (length E);
    * ``identity_names: list[str]`` (length I);
    * ``landmarks68: (68,) int64`` Multi-PIE landmark vertex indices;
    * ``regions: dict[str, tuple[int, int]]`` name -> [start, stop) vertex range;
    * ``units = "cm"``; ``source`` where it was loaded from.
    """

    units = "cm"

    def __init__(self, faces, neutral, identity_modes, expression_modes, expression_names,
                 landmarks68, regions: Mapping[str, Sequence[int]], identity_names=None,
                 source: str = "<arrays>"):
        """Build a model from arrays; shapes as in the class docstring (see :class:`ICTModel`).

        ``regions`` maps a region name to ``(start, stop)``; ``identity_names`` defaults to
        ``identity000..``.  Inconsistent arrays raise :class:`ScanError`.
        """
        self.source = str(source)
        neutral = _check_array("neutral", neutral, (None, 3), self.source)
        n_v = neutral.shape[0]
        faces = _check_array("faces", faces, (None, 3), self.source)
        identity_modes = _check_array("identity_modes", identity_modes, (None, n_v, 3), self.source)
        expression_modes = _check_array(
            "expression_modes", expression_modes, (None, n_v, 3), self.source)
        landmarks68 = _check_array("landmarks68", landmarks68, (68,), self.source)
        if faces.size and (faces.min() < 0 or faces.max() >= n_v):
            raise ScanError(f"{self.source}: faces must index vertices 0..{n_v - 1}, "
                            f"found {int(faces.min())}..{int(faces.max())}")
        if landmarks68.min() < 0 or landmarks68.max() >= n_v:
            raise ScanError(f"{self.source}: landmarks68 must index vertices 0..{n_v - 1}, "
                            f"found {int(landmarks68.min())}..{int(landmarks68.max())}")
        names = [str(s) for s in expression_names]
        if len(names) != expression_modes.shape[0] or len(set(names)) != len(names):
            raise ScanError(f"{self.source}: expression_names must be {expression_modes.shape[0]} "
                            f"distinct names, got {len(names)} ({len(set(names))} distinct)")
        if identity_names is None:
            identity_names = [f"identity{i:03d}" for i in range(identity_modes.shape[0])]
        identity_names = [str(s) for s in identity_names]
        if len(identity_names) != identity_modes.shape[0]:
            raise ScanError(f"{self.source}: identity_names must have {identity_modes.shape[0]} "
                            f"entries, got {len(identity_names)}")
        regs: dict[str, tuple[int, int]] = {}
        for rname, rng in dict(regions).items():
            start, stop = (int(x) for x in rng)
            if not 0 <= start < stop <= n_v:
                raise ScanError(f"{self.source}: region {rname!r} must be a range within "
                                f"0..{n_v}, got [{start}, {stop})")
            regs[str(rname)] = (start, stop)
        if "face" not in regs:
            raise ScanError(f"{self.source}: regions must include 'face', got {sorted(regs)}")

        self.faces = faces.astype(np.int64)
        self.neutral = neutral.astype(np.float32)
        self.identity_modes = identity_modes.astype(np.float32)
        self.expression_modes = expression_modes.astype(np.float32)
        self.expression_names = names
        self.identity_names = identity_names
        self.landmarks68 = landmarks68.astype(np.int64)
        self.regions = regs
        self._name_index = {n: i for i, n in enumerate(names)}
        self._cache: dict = {}

    # ---------------------------------------------------------------- loading
    @classmethod
    def from_npz(cls, path: str | os.PathLike) -> "ICTModel":
        """Load the packed ICT model (``ict_face_dev.npz``, layout in its README)."""
        path = Path(path)
        if not path.is_file():
            raise ScanError(f"ICT model file {path}: not found")
        from .npzsafe import open_npz

        # checked before reading (no pickles, declared sizes, zip bombs, truncated files)
        with open_npz(path, "ICT model", max_bytes=2 << 30, error=ScanError) as data:
            need = ("faces", "neutral", "identity_modes", "expression_modes",
                    "expression_names", "landmarks68", "regions", "region_names")
            missing = [k for k in need if k not in data.files]
            if missing:
                raise ScanError(f"ICT model file {path}: missing arrays {missing}, "
                                f"found {sorted(data.files)}")
            kinds = {"faces": "iu", "landmarks68": "iu", "regions": "iu", "neutral": "f",
                     "identity_modes": "f", "expression_modes": "f", "expression_names": "U",
                     "region_names": "U", "identity_names": "U", "units": "U"}
            for k, kind in kinds.items():
                if k in data.files and data.dtype(k).kind not in kind:
                    raise ScanError(f"ICT model file {path}: {k} must have dtype kind {kind!r}, "
                                    f"got {data.dtype(k)}")
            for k in ("neutral", "identity_modes", "expression_modes"):
                if not np.isfinite(data[k]).all():
                    raise ScanError(f"ICT model file {path}: {k} must be finite, got NaN/inf")
            units = str(data["units"]) if "units" in data.files else "cm"
            if units != "cm":
                raise ScanError(f"ICT model file {path}: units must be 'cm', got {units!r}")
            region_ranges = _check_array("regions", data["regions"], (None, 2), str(path))
            region_names = [str(s) for s in data["region_names"]]
            if len(region_names) != len(region_ranges):
                raise ScanError(f"ICT model file {path}: region_names must have "
                                f"{len(region_ranges)} entries, got {len(region_names)}")
            model = cls(
                faces=data["faces"], neutral=data["neutral"],
                identity_modes=data["identity_modes"], expression_modes=data["expression_modes"],
                expression_names=data["expression_names"], landmarks68=data["landmarks68"],
                regions={n: tuple(r) for n, r in zip(region_names, region_ranges)},
                identity_names=data["identity_names"] if "identity_names" in data.files else None,
                source=str(path))
        log.info("loaded ICT model %s: %d vertices, %d identity, %d expression modes",
                 path, len(model.neutral), len(model.identity_modes), len(model.expression_modes))
        return model

    @classmethod
    def from_facekit(cls, directory: str | os.PathLike,
                     template: "str | os.PathLike | ICTModel | None" = None) -> "ICTModel":
        """Load an ICT-FaceKit checkout: ``FaceXModel/generic_neutral_mesh.obj``,
        ``FaceXModel/identity000.obj``, ``identity001.obj``, ... (consecutive, until the first
        missing number) and one ``FaceXModel/<name>.obj`` per expression.

        ``directory`` is the checkout root or its ``FaceXModel`` folder.  The expression names
        are the checkout's ``vertex_indices.json`` ``"expressions"`` list if present, else the
        template's names, else :data:`ICT_EXPRESSION_NAMES`; every listed OBJ must exist.
        Shapes become deltas from the neutral mesh; quads are split into triangles.
        Landmarks and regions: ``template`` (a packed npz path or an :class:`ICTModel` of the
        same vertex count) > ``vertex_indices.json`` ``idx_to_landmark_verts`` > the packed-npz
        conventions (:data:`ICT_LIGHT_LANDMARKS68`, :data:`ICT_LIGHT_REGIONS`), see the module
        docstring.
        """
        root = Path(directory)
        folder = root / "FaceXModel" if (root / "FaceXModel").is_dir() else root
        neutral_path = folder / "generic_neutral_mesh.obj"
        if not neutral_path.is_file():
            raise ScanError(f"ICT-FaceKit directory {root}: expected "
                            f"FaceXModel/generic_neutral_mesh.obj, not found")
        if template is not None and not isinstance(template, ICTModel):
            template = cls.from_npz(template)
        config: dict = {}
        config_path = folder / "vertex_indices.json"
        if config_path.is_file():
            try:
                config = json.loads(config_path.read_text())
            except (OSError, ValueError) as exc:
                raise ScanError(f"ICT-FaceKit file {config_path}: not readable JSON ({exc})") from exc
            if not isinstance(config, dict):
                raise ScanError(f"ICT-FaceKit file {config_path}: expected a JSON object, "
                                f"got {type(config).__name__}")

        neutral, faces = read_obj(neutral_path)
        n_v = len(neutral)

        def deltas(paths: list[Path]) -> np.ndarray:
            out = np.empty((len(paths), n_v, 3), dtype=np.float32)
            for k, p in enumerate(paths):
                v, _ = read_obj(p)
                if v.shape != neutral.shape:
                    raise ScanError(f"OBJ file {p}: expected {n_v} vertices like "
                                    f"generic_neutral_mesh.obj, got {len(v)}")
                out[k] = v - neutral
            return out

        id_paths = []
        while (folder / f"identity{len(id_paths):03d}.obj").is_file():
            id_paths.append(folder / f"identity{len(id_paths):03d}.obj")
        if "expressions" in config:
            ex_names = [str(s) for s in config["expressions"]]
        elif template is not None:
            ex_names = list(template.expression_names)
        else:
            ex_names = list(ICT_EXPRESSION_NAMES)
        ex_paths = [folder / f"{name}.obj" for name in ex_names]
        for p in ex_paths:
            if not p.is_file():
                raise ScanError(f"ICT-FaceKit directory {folder}: expression file {p.name} "
                                f"not found")

        if template is not None:
            if len(template.neutral) != n_v:
                raise ScanError(f"template {template.source}: expected {n_v} vertices like "
                                f"{neutral_path}, got {len(template.neutral)}")
            landmarks = template.landmarks68
            regions = dict(template.regions)
        else:
            if "idx_to_landmark_verts" in config:
                landmarks = np.asarray(config["idx_to_landmark_verts"], dtype=np.int64)
            elif n_v >= ICT_LIGHT_REGIONS["teeth"][1]:
                landmarks = np.asarray(ICT_LIGHT_LANDMARKS68, dtype=np.int64)
            else:
                raise ScanError(f"ICT-FaceKit directory {folder}: no landmarks (no template, no "
                                f"vertex_indices.json) and {n_v} vertices is too few for the "
                                f"ICT Light conventions ({ICT_LIGHT_REGIONS['teeth'][1]})")
            if n_v < ICT_LIGHT_REGIONS["teeth"][1]:
                raise ScanError(f"ICT-FaceKit directory {folder}: no template given and {n_v} "
                                f"vertices is too few for the ICT Light region ranges "
                                f"({ICT_LIGHT_REGIONS['teeth'][1]}); pass template=")
            regions = dict(ICT_LIGHT_REGIONS)
            log.warning("ICT-FaceKit %s: landmarks from %s, regions from the packed-npz "
                        "conventions; pass template= to be sure they fit this topology", folder,
                        "vertex_indices.json" if "idx_to_landmark_verts" in config
                        else "the packed-npz conventions")
        model = cls(faces=faces, neutral=neutral, identity_modes=deltas(id_paths),
                    expression_modes=deltas(ex_paths), expression_names=ex_names,
                    landmarks68=landmarks, regions=regions,
                    identity_names=[p.stem for p in id_paths], source=str(folder))
        log.info("loaded ICT-FaceKit %s: %d vertices, %d identity, %d expression shapes",
                 folder, n_v, len(id_paths), len(ex_paths))
        return model

    def save_npz(self, path: str | os.PathLike) -> Path:
        """Write the model in the packed layout that :meth:`from_npz` reads (``ict_face_dev.npz``'s
        keys, compressed; atomic).  Packing an ICT-FaceKit checkout once makes later loads take
        a second instead of parsing every OBJ."""
        from .fileio import atomic_path

        path = Path(path)
        names = list(self.regions)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(
                    fh, faces=self.faces.astype(np.int32), neutral=self.neutral,
                    identity_modes=self.identity_modes, identity_names=np.array(self.identity_names),
                    expression_modes=self.expression_modes,
                    expression_names=np.array(self.expression_names),
                    landmarks68=self.landmarks68.astype(np.int32),
                    regions=np.array([self.regions[n] for n in names], dtype=np.int32),
                    region_names=np.array(names), units=np.array(self.units))
        log.info("packed ICT model %s -> %s", self.source, path)
        return path

    # ---------------------------------------------------------------- sizes
    @property
    def n_vertices(self) -> int:
        return int(self.neutral.shape[0])

    @property
    def n_identity(self) -> int:
        return int(self.identity_modes.shape[0])

    @property
    def n_expressions(self) -> int:
        return int(self.expression_modes.shape[0])

    def region_vertices(self, name: str) -> np.ndarray:
        """Vertex indices ``(n,) int64`` of region ``name``."""
        if name not in self.regions:
            raise ConfigError(f"region: expected one of {sorted(self.regions)}, got {name!r}")
        start, stop = self.regions[name]
        return np.arange(start, stop, dtype=np.int64)

    # ---------------------------------------------------------------- weights
    def identity_weights(self, seed: int | None) -> np.ndarray:
        """Identity weights ``(I,) float64``: zeros (the neutral identity) for ``seed`` None or
        0, otherwise ``numpy.random.default_rng(seed).standard_normal(I)``."""
        if seed is None or (isinstance(seed, numbers.Integral) and not isinstance(seed, bool)
                            and int(seed) == 0):
            return np.zeros(self.n_identity)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise ConfigError(f"seed: expected None or an integer >= 0, got {seed!r}")
        return np.random.default_rng(int(seed)).standard_normal(self.n_identity)

    def _resolve(self, name: str) -> list[int]:
        if name in self._name_index:
            return [self._name_index[name]]
        pair = [f"{name}_L", f"{name}_R"]
        if all(p in self._name_index for p in pair):
            return [self._name_index[p] for p in pair]
        bases = sorted({n[:-2] for n in self.expression_names if n.endswith(("_L", "_R"))})
        close = difflib.get_close_matches(str(name), self.expression_names + bases, n=4,
                                          cutoff=0.6)
        hint = f"close matches: {', '.join(close)}" if close else \
            f"known: {', '.join(self.expression_names)}"
        raise ConfigError(f"expressions: unknown expression name {name!r}; expected an ICT "
                          f"ARKit name (a left/right pair may be named without _L/_R); {hint}")

    def expression_vector(self, expressions: Mapping[str, float] | None) -> np.ndarray:
        """Expression weights ``(E,) float64`` from ``{name: weight}``.

        A name is an entry of :attr:`expression_names`, or an ARKit name without its ``_L``/``_R``
        suffix (``mouthSmile=0.5`` sets ``mouthSmile_L`` and ``mouthSmile_R``).  Setting one
        blendshape twice (``mouthSmile`` and ``mouthSmile_L``) is a :class:`ConfigError`.
        """
        vec = np.zeros(self.n_expressions)
        if expressions is None:
            return vec
        if not isinstance(expressions, Mapping):
            raise ConfigError(f"expressions: expected a mapping name -> weight, "
                              f"got {type(expressions).__name__}")
        set_by: dict[int, str] = {}
        for name, value in expressions.items():
            if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                    or not math.isfinite(float(value)):
                raise ConfigError(f"expressions[{name!r}]: expected a finite number, "
                                  f"got {value!r}")
            for j in self._resolve(str(name)):
                if j in set_by:
                    raise ConfigError(f"expressions: {self.expression_names[j]} is set twice, "
                                      f"by {set_by[j]!r} and {name!r}")
                set_by[j] = str(name)
                vec[j] = float(value)
        return vec

    def _identity_offset_cm(self, identity_weights) -> np.ndarray:
        """``neutral + Σ w_i identity_i`` as ``(V, 3) float64`` cm."""
        if identity_weights is None:
            return self.neutral.astype(np.float64)
        w = np.asarray(identity_weights, dtype=np.float64)
        if w.shape != (self.n_identity,) or not np.all(np.isfinite(w)):
            raise ConfigError(f"identity_weights: expected {self.n_identity} finite numbers, "
                              f"got shape {w.shape}")
        return self.neutral.astype(np.float64) + np.tensordot(
            w, self.identity_modes.astype(np.float64), axes=1)

    # ---------------------------------------------------------------- posing
    def face(self, identity_weights=None, expressions: Mapping[str, float] | None = None
             ) -> np.ndarray:
        """Posed face vertices ``(V, 3) float64`` in **millimetres**.

        ``identity_weights: (I,) float`` or None (neutral identity), ``expressions`` as for
        :meth:`expression_vector`.  ``neutral + Σ w_i identity_i + Σ e_j expression_j``, × 10.
        """
        return self.faces_from_weights(self.expression_vector(expressions)[None],
                                       identity_weights)[0]

    def faces_from_weights(self, expr_weights, identity_weights=None):
        """Batched posing for animation: ``expr_weights: (T, E)`` -> vertices ``(T, V, 3)`` mm.

        A numpy (or list) input gives a numpy ``float64`` result.  A ``torch.Tensor`` input
        (floating point) gives a tensor of its dtype and device, differentiable with respect to
        ``expr_weights``.  ``identity_weights: (I,) float`` or None as in :meth:`face`.
        """
        base_cm = self._identity_offset_cm(identity_weights)
        n_e = self.n_expressions
        try:
            import torch
        except ImportError:  # pragma: no cover - torch is a dependency
            torch = None
        if torch is not None and isinstance(expr_weights, torch.Tensor):
            if not expr_weights.is_floating_point() or expr_weights.ndim != 2 \
                    or expr_weights.shape[1] != n_e:
                raise ConfigError(f"expr_weights: expected a floating tensor of shape (T, {n_e}), "
                                  f"got {tuple(expr_weights.shape)} {expr_weights.dtype}")
            key = ("torch_modes", expr_weights.dtype, expr_weights.device)
            if key not in self._cache:
                self._cache[key] = torch.as_tensor(
                    self.expression_modes.reshape(n_e, -1) * CM_TO_MM,
                    dtype=expr_weights.dtype, device=expr_weights.device)
            modes = self._cache[key]
            base = torch.as_tensor(base_cm * CM_TO_MM, dtype=expr_weights.dtype,
                                   device=expr_weights.device)
            return base + (expr_weights @ modes).reshape(-1, self.n_vertices, 3)
        w = np.asarray(expr_weights, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != n_e or not np.all(np.isfinite(w)):
            raise ConfigError(f"expr_weights: expected finite numbers of shape (T, {n_e}), "
                              f"got {w.shape}")
        if "np_modes" not in self._cache:
            self._cache["np_modes"] = self.expression_modes.reshape(n_e, -1).astype(np.float64)
        out = (w @ self._cache["np_modes"]).reshape(-1, self.n_vertices, 3)
        out += base_cm
        out *= CM_TO_MM
        return out

    # ---------------------------------------------------------------- topology helpers
    def _region_faces(self, names: Sequence[str]) -> np.ndarray:
        """Triangles ``(F', 3)`` whose three vertices all lie in the union of regions ``names``."""
        mask = np.zeros(self.n_vertices, dtype=bool)
        for n in names:
            mask[self.region_vertices(n)] = True
        return self.faces[mask[self.faces].all(axis=1)]

    def _face_edges(self) -> np.ndarray:
        """Unique edges ``(K, 2)`` of the face-region triangles."""
        if "face_edges" not in self._cache:
            f = self._region_faces(["face"])
            e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
            self._cache["face_edges"] = np.unique(np.sort(e, axis=1), axis=0)
        return self._cache["face_edges"]

    def _adjacency(self, edges: np.ndarray, weights: np.ndarray | None = None) -> sp.csr_matrix:
        n = self.n_vertices
        w = np.ones(len(edges)) if weights is None else weights
        return sp.coo_matrix((np.r_[w, w], (np.r_[edges[:, 0], edges[:, 1]],
                                            np.r_[edges[:, 1], edges[:, 0]])),
                             shape=(n, n)).tocsr()

    def lip_paths(self) -> dict[str, np.ndarray]:
        """Lip contour vertex index paths ``{key: (n,) int64}`` (computed once, cached).

        Keys and directions as in the module docstring: ``outer_upper``/``outer_lower`` from
        landmark 48 (speaker's right corner, -x) to 54; ``inner_upper``/``inner_lower`` from 60
        to 64.  Consecutive entries are joined by an edge of the face-region mesh.
        """
        if "lip_paths" not in self._cache:
            edges = self._face_edges()
            length = np.linalg.norm(self.neutral[edges[:, 0]].astype(np.float64)
                                    - self.neutral[edges[:, 1]], axis=1)
            graph = self._adjacency(edges, np.maximum(length, 1e-9))
            lm = self.landmarks68
            face_start, face_stop = self.regions["face"]
            used = sorted({int(lm[i]) for seq in LIP_LANDMARK_SEQUENCES.values() for i in seq})
            for v in used:
                if not face_start <= v < face_stop:
                    raise ScanError(f"{self.source}: lip landmark vertex {v} must lie in the "
                                    f"face region [{face_start}, {face_stop})")
            row = {v: k for k, v in enumerate(used)}
            dist, pred = dijkstra(graph, directed=False, indices=used, return_predecessors=True)
            paths = {}
            for key, seq in LIP_LANDMARK_SEQUENCES.items():
                out = [int(lm[seq[0]])]
                for a, b in zip(seq[:-1], seq[1:]):
                    u, v = int(lm[a]), int(lm[b])
                    if not np.isfinite(dist[row[u], v]):
                        raise ScanError(f"{self.source}: lip landmarks {a} and {b} are not "
                                        f"connected in the face region mesh")
                    seg = [v]
                    while seg[-1] != u:
                        seg.append(int(pred[row[u], seg[-1]]))
                    out.extend(seg[::-1][1:])
                paths[key] = np.asarray(out, dtype=np.int64)
            self._cache["lip_paths"] = paths
        return {k: v.copy() for k, v in self._cache["lip_paths"].items()}

    def _lip_masks(self) -> dict[str, np.ndarray]:
        if "lip_masks" not in self._cache:
            paths = self.lip_paths()
            n = self.n_vertices
            edges = self._face_edges()
            outer = np.zeros(n, dtype=bool)
            outer[np.r_[paths["outer_upper"], paths["outer_lower"]]] = True
            inner = np.zeros(n, dtype=bool)
            inner[np.r_[paths["inner_upper"], paths["inner_lower"]]] = True
            if (outer & inner).any():
                raise ScanError(f"{self.source}: the inner and outer lip contours share "
                                f"vertices {np.flatnonzero(outer & inner)[:5].tolist()}")

            def components(blocked: np.ndarray) -> np.ndarray:
                keep = ~blocked[edges].any(axis=1)
                _, lab = connected_components(self._adjacency(edges[keep]), directed=False)
                return lab

            # 1. everything reachable from the inner contour without crossing the outer contour
            lab = components(outer)
            seeds = np.flatnonzero(inner)
            lips = np.isin(lab, np.unique(lab[seeds]))
            lips[~self._face_region_mask()] = False
            lips |= outer
            for lm_id in (8, 30):  # chin, nose tip: a leak would reach them
                if lips[self.landmarks68[lm_id]]:
                    raise ScanError(f"{self.source}: the lip flood fill leaked past the outer "
                                    f"lip contour (reached landmark {lm_id})")
            # 2. split by the inner contour: the side that reaches the face region's own
            #    boundary at the mouth (where the mouth socket starts) is the inside.
            lab2 = components(outer | inner | ~lips)
            boundary = self._face_boundary_mask() & lips & ~outer & ~inner
            inside = lips & ~outer & ~inner & np.isin(lab2, np.unique(lab2[boundary]))
            visible = lips & ~inside
            self._cache["lip_masks"] = {"lips": lips, "visible": visible, "inside": inside}
        return {k: v.copy() for k, v in self._cache["lip_masks"].items()}

    def _face_region_mask(self) -> np.ndarray:
        m = np.zeros(self.n_vertices, dtype=bool)
        m[self.region_vertices("face")] = True
        return m

    def _face_boundary_mask(self) -> np.ndarray:
        """Vertices on a boundary edge (used by one triangle) of the face-region mesh."""
        f = self._region_faces(["face"])
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, count = np.unique(e, axis=0, return_counts=True)
        m = np.zeros(self.n_vertices, dtype=bool)
        m[uniq[count == 1].ravel()] = True
        return m


# --------------------------------------------------------------------------------------------
# module functions
# --------------------------------------------------------------------------------------------

def _check_verts(model: ICTModel, verts_mm) -> np.ndarray:
    v = np.asarray(verts_mm, dtype=np.float64)
    if v.shape != (model.n_vertices, 3) or not np.all(np.isfinite(v)):
        raise ConfigError(f"verts_mm: expected finite numbers of shape ({model.n_vertices}, 3), "
                          f"got {v.shape}")
    return v


def scanner_axis(model: ICTModel, verts_mm) -> dict:
    """The scanner axis of an ICT face: ``{"origin": [0, y_mouth, 0], "direction": [0, 1, 0],
    "front": [0, 0, 1]}`` in mm, ``y_mouth`` the mean y of the outer lip landmarks 48..59.

    ``verts_mm: (V, 3) float`` a posed face in millimetres.
    """
    v = _check_verts(model, verts_mm)
    y_mouth = float(v[model.landmarks68[48:60], 1].mean())
    return {"origin": [0.0, y_mouth, 0.0], "direction": [0.0, 1.0, 0.0],
            "front": [0.0, 0.0, 1.0]}


def mouth_scan_settings(contours_doc: dict, noise_mm: float = 0.1, seed: int = 0):
    """Virtual-scan settings for the mouth of an ICT face: the contour file's scanner axis,
    θ ±60° and z ±40 mm about it (the lips with margin), 0.7° × 0.6 mm, ``noise_mm`` range noise.
    ``contours_doc``: the dict of :func:`ict_contours`."""
    from .scanner import ScanSettings

    return ScanSettings(axis_origin=tuple(contours_doc["axis"]["origin"]), noise_mm=noise_mm, seed=seed,
                        theta_range_deg=(-60, 60), z_range_mm=(-40, 40))


def ict_contours(model: ICTModel, verts_mm) -> dict:
    """The lip contours of a posed face in the contour-file format (``liptorch-contours/1``).

    ``verts_mm: (V, 3) float`` in millimetres.  Returns ``{"format", "units": "mm", "axis",
    "outer_upper", "outer_lower", "inner_upper", "inner_lower"}``, each contour a list of
    ``[x, y, z]`` (directions as in :meth:`ICTModel.lip_paths`); JSON-serialisable.
    """
    v = _check_verts(model, verts_mm)
    paths = model.lip_paths()
    out = {"format": CONTOUR_FORMAT, "units": "mm", "axis": scanner_axis(model, v)}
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
    v = _check_verts(model, verts_mm)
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
        faces = model._region_faces(names)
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
    return model._lip_masks()["lips"]


def lip_masks(model: ICTModel) -> dict[str, np.ndarray]:
    """Split :func:`lip_region_mask` into ``{"visible": (V,) bool, "inside": (V,) bool}``.

    ``visible``: between the outer and the inner contour, both contours included (what a
    scanner can see of a closed mouth).  ``inside``: beyond the inner contour, into the mouth
    (the side of the inner contour that reaches the face region's boundary with the mouth
    socket).  The two are disjoint and together give the lip region.
    """
    m = model._lip_masks()
    return {"visible": m["visible"], "inside": m["inside"]}


def write_ict(model: ICTModel, out_dir: str | os.PathLike, seed: int | None = None,
              expressions: Mapping[str, float] | None = None) -> dict[str, Path]:
    """Write one posed ICT face to ``out_dir``; returns ``{"face", "gt", "contours"}`` paths.

    ``face.ply``: the face region (the simulated scan), ``gt.ply``: all regions (ground truth
    with the inside of the mouth), ``contours.json``: :func:`ict_contours`.  All in mm, each
    written atomically.  ``seed`` picks the identity (:meth:`ICTModel.identity_weights`),
    ``expressions`` as for :meth:`ICTModel.face`.
    """
    out = Path(out_dir)
    verts = model.face(model.identity_weights(seed), expressions)
    paths = {"face": out / "face.ply", "gt": out / "gt.ply", "contours": out / "contours.json"}
    meshes = {}
    for key, regions in (("face", ("face",)), ("gt", "all")):
        meshes[key] = face_mesh(model, verts, regions)
        meshes[key].metadata.pop("ict_vertex_ids", None)
    contours = ict_contours(model, verts)
    from .contours import contours_from_dict

    contours_from_dict(contours, source="ICT contours")  # refused before anything is written
    text = json.dumps(contours, indent=1)
    for key, mesh in meshes.items():
        with atomic_path(paths[key]) as tmp:
            mesh.export(tmp)
    with atomic_path(paths["contours"]) as tmp:
        tmp.write_text(text + "\n")
    log.info("wrote ICT face (seed=%s, expressions=%s) to %s", seed, dict(expressions or {}), out)
    return paths
