"""The contour-driven lip model: contours → sections → B-spline curves → lip surface.

``LipModel`` holds the fixed data (section layout, triangles, labels, default control
parameters) as buffers and the speaker's fitted control parameters as an ``nn.Parameter``.
:func:`generate` is the parameter-free functional form used for batched inference.

Stages (the ATR method's Figures 6, 7, 8):

* ``basic``: planes ⟂ the outer contour, lip height from the outer contours, default control
  points (the ATR method, section 2.1);
* ``thickness``: planes turned toward the inner contour, lip height from it, the margin raised
  (the ATR method's curves: b2 solved; version 2: M, C3, C5 together, :func:`curves.solve_middle_height`) so every
  curve reaches its P_i (the ATR method, section 2.2 (1));
* ``adapted``: the thickness planes with the speaker's fitted control points (the ATR method, section 3).
"""
from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, field, replace

import numpy as np
import torch
from torch import nn

from . import curves
from .contours import Contours
from .cylinder import CylinderFrame
from ..errors import ConfigError, ContourError, LiptorchError
from ..settings import check_bool, check_choice, check_float, check_floats, check_int
from .polyline import resample_polyline
from .sections import LOWER, SectionGeometry, SectionLayout, section_geometry
from .surface import build_faces, uvs, vertex_labels, vertex_normals, vertices
from .thickness import correspondences, extreme_point, turn_toward

STAGES = ("basic", "thickness", "adapted")
CONTROL_PRIORS = ("seed", "learned")
#: upper bounds that keep a model's tensors small: at most 402 · 128 vertices (1.2 MB float64) a frame
MAX_SECTIONS_PER_LIP = 200
MAX_SAMPLES = 128
MAX_RESAMPLE = 4096


