"""Speaker adaptation (seed 3.2): fit the section control points to the scan, all sections at once.

Unknowns: the fourteen in-plane coordinates (a1, b1, …, a7, b7) of the seven interior control
points of every covered section (P_o and P_b stay fixed; the margin knot τ of the start curve
too), in the section-local units of :mod:`liptorch.geometry.curves`, in the planes of the
thickness correction.

Objective (mm²), summed over covered sections s::

    E = Σ_s mean_m |C_s(t_sm) − T_sm|²                       seed objective (fixed correspondences)
      + w_curve Σ_s mean_m dist(T_sm, C_s)²                   point-to-curve term
      + Σ_(s,s') |W (p_s − p_s')|²                             neighbouring sections (same lip)
      + w_prior Σ_s |D (p_s − p⁰_s)|²                          keep an inside of the mouth (prior "fixed")

where t_sm = τ_s · m / (M_v − 1) are the model's visible samples (τ the lip margin), T_sm the
targets, D = diag(d, h, …, d, h) turns normalised coordinates into mm, W = D · diag(√w_smooth on
the visible side, √w_smooth_hidden on the hidden half), and p⁰ the thickness-corrected
defaults.  The scan only constrains the visible part.

With ``prior="learned"`` (the learned lip prior, :func:`liptorch.geometry.prior.prior_conditional`)
the last term is the learned Gaussian split in two: the visible side v (C1–C3 and the margin
point M) is pulled toward the thickness start by its marginal Mahalanobis distance,
w_learned (v − v⁰)ᵀ Σ_vv⁻¹ (v − v⁰), and the hidden half h (C5–C7, acting past the lip margin
only) toward its conditional mean given v, w_conditional |Lᵀ(h − μ_h − B (v − μ_v))|² with
Λ_h|v = L Lᵀ (``hidden_anchor="start"``: toward h⁰ + B (v − v⁰) instead): the scan moves the
visible points, and the inside follows them exactly as far as the learned correlation says.

The defaults (issue 20 item 3) set w_learned = w_conditional = w_smooth_hidden = 0: the visible
side is fitted to the scan with the smoothness across sections alone (no pull toward the prior,
which an identity it never saw does not follow) and the hidden half stays at the start, whose
shape the learned control prior (``LipConfig.control_prior``) gives, as the seed's per-section fit
leaves it; on held-out ICT faces that is at least as accurate as Nelder–Mead on every face, inside
and out, where the learned pulls were not (docs/fit-accuracy.md).  ``hidden_shift="shrunk"``
moves the hidden half after the fit by the learned conditional's shift given the fitted visible
side, shrunk toward the start where that shift is small (positive-part James–Stein,
:func:`liptorch.fitting.solvers.shrunk_hidden_shift`): nearer the truth on average (much nearer on
the synthetic speakers), but not on every held-out face.

Solver: the sample parameters t_sm = τ·m/(M_v − 1) are fixed, so the seed residual is linear in
the control points: one batched least-squares solve (normal equations, 4 × 4 per coordinate and
section) gives one start; batched Levenberg–Marquardt from it and from the thickness
parameters then minimises E (the seed rows' Jacobian in closed form, :func:`seed_jacobian`;
``jacobian="autograd"`` is the reference), and L-BFGS (torch autograd, strong-Wolfe line
search) polishes the full objective when w_curve > 0.  The baseline ``nelder-mead`` runs scipy's
Nelder–Mead per section on the seed objective (the visible side's 8 coordinates, all it sees)
from the same start with fminsearch's defaults (TolX = TolFun = 1e-4, at most 200 × 8
iterations and evaluations).
"""
from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch
import trimesh

from ..geometry import curves
from ..geometry.contours import Contours
from ..geometry.cylinder import CylinderFrame
from ..errors import ScanError
from .scanio import check_scan
from ..geometry.model import LipConfig, default_params, section_planes
from .fitsettings import JACOBIANS, OPTIMIZERS, PRIORS, FitSettings
from .problem import SectionProblem, build_problem, learned_prior_rows, linear_start, objective, seed_jacobian, seed_residual
from .solvers import optimize_autograd, optimize_nelder_mead
from .targets import extract_targets, q_function, Targets

__all__ = ["FitResult", "FitSettings", "JACOBIANS", "OPTIMIZERS", "PRIORS", "SectionProblem", "build_problem",
           "fit_speaker", "learned_prior_rows", "linear_start", "objective", "optimize_autograd",
           "optimize_nelder_mead", "seed_jacobian", "seed_residual"]
log = logging.getLogger(__name__)


