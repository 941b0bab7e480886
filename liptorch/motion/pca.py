"""The PCA motion model of one speaker: a face posture from P coefficients.

In this module **P counts PCA components** (in :mod:`liptorch.motion.postures` it counts postures);
T frames, V vertices, E expression blendshapes, N_k vertices of contour path k.

A face is ``mean + Σ_p c_p components[p]``.  :func:`fit_motion` finds the components by PCA of
a :class:`~liptorch.motion.postures.PostureSet` (all vertices of the mesh, so the teeth and tongue move
with the jaw; the SVD is done through the (postures × postures) Gram matrix in float64, a few
tenths of a second for 200 postures of the 21,451-vertex ICT mesh).

Per frame only the lip contours are needed: :meth:`MotionModel.contours_from_coeffs` multiplies
the coefficients with the component rows of the contour vertices only (gathered once and cached
per dtype and device), so T frames cost ``T × P × 3·ΣN_k`` multiply-adds and an output of
``T × ΣN_k × 3`` numbers (ICT: ΣN_k = 154, 185 MB for T = 100,000 in float32).  Callers that
process long sequences should pass chunks of T (e.g. 10,000 frames) to bound the memory; the
results do not depend on the chunking.

File format ``liptorch-motion/1`` (``.npz``, no pickles): ``format`` () str, ``mean`` (V, 3)
float32 mm, ``components`` (P, V, 3) float32 (orthonormal when flattened to (P, 3V)),
``explained_variance`` (P,) float64 mm² (variance of the postures along each component, over
all 3V coordinates), ``explained_ratio`` (P,) float64 (fraction of the total posture variance),
``contour_error_mm`` (2,) float64 [mean, max] distance of the reconstructed contour vertices of
the training postures, ``n_postures`` () int64, ``faces`` (F, 3) int32, ``axis`` (3, 3) float64
(rows origin, direction, front), the paths ``outer_upper``, ``outer_lower``, ``inner_upper``,
``inner_lower`` (n,) int32, ``face_region`` (2,) int64, ``regions`` (R, 2) int64,
``region_names`` (R,) str and, for ICT speakers, ``neutral`` (V, 3) float32 mm,
``expression_modes`` (E, V, 3) float32 mm and ``expression_names`` (E,) str; optional (when
the postures had viseme postures, ``liptorch postures --visemes``) ``viseme_names`` (C,) str
and ``viseme_error_mm`` (C, 2) float64: [RMS, max] distance (mm) of each viseme posture's
reconstructed lip contour vertices (the four contour paths, each vertex once) from its own,
after projecting the whole face on the model (:meth:`MotionModel.project`).  Files without
them load with no visemes.

**Weighted PCA.**  A posture set may weigh its postures (``posture_weights``, w_i > 0; a weight
is a multiplicity: w = 3 fits like three copies): the mean is Σ w_i x_i / Σ w_i and the
components are the principal directions of the rows √w_i (x_i − mean).  ``liptorch postures
--visemes`` weighs its viseme postures so that a 12-component model spans them (README, "A real
face").
"""
from __future__ import annotations

import logging
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..errors import ConfigError, FrameInputError
from ..io.outputs import atomic_path
from ..io.npzsafe import check_array, check_format, check_index_range, check_keys, open_npz
from ..io.postureset import (
    PATH_KEYS, PostureSet, check_ict_extras, check_mouth_width, check_paths, check_regions, regions_arrays,
    regions_from_arrays, validate_postures,
)

log = logging.getLogger(__name__)

__all__ = ["MOTION_FORMAT", "MotionModel", "fit_motion", "save_motion", "load_motion"]

MOTION_FORMAT = "liptorch-motion/1"
ORTHONORMAL_TOL = 1e-3  # loading: max |C Cᵀ - I| accepted
#: Largest RMS vertex motion (mm) of a component at one standard deviation accepted on loading.
MAX_COMPONENT_RMS_MM = 100.0
_NULL_RATIO = 1e-10     # eigenvalue / largest below which a component carries no variance


