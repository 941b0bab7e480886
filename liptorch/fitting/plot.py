"""``fit.png``: a figure to check a speaker fit at a glance.

Top: the seed objective's RMS residual of every section across the mouth (upper and lower lip,
thickness-corrected start vs fitted; uncovered sections marked).  Bottom: four sections in their
planes — scan curve, targets, fitted curve (visible part solid, inside of the mouth dashed) and
its control polygon, with the thickness-corrected curve for comparison.
"""
from __future__ import annotations

import os

import numpy as np
import torch

from ..geometry import curves
from ..io.outputs import atomic_path


def plot_fit(path: str | os.PathLike, result, geometry: dict, x: np.ndarray, kind: np.ndarray, title: str = "") -> None:
    """result: :class:`~liptorch.fitting.fit.FitResult`; geometry: p_o, e_d, e_h (S, 3), depth, height (S,)
    numpy; x: (S,) section positions; kind: (S,) 0 upper, 1 lower, 2 corner."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(11, 7.5))
    ax = fig.add_subplot(2, 1, 1)
    rep = result.report
    start_rms = np.asarray(rep.get("residual_rms_mm_start", [np.nan] * len(x)), float)
    fit_rms = np.asarray([np.nan if v is None else v for v in rep["residual_rms_mm"]], float)
    for k, name, col in ((0, "upper", "tab:red"), (1, "lower", "tab:blue")):
        m = (kind == k) | (kind == 2)
        order = np.argsort(x[m])
        ax.plot(x[m][order], fit_rms[m][order], "o-", color=col, ms=3, label=f"{name} lip, adapted")
        ax.plot(x[m][order], start_rms[m][order], ":", color=col, alpha=0.6, label=f"{name} lip, thickness only")
    for s in rep["uncovered_sections"]:
        ax.axvline(x[s], color="0.6", lw=0.8)
    ax.set_xlabel("x across the mouth (0 = right corner, 1 = left corner)")
    ax.set_ylabel("RMS residual (mm)")
    ax.set_yscale("log")
    ax.set_title(title or f"speaker fit ({rep['optimizer']}): median {rep['residual_rms_mm_median']:.3f} mm, "
                 f"{len(rep['uncovered_sections'])} uncovered (grey)")
    ax.legend(fontsize=7, ncol=2)
    covered = np.flatnonzero(result.targets.valid)
    picks = [covered[np.argmin(np.abs(x[covered] - v) + 10 * (kind[covered] != k))] for k, v in
             ((0, 0.5), (0, 0.25), (1, 0.5), (1, 0.75))] if len(covered) else []
    for i, s in enumerate(picks):
        a = fig.add_subplot(2, 4, 5 + i)
        _section(a, s, result, geometry)
        a.set_title(f"section {s} ({'upper' if kind[s] == 0 else 'lower'}, x={x[s]:.2f})", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def _section(a, s: int, result, g: dict) -> None:
    d, h = g["depth"][s], g["height"][s]

    def to_plane(p: np.ndarray) -> np.ndarray:
        rel = p - g["p_o"][s]
        return np.stack([rel @ g["e_d"][s], rel @ g["e_h"][s]], -1)

    t = torch.linspace(0, 1, 120, dtype=torch.float64)
    for params, style, label in ((result.start[s], dict(color="0.6", ls=":"), "thickness"),
                                 (result.params[s], dict(color="tab:red"), "adapted")):
        ab = curves.curve_points(params, t).numpy() * [d, h]
        ts = float(curves.extreme_t(params))
        vis = t.numpy() <= ts
        a.plot(ab[vis, 0], ab[vis, 1], **style, label=label)
        a.plot(ab[~vis, 0], ab[~vis, 1], **{**style, "ls": "--"})
        if label == "adapted":
            cp = curves.control_polygon(params).numpy() * [d, h]
            a.plot(cp[:, 0], cp[:, 1], "s-", color="tab:green", ms=3, lw=0.6, label="control polygon")
    curve = result.targets.curves[s]
    if curve is not None:
        sc = to_plane(curve)
        a.plot(sc[:, 0], sc[:, 1], "k-", lw=2, alpha=0.35, label="scan")
    tg = to_plane(result.targets.points[s])
    a.plot(tg[:, 0], tg[:, 1], "ko", ms=3, mfc="none", label="targets")
    a.axhline(0, color="0.85", lw=0.5)
    a.set_aspect("equal")
    a.set_xlabel("depth (mm, into the mouth →)", fontsize=7)
    a.set_ylabel("height toward the opening (mm)", fontsize=7)
    a.tick_params(labelsize=6)
    a.legend(fontsize=5, loc="lower right")
