"""The optimisers of speaker adaptation: batched Levenberg–Marquardt (+ L-BFGS polish) and the
seed's per-section Nelder–Mead baseline."""
from __future__ import annotations

import numpy as np
import torch

from ..geometry import curves
from .fitsettings import FitSettings
from .problem import (SectionProblem, coords, hidden_jacobian, linear_start, objective, regular_rows,
                      seed_jacobian, seed_residual, smooth_scale, tile)


def optimize_autograd(prob: SectionProblem, s: FitSettings) -> torch.Tensor:
    """Batched Levenberg–Marquardt from two starts per section; the better one is kept.

    The starts are the linear least-squares solution and the thickness-corrected parameters (the
    baseline's start), run together as one batch of 2·C sections, so the fit explores the
    baseline's basin too at little extra cost.
    """
    C = len(prob.start)
    both = tile(prob, 2)
    x0 = torch.cat([linear_start(prob, s.w_prior), prob.start])
    x = levenberg_marquardt(both, x0, s)
    with torch.no_grad():
        r = seed_residual(x, both)
        f = (r * r).sum(-1).mean(-1) + (regular_rows(x, both, s) ** 2).sum(-1)
    best = (f[C:] < f[:C])
    x = torch.where(best[:, None], x[C:], x[:C])
    if s.w_curve and s.lbfgs_iters:
        x = lbfgs_polish(prob, x, s)
    if s.hidden_shift == "shrunk" and prob.cond_gain is not None:
        x = shrunk_hidden_shift(prob, x, s)
    return x


def shrunk_hidden_shift(prob: SectionProblem, x: torch.Tensor, s: FitSettings) -> torch.Tensor:
    """The hidden half moved by the learned conditional's shift B (v − v⁰), shrunk toward the
    start (positive-part James–Stein): h = h⁰ + g · B (v − v⁰), g = max(0, 1 − k / m²) with m² the
    shift's Mahalanobis size under the conditional precision, k = ``shift_threshold``: a shift no
    larger than the conditional's own spread is a guess and leaves the start; a large one is kept."""
    v, h = list(curves.VISIBLE), list(curves.HIDDEN)
    shift = (prob.cond_gain @ (x[:, v] - prob.start[:, v]).unsqueeze(-1)).squeeze(-1)  # (C, 6)
    m2 = (shift.unsqueeze(-2) @ prob.cond_precision @ shift.unsqueeze(-1)).reshape(-1)
    g = (1 - s.shift_threshold / m2.clamp_min(1e-12)).clamp_min(0)
    out = x.clone()
    out[:, h] = prob.start[:, h] + g.unsqueeze(-1) * shift
    return out


def levenberg_marquardt(prob: SectionProblem, x: torch.Tensor, s: FitSettings) -> torch.Tensor:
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
                      + ([hidden_jacobian(prob, s)] if s.w_hidden and prob.hidden_basis is not None else [])
                      + ([torch.diag_embed(2 ** 0.5 * smooth_scale(prob, s))] if s.w_smooth or s.w_smooth_hidden else []),
                      1)  # (C, rows of regular_rows, 6), in its order

    def rows(p):
        t_star = curves.extreme_t(p)
        return torch.cat([seed_residual(p, prob, t_star).reshape(C, -1) / mv ** 0.5, regular_rows(p, prob, s)],
                         -1), t_star

    def autograd_jacobian(p):
        rep = p.detach().expand(n_rows, C, P).clone().requires_grad_(True)
        with torch.enable_grad():
            res = seed_residual(rep.reshape(-1, P), tiled).reshape(n_rows, C, n_rows)
            torch.diagonal(res, dim1=0, dim2=2).sum().backward()
        return rep.grad.permute(1, 0, 2)[..., :curves.N_COORDS] / mv ** 0.5  # (C, 2·Mv, 14)

    if s.jacobian == "autograd":
        tiled = tile(prob, n_rows)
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


def lbfgs_polish(prob: SectionProblem, x: torch.Tensor, s: FitSettings) -> torch.Tensor:
    """L-BFGS on the full objective (with the point-to-curve term)."""
    tau = x[..., curves.TAU:].detach()
    x = coords(x).detach().requires_grad_(True)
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

    The seed objective of a section is mean_m |r_m|² with r affine in the visible side's 8
    coordinates (the samples t = τ·m/(M_v − 1) are fixed): r = A v + b, A (2·M_v, 8) the closed-form
    Jacobian (:func:`seed_jacobian`), b the residual at v = 0; Nelder–Mead evaluates it in numpy
    (the same function as :func:`seed_residual`, to rounding, without a torch call per evaluation).
    ``progress(1)`` is called after each section (seconds in all)."""
    from scipy.optimize import minimize

    n = 8  # the visible side C1–C3, M: the seed rows see nothing else
    mv = prob.target_ab.shape[1]
    with torch.no_grad():
        J = seed_jacobian(prob.start, prob)  # (C, 2·Mv, 14)
        r0 = seed_residual(prob.start, prob).reshape(len(J), -1)  # (C, 2·Mv) at the start
        b = r0 - (J[..., :n] @ coords(prob.start)[:, :n].unsqueeze(-1)).squeeze(-1)  # residual at v = 0
    out = prob.start.clone()
    for c in range(len(prob.start)):
        A_c, b_c = J[c, :, :n].numpy(), b[c].numpy()

        def f(v: np.ndarray) -> float:
            r = A_c @ v + b_c
            return float(r @ r) / mv

        res = minimize(f, coords(prob.start[c]).numpy()[:n], method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-4, "maxiter": 200 * n, "maxfev": 200 * n})
        out[c, :n] = torch.as_tensor(res.x, dtype=out.dtype)
        if progress is not None:
            progress(1)
    return out