def _as_float_tensor(x, name: str, shape: tuple) -> torch.Tensor:
    """``x`` (tensor or array-like) as a floating tensor of ``shape`` (None = any); keeps a
    floating tensor's dtype and device, otherwise float32 on the CPU."""
    if isinstance(x, torch.Tensor):
        t = x
    else:
        a = np.asarray(x)
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise FrameInputError(f"{name}: expected numbers, got dtype {a.dtype}")
        t = torch.as_tensor(a)
    if t.is_complex() or t.dtype == torch.bool:
        raise FrameInputError(f"{name}: expected real numbers, got dtype {t.dtype}")
    if not t.is_floating_point():
        t = t.to(torch.float32)
    if t.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, t.shape)):
        parts = ["*" if s is None else str(s) for s in shape]
        want = "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"
        raise FrameInputError(f"{name}: expected shape {want}, got {tuple(t.shape)}")
    return t


@dataclass
class MotionModel:
    """A PCA motion model (torch tensors, CPU float32 as fitted or loaded).

    * ``mean: (V, 3)`` mm; ``components: (P, V, 3)``, orthonormal as ``(P, 3V)``;
    * ``explained_variance: (P,) float64`` mm², ``explained_ratio: (P,) float64``;
    * ``faces: (F, 3) int64``; ``axis: (3, 3) float64`` rows origin, direction, front;
    * ``paths: {outer_upper, outer_lower, inner_upper, inner_lower: (N_k,) int64}``;
    * ``contour_error_mm: {"mean": float, "max": float}`` training reconstruction error of the
      contour vertices; ``n_postures``: how many postures it was fitted to;
    * ``face_region: (start, stop)``, ``regions: {name: (start, stop)}``;
    * ICT speakers: ``neutral: (V, 3)`` mm, ``expression_modes: (E, V, 3)`` mm deltas,
      ``expression_names: list[str]``; otherwise None, None, [];
    * ``viseme_error_mm: {posture name: {"rms_mm", "max_mm"}}``: each viseme posture's
      projection error over the contour vertices (empty when the postures had none).

    The methods accept tensors of any floating dtype and device (and numpy arrays, taken as
    CPU tensors) and compute in that dtype on that device.
    """

    mean: torch.Tensor
    components: torch.Tensor
    explained_variance: torch.Tensor
    explained_ratio: torch.Tensor
    faces: torch.Tensor
    axis: torch.Tensor
    paths: dict[str, torch.Tensor]
    contour_error_mm: dict[str, float]
    n_postures: int
    face_region: tuple[int, int]
    regions: dict[str, tuple[int, int]] = field(default_factory=dict)
    neutral: torch.Tensor | None = None
    expression_modes: torch.Tensor | None = None
    expression_names: list[str] = field(default_factory=list)
    viseme_error_mm: dict[str, dict[str, float]] = field(default_factory=dict)
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    # ---------------------------------------------------------------- sizes
    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.mean.shape[0])

    @property
    def has_expression_modes(self) -> bool:
        return self.expression_modes is not None

    def cumulative_ratio(self) -> torch.Tensor:
        """``(P,) float64``: fraction of the posture variance explained by the first p+1 components."""
        return torch.cumsum(self.explained_ratio, 0)

    # ---------------------------------------------------------------- cached operators
    def _get(self, key: str, dtype: torch.dtype, device: torch.device, make):
        k = (key, dtype, device)
        if k not in self._cache:
            self._cache[k] = make()
        return self._cache[k]

    def _flat(self, dtype, device) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean (3V,), components (P, 3V))`` in ``dtype`` on ``device``."""
        return self._get("flat", dtype, device, lambda: (
            self.mean.reshape(-1).to(device=device, dtype=dtype),
            self.components.reshape(self.n_components, -1).to(device=device, dtype=dtype)))

    def _contour_ops(self, dtype, device) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        """Per path ``(mean (3N_k,), components (P, 3N_k))``: the gathered contour rows."""
        def make():
            out = {}
            for k, idx in self.paths.items():
                i = idx.to(self.mean.device)
                out[k] = (self.mean[i].reshape(-1).to(device=device, dtype=dtype).contiguous(),
                          self.components[:, i].reshape(self.n_components, -1)
                          .to(device=device, dtype=dtype).contiguous())
            return out
        return self._get("contours", dtype, device, make)

    def _check_coeffs(self, coeffs) -> torch.Tensor:
        c = _as_float_tensor(coeffs, "coeffs", (None, self.n_components))
        return c

    # ---------------------------------------------------------------- evaluation
    def faces_from_coeffs(self, coeffs) -> torch.Tensor:
        """``coeffs: (T, P) float`` -> all vertices ``(T, V, 3)`` mm (dtype/device of ``coeffs``).

        Memory is ``T × V × 3`` numbers (ICT: 257 kB per frame in float32): chunk T.
        """
        c = self._check_coeffs(coeffs)
        mean, comps = self._flat(c.dtype, c.device)
        return torch.addmm(mean, c, comps).reshape(c.shape[0], self.n_vertices, 3)

    def contours_from_coeffs(self, coeffs) -> dict[str, torch.Tensor]:
        """``coeffs: (T, P) float`` -> ``{path key: (T, N_k, 3)}`` mm, computing only the
        contour vertices (equal to gathering :meth:`faces_from_coeffs` at :attr:`paths`).

        Cost and memory are linear in T (ICT: 1.8 kB per frame in float32); chunk long T.
        """
        c = self._check_coeffs(coeffs)
        ops = self._contour_ops(c.dtype, c.device)
        return {k: torch.addmm(m, c, a).reshape(c.shape[0], -1, 3) for k, (m, a) in ops.items()}

    def project(self, faces) -> torch.Tensor:
        """Least-squares coefficients ``(T, P)`` of ``faces: (T, V, 3) float`` mm.

        ``argmin_c |mean + cᵀ components - face|²`` per frame (the components are orthonormal,
        so this is ``(face - mean) · components`` up to rounding; the normal equations are solved
        exactly anyway).  ``project(faces_from_coeffs(c)) == c``.  The input is the big array
        here (T × V × 3): callers chunk T.
        """
        f = _as_float_tensor(faces, "faces", (None, self.n_vertices, 3))
        mean, comps = self._flat(f.dtype, f.device)
        gram_inv = self._get("gram_inv", f.dtype, f.device, lambda: torch.linalg.inv(
            (comps.double() @ comps.double().T)).to(f.dtype))
        rhs = (f.reshape(f.shape[0], -1) - mean) @ comps.T
        return rhs @ gram_inv

    def expression_operator(self, dtype=torch.float32, device=None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(offset (P,), matrix (E, P))`` with ``project(neutral + e @ modes) = offset + e @ matrix``.

        The projection is linear, so ARKit weights go to coefficients without building faces
        (:func:`liptorch.motion.sequences.arkit_to_coeffs`).  Computed once in float64 and cached.
        """
        if not self.has_expression_modes:
            raise FrameInputError("motion model: has no ICT expression modes (neutral, "
                                  "expression_modes); expected a model fitted to ICT postures")
        device = torch.device("cpu") if device is None else torch.device(device)

        def make():
            comps = self.components.reshape(self.n_components, -1).double()
            gram_inv = torch.linalg.inv(comps @ comps.T)
            offset = ((self.neutral.double() - self.mean.double()).reshape(-1) @ comps.T) @ gram_inv
            matrix = (self.expression_modes.double().reshape(len(self.expression_modes), -1)
                      @ comps.T) @ gram_inv
            return offset.to(device=device, dtype=dtype), matrix.to(device=device, dtype=dtype)
        return self._get("expr_op", dtype, device, make)

    def to(self, device=None, dtype: torch.dtype | None = None) -> "MotionModel":
        """A copy with the floating tensors (not the float64 statistics) on ``device`` / in ``dtype``."""
        def mv(t):
            if t is None:
                return None
            return t.to(device=device, dtype=dtype if t.is_floating_point() else None)
        return MotionModel(
            mean=mv(self.mean), components=mv(self.components),
            explained_variance=self.explained_variance.to(device=device),
            explained_ratio=self.explained_ratio.to(device=device),
            faces=self.faces.to(device=device), axis=self.axis.to(device=device),
            paths={k: v.to(device=device) for k, v in self.paths.items()},
            contour_error_mm=dict(self.contour_error_mm), n_postures=self.n_postures,
            face_region=self.face_region, regions=dict(self.regions), neutral=mv(self.neutral),
            expression_modes=mv(self.expression_modes),
            expression_names=list(self.expression_names),
            viseme_error_mm={k: dict(v) for k, v in self.viseme_error_mm.items()})


