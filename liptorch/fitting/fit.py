"""Speaker adaptation (seed 3.2): fit the section control points to the scan, all sections at once.

Unknowns: the fourteen in-plane coordinates (a1, b1, …, a7, b7) of the seven interior control
points of every covered section (P_o and P_b stay fixed; the margin knot τ of the start curve
too), in the section-local units of :mod:`liptorch.geometry.curves`, in the planes of the
thickness correction.

Objective (mm²), summed over covered sections s::

    E = Σ_s mean_m |C_s(t_sm) − T_sm|²                       seed objective (fixed correspondences)
      + w_curve Σ_s mean_m dist(T_sm, C_s)²                   point-to-curve term
      + w_smooth Σ_(s,s') |D (p_s − p_s')|²                   neighbouring sections (same lip)
      + w_prior Σ_s |D (p_s − p⁰_s)|²                          keep an inside of the mouth (prior "fixed")

where t_sm = τ_s · m / (M_v − 1) are the model's visible samples (τ the lip margin), T_sm the
targets, D = diag(d, h, …, d, h) turns normalised coordinates into mm, and p⁰ the
thickness-corrected defaults.  The scan only constrains the visible part; the prior and the
smoothness term are what keep the inside of the mouth anatomically shaped.

With ``prior="learned"`` (the learned lip prior, :func:`liptorch.geometry.prior.prior_conditional`)
the last term is the learned Gaussian split in two: the visible side v (C1–C3 and the margin
point M) is pulled toward the thickness start by its marginal Mahalanobis distance,
w_learned (v − v⁰)ᵀ Σ_vv⁻¹ (v − v⁰), and the hidden half h (C5–C7, acting past the lip margin
only) toward its conditional mean given v, w_conditional |Lᵀ(h − μ_h − B (v − μ_v))|² with
Λ_h|v = L Lᵀ: the scan moves the visible points, and the inside follows them exactly as far as
the learned correlation says (the data term never sees h, so nothing else moves it).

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
from ..geometry.polyline import nearest_on_polyline
from ..errors import ConfigError, ScanError
from ..settings import check_choice, check_float, check_int
from .scanio import check_scan
from ..geometry.model import LipConfig, default_params, section_planes
from .targets import TargetSettings, Targets, extract_targets, q_function

log = logging.getLogger(__name__)
OPTIMIZERS = ("autograd", "nelder-mead")
JACOBIANS = ("analytic", "autograd")
PRIORS = ("fixed", "learned")


@dataclass
class FitSettings:
    optimizer: str = "autograd"
    w_curve: float = 0.0
    w_smooth: float = 0.002
    w_prior: float = 0.0002
    # "fixed": the isotropic pull w_prior Σ|D(p − p⁰)|² toward the thickness-corrected defaults;
    # "learned": the visible control points' marginal Mahalanobis pull (w_learned) and the hidden
    # half's conditional Gaussian given them (w_conditional), liptorch/data/lip_prior_v2.npz: the
    # hidden control points follow the visible ones only as far as their learned correlation says
    prior: str = "learned"
    w_learned: float = 0.002
    w_conditional: float = 0.0001
    # hold the hidden half: w_hidden Σ_s mean_m |D_s N(t⁰_m) (c − c⁰)|², the start curve's hidden
    # samples (t⁰_m beyond its extreme point) kept in place unless the visible evidence pays for moving them
    w_hidden: float = 0.0
    lm_iters: int = 20
    lbfgs_iters: int = 30
    jacobian: str = "analytic"  # the Levenberg–Marquardt Jacobian: closed form, or autograd (the reference)
    targets: TargetSettings = field(default_factory=TargetSettings)

    def __post_init__(self):
        self.optimizer = check_choice("optimizer", self.optimizer, OPTIMIZERS)
        self.jacobian = check_choice("jacobian", self.jacobian, JACOBIANS)
        self.prior = check_choice("prior", self.prior, PRIORS)
        for k in ("w_curve", "w_smooth", "w_prior", "w_learned", "w_conditional", "w_hidden"):  # relative to the data term (weight 1)
            setattr(self, k, check_float(k, getattr(self, k), 0.0, 1000.0))
        self.lm_iters = check_int("lm_iters", self.lm_iters, 0, 10000)  # 0: the linear start only
        self.lbfgs_iters = check_int("lbfgs_iters", self.lbfgs_iters, 0, 10000)
        if not isinstance(self.targets, TargetSettings):
            raise ConfigError(f"targets: expected a TargetSettings, got {type(self.targets).__name__}")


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


@dataclass
class SectionProblem:
    """The normalised fitting problem of the covered sections (C of them).

    target_ab: (C, M_v, 2) targets in (a, b) units; scale: (C, 2) = (d, h) mm; start: (C, 12);
    prev, next: (C,) neighbour indices among the covered sections (self where none);
    prior_A, prior_c: (C, R, 12), (C, R): the prior's rows are ``prior_A p − prior_c`` (linear; the
    learned prior's R = 12, :func:`learned_prior_rows`), or None for the fixed isotropic prior
    (√w_prior · D (p − p⁰), built from the settings); hidden_basis: (C, M − M_v, 6) B-spline weights of the interior
    control points at the start curve's hidden samples, or None (no hidden-half term).
    """

    target_ab: torch.Tensor
    scale: torch.Tensor
    start: torch.Tensor
    prev: torch.Tensor
    next: torch.Tensor
    prior_A: torch.Tensor | None = None
    prior_c: torch.Tensor | None = None
    hidden_basis: torch.Tensor | None = None


def seed_residual(params: torch.Tensor, prob: SectionProblem, t_star: torch.Tensor | None = None) -> torch.Tensor:
    """(C, 12) → (C, M_v, 2) mm residuals of the model's visible samples against the targets.

    t_star: (C,) the sections' extreme parameters if already known (``curves.extreme_t(params)``)."""
    mv = prob.target_ab.shape[1]
    if t_star is None:
        t_star = curves.extreme_t(params)
    t = t_star.unsqueeze(-1) * torch.linspace(0, 1, mv, dtype=params.dtype, device=params.device)
    ab = curves.curve_points(params, t)
    return (ab - prob.target_ab) * prob.scale.unsqueeze(1)


