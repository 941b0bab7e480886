"""One Gauss-Newton step of pose, scale and model coefficients together (point-to-plane).

The model point ``y_k = s·R·(n_k + B_k c) + t`` in the scan's frame is linearised in the
coefficient step ``δc``, a small rotation ``ω`` about the points' centroid ``o``, a translation
``δt`` and a log-scale step ``δσ``:

    y_k(δ) ≈ y_k + s·R·B_k δc + ω × (y_k − o) + δt + δσ (y_k − t)

and the point-to-plane residuals ``n̂_kᵀ (y_k(δ) − p_k)`` of the closest-point pairs are solved
in least squares together with the Gaussian prior on ``c + δc`` (identity ~ N(0, 1/λ_I),
expression ~ N(0, 1/λ_E), within their bounds) and on the scale (``λ_s (σ + δσ)²``).  Solving
pose and shape at once keeps the identity from absorbing a pose error (a local minimum that
alternating the two falls into).
"""
from __future__ import annotations

import numpy as np

from .rigid import Pose
from .template import IDENTITY_BOUND, FaceTemplate, bounded_quadratic

__all__ = ["joint_step", "rodrigues"]


def rodrigues(omega: np.ndarray) -> np.ndarray:
    """The rotation ``(3, 3)`` of the rotation vector ``omega (3,)``."""
    th = float(np.linalg.norm(omega))
    if th < 1e-12:
        return np.eye(3)
    k = omega / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * (kx @ kx)


def joint_step(t: FaceTemplate, pose: Pose, coeffs: np.ndarray, sel: np.ndarray,
               points: np.ndarray, normals: np.ndarray, weights: np.ndarray,
               prior_identity: float, prior_expression: float, prior_scale: float = 1e4,
               extra=None) -> tuple[Pose, np.ndarray]:
    """One step from ``pose``/``coeffs (P,)``: local vertices ``sel (M,)`` paired with scan
    ``points (M, 3)`` mm with unit ``normals (M, 3)`` (point-to-plane), ``weights (M,)``.
    ``extra``: optional point-to-point pairs ``(local ids (L,), scan points (L, 3), weights (L,))``
    (landmarks).  Returns the new pose and coefficients."""
    p_n = t.n_coeffs
    n_id = t.n_identity
    x = t.shape(coeffs)
    y = pose.apply(x)
    o = y[sel].mean(0)
    sr = pose.scale * pose.R
    rows, rhs, wts = [], [], []

    def block(ids, dirs, target, w):
        # one row per (pair, direction): dirsᵀ(y(δ) − target)
        rd = dirs @ sr  # (M, 3): (sR)ᵀ n
        yy = y[ids]
        j_c = (rd[:, None, :] @ t.basis_t[ids])[:, 0]
        j_w = np.cross(yy - o, dirs)
        j_s = np.einsum("mk,mk->m", yy - pose.t, dirs)[:, None]
        rows.append(np.hstack([j_c, j_w, dirs, j_s]))
        rhs.append(-np.einsum("mk,mk->m", yy - target, dirs))
        wts.append(w)

    block(sel, normals, points, weights)
    if extra is not None and len(extra[0]):
        ids, tgt, w = extra
        for k in range(3):
            e = np.zeros((len(ids), 3))
            e[:, k] = 1.0
            block(ids, e, tgt, w)
    j = np.concatenate(rows)
    r = np.concatenate(rhs)
    w = np.concatenate(wts)
    jw = j * w[:, None]
    h = jw.T @ j
    g = jw.T @ r
    lam = np.r_[np.full(n_id, prior_identity), np.full(p_n - n_id, prior_expression)]
    sigma = np.log(pose.scale)
    h[np.arange(p_n), np.arange(p_n)] += lam
    g[:p_n] -= lam * coeffs
    h[-1, -1] += prior_scale
    g[-1] -= prior_scale * sigma
    h[p_n:p_n + 6, p_n:p_n + 6] += 1e-6 * np.eye(6)
    lo = np.r_[-IDENTITY_BOUND - coeffs[:n_id], -coeffs[n_id:], np.full(7, -np.inf)]
    hi = np.r_[IDENTITY_BOUND - coeffs[:n_id], 1.0 - coeffs[n_id:], np.full(7, np.inf)]
    d = bounded_quadratic(h, g, lo, hi)
    new_c = coeffs + d[:p_n]
    omega, dt, ds = d[p_n:p_n + 3], d[p_n + 3:p_n + 6], d[p_n + 6]
    rot = rodrigues(omega)
    # the scale about t first (y − t grows by e^δσ), then the rotation about o and the shift
    new_r = rot @ pose.R
    new_t = rot @ (pose.t - o) + o + dt
    return Pose(R=new_r, t=new_t, scale=pose.scale * float(np.exp(ds))), new_c