# --------------------------------------------------------------------------------------------
# fitting
# --------------------------------------------------------------------------------------------

def fit_motion(postures: PostureSet, components: int = 12) -> MotionModel:
    """PCA of ``postures`` (all V vertices): ``components`` principal directions of the centred
    ``(postures, 3V)`` matrix, via the eigen-decomposition of its Gram matrix in float64.

    The postures' ``posture_weights`` (all 1 when absent) weigh the mean and the rows (module
    docstring); ``explained_variance`` is the weighted variance (Σ w_i · n / (n − 1)
    normalisation, the sample variance for unit weights) and ``contour_error_mm`` the
    unweighted mean / max over all postures.  Postures named ``viseme:...`` get their
    projection error in ``viseme_error_mm`` (RMS and max over the contour vertices).

    ``1 <= components <= n_postures - 1``, otherwise :class:`ConfigError`.  Components beyond
    the rank of the postures (directions without variance) are completed to an orthonormal set
    (with a warning).  Each component's sign is chosen so that its largest entry is positive.
    """
    ps = validate_postures(postures, "postures")
    n = ps.n_postures
    if isinstance(components, bool) or not isinstance(components, numbers.Integral):
        raise ConfigError(f"components: expected an integer, got {components!r}")
    k = int(components)
    if not 1 <= k <= n - 1:
        raise ConfigError(f"components: expected 1..{n - 1} (number of postures - 1) for "
                          f"{n} postures, got {k}")
    n_v = ps.n_vertices
    x = torch.from_numpy(np.ascontiguousarray(ps.verts)).reshape(n, -1).double()
    w = torch.from_numpy(ps.weights)                   # (n,) float64, > 0
    mean = (w @ x) / w.sum()
    xc = x - mean
    xs = xc * w.sqrt()[:, None]                         # weighted rows
    gram = xs @ xs.T                                    # (n, n)
    evals, evecs = torch.linalg.eigh(gram)             # ascending
    evals = evals.flip(0).clamp_min(0.0)
    evecs = evecs.flip(1)
    total = float(evals.sum())
    if total <= 0.0:
        raise ConfigError(f"postures: expected postures that differ, got {n} identical faces")
    rows = evecs[:, :k].T @ xs                         # (k, 3V) = s_i v_iᵀ
    comps = torch.linalg.qr(rows.T)[0].T               # orthonormal, same leading spans
    big = comps.abs().argmax(1)
    comps = comps * torch.sign(comps.gather(1, big[:, None]))
    null = evals[:k] <= _NULL_RATIO * float(evals[0])
    if bool(null.any()):
        log.warning("components %d..%d carry no variance: the %d postures span only %d "
                    "dimensions", int(null.nonzero()[0]) + 1, k, n, int((~null[:k]).sum()))
    var = evals[:k] / float(w.sum()) * (n / (n - 1))
    ratio = evals[:k] / total

    # reconstruction error of the training postures at the contour vertices
    cv = torch.from_numpy(ps.contour_vertices())
    cols = (cv[:, None] * 3 + torch.arange(3)).reshape(-1)
    coeffs = xc @ comps.T                               # (n, k)
    rec = coeffs @ comps[:, cols]
    err = (rec - xc[:, cols]).reshape(n, -1, 3).norm(dim=-1)     # (n, contour vertices)
    contour_error = {"mean": float(err.mean()), "max": float(err.max())}
    names = ps.names
    viseme_error = {names[i]: {"rms_mm": float(err[i].square().mean().sqrt()),
                               "max_mm": float(err[i].max())} for i in ps.viseme_indices()}

    model = MotionModel(
        mean=mean.reshape(n_v, 3).float(), components=comps.reshape(k, n_v, 3).float(),
        explained_variance=var, explained_ratio=ratio,
        faces=torch.from_numpy(ps.faces.astype(np.int64)),
        axis=torch.from_numpy(ps.axis.astype(np.float64)),
        paths={key: torch.from_numpy(p.astype(np.int64)) for key, p in ps.paths.items()},
        contour_error_mm=contour_error, n_postures=n, face_region=tuple(ps.face_region),
        regions=dict(ps.regions),
        neutral=None if ps.neutral is None else torch.from_numpy(ps.neutral.copy()),
        expression_modes=None if ps.expression_modes is None
        else torch.from_numpy(ps.expression_modes.copy()),
        expression_names=list(ps.expression_names), viseme_error_mm=viseme_error)
    log.info("motion model: %d components of %d postures explain %.2f %% of the variance; "
             "contour error mean %.3f mm, max %.3f mm", k, n, 100 * float(ratio.sum()),
             contour_error["mean"], contour_error["max"])
    for name, e in viseme_error.items():
        log.info("  %s: projection error %.3f mm RMS, %.3f mm max (contour vertices)", name,
                 e["rms_mm"], e["max_mm"])
    return model


