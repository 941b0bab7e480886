"""ICT Face Model: :class:`ICTModel` (loading, identity and expression blendshapes, lip paths)."""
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

from ...errors import ConfigError, ScanError
from ...io.outputs import atomic_path
from . import lippaths
from .obj import CM_TO_MM, ICT_EXPRESSION_NAMES, ICT_LIGHT_LANDMARKS68, ICT_LIGHT_REGIONS, read_obj

log = logging.getLogger(__name__)

__all__ = ["ICTModel", "check_verts", "scanner_axis"]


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

    def derived(self, key, compute):
        """Data derived from this model (lip paths, masks, contour points, mode matrices): what
        ``compute()`` returns the first time ``key`` is asked for, kept with the model after."""
        if key not in self._cache:
            self._cache[key] = compute()
        return self._cache[key]

    # ---------------------------------------------------------------- loading
    @classmethod
    def from_npz(cls, path: str | os.PathLike) -> "ICTModel":
        """Load the packed ICT model (``ict_face_dev.npz``, layout in its README)."""
        path = Path(path)
        if not path.is_file():
            raise ScanError(f"ICT model file {path}: not found")
        from ...io.npzsafe import open_npz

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
            for k in ("expression_names", "region_names", "identity_names"):
                if k in data.files and data[k].ndim != 1:
                    raise ScanError(f"ICT model file {path}: {k} must be a 1-D array of names, "
                                    f"got shape {data[k].shape}")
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
        config = _facekit_config(folder)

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

        landmarks, regions = _facekit_landmarks(template, config, folder, neutral_path, n_v)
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

    # ---------------------------------------------------------------- lip paths
    def lip_paths(self) -> dict[str, np.ndarray]:
        """Lip contour vertex index paths ``{key: (n,) int64}`` (cached): the graph search of
        :func:`liptorch.sources.ict.lippaths.lip_paths`."""
        return lippaths.lip_paths(self)


def _facekit_config(folder: Path) -> dict:
    """A FaceKit checkout's ``vertex_indices.json`` (empty when there is none)."""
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
    return config


def _facekit_landmarks(template, config: dict, folder: Path, neutral_path: Path,
                       n_v: int) -> tuple[np.ndarray, dict]:
    """Landmarks (68,) and regions of a FaceKit checkout of ``n_v`` vertices: the template's, else
    ``vertex_indices.json``'s landmarks, else the packed-npz conventions (module docstring)."""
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
    return landmarks, regions


def check_verts(model: ICTModel, verts_mm) -> np.ndarray:
    """``verts_mm`` as (V, 3) float64 when it is a finite face of ``model``, else a ConfigError."""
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
    v = check_verts(model, verts_mm)
    y_mouth = float(v[model.landmarks68[48:60], 1].mean())
    return {"origin": [0.0, y_mouth, 0.0], "direction": [0.0, 1.0, 0.0],
            "front": [0.0, 0.0, 1.0]}