@dataclass
class FitResult:
    """params: (S, 12) fitted; start: (S, 12) thickness parameters; targets: the seed's targets;
    residual_rms_mm: (S,) seed objective per section (NaN where uncovered); report: dict;
    geometry: the section planes the fit used."""

    params: torch.Tensor
    start: torch.Tensor
    targets: Targets
    residual_rms_mm: np.ndarray
    report: dict
    geometry: dict = field(default_factory=dict)  # p_o, e_d, e_h (S, 3); depth, height (S,) numpy


def _rms(r: torch.Tensor) -> np.ndarray:
    """(C, M_v, 2) residuals → (C,) RMS point distance, mm."""
    return torch.sqrt((r * r).sum(-1).mean(-1)).numpy()


def fit_speaker(scan: trimesh.Trimesh, contours: Contours, config: LipConfig | None = None,
                settings: FitSettings | None = None, progress=None) -> FitResult:
    """Fit the lip model of one face (contours with no leading dims) to its scan.

    ``progress(n)``: called as Nelder–Mead finishes sections (the autograd fit takes well under
    a second and does not report)."""
    config = config or LipConfig()
    settings = settings or FitSettings()
    with _torch_threads(1):  # hundreds of tiny kernels: intra-op threads only add overhead
        return _fit(scan, contours, config, settings, progress)


@contextlib.contextmanager
def _torch_threads(n: int):
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _fit(scan: trimesh.Trimesh, contours: Contours, config: LipConfig, settings: FitSettings,
         progress=None) -> FitResult:
    check_scan(scan)
    c64 = contours.to(dtype=torch.float64)
    t0 = time.perf_counter()
    with torch.no_grad():
        _, geo, p_thick, q_i = section_planes(c64, config, default_params(config), "thickness")
    g = {k: getattr(geo, k)[0] for k in ("p_o", "e_d", "e_h", "depth", "height")}
    frame = CylinderFrame(geo.frame.origin[0], geo.frame.up[0], geo.frame.front[0])
    mv = config.visible_samples
    targets = extract_targets(scan, g["p_o"].numpy(), g["e_d"].numpy(), g["e_h"].numpy(), q_i[0].numpy(),
                              q_function(frame, float(geo.r_ref[0])), mv, settings.targets)
    targets_s = time.perf_counter() - t0
    if not targets.valid.any():
        raise ScanError(f"scan: expected surface on the lips, got no section of the {len(targets.valid)} "
                        f"reaching from the outer to the inner contour: the scan does not cover the mouth")
    start = p_thick[0]
    params = start.clone()
    residual = np.full(len(start), np.nan)
    t1 = time.perf_counter()
    prob, idx = build_problem(targets, g["p_o"], g["e_d"], g["e_h"], g["depth"], g["height"], start, config.layout)
    if settings.prior == "learned":
        from ..geometry.prior import prior_conditional

        cond = {k: v[torch.as_tensor(idx)] for k, v in prior_conditional(config.layout).items()}
        prob.prior_A, prob.prior_c = learned_prior_rows(cond, prob.start, settings)
        prob.cond_gain, prob.cond_precision = cond["gain"].to(prob.start.dtype), cond["hidden_precision"].to(prob.start.dtype)
    if settings.w_hidden:
        t_s = curves.extreme_t(prob.start)
        t_h = curves.sample_t(t_s, config.samples, mv)[:, mv:]  # the start curve's hidden samples
        prob.hidden_basis = curves.basis(prob.start, t_h)[..., 1:-1].contiguous()
    if settings.optimizer == "autograd":
        fitted = optimize_autograd(prob, settings)
    else:
        fitted = optimize_nelder_mead(prob, progress)
    optimize_s = time.perf_counter() - t1
    params[idx] = fitted
    with torch.no_grad():
        residual[idx] = _rms(seed_residual(fitted, prob))
        start_rms = _rms(seed_residual(prob.start, prob))
    start_full = np.full(len(start), np.nan)
    start_full[idx] = start_rms
    uncovered = np.flatnonzero(~targets.valid).tolist()
    report = {
        "optimizer": settings.optimizer,
        "targets_s": targets_s,
        "optimize_s": optimize_s,
        "residual_rms_mm": [None if not np.isfinite(v) else float(v) for v in residual],
        "uncovered_sections": uncovered,
        "sections": int(len(start)),
        "covered_sections": int(targets.valid.sum()),
        "residual_rms_mm_median": float(np.nanmedian(residual)),
        "residual_rms_mm_thickness_median": float(np.median(start_rms)),
        "residual_rms_mm_start": [None if not np.isfinite(v) else float(v) for v in start_full],
        "settings": {k: v for k, v in asdict(settings).items() if k != "targets"},
    }
    log.info("fit (%s): %d/%d sections, targets %.3f s, optimisation %.3f s, median residual %.3f mm",
             settings.optimizer, report["covered_sections"], len(start), targets_s, optimize_s,
             report["residual_rms_mm_median"])
    return FitResult(params, start, targets, residual, report,
                     {k: v.numpy() for k, v in g.items()})