# --------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------

MOTION_KEYS = ("format", "mean", "components", "explained_variance", "explained_ratio",
               "contour_error_mm", "n_postures", "faces", "axis", *PATH_KEYS, "face_region",
               "regions", "region_names")


def save_motion(m: MotionModel, path: str | os.PathLike) -> Path:
    """Write ``m`` as a ``liptorch-motion/1`` npz file (atomically); returns the path."""
    path = Path(path)
    ranges, names = regions_arrays(m.regions)
    np_ = lambda t, dt: t.detach().cpu().numpy().astype(dt)  # noqa: E731
    arrays = dict(
        format=np.array(MOTION_FORMAT), mean=np_(m.mean, np.float32),
        components=np_(m.components, np.float32),
        explained_variance=np_(m.explained_variance, np.float64),
        explained_ratio=np_(m.explained_ratio, np.float64),
        contour_error_mm=np.array([m.contour_error_mm["mean"], m.contour_error_mm["max"]]),
        n_postures=np.array(int(m.n_postures), dtype=np.int64),
        faces=np_(m.faces, np.int32), axis=np_(m.axis, np.float64),
        **{k: np_(m.paths[k], np.int32) for k in PATH_KEYS},
        face_region=np.asarray(m.face_region, dtype=np.int64), regions=ranges, region_names=names)
    if m.has_expression_modes:
        arrays.update(neutral=np_(m.neutral, np.float32),
                      expression_modes=np_(m.expression_modes, np.float32),
                      expression_names=np.array(m.expression_names, dtype=np.str_))
    if m.viseme_error_mm:
        arrays.update(viseme_names=np.array(list(m.viseme_error_mm), dtype=np.str_),
                      viseme_error_mm=np.array([[e["rms_mm"], e["max_mm"]]
                                                for e in m.viseme_error_mm.values()],
                                               dtype=np.float64))
    _validate_arrays(f"motion model for {path}", arrays)
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)
    log.info("wrote %s: %d components of %d vertices", path, m.n_components, m.n_vertices)
    return path


