"""The learned interior prior: what the section curves of real lips look like, inside included.

``liptorch/data/lip_prior_v2.npz`` (rebuilt by ``experiments/learn_lip_prior.py`` from the ICT
Face Model) holds, for the sections of each lip (corner, the lip's sections, corner; normalised
position x along the mouth), the mean of the fifteen control parameters (a1, b1, …, a7, b7, τ)
of the version-2 curves (:mod:`liptorch.geometry.curves`) fitted to the TRUE lip surface of ICT
faces — visible side and hidden half alike (the ICT mouth socket is real geometry) — and the
covariance of the fourteen control coordinates (τ, the margin knot, is fixed per section, not
fitted).  The training faces and expression families are recorded in the file.  (Version 1,
``lip_prior_v1.npz``, the six parameters of the ATR method's five-point curve, is replaced: a Gaussian
of six numbers says nothing about the new curve's hidden control points.)

* :func:`prior_params` gives the mean as a model's default control points (``LipConfig``
  ``control_prior="learned"``);
* :func:`prior_precision` gives the inverse covariance;
* :func:`prior_conditional` gives the linear Gaussian of the hidden half (C5–C7:
  :data:`curves.HIDDEN`) given the visible control points: mean μ_h + B (v − μ_v), precision
  Λ_hh — the fit's prior of what the scan cannot see (``FitSettings(prior="learned")``), and the
  visible half's marginal precision.

A layout other than the file's is served by linear interpolation in x along each lip.
"""
from __future__ import annotations

import functools
import os
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from . import curves
from ..errors import ConfigError
from ..io.npzsafe import check_array, check_format, check_keys, load_npz
from .sections import LOWER, SectionLayout

FORMAT = "liptorch.lip_prior/2"
DEFAULT_FILE = "lip_prior_v2.npz"
KEYS = ("format", "x_upper", "mean_upper", "cov_upper", "x_lower", "mean_lower", "cov_lower",
        "train_identity_modes", "families", "n_faces", "script")


class PriorFileError(ConfigError):
    """A lip prior file is malformed."""


def default_path() -> Path:
    return Path(str(resources.files("liptorch") / "data" / DEFAULT_FILE))


def load_prior(path: str | os.PathLike | None = None) -> dict[str, np.ndarray]:
    """Read and check a lip prior file (default: the packaged one).

    → {"x_upper": (Nu,), "mean_upper": (Nu, 15), "cov_upper": (Nu, 14, 14), same for lower, ...};
    a malformed file raises a one-line :class:`PriorFileError`.
    """
    path = Path(path) if path is not None else default_path()
    src = str(path)
    d = load_npz(path, "lip prior", error=PriorFileError)
    check_format(src, d, FORMAT, error=PriorFileError)
    check_keys(src, d.keys(), KEYS, error=PriorFileError)
    out = {k: d[k] for k in KEYS}
    for lip in ("upper", "lower"):
        x = check_array(src, f"x_{lip}", d[f"x_{lip}"], (None,), error=PriorFileError).astype(np.float64)
        n = len(x)
        if n < 3 or x[0] != 0.0 or x[-1] != 1.0 or np.any(np.diff(x) <= 0):
            raise PriorFileError(f"{src}: x_{lip} must rise strictly from 0 to 1 (corner, sections, corner) "
                                 f"with at least 3 entries, got {n} entries from {x[0] if n else None} "
                                 f"to {x[-1] if n else None}")
        K = curves.N_COORDS
        m = check_array(src, f"mean_{lip}", d[f"mean_{lip}"], (n, curves.N_PARAMS), error=PriorFileError).astype(np.float64)
        if np.abs(m).max() > 5.0:
            raise PriorFileError(f"{src}: mean_{lip} must lie in [-5, 5] (control points in depths and "
                                 f"lip heights), got {np.abs(m).max():.3g}")
        tau = m[:, curves.TAU]
        if not np.all((tau > 0.05) & (tau < 0.95)):
            raise PriorFileError(f"{src}: mean_{lip}'s margin knots τ (column {curves.TAU}) must lie in "
                                 f"(0.05, 0.95), got {tau.min():.3g} to {tau.max():.3g}")
        c = check_array(src, f"cov_{lip}", d[f"cov_{lip}"], (n, K, K), error=PriorFileError).astype(np.float64)
        if not np.allclose(c, c.transpose(0, 2, 1), atol=1e-12):
            raise PriorFileError(f"{src}: cov_{lip} must be symmetric, got an asymmetry of "
                                 f"{np.abs(c - c.transpose(0, 2, 1)).max():.3g}")
        ev = np.linalg.eigvalsh(c).min()
        if ev <= 0:
            raise PriorFileError(f"{src}: cov_{lip} must be positive definite, got an eigenvalue of {ev:.3g}")
        out[f"x_{lip}"], out[f"mean_{lip}"], out[f"cov_{lip}"] = x, m, c
    return out