@dataclass
class LipConfig:
    """Settings of the lip model (lengths in mm)."""

    depth_mm: float = 12.0  # d_c of the ATR method's eq. (1)
    allow_any_depth: bool = False  # the ATR method assumes 8 < d_c < 20
    n_upper: int = 40
    n_lower: int = 20
    upper_density: float = 0.5
    lower_density: float = 0.0
    samples: int = 16  # M, samples per section curve
    visible_samples: int = 8  # samples on [P_o, lip margin]
    resample: int = 64  # arc-length resampling of the outer contours (0.8 mm spacing on a 50 mm mouth)
    blend_x: float = 0.12  # corner blend width, in normalised x
    lip_height_upper: tuple[float, float] = (0.70, 0.45)  # basic height: min(κ·d, φ·gap)
    lip_height_lower: tuple[float, float] = (0.85, 0.55)
    min_height_mm: float = 0.5
    smooth_passes: int = 1
    smooth_max_shift_mm: float = 0.15
    turn_iters: int = 2  # fixed-point iterations of the plane turn (θ error 5e-5 mm after 2)
    texture_fold: float = 0.5
    # the ATR method's control points: 6 numbers (its five-point curve, curves.upgrade) or 15 (version 2)
    upper_params: tuple = curves.DEFAULT_UPPER
    lower_params: tuple = curves.DEFAULT_LOWER
    # default control points: "seed" (the ATR method's: upper_params / lower_params, drawn after MRI profiles) or
    # "learned" (per section, the mean of liptorch/data/lip_prior_v2.npz: curves fitted to the
    # true ICT lips, inside included; upper_params / lower_params are then unused)
    control_prior: str = "learned"

    def __post_init__(self):
        """Every field checked (one-line ``ConfigError``); numbers and tuples normalised."""
        self.allow_any_depth = check_bool("allow_any_depth", self.allow_any_depth)
        # d(0) = d_c − 5 at the corners must stay positive; beyond 60 mm the "inside of the
        # mouth" would reach the back of the head
        self.depth_mm = check_float("depth_mm", self.depth_mm, 5.0, 60.0, lo_open=True, unit="mm")
        if not self.allow_any_depth and not 8.0 < self.depth_mm < 20.0:
            raise ConfigError(f"depth_mm: expected 8 < d_c < 20 mm (the ATR method's eq. 1; allow_any_depth=True to override), "
                              f"got {self.depth_mm}")
        self.n_upper = check_int("n_upper", self.n_upper, 2, MAX_SECTIONS_PER_LIP)
        self.n_lower = check_int("n_lower", self.n_lower, 2, MAX_SECTIONS_PER_LIP)
        # x = u + a·sin(2πu)/(2π) has dx/du = 1 + a·cos(2πu): monotonic (sections in order, none
        # folded back over another) exactly when |a| < 1
        for name in ("upper_density", "lower_density"):
            setattr(self, name, check_float(name, getattr(self, name), -1.0, 1.0, lo_open=True, hi_open=True))
        self.samples = check_int("samples", self.samples, 3, MAX_SAMPLES)
        self.visible_samples = check_int("visible_samples", self.visible_samples, 2, self.samples - 1)
        self.resample = check_int("resample", self.resample, 8, MAX_RESAMPLE)
        self.blend_x = check_float("blend_x", self.blend_x, 0.0, 0.5, lo_open=True)
        # (κ, φ): basic lip height min(κ·d, φ·gap); φ is the lip's share of the outer-contour gap
        for name in ("lip_height_upper", "lip_height_lower"):
            kappa, phi = check_floats(name, getattr(self, name), 2, 0.0, None, lo_open=True)
            if kappa > 3.0 or phi > 1.0:
                raise ConfigError(f"{name}: expected (κ, φ) with 0 < κ ≤ 3 and 0 < φ ≤ 1, got {getattr(self, name)!r}")
            setattr(self, name, (kappa, phi))
        self.min_height_mm = check_float("min_height_mm", self.min_height_mm, 0.0, 20.0, lo_open=True, unit="mm")
        self.smooth_passes = check_int("smooth_passes", self.smooth_passes, 0, 100)
        self.smooth_max_shift_mm = check_float("smooth_max_shift_mm", self.smooth_max_shift_mm, 0.0, 10.0, unit="mm")
        self.turn_iters = check_int("turn_iters", self.turn_iters, 1, 100)
        self.texture_fold = check_float("texture_fold", self.texture_fold, 0.0, 1.0)
        # control points (a, b) in units of (depth, lip height); a curve reaching 5 depths away
        # is no lip
        for name in ("upper_params", "lower_params"):
            v = getattr(self, name)
            n = (curves.N_PARAMS if not isinstance(v, (str, bytes)) and hasattr(v, "__len__")
                 and len(v) == curves.N_PARAMS else curves.LEGACY_N_PARAMS)
            setattr(self, name, check_floats(name, v, n, -5.0, 5.0))
        self.control_prior = check_choice("control_prior", self.control_prior, CONTROL_PRIORS)
        if self.control_prior == "learned":  # own control points would be ignored without a word
            for name, default in (("upper_params", curves.DEFAULT_UPPER), ("lower_params", curves.DEFAULT_LOWER)):
                if getattr(self, name) != tuple(float(x) for x in default):
                    raise ConfigError(f"{name}: expected the ATR method's values with control_prior='learned' (the "
                                      f"learned means replace them; control_prior='seed' uses your own), got "
                                      f"{getattr(self, name)}")
        object.__setattr__(self, "_checked", True)

    def __setattr__(self, name: str, value) -> None:
        """A field set after construction is checked like the rest (on a copy, so a refused value
        leaves the config as it was)."""
        if self.__dict__.get("_checked") and name in self.__dataclass_fields__:
            value = getattr(replace(self, **{name: value}), name)
        object.__setattr__(self, name, value)

    @property
    def layout(self) -> SectionLayout:
        return SectionLayout(self.n_upper, self.n_lower, self.upper_density, self.lower_density)


@dataclass
class LipMesh:
    """Result of the lip model.

    verts: (..., V, 3) mm; uv: (..., V, 2); t: (..., V) curve parameter; faces: (F, 3) int64;
    region, lip, section: (V,) int64; geometry: section planes (leading dims flattened to B);
    params: (B, S, 15) control parameters used; q_inner: (B, S, 2) P_i in (θ, z) mm or None.
    """

    verts: torch.Tensor
    uv: torch.Tensor
    t: torch.Tensor
    faces: torch.Tensor
    region: torch.Tensor
    lip: torch.Tensor
    section: torch.Tensor
    geometry: SectionGeometry
    params: torch.Tensor
    q_inner: torch.Tensor | None = None
    extra: dict = field(default_factory=dict)