def _validate_arrays(source: str, a: dict) -> MotionModel:
    check_format(source, a, MOTION_FORMAT)
    check_keys(source, a.keys(), MOTION_KEYS)
    mean = check_array(source, "mean", a["mean"], (None, 3))
    n_v = mean.shape[0]
    comps = check_array(source, "components", a["components"], (None, n_v, 3))
    k = comps.shape[0]
    if k < 1:
        raise FrameInputError(f"{source}: components must hold at least 1 component, got 0")
    flat = comps.reshape(k, -1).astype(np.float64)
    dev = float(np.abs(flat @ flat.T - np.eye(k)).max())
    if dev > ORTHONORMAL_TOL:
        raise FrameInputError(f"{source}: components must be orthonormal (|C Cᵀ - I| <= "
                              f"{ORTHONORMAL_TOL}), got a deviation of {dev:.3g}")
    var = check_array(source, "explained_variance", a["explained_variance"], (k,))
    rms = np.sqrt(np.maximum(var.astype(np.float64), 0.0) / n_v)
    if (var < 0).any() or (rms > MAX_COMPONENT_RMS_MM).any():
        j = int(np.flatnonzero((var < 0) | (rms > MAX_COMPONENT_RMS_MM))[0])
        raise FrameInputError(f"{source}: explained_variance[{j}] is {float(var[j]):.6g} "
                              f"(an RMS vertex motion of {float(rms[j]):.6g} mm at one standard "
                              f"deviation), expected 0 to {MAX_COMPONENT_RMS_MM:g} mm: not in "
                              f"millimetres?")
    ratio = check_array(source, "explained_ratio", a["explained_ratio"], (k,))
    cerr = check_array(source, "contour_error_mm", a["contour_error_mm"], (2,))
    n_p = check_array(source, "n_postures", a["n_postures"], (), "int")
    if int(n_p) < k + 1:
        raise FrameInputError(f"{source}: n_postures must be at least components + 1 = {k + 1}, "
                              f"got {int(n_p)}")
    faces = check_array(source, "faces", a["faces"], (None, 3), "int")
    check_index_range(source, "faces", faces, n_v)
    axis = check_array(source, "axis", a["axis"], (3, 3))
    paths = check_paths(source, {kk: a[kk] for kk in PATH_KEYS}, n_v)
    check_mouth_width(source, "mean", mean, paths["outer_upper"])
    regions = regions_from_arrays(source, a["regions"], a["region_names"])
    fr = check_array(source, "face_region", a["face_region"], (2,), "int")
    check_regions(source, fr, regions, n_v)
    neutral, modes, names = check_ict_extras(source, a, n_v)
    if neutral is not None:
        check_mouth_width(source, "neutral", neutral, paths["outer_upper"])
    visemes = _check_visemes(source, a)
    return MotionModel(
        mean=torch.from_numpy(mean.astype(np.float32)),
        components=torch.from_numpy(comps.astype(np.float32)),
        explained_variance=torch.from_numpy(var.astype(np.float64)),
        explained_ratio=torch.from_numpy(ratio.astype(np.float64)),
        faces=torch.from_numpy(faces.astype(np.int64)),
        axis=torch.from_numpy(axis.astype(np.float64)),
        paths={kk: torch.from_numpy(p) for kk, p in paths.items()},
        contour_error_mm={"mean": float(cerr[0]), "max": float(cerr[1])},
        n_postures=int(n_p), face_region=(int(fr[0]), int(fr[1])), regions=regions,
        neutral=None if neutral is None else torch.from_numpy(neutral),
        expression_modes=None if modes is None else torch.from_numpy(modes),
        expression_names=names, viseme_error_mm=visemes)