@functools.lru_cache(maxsize=4)
def _packaged() -> dict:
    return load_prior()


def _interp(x_new: np.ndarray, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    flat = v.reshape(len(x), -1)
    return np.stack([np.interp(x_new, x, flat[:, j]) for j in range(flat.shape[1])], -1).reshape(
        len(x_new), *v.shape[1:])


def _per_section(layout: SectionLayout, what: str, prior: dict) -> np.ndarray:
    x = layout.x().numpy()
    kind = layout.kind().numpy()
    out = _interp(x, prior["x_upper"], prior[f"{what}_upper"])
    low = kind == LOWER
    out[low] = _interp(x[low], prior["x_lower"], prior[f"{what}_lower"])
    if what == "mean":
        # the corners (shared by both lips) take the mean of the two lips' corner entries
        for c in (0, layout.corner_b):
            out[c] = 0.5 * (_interp(x[c:c + 1], prior["x_upper"], prior["mean_upper"])[0]
                            + _interp(x[c:c + 1], prior["x_lower"], prior["mean_lower"])[0])
    return out


def prior_params(layout: SectionLayout, prior: dict | None = None) -> torch.Tensor:
    """(S, 15) float64 learned mean control parameters of the layout's sections."""
    return torch.as_tensor(_per_section(layout, "mean", prior or _packaged()), dtype=torch.float64)


def prior_precision(layout: SectionLayout, prior: dict | None = None) -> torch.Tensor:
    """(S, 14, 14) float64 inverse covariance of the control coordinates (normalised units)."""
    cov = _per_section(layout, "cov", prior or _packaged())
    return torch.as_tensor(np.linalg.inv(cov), dtype=torch.float64)


def prior_conditional(layout: SectionLayout, prior: dict | None = None) -> dict[str, torch.Tensor]:
    """The learned Gaussian split into the visible side v (C1–C3, M: :data:`curves.VISIBLE`)
    and the hidden half h (C5–C7, :data:`curves.HIDDEN`), per section, float64:

    ``mean`` (S, 15); ``gain`` B (S, 6, 8) = Σ_hv Σ_vv⁻¹, so E[h | v] = μ_h + B (v − μ_v);
    ``hidden_precision`` Λ_h|v (S, 6, 6) = (Σ_hh − B Σ_vh)⁻¹; ``visible_precision`` (S, 8, 8) =
    Σ_vv⁻¹, the visible half's marginal.  (Together: the joint Mahalanobis distance is the
    visible marginal's plus the conditional's.)
    """
    prior = prior or _packaged()
    cov = _per_section(layout, "cov", prior)
    v, h = list(curves.VISIBLE), list(curves.HIDDEN)
    s_vv = cov[:, v][:, :, v]
    s_hv = cov[:, h][:, :, v]
    s_hh = cov[:, h][:, :, h]
    gain = np.linalg.solve(s_vv, s_hv.transpose(0, 2, 1)).transpose(0, 2, 1)  # Σ_hv Σ_vv⁻¹ (Σ_vv symmetric)
    cond = s_hh - gain @ s_hv.transpose(0, 2, 1)
    t = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    return {"mean": t(_per_section(layout, "mean", prior)), "gain": t(gain),
            "hidden_precision": t(np.linalg.inv(0.5 * (cond + cond.transpose(0, 2, 1)))),
            "visible_precision": t(np.linalg.inv(s_vv))}