def default_params(config: LipConfig) -> torch.Tensor:
    """(S, 6) or (S, 15) float64 default control parameters: ``control_prior="seed"``: upper
    values for the upper lip and corners, lower values for the lower lip (the ATR method's six
    numbers: its thickness stage solves them as the ATR method did, :func:`curves.solve_middle_height`);
    ``"learned"``: the learned per-section mean (S, 15) (:func:`liptorch.geometry.prior.prior_params`)."""
    if config.control_prior == "learned":
        from .prior import prior_params

        return prior_params(config.layout)
    kind = config.layout.kind()
    up = torch.tensor(config.upper_params, dtype=torch.float64)
    lo = torch.tensor(config.lower_params, dtype=torch.float64)
    if up.shape != lo.shape:
        up, lo = curves.upgrade(up), curves.upgrade(lo)
    return torch.where((kind == LOWER)[:, None], lo, up)


@functools.lru_cache(maxsize=8)
def _plane_extreme(config_key: tuple) -> torch.Tensor:
    config = LipConfig(**dict(config_key))
    return extreme_point(curves.solve_middle_height(default_params(config)))


def plane_extreme(config: LipConfig) -> torch.Tensor:
    """(S, 2) normalised margin point of the default curves with the margin solved (defines the planes)."""
    return _plane_extreme(tuple(sorted(asdict(config).items())))


def _flatten(contours: Contours) -> tuple[tuple, list[torch.Tensor], CylinderFrame]:
    polys = list(contours.tensors())
    lead = polys[0].shape[:-2]
    for name, p in zip(("outer_upper", "outer_lower", "inner_upper", "inner_lower"), polys):
        if p.dim() < 2 or p.shape[-1] != 3:
            raise ContourError(f"{name}: expected a (..., N, 3) tensor, got shape {tuple(p.shape)}")
        if p.shape[:-2] != lead:
            raise ContourError(f"{name}: expected leading dims {tuple(lead)}, got {tuple(p.shape[:-2])}")
        if p.shape[-2] < 3:
            raise ContourError(f"{name}: expected at least 3 points, got {p.shape[-2]}")
    B = int(torch.tensor(lead).prod()) if len(lead) else 1
    flat = [p.reshape(B, p.shape[-2], 3) for p in polys]
    ref = flat[0]
    fr = contours.frame

    def expand(v: torch.Tensor) -> torch.Tensor:
        v = v.to(dtype=ref.dtype, device=ref.device)
        return v.reshape(1, 3) if v.dim() == 1 else v.reshape(B, 3)  # a shared frame stays (1, 3)

    return lead, flat, CylinderFrame(expand(fr.origin), expand(fr.up), expand(fr.front))


def section_planes(contours: Contours, config: LipConfig, params: torch.Tensor, stage: str):
    """Section geometry and control parameters of a stage.

    params: (S, 15) or (B, S, 15) (the ATR method's (..., 6) are upgraded, :func:`curves.upgrade`) →
    (lead dims, geometry, params (B, S, 15), q_inner (B, S, 2) or None).
    """
    if stage not in STAGES:
        raise ConfigError(f"stage: expected one of {', '.join(STAGES)}, got {stage!r}")
    lead, (ou, ol, iu, il), frame = _flatten(contours)
    # The outer contours are resampled by arc length; the inner ones are searched as given: the
    # nearest point on a polyline does not depend on its density, and resampling a contour whose
    # noise is mostly in r (the ATR method, section 2.2 (1)) by 3-D arc length would move it in (θ, z).
    ou, ol = (resample_polyline(p, config.resample) for p in (ou, ol))
    layout = config.layout
    geo = section_geometry(ou, ol, frame, layout, config.depth_mm, config.blend_x,
                           (config.lip_height_upper, config.lip_height_lower), config.min_height_mm,
                           basic_height=(stage == "basic"))
    B, S = ou.shape[0], layout.n_sections
    params = params.to(dtype=ou.dtype, device=ou.device)
    K = curves.N_PARAMS
    if params.dim() < 2 or params.shape[-2] != S or params.shape[-1] not in (K, curves.LEGACY_N_PARAMS):
        raise ConfigError(f"params: expected (..., {S}, {K}), got {tuple(params.shape)}")
    params = params.expand(B, S, params.shape[-1]) if params.dim() == 2 else params.reshape(B, S, params.shape[-1])
    q_i = None
    if stage != "basic":
        # The turned planes depend on the contours only: they are found with the default control
        # points (margin solved), so every parameter set — fitted, or a new frame's — shares them.
        q_i = correspondences(geo, iu, il, layout, config.smooth_passes, config.smooth_max_shift_mm)
        geo = turn_toward(geo, q_i, plane_extreme(config).to(ou), config.turn_iters)
        if stage == "thickness":
            params = curves.solve_middle_height(params)
    return lead, geo, curves.upgrade(params), q_i


