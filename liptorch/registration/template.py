"""The model's face region as registration fits it: a linear basis in mm, weights, a Laplacian.

``FaceTemplate`` holds the ICT model's ``face`` region (what a scanner sees) as
``x(c) = neutral + basis · c`` with ``c = [identity (I), expression (E)]`` in mm, the lips'
weights, the landmark and nose-tip vertices, and the uniform graph Laplacian of the region's
mesh (the non-rigid refinement's prior).  Identity and expression coefficients are found by a
bounded linear least-squares solve with a Gaussian prior (:meth:`FaceTemplate.solve_coefficients`).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import factorized

from ..sources.ict.lippaths import lip_vertex_masks, region_faces
from .scan import mesh_normals

log = logging.getLogger(__name__)

__all__ = ["FaceTemplate", "CM_TO_MM", "bounded_quadratic"]

CM_TO_MM = 10.0
#: identity weights are N(0, 1): the solve keeps them within this many standard deviations
IDENTITY_BOUND = 4.0


def bounded_quadratic(h: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                      max_iter: int = 100) -> np.ndarray:
    """``argmin ½ xᵀHx − gᵀx`` over ``lo ≤ x ≤ hi`` (``h (n, n)`` positive definite; ±inf bounds
    allowed): a primal active-set method that frees one bound variable at a time."""
    n = len(g)
    x = np.clip(np.linalg.solve(h, g), lo, hi)
    at_lo, at_hi = x <= lo, x >= hi
    for _ in range(max_iter):
        fixed = at_lo | at_hi
        free = ~fixed
        x = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
        if free.any():
            rhs = g[free] - h[np.ix_(free, fixed)] @ x[fixed]
            x[free] = np.linalg.solve(h[np.ix_(free, free)], rhs)
        bad_lo, bad_hi = free & (x < lo), free & (x > hi)
        if bad_lo.any() or bad_hi.any():
            at_lo |= bad_lo
            at_hi |= bad_hi
            continue
        grad = h @ x - g  # KKT: ≥ 0 at a lower bound, ≤ 0 at an upper one
        viol = np.where(at_lo, -grad, 0.0) + np.where(at_hi, grad, 0.0)
        if n == 0 or viol.max() <= 1e-10 * max(1.0, float(np.abs(g).max())):
            break
        k = int(np.argmax(viol))
        at_lo[k] = at_hi[k] = False
    return np.clip(x, lo, hi)


@dataclass
class FaceTemplate:
    """ids: (F,) model vertex ids of the face region; neutral: (F, 3) mm; basis: (P, F, 3) mm
    (P = I + E); faces: (T, 3) local triangles; lips: (F,) bool (visible lip vertices);
    landmarks: (68,) local ids (-1 outside the region); nose: local id of landmark 30;
    laplacian: (F, F) sparse uniform Laplacian."""

    model: object
    ids: np.ndarray
    neutral: np.ndarray
    basis: np.ndarray
    faces: np.ndarray
    lips: np.ndarray
    landmarks: np.ndarray
    nose: int
    laplacian: sp.csr_matrix

    @property
    def n_identity(self) -> int:
        return int(self.model.n_identity)

    @property
    def n_coeffs(self) -> int:
        return int(self.basis.shape[0])

    @classmethod
    def from_model(cls, model) -> "FaceTemplate":
        """Build from an :class:`~liptorch.sources.ict.ICTModel`."""
        ids = model.region_vertices("face")
        local = np.full(model.n_vertices, -1, dtype=np.int64)
        local[ids] = np.arange(len(ids))
        faces = local[region_faces(model, ["face"])]
        neutral = model.neutral[ids].astype(np.float64) * CM_TO_MM
        basis = np.concatenate([model.identity_modes[:, ids], model.expression_modes[:, ids]]
                               ).astype(np.float64) * CM_TO_MM
        lips = lip_vertex_masks(model)["visible"][ids]
        lm = local[model.landmarks68]
        e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
        e = np.unique(e, axis=0)
        n = len(ids)
        adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                            shape=(n, n)).tocsr()
        deg = np.asarray(adj.sum(1)).ravel()
        lap = (sp.diags(np.ones(n)) - sp.diags(1.0 / np.maximum(deg, 1)) @ adj).tocsr()
        return cls(model=model, ids=ids, neutral=neutral, basis=basis, faces=faces, lips=lips,
                   landmarks=lm, nose=int(lm[30]), laplacian=lap)

    def __post_init__(self):
        # (F, 3, P): the rows of a vertex subset gather contiguously
        self.basis_t = np.ascontiguousarray(self.basis.transpose(1, 2, 0))

    def shape(self, coeffs: np.ndarray) -> np.ndarray:
        """Face-region vertices ``(F, 3)`` mm of coefficients ``(P,)``."""
        return self.neutral + self.basis_t @ coeffs

    def normals(self, verts: np.ndarray) -> np.ndarray:
        return mesh_normals(verts, self.faces)

    def full_face(self, coeffs: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
        """All model vertices ``(V, 3)`` mm (every region) of coefficients ``(P,)``, with the face
        region's non-rigid ``offsets (F, 3)`` mm added."""
        i = self.n_identity
        v = self.model.faces_from_weights(coeffs[None, i:], coeffs[:i])[0]
        if offsets is not None:
            v[self.ids] += offsets
        return v

    def solve_coefficients(self, sel: np.ndarray, target: np.ndarray, weights: np.ndarray,
                           prior_identity: float = 1.0, prior_expression: float = 4.0,
                           extra=None) -> np.ndarray:
        """Coefficients ``(P,)`` minimising ``Σ w_k |x_k(c) − target_k|² + λ_I |c_I|² + λ_E |c_E|²``
        over local vertices ``sel (M,)`` with ``target (M, 3)`` mm (model frame) and
        ``weights (M,)``; identity within ±:data:`IDENTITY_BOUND`, expressions in [0, 1].
        ``extra``: optional ``(sel, target, weights)`` added the same way (landmarks)."""
        h = np.zeros((self.n_coeffs, self.n_coeffs))
        g = np.zeros(self.n_coeffs)
        for s, tgt, w in [(sel, target, weights)] + ([extra] if extra is not None else []):
            a = self.basis_t[s].reshape(-1, self.n_coeffs)  # (3M, P)
            aw = a * np.repeat(np.asarray(w, dtype=np.float64), 3)[:, None]
            h += aw.T @ a
            g += aw.T @ (np.asarray(tgt) - self.neutral[s]).ravel()
        h[np.diag_indices_from(h)] += np.r_[np.full(self.n_identity, prior_identity),
                                            np.full(self.n_coeffs - self.n_identity, prior_expression)]
        lo = np.r_[np.full(self.n_identity, -IDENTITY_BOUND), np.zeros(self.n_coeffs - self.n_identity)]
        hi = np.r_[np.full(self.n_identity, IDENTITY_BOUND), np.ones(self.n_coeffs - self.n_identity)]
        return bounded_quadratic(h, g, lo, hi)

    def solve_offsets(self, sel: np.ndarray, target: np.ndarray, weights: np.ndarray,
                      base: np.ndarray, stiffness: float, damping: float = 1e-3) -> np.ndarray:
        """Per-vertex offsets ``(F, 3)`` mm of ``base (F, 3)`` toward ``target (M, 3)`` at local
        vertices ``sel (M,)`` (``weights (M,)``) under the Laplacian prior
        ``stiffness · |L·D|²`` (+ ``damping · |D|²``): one sparse linear solve per axis."""
        n = len(self.ids)
        w = np.zeros(n)
        np.add.at(w, sel, weights)
        rhs = np.zeros((n, 3))
        np.add.at(rhs, sel, (np.asarray(target) - base[sel]) * np.asarray(weights)[:, None])
        lap = self.laplacian
        a = (sp.diags(w + damping) + stiffness * (lap.T @ lap)).tocsc()
        solve = factorized(a)
        return np.stack([solve(rhs[:, k]) for k in range(3)], 1)