def seed_jacobian(params: torch.Tensor, prob: SectionProblem, t_star: torch.Tensor | None = None) -> torch.Tensor:
    """Closed-form Jacobian of :func:`seed_residual` by the control coordinates: (C, 15) →
    (C, M_v·2, 14), rows in the order of ``seed_residual(params, prob).reshape(C, -1)``
    (sample-major, then a, b), columns (a1, b1, …, a7, b7).

    The residual of sample m is (C(t_m) − T_m)·(d, h) with t_m = τ·m/(M_v − 1): τ, the margin
    knot, is fixed, and C is linear in the control points, ∂C_a/∂a_j = ∂C_b/∂b_j = N_j(t_m).
    (t_star: unused, kept for the callers that pass the margin along.)
    """
    C, mv = len(params), prob.target_ab.shape[1]
    u = torch.linspace(0, 1, mv, dtype=params.dtype, device=params.device)
    t = curves.extreme_t(params).unsqueeze(-1) * u  # (C, Mv)
    n0 = curves.basis(params, t)[..., 1:-1]  # (C, Mv, 7): the interior control points' weights
    J = params.new_zeros(C, mv, 2, curves.N_COORDS)
    J[:, :, 0, 0::2] = n0  # C_a by a_j
    J[:, :, 1, 1::2] = n0  # C_b by b_j
    J = J * prob.scale[:, None, :, None]
    return J.reshape(C, 2 * mv, curves.N_COORDS)


def _coords(params: torch.Tensor) -> torch.Tensor:
    """(C, 15) → (C, 14): the control coordinates (τ dropped)."""
    return params[..., :curves.N_COORDS]


def _with_tau(x: torch.Tensor, prob: SectionProblem) -> torch.Tensor:
    """(C, 14) control coordinates → (C, 15) params with the start's τ."""
    return torch.cat([x, prob.start[..., curves.TAU:]], -1)