def surface_from_planes(geo: SectionGeometry, params: torch.Tensor, config: LipConfig, texture) -> tuple:
    """Sample the curves.  → verts (B, V, 3), uv (B, V, 2), t (B, V)."""
    t_star = curves.extreme_t(params)
    t = curves.sample_t(t_star, config.samples, config.visible_samples)  # (B, S, M)
    ab = curves.curve_points(params, t)
    verts = vertices(geo.p_o, geo.e_d, geo.e_h, geo.depth, geo.height, ab)
    uv = uvs(verts, geo.frame, texture, config.samples, config.visible_samples, config.texture_fold)
    return verts, uv, t.reshape(t.shape[0], -1)


def generate(contours: Contours, params: torch.Tensor, config: LipConfig, stage: str = "thickness",
             topology: dict | None = None) -> LipMesh:
    """Parameter-free lip model.

    contours: polylines (..., N, 3) mm; params: (S, 15) or (..., S, 15) normalised control
    parameters, used by every stage (:func:`default_params` gives the ATR method's basic and thickness
    models; for ``thickness`` the margin height is re-solved).  → :class:`LipMesh` with verts (..., V, 3), V = S·M.
    """
    lead, geo, p, q_i = section_planes(contours, config, params, stage)
    verts, uv, t = surface_from_planes(geo, p, config, contours.texture)
    if topology is None:
        topology = {"faces": build_faces(config.layout, config.samples),
                    **vertex_labels(config.layout, config.samples, config.visible_samples)}
    V = verts.shape[1]
    return LipMesh(verts.reshape(*lead, V, 3), uv.reshape(*lead, V, 2), t.reshape(*lead, V),
                   topology["faces"], topology["region"], topology["lip"], topology["section"], geo, p, q_i)


class LipModel(nn.Module):
    """Lip model with the speaker's fitted control parameters.

    Buffers: ``faces`` (F, 3), ``region``/``lip``/``section`` (V,), ``x`` (S,), ``default_params``
    (S, 6) or (S, 15).  Parameter: ``params`` (S, 15), initialised to the defaults, set by speaker adaptation.
    """

    def __init__(self, config: LipConfig | None = None):
        super().__init__()
        self.config = config or LipConfig()
        c = self.config
        self.register_buffer("faces", build_faces(c.layout, c.samples))
        for k, v in vertex_labels(c.layout, c.samples, c.visible_samples).items():
            self.register_buffer(k, v)
        self.register_buffer("x", c.layout.x())
        self.register_buffer("default_params", default_params(c))
        self.params = nn.Parameter(curves.upgrade(self.default_params).clone())

    @property
    def topology(self) -> dict:
        return {"faces": self.faces, "region": self.region, "lip": self.lip, "section": self.section}

    def forward(self, contours: Contours, stage: str = "adapted") -> LipMesh:
        """contours: polylines (..., N, 3) mm → :class:`LipMesh` with verts (..., V, 3)."""
        params = self.params if stage == "adapted" else self.default_params
        return generate(contours, params, self.config, stage, self.topology)


def lip_mesh_arrays(mesh, index: int | None = None) -> dict[str, np.ndarray]:
    """Numpy arrays of a :class:`LipMesh` for :func:`liptorch.io.meshes.write_lip_mesh` (one face:
    ``index`` picks a batch item): verts (V, 3), normals (V, 3), uv (V, 2), t (V,), faces (F, 3), labels."""
    verts, uv, t = mesh.verts, mesh.uv, mesh.t
    if index is not None:
        verts, uv, t = verts[index], uv[index], t[index]
    if verts.dim() != 2:
        raise LiptorchError(f"mesh: expected one face (V, 3) to write, got shape {tuple(verts.shape)}")
    with torch.no_grad():
        normals = vertex_normals(verts[None], mesh.faces.to(verts.device))[0]
    f = lambda a: a.detach().cpu().numpy()  # noqa: E731
    return {"verts": f(verts), "normals": f(normals), "uv": f(uv), "t": f(t), "faces": f(mesh.faces),
            "region": f(mesh.region), "lip": f(mesh.lip), "section": f(mesh.section)}
