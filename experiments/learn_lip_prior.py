"""Rebuild ``liptorch/data/lip_prior_v1.npz``, the learned interior prior of the section curves.

    .venv/bin/python experiments/learn_lip_prior.py [--ict ../shared/data/ict/ict_face_dev.npz |
        --facekit ICT-FaceKit/FaceXModel] [--identities 16] [--out liptorch/data/lip_prior_v1.npz]

Training faces: ``--identities`` random identities drawn on ICT identity modes 0..39 only
(modes 40..49 are held out for ``experiments/fit_accuracy.py --identity-modes 40:50``) × every
expression family of ``fit_accuracy.FAMILIES`` (neutral, smile, jawOpen, funnel 0.4, pucker 0.5,
two mixes).

Per face and section, the "true" control parameters are the curve (in the section's
thickness-corrected plane, P_o and P_b fixed) closest to the TRUE lip surface (ICT lip region:
the red of the lips and the part rolling into the mouth), visible and hidden half alike:
iterated closest points — the model's curve samples go to their closest points on the true lip
mesh, projected into the section plane, and the three interior control points are solved by
linear least squares with the curve parameters fixed (a small ridge toward the current values
keeps an unseen stretch where it is); 12 iterations.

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
from liptorch.geometry import bspline, curves  # noqa: E402
from liptorch.geometry.contours import contours_from_dict  # noqa: E402
from liptorch.geometry.model import LipConfig, default_params, section_planes  # noqa: E402
from liptorch.geometry.prior import FORMAT  # noqa: E402
from liptorch.io.outputs import atomic_path  # noqa: E402

DATA = ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz"
TRAIN_MODES = (0, 40)
SAMPLES = 24
ITERS = 12
RIDGE = 1e-3
COV_EPS = 1e-4


def true_params(geo, true_lip: trimesh.Trimesh, p0: torch.Tensor, iters: int = ITERS) -> np.ndarray:
    """(S, 6) control parameters of the curves closest to the true lip surface (ICP, see module)."""
    p_o, e_d, e_h = geo.p_o[0], geo.e_d[0], geo.e_h[0]
    d, h = geo.depth[0], geo.height[0]
    S = len(p0)
    p = p0.clone()
    t = torch.linspace(0, 1, SAMPLES, dtype=torch.float64).expand(S, SAMPLES)
    N = bspline.basis(t)  # (S, n, 5)
    A = N[..., 1:4]
    for _ in range(iters):
        ab = curves.curve_points(p, t)  # (S, n, 2)
        pts = p_o[:, None] + (ab[..., :1] * d[:, None, None]) * e_d[:, None] + (ab[..., 1:] * h[:, None, None]) * e_h[:, None]
        cp, _, _ = trimesh.proximity.closest_point(true_lip, pts.reshape(-1, 3).numpy())
        rel = torch.as_tensor(cp, dtype=torch.float64).reshape(S, SAMPLES, 3) - p_o[:, None]
        ta = (rel * e_d[:, None]).sum(-1) / d[:, None]
        tb = (rel * e_h[:, None]).sum(-1) / h[:, None]
        new = p.clone()
        for k, tgt, end in ((0, ta, 1.0), (1, tb, 0.0)):
            rhs = tgt - N[..., 4] * end
            AtA = A.transpose(1, 2) @ A + RIDGE * SAMPLES * torch.eye(3, dtype=torch.float64)
            Atb = (A.transpose(1, 2) @ rhs.unsqueeze(-1)).squeeze(-1) + RIDGE * SAMPLES * p[:, k::2]
            new[:, k::2] = torch.linalg.solve(AtA, Atb)
        p = new.clamp(-5.0, 5.0)
    return p.numpy()


def training_faces(model, n_identities: int, seed: int):
    from liptorch.sources.ict import face_mesh, ict_contours, lip_region_mask

    lips = lip_region_mask(model)
    ids = np.random.default_rng([seed, 0x7EA1]).integers(1, 100_000, size=n_identities)
    for ident in ids:
        w = identity_in_modes(model.n_identity, TRAIN_MODES, int(ident))
        for fam, expr in FAMILIES.items():
            verts = model.face(w, expr)
            true = face_mesh(model, verts, regions="all")
            keep = lips[true.faces].all(1)
            yield f"id{ident} {fam}", ict_contours(model, verts), trimesh.Trimesh(true.vertices, true.faces[keep],
                                                                                 process=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ict", default=str(DATA), help="packed ICT model (.npz)")
    ap.add_argument("--facekit", default=None, help="an ICT-FaceKit FaceXModel folder instead of --ict")
    ap.add_argument("--identities", type=int, default=16, help="training identities (× 7 families)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "liptorch" / "data" / "lip_prior_v1.npz"))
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
    for label, doc, true_lip in training_faces(model, args.identities, args.seed):
        try:
            c = contours_from_dict(doc).to(dtype=torch.float64)
        except ContourError as e:
            refused.append(f"{label}: {e}")
            continue
        with torch.no_grad():
            _, geo, p_thick, _ = section_planes(c, config, default_params(config), "thickness")
        rows.append(true_params(geo, true_lip, p_thick[0]))
        print(f"{label}: done ({time.perf_counter() - t0:.0f} s)", flush=True)
    for line in refused:
        print(f"refused: {line}")
    P = np.stack(rows)  # (F, S, 6)
    mean = P.mean(0)
    dev = P - mean
    cov = np.einsum("fsi,fsj->sij", dev, dev) / max(len(P) - 1, 1) + COV_EPS * np.eye(6)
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
