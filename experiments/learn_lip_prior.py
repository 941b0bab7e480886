"""Rebuild ``liptorch/data/lip_prior_v2.npz``, the learned interior prior of the section curves.

    .venv/bin/python experiments/learn_lip_prior.py [--ict ../shared/data/ict/ict_face_dev.npz |
        --facekit ICT-FaceKit/FaceXModel] [--identities 40] [--out liptorch/data/lip_prior_v2.npz]

Training faces: ``--identities`` random identities drawn on ICT identity modes 0..39 only
(modes 40..49 are held out for ``experiments/fit_accuracy.py --identity-modes 40:50``) × every
expression family of ``fit_accuracy.FAMILIES`` (neutral, smile, jawOpen, funnel 0.4, pucker 0.5,
two mixes).

Per face and section, the "true" control parameters are those of the version-2 curve
(:mod:`liptorch.geometry.curves`: a triple knot at the lip margin τ, fixed at the thickness
start's; P_o and P_b fixed) that best follows the TRUE lips, in the section's
thickness-corrected plane:

* the visible side (C1–C3 and the margin point M) is what ``fit_speaker`` fits to a virtual
  scan of the face (``--visible scan``, the default: the mouth scan of ``fit_accuracy`` with
  0.1 mm range noise, its own seed per face) — the same targets (equal arc length along the
  plane section from P_o to P_i) and objective — so the prior's visible half is what the fit
  will see, noise included, and the conditional of the hidden half given it is fitted on the
  very evidence it is applied to (``--visible true``: the noise-free true face as the scan);
  sections the cut misses take the hidden step's closest points instead;
* the hidden half (C5–C7), which only acts on t ∈ [τ, 1], by iterated closest points to the
  TRUE lip surface (ICT lip region: the red of the lips and the part rolling into the mouth):
  the curve's hidden samples go to their closest points on the true lip mesh, projected into
  the section plane, and C5–C7 are solved by linear least squares with the curve parameters
  fixed (a small ridge toward the current values keeps an unseen stretch where it is, and a
  penalty on the hidden control polygon's second differences keeps the curve's deep end from
  folding back over the lip); 12 iterations.

The prior: per section, the mean and the covariance (+ 1e-4 on the diagonal) of these
parameters over the training faces.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

from fit_accuracy import FAMILIES, identity_in_modes  # noqa: E402
from liptorch.errors import ContourError  # noqa: E402
from liptorch.fitting.fit import FitSettings, fit_speaker  # noqa: E402
from liptorch.geometry import curves  # noqa: E402
from liptorch.geometry.contours import contours_from_dict  # noqa: E402
from liptorch.geometry.model import LipConfig, default_params, section_planes  # noqa: E402
from liptorch.geometry.prior import FORMAT  # noqa: E402
from liptorch.io.outputs import atomic_path  # noqa: E402

DATA = ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz"
TRAIN_MODES = (0, 40)
SAMPLES = 32
ITERS = 12
RIDGE = 1e-3
#: weight of the hidden control polygon's second differences (M, C5, C6, C7, P_b) in the ICP: without
#: it the curve's deep end, pulled toward the nearest lip surface, folds back over the lip (a loop)
BEND = 0.05
COV_EPS = 1e-4


def _plane_points(geo, p: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    ab = curves.curve_points(p, t)  # (S, n, 2)
    d, h = geo.depth[0], geo.height[0]
    return (geo.p_o[0][:, None] + (ab[..., :1] * d[:, None, None]) * geo.e_d[0][:, None]
            + (ab[..., 1:] * h[:, None, None]) * geo.e_h[0][:, None])


def true_params(geo, fitted: torch.Tensor, covered: np.ndarray, true_lip: trimesh.Trimesh,
                iters: int = ITERS) -> np.ndarray:
    """(S, 15) control parameters of the curves closest to the true lips (see the module).

    fitted: (S, 15) ``fit_speaker`` on the true face (start values where ``covered`` is False)."""
    p_o, e_d, e_h = geo.p_o[0], geo.e_d[0], geo.e_h[0]
    d, h = geo.depth[0], geo.height[0]
    S = len(fitted)
    p = fitted.clone()
    tau = curves.extreme_t(p)
    u = torch.linspace(0, 1, SAMPLES, dtype=torch.float64)
    lo = 0.0 * u  # all of [0, 1] where the visible side is free too, else [τ, 1]
    cov = torch.as_tensor(covered)
    t = torch.where(cov[:, None], tau[:, None] + (1 - tau[:, None]) * u, lo + u)
    N = curves.basis(p, t)  # (S, n, 9)
    free = torch.zeros(S, curves.N_FREE, dtype=torch.bool)
    free[:, curves.HIDDEN[0] // 2:] = True  # C5–C7
    free[~cov] = True
    second = torch.zeros(3, curves.N_CTRL, dtype=torch.float64)  # rows j = C5, C6, C7: P_{j−1} − 2 P_j + P_{j+1}
    for r, j in enumerate(range(curves.MARGIN + 2, curves.N_CTRL - 1)):
        second[r, j - 1:j + 2] = torch.tensor([1.0, -2.0, 1.0], dtype=torch.float64)
    for _ in range(iters):
        pts = _plane_points(geo, p, t)
        cp, _, _ = trimesh.proximity.closest_point(true_lip, pts.reshape(-1, 3).numpy())
        rel = torch.as_tensor(cp, dtype=torch.float64).reshape(S, SAMPLES, 3) - p_o[:, None]
        tgt = torch.stack([(rel * e_d[:, None]).sum(-1) / d[:, None], (rel * e_h[:, None]).sum(-1) / h[:, None]], -1)
        ctrl = curves.control_polygon(p)  # (S, 9, 2)
        new = ctrl.clone()
        for s in range(S):
            f = torch.nonzero(free[s]).flatten() + 1  # control point indices being solved
            A = N[s][:, f]
            rest = N[s] @ ctrl[s] - A @ ctrl[s][f]
            Bf = second[:, f]
            brest = second @ ctrl[s] - Bf @ ctrl[s][f]
            AtA = A.T @ A + RIDGE * SAMPLES * torch.eye(len(f), dtype=torch.float64) + BEND * SAMPLES * Bf.T @ Bf
            new[s][f] = torch.linalg.solve(AtA, A.T @ (tgt[s] - rest) + RIDGE * SAMPLES * ctrl[s][f]
                                           - BEND * SAMPLES * Bf.T @ brest)
        p = torch.cat([new[:, 1:-1].reshape(S, -1).clamp(-5.0, 5.0), tau[:, None]], -1)
    return p.numpy()


def training_faces(model, n_identities: int, seed: int):
    """Yield (label, contour document, true face (the scanned regions), true lip mesh, face index)."""
    from liptorch.sources.ict import face_mesh, ict_contours, lip_region_mask

    lips = lip_region_mask(model)
    ids = np.random.default_rng([seed, 0x7EA1]).integers(1, 100_000, size=n_identities)
    for ident in ids:
        w = identity_in_modes(model.n_identity, TRAIN_MODES, int(ident))
        for fam, expr in FAMILIES.items():
            verts = model.face(w, expr)
            true = face_mesh(model, verts, regions="all")
            keep = lips[true.faces].all(1)
            yield (f"id{ident} {fam}", ict_contours(model, verts), face_mesh(model, verts),
                   trimesh.Trimesh(true.vertices, true.faces[keep], process=False))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ict", default=str(DATA), help="packed ICT model (.npz)")
    ap.add_argument("--facekit", default=None, help="an ICT-FaceKit FaceXModel folder instead of --ict")
    ap.add_argument("--identities", type=int, default=40, help="training identities (× 7 families)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--visible", choices=("scan", "true"), default="scan",
                    help="the visible side from a fit to a 0.1 mm-noise virtual scan (default) or to the true face")
    ap.add_argument("--out", default=str(ROOT / "liptorch" / "data" / "lip_prior_v2.npz"))
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    from liptorch.sources.ict import ICTModel

    model = ICTModel.from_facekit(args.facekit) if args.facekit else ICTModel.from_npz(Path(args.ict).resolve())
    if model.n_identity < TRAIN_MODES[1]:
        ap.error(f"--ict/--facekit: expected at least {TRAIN_MODES[1]} identity modes, got {model.n_identity}")
    config = LipConfig()
    layout = config.layout
    t0 = time.perf_counter()
    rows, refused = [], []
    from liptorch.sources.ict.faces import mouth_scan_settings
    from liptorch.sources.scanner import scan_mesh

    for k, (label, doc, face, true_lip) in enumerate(training_faces(model, args.identities, args.seed)):
        try:
            c = contours_from_dict(doc).to(dtype=torch.float64)
        except ContourError as e:
            refused.append(f"{label}: {e}")
            continue
        with torch.no_grad():
            _, geo, _, _ = section_planes(c, config, default_params(config), "thickness")
        seen = face if args.visible == "true" else scan_mesh(face, mouth_scan_settings(doc, noise_mm=0.1,
                                                                                        seed=10_000 + k))
        fit = fit_speaker(seen, c, config, FitSettings(prior="fixed"))
        rows.append(true_params(geo, fit.params, fit.targets.valid, true_lip))
        print(f"{label}: done ({time.perf_counter() - t0:.0f} s)", flush=True)
    for line in refused:
        print(f"refused: {line}")
    P = np.stack(rows)  # (F, S, 15)
    mean = P.mean(0)
    dev = (P - mean)[..., :curves.N_COORDS]  # τ is fixed per section, not a random variable
    cov = np.einsum("fsi,fsj->sij", dev, dev) / max(len(P) - 1, 1) + COV_EPS * np.eye(curves.N_COORDS)
    up, lo = layout.strips()
    out = {
        "format": np.array(FORMAT),
        "x_upper": layout.x().numpy()[up], "mean_upper": mean[up], "cov_upper": cov[up],
        "x_lower": layout.x().numpy()[lo], "mean_lower": mean[lo], "cov_lower": cov[lo],
        "train_identity_modes": np.array(TRAIN_MODES),
        "families": np.array(list(FAMILIES)),
        "n_faces": np.array(len(P)),
        "script": np.array("experiments/learn_lip_prior.py"),
    }
    with atomic_path(args.out) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **out)
    print(f"{len(P)} faces ({len(refused)} refused), {time.perf_counter() - t0:.0f} s → {args.out}")
    print("mean upper (mid):", np.round(mean[up][len(up) // 2], 3), " lower (mid):", np.round(mean[lo][len(lo) // 2], 3))
    print("default upper:", curves.DEFAULT_UPPER, " lower:", curves.DEFAULT_LOWER)
    return 0


if __name__ == "__main__":
    main()