def _curve_distance(params: torch.Tensor, prob: SectionProblem, n: int = 48) -> torch.Tensor:
    """(C, M_v) mm: distance of each target to the densely sampled visible curve (+10 %)."""
    t_star = curves.extreme_t(params).detach()
    t = (t_star.unsqueeze(-1) * 1.1).clamp(max=1.0) * torch.linspace(0, 1, n, dtype=params.dtype, device=params.device)
    ab = curves.curve_points(params, t) * prob.scale.unsqueeze(1)  # (C, n, 2)
    tg = prob.target_ab * prob.scale.unsqueeze(1)  # (C, Mv, 2)
    e = tg - nearest_on_polyline(tg, ab)
    return torch.sqrt((e * e).sum(-1) + 1e-12)


def objective(params: torch.Tensor, prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    r = seed_residual(params, prob)
    e = (r * r).sum(-1).mean(-1).sum()
    if s.w_curve:
        e = e + s.w_curve * (_curve_distance(params, prob) ** 2).mean(-1).sum()
    D = prob.scale.repeat(1, curves.N_FREE)  # (C, 14) = (d, h, …, d, h)
    if s.w_smooth:
        diff = _coords(params - params[prob.next]) * D
        e = e + s.w_smooth * (diff * diff).sum()
    if s.w_hidden and prob.hidden_basis is not None:
        e = e + (_hidden_rows(params, prob, s) ** 2).sum()
    if prob.prior_A is not None:
        e = e + (_prior_rows(params, prob, s) ** 2).sum()
    elif s.w_prior:
        dp = _coords(params - prob.start) * D
        e = e + s.w_prior * (dp * dp).sum()
    return e


def _hidden_rows(params: torch.Tensor, prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """(C, 2·M_h) mm rows of the hidden-half term: √(w_hidden / M_h) · D N_h (c − c⁰)."""
    nh = prob.hidden_basis
    dc = _coords(params - prob.start).reshape(-1, curves.N_FREE, 2)
    return ((s.w_hidden / nh.shape[1]) ** 0.5 * (nh @ dc) * prob.scale.unsqueeze(1)).reshape(len(params), -1)


def _hidden_jacobian(prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """(C, 2·M_h, 14) constant Jacobian of :func:`_hidden_rows`."""
    nh = prob.hidden_basis
    eye = torch.eye(2, dtype=nh.dtype, device=nh.device)
    J = torch.einsum("cmj,ck,kl->cmkjl", nh, prob.scale, eye) * (s.w_hidden / nh.shape[1]) ** 0.5
    return J.reshape(len(nh), -1, curves.N_COORDS)


def _prior_rows(params: torch.Tensor, prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """(C, R) residual rows of the prior: √w_prior · D (p − p⁰) mm, or the learned prior's
    ``prior_A p − prior_c``."""
    if prob.prior_A is not None:
        return (prob.prior_A @ _coords(params).unsqueeze(-1)).squeeze(-1) - prob.prior_c
    return s.w_prior ** 0.5 * _coords(params - prob.start) * prob.scale.repeat(1, curves.N_FREE)


def learned_prior_rows(cond: dict, start: torch.Tensor, s: FitSettings) -> tuple[torch.Tensor, torch.Tensor]:
    """The learned prior's linear rows ``A x − c`` (C, 14) of the covered sections, x the control
    coordinates (params without τ).

    cond: :func:`liptorch.geometry.prior.prior_conditional` of those sections (mean (C, 15), gain
    (C, 6, 8), hidden_precision (C, 6, 6), visible_precision (C, 8, 8)); start: (C, 15) the
    thickness parameters.  Rows 0–7: √w_learned · L_vᵀ (v − v⁰) (Σ_vv⁻¹ = L_v L_vᵀ); rows 8–13:
    √w_conditional · L_hᵀ (h − μ_h − B (v − μ_v)) (Λ_h|v = L_h L_hᵀ).  → A (C, 14, 14), c (C, 14).
    """
    v, h = list(curves.VISIBLE), list(curves.HIDDEN)
    dt = start.dtype
    lv = torch.linalg.cholesky(cond["visible_precision"].to(dt)).transpose(-1, -2)  # (C, 8, 8)
    lh = torch.linalg.cholesky(cond["hidden_precision"].to(dt)).transpose(-1, -2)  # (C, 4, 4)
    gain, mean = cond["gain"].to(dt), cond["mean"].to(dt)
    C = len(start)
    A = start.new_zeros(C, curves.N_COORDS, curves.N_COORDS)
    A[:, :len(v), v] = s.w_learned ** 0.5 * lv
    A[:, len(v):, h] = s.w_conditional ** 0.5 * lh
    A[:, len(v):, v] = -s.w_conditional ** 0.5 * lh @ gain
    c_vis = s.w_learned ** 0.5 * (lv @ start[:, v].unsqueeze(-1)).squeeze(-1)
    offset = mean[:, h] - (gain @ mean[:, v].unsqueeze(-1)).squeeze(-1)  # h − B v at the conditional mean
    c_hid = s.w_conditional ** 0.5 * (lh @ offset.unsqueeze(-1)).squeeze(-1)
    return A, torch.cat([c_vis, c_hid], -1)


def linear_start(prob: SectionProblem, w_prior: float) -> torch.Tensor:
    """Batched least squares of the seed rows (the sample parameters t = τ·m/(M_v − 1) are
    fixed): the visible control points C1–C3 and M are solved, the hidden half (C5–C7, which the
    visible samples never see) stays at the start."""
    p0 = prob.start
    mv = prob.target_ab.shape[1]
    t = curves.extreme_t(p0).unsqueeze(-1) * torch.linspace(0, 1, mv, dtype=p0.dtype, device=p0.device)
    N = curves.basis(p0, t)  # (C, Mv, K)
    nv = len(curves.VISIBLE) // 2
    A = N[..., 1:1 + nv]  # unknown control points C1..C4
    held = N[..., 1 + nv:-1]  # C5, C6 at the start
    out = p0.clone()
    for k, fixed_end in ((0, 1.0), (1, 0.0)):  # a: P_b = (1, 0); b: 0 at both ends
        fixed = (held @ p0[:, 2 * nv + k:curves.N_COORDS:2].unsqueeze(-1)).squeeze(-1)
        rhs = prob.target_ab[..., k] - N[..., -1] * fixed_end - fixed  # (C, Mv)
        lam = w_prior * mv  # the same relative prior weight as in the objective
        AtA = A.transpose(1, 2) @ A + lam * torch.eye(nv, dtype=A.dtype, device=A.device)
        Atb = (A.transpose(1, 2) @ rhs.unsqueeze(-1)).squeeze(-1) + lam * p0[:, k:2 * nv:2]
        out[:, k:2 * nv:2] = torch.linalg.solve(AtA, Atb)
    return out


def build_problem(targets: Targets, p_o, e_d, e_h, depth, height, start: torch.Tensor,
                  layout) -> tuple[SectionProblem, np.ndarray]:
    """Normalise the covered sections' targets.  p_o, e_d, e_h: (S, 3) tensors; depth, height: (S,)."""
    idx = np.flatnonzero(targets.valid)
    dt = start.dtype
    T = torch.as_tensor(targets.points[idx], dtype=dt)
    rel = T - p_o[idx].unsqueeze(1)
    ab = torch.stack([(rel * e_d[idx].unsqueeze(1)).sum(-1) / depth[idx, None],
                      (rel * e_h[idx].unsqueeze(1)).sum(-1) / height[idx, None]], -1)
    pos = -np.ones(len(targets.valid), np.int64)
    pos[idx] = np.arange(len(idx))
    prev_all, next_all = (t.numpy() for t in layout.neighbours())
    nxt = np.array([pos[next_all[s]] if pos[next_all[s]] >= 0 else pos[s] for s in idx])
    prv = np.array([pos[prev_all[s]] if pos[prev_all[s]] >= 0 else pos[s] for s in idx])
    prob = SectionProblem(ab, torch.stack([depth[idx], height[idx]], -1), start[idx].clone(),
                          torch.as_tensor(prv), torch.as_tensor(nxt))
    return prob, idx


def _regular_rows(params: torch.Tensor, prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """(C, rows) mm residual rows of the prior and (block-Jacobi) smoothness terms."""
    D = prob.scale.repeat(1, curves.N_FREE)
    rows = [_prior_rows(params, prob, s)]
    if s.w_hidden and prob.hidden_basis is not None:
        rows.append(_hidden_rows(params, prob, s))
    if s.w_smooth:
        nb = 0.5 * (params[prob.next] + params[prob.prev]).detach()
        rows.append((2 * s.w_smooth) ** 0.5 * _coords(params - nb) * D)
    return torch.cat(rows, -1)


def _tile(prob: SectionProblem, n: int) -> SectionProblem:
    """The problem repeated n times along the section axis (for batched Jacobians)."""
    C = len(prob.start)
    return SectionProblem(prob.target_ab.repeat(n, 1, 1), prob.scale.repeat(n, 1), prob.start.repeat(n, 1),
                          prob.prev.repeat(n) + C * torch.arange(n).repeat_interleave(C),
                          prob.next.repeat(n) + C * torch.arange(n).repeat_interleave(C),
                          None if prob.prior_A is None else prob.prior_A.repeat(n, 1, 1),
                          None if prob.prior_c is None else prob.prior_c.repeat(n, 1),
                          None if prob.hidden_basis is None else prob.hidden_basis.repeat(n, 1, 1))


def optimize_autograd(prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """Batched Levenberg–Marquardt from two starts per section; the better one is kept.

    The starts are the linear least-squares solution and the thickness-corrected parameters (the
    baseline's start), run together as one batch of 2·C sections, so the fit explores the
    baseline's basin too at little extra cost.
    """
    C = len(prob.start)
    both = _tile(prob, 2)
    x0 = torch.cat([linear_start(prob, s.w_prior), prob.start])
    x = _levenberg_marquardt(both, x0, s)
    with torch.no_grad():
        r = seed_residual(x, both)
        f = (r * r).sum(-1).mean(-1) + (_regular_rows(x, both, s) ** 2).sum(-1)
    best = (f[C:] < f[:C])
    x = torch.where(best[:, None], x[C:], x[:C])
    if s.w_curve and s.lbfgs_iters:
        x = _lbfgs_polish(prob, x, s)
    return x


def _levenberg_marquardt(prob: SectionProblem, x: torch.Tensor, s: FitSettings) -> torch.Tensor:
    """Batched Levenberg–Marquardt over all sections.

    The seed rows' Jacobian is :func:`seed_jacobian`'s closed form (``jacobian="analytic"``) or,
    the reference, autograd: sections' seed residuals are independent, so all Jacobians come from
    ONE reverse pass, the parameters replicated once per residual row (2·M_v copies) and copy j
    only feeding row j.  The prior's rows are linear; the smoothness rows are linearised around the neighbours'
    current values (block Jacobi), which keeps every section's normal equations 12 × 12.
    """
    C, mv = len(x), prob.target_ab.shape[1]
    n_rows = 2 * mv
    P = x.shape[-1]
    D = prob.scale.repeat(1, curves.N_FREE)
    pad = x.new_zeros(C, P - curves.N_COORDS)  # τ is not fitted
    prior_J = prob.prior_A if prob.prior_A is not None else torch.diag_embed(s.w_prior ** 0.5 * D)
    reg_J = torch.cat([prior_J]
                      + ([_hidden_jacobian(prob, s)] if s.w_hidden and prob.hidden_basis is not None else [])
                      + ([torch.diag_embed((2 * s.w_smooth) ** 0.5 * D)] if s.w_smooth else []),
                      1)  # (C, rows of _regular_rows, 6), in its order

    def rows(p):
        t_star = curves.extreme_t(p)
        return torch.cat([seed_residual(p, prob, t_star).reshape(C, -1) / mv ** 0.5, _regular_rows(p, prob, s)],
                         -1), t_star

    def autograd_jacobian(p):
        rep = p.detach().expand(n_rows, C, P).clone().requires_grad_(True)
        with torch.enable_grad():
            res = seed_residual(rep.reshape(-1, P), tiled).reshape(n_rows, C, n_rows)
            torch.diagonal(res, dim1=0, dim2=2).sum().backward()
        return rep.grad.permute(1, 0, 2)[..., :curves.N_COORDS] / mv ** 0.5  # (C, 2·Mv, 14)

    if s.jacobian == "autograd":
        tiled = _tile(prob, n_rows)
    mu = torch.full((C,), 1e-3, dtype=x.dtype, device=x.device)
    x = x.detach()
    r, t_star = rows(x)
    f = (r * r).sum(-1)
    for _ in range(s.lm_iters):
        Js = seed_jacobian(x, prob, t_star) / mv ** 0.5 if s.jacobian == "analytic" else autograd_jacobian(x)
        J = torch.cat([Js, reg_J], 1)
        JtJ = J.transpose(1, 2) @ J
        g = (J.transpose(1, 2) @ r.unsqueeze(-1)).squeeze(-1)
        A = JtJ + mu[:, None, None] * torch.diag_embed(torch.diagonal(JtJ, dim1=1, dim2=2) + 1e-9)
        x_new = x + torch.cat([torch.linalg.solve(A, -g), pad], -1)
        r_new, t_new = rows(x_new)
        f_new = (r_new * r_new).sum(-1)
        ok = f_new < f
        gain = ((f - f_new) / f.clamp_min(1e-18)).clamp_min(0)
        x = torch.where(ok[:, None], x_new, x)
        r = torch.where(ok[:, None], r_new, r)
        t_star = torch.where(ok, t_new, t_star)
        f = torch.where(ok, f_new, f)
        mu = torch.where(ok, mu * 0.3, mu * 10).clamp(1e-9, 1e6)
        if bool((ok & (gain < 1e-7) | ~ok & (mu > 1e4)).all()):
            break
    return x.detach()


def _lbfgs_polish(prob: SectionProblem, x: torch.Tensor, s: FitSettings) -> torch.Tensor:
    """L-BFGS on the full objective (with the point-to-curve term)."""
    tau = x[..., curves.TAU:].detach()
    x = _coords(x).detach().requires_grad_(True)
    opt = torch.optim.LBFGS([x], lr=1.0, max_iter=s.lbfgs_iters, tolerance_grad=1e-9, tolerance_change=1e-12,
                            history_size=20, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        e = objective(torch.cat([x, tau], -1), prob, s)
        e.backward()
        return e

    opt.step(closure)
    return torch.cat([x.detach(), tau], -1)


def optimize_nelder_mead(prob: SectionProblem, progress=None) -> torch.Tensor:
    """Per-section Nelder–Mead on the seed objective (fminsearch defaults), from the same start.

    ``progress(1)`` is called after each section (it takes tens of seconds in all)."""
    from scipy.optimize import minimize

    out = prob.start.clone()
    for c in range(len(prob.start)):
        sub = SectionProblem(prob.target_ab[c:c + 1], prob.scale[c:c + 1], prob.start[c:c + 1],
                             torch.zeros(1, dtype=torch.long), torch.zeros(1, dtype=torch.long))

        def f(v: np.ndarray) -> float:
            r = seed_residual(_with_tau(torch.as_tensor(v, dtype=prob.start.dtype)[None], sub), sub)
            return float((r * r).sum(-1).mean())

        n = 8  # the visible side C1–C3, M: the seed rows see nothing else
        x0 = _coords(prob.start[c]).numpy()
        res = minimize(lambda v: f(np.concatenate([v, x0[n:]])), x0[:n], method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-4, "maxiter": 200 * n, "maxfev": 200 * n})
        out[c, :n] = torch.as_tensor(res.x, dtype=out.dtype)
        if progress is not None:
            progress(1)
    return out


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
