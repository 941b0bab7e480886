"""The normalised fitting problem of the covered sections: residual rows, Jacobians, the objective.

See :mod:`liptorch.fitting.fit` for the objective's terms.  Every function works on all covered
sections at once (C of them): params (C, 15), control coordinates (C, 14).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..geometry import curves
from ..geometry.polyline import nearest_on_polyline
from .fitsettings import FitSettings
from .targets import Targets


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
    cond_gain: torch.Tensor | None = None  # (C, 6, 8) the learned conditional's gain B (hidden_shift "shrunk")
    cond_precision: torch.Tensor | None = None  # (C, 6, 6) its precision Λ_h|v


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


def coords(params: torch.Tensor) -> torch.Tensor:
    """(C, 15) → (C, 14): the control coordinates (τ dropped)."""
    return params[..., :curves.N_COORDS]


def with_tau(x: torch.Tensor, prob: SectionProblem) -> torch.Tensor:
    """(C, 14) control coordinates → (C, 15) params with the start's τ."""
    return torch.cat([x, prob.start[..., curves.TAU:]], -1)


def curve_distance(params: torch.Tensor, prob: SectionProblem, n: int = 48) -> torch.Tensor:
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
        e = e + s.w_curve * (curve_distance(params, prob) ** 2).mean(-1).sum()
    D = prob.scale.repeat(1, curves.N_FREE)  # (C, 14) = (d, h, …, d, h)
    if s.w_smooth or s.w_smooth_hidden:
        diff = coords(params - params[prob.next]) * smooth_scale(prob, s)
        e = e + (diff * diff).sum()
    if s.w_hidden and prob.hidden_basis is not None:
        e = e + (hidden_rows(params, prob, s) ** 2).sum()
    if prob.prior_A is not None:
        e = e + (prior_rows(params, prob, s) ** 2).sum()
    elif s.w_prior:
        dp = coords(params - prob.start) * D
        e = e + s.w_prior * (dp * dp).sum()
    return e


def smooth_scale(prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """(C, 14): √w · D per control coordinate of the smoothness term, w = w_smooth on the visible
    side (C1–C3, M) and w_smooth_hidden on the hidden half (C5–C7)."""
    w = prob.scale.new_full((curves.N_COORDS,), s.w_smooth ** 0.5)
    w[list(curves.HIDDEN)] = s.w_smooth_hidden ** 0.5
    return prob.scale.repeat(1, curves.N_FREE) * w


def hidden_rows(params: torch.Tensor, prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """(C, 2·M_h) mm rows of the hidden-half term: √(w_hidden / M_h) · D N_h (c − c⁰)."""
    nh = prob.hidden_basis
    dc = coords(params - prob.start).reshape(-1, curves.N_FREE, 2)
    return ((s.w_hidden / nh.shape[1]) ** 0.5 * (nh @ dc) * prob.scale.unsqueeze(1)).reshape(len(params), -1)


def hidden_jacobian(prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """(C, 2·M_h, 14) constant Jacobian of :func:`hidden_rows`."""
    nh = prob.hidden_basis
    eye = torch.eye(2, dtype=nh.dtype, device=nh.device)
    J = torch.einsum("cmj,ck,kl->cmkjl", nh, prob.scale, eye) * (s.w_hidden / nh.shape[1]) ** 0.5
    return J.reshape(len(nh), -1, curves.N_COORDS)


def prior_rows(params: torch.Tensor, prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """(C, R) residual rows of the prior: √w_prior · D (p − p⁰) mm, or the learned prior's
    ``prior_A p − prior_c``."""
    if prob.prior_A is not None:
        return (prob.prior_A @ coords(params).unsqueeze(-1)).squeeze(-1) - prob.prior_c
    return s.w_prior ** 0.5 * coords(params - prob.start) * prob.scale.repeat(1, curves.N_FREE)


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
    anchor = mean if s.hidden_anchor == "mean" else start  # "start": h⁰ + B (v − v⁰), the start moved as v moves
    offset = anchor[:, h] - (gain @ anchor[:, v].unsqueeze(-1)).squeeze(-1)  # h − B v at the anchor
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


def regular_rows(params: torch.Tensor, prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """(C, rows) mm residual rows of the prior and (block-Jacobi) smoothness terms."""
    rows = [prior_rows(params, prob, s)]
    if s.w_hidden and prob.hidden_basis is not None:
        rows.append(hidden_rows(params, prob, s))
    if s.w_smooth or s.w_smooth_hidden:
        nb = 0.5 * (params[prob.next] + params[prob.prev]).detach()
        rows.append(2 ** 0.5 * coords(params - nb) * smooth_scale(prob, s))
    return torch.cat(rows, -1)


def tile(prob: SectionProblem, n: int) -> SectionProblem:
    """The problem repeated n times along the section axis (for batched Jacobians)."""
    C = len(prob.start)
    return SectionProblem(prob.target_ab.repeat(n, 1, 1), prob.scale.repeat(n, 1), prob.start.repeat(n, 1),
                          prob.prev.repeat(n) + C * torch.arange(n).repeat_interleave(C),
                          prob.next.repeat(n) + C * torch.arange(n).repeat_interleave(C),
                          None if prob.prior_A is None else prob.prior_A.repeat(n, 1, 1),
                          None if prob.prior_c is None else prob.prior_c.repeat(n, 1),
                          None if prob.hidden_basis is None else prob.hidden_basis.repeat(n, 1, 1))
