"""The learned interior prior: what the section curves of real lips look like, inside included.

``liptorch/data/lip_prior_v1.npz`` (rebuilt by ``experiments/learn_lip_prior.py`` from the ICT
Face Model) holds, for the sections of each lip (corner, the lip's sections, corner; normalised
position x along the mouth), the mean and the covariance of the six control parameters
(a1, b1, a2, b2, a3, b3) of curves fitted to the TRUE lip surface of ICT faces — visible and
hidden half alike (the ICT mouth socket is real geometry).  The training faces and expression
families are recorded in the file.

* :func:`prior_params` gives the mean as a model's default control points (``LipConfig``
  ``control_prior="learned"``);
* :func:`prior_precision` gives the inverse covariance, the fit's Mahalanobis prior
  (``FitSettings(prior="learned")``): hidden control points move with the visible ones only as
  far as their learned correlation says, and no further.

A layout other than the file's is served by linear interpolation in x along each lip.
"""
from __future__ import annotations

import functools
import os
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from ..errors import ConfigError
from ..io.npzsafe import check_array, check_format, check_keys, load_npz
from .sections import LOWER, SectionLayout

FORMAT = "liptorch.lip_prior/1"
DEFAULT_FILE = "lip_prior_v1.npz"
KEYS = ("format", "x_upper", "mean_upper", "cov_upper", "x_lower", "mean_lower", "cov_lower",
        "train_identity_modes", "families", "n_faces", "script")


class PriorFileError(ConfigError):
    """A lip prior file is malformed."""


def default_path() -> Path:
    return Path(str(resources.files("liptorch") / "data" / DEFAULT_FILE))


def load_prior(path: str | os.PathLike | None = None) -> dict[str, np.ndarray]:
    """Read and check a lip prior file (default: the packaged one).

    → {"x_upper": (Nu,), "mean_upper": (Nu, 6), "cov_upper": (Nu, 6, 6), same for lower, ...};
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
        m = check_array(src, f"mean_{lip}", d[f"mean_{lip}"], (n, 6), error=PriorFileError).astype(np.float64)
        if np.abs(m).max() > 5.0:
            raise PriorFileError(f"{src}: mean_{lip} must lie in [-5, 5] (control points in depths and "
                                 f"lip heights), got {np.abs(m).max():.3g}")
        c = check_array(src, f"cov_{lip}", d[f"cov_{lip}"], (n, 6, 6), error=PriorFileError).astype(np.float64)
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
    """(S, 6) float64 learned mean control parameters of the layout's sections."""
    return torch.as_tensor(_per_section(layout, "mean", prior or _packaged()), dtype=torch.float64)


def prior_precision(layout: SectionLayout, prior: dict | None = None) -> torch.Tensor:
    """(S, 6, 6) float64 inverse covariance of the control parameters (normalised units)."""
    cov = _per_section(layout, "cov", prior or _packaged())
    return torch.as_tensor(np.linalg.inv(cov), dtype=torch.float64)