def _check_visemes(source: str, a: dict) -> dict[str, dict[str, float]]:
    """The optional ``viseme_names`` (C,) / ``viseme_error_mm`` (C, 2) pair as a dict."""
    present = [k for k in ("viseme_names", "viseme_error_mm") if k in a]
    if not present:
        return {}
    if len(present) == 1:
        raise FrameInputError(f"{source}: viseme_names and viseme_error_mm must come together, "
                              f"got only {present[0]}")
    names = check_array(source, "viseme_names", a["viseme_names"], (None,), "str")
    err = check_array(source, "viseme_error_mm", a["viseme_error_mm"], (len(names), 2))
    if (err < 0).any():
        raise FrameInputError(f"{source}: viseme_error_mm must be >= 0, got "
                              f"{float(err.min()):.6g}")
    if len(set(names.tolist())) != len(names):
        raise FrameInputError(f"{source}: viseme_names must be distinct, got {names.tolist()}")
    return {str(nm): {"rms_mm": float(e[0]), "max_mm": float(e[1])} for nm, e in zip(names, err)}


def load_motion(path: str | os.PathLike) -> MotionModel:
    """Read and validate a ``liptorch-motion/1`` file (one-line FrameInputError on error)."""
    source = f"motion file {Path(path)}"
    with open_npz(path, "motion") as data:
        arrays = {k: data[k] for k in data.files}
    return _validate_arrays(source, arrays)
