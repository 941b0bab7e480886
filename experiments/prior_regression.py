"""Does the inside follow the visible fit?  A linear regression of the true control points from the fitted ones.

    .venv/bin/python experiments/prior_regression.py [N_TRAIN_IDENTITIES=6]

Training: N identities on ICT identity modes 0..39 × the 7 families of fit_accuracy; per face the
fit (learned defaults and prior) of its virtual scan and the true control points
(learn_lip_prior.true_params); one pooled ridge regression true − start = A (fitted − start) + b.
Held out: 3 identities on modes 40..49 × 7 families; prints the hidden lip's mean distance to
the true face (thickness, fitted, regressed) and the visible lip's RMS to the scan.
"""
import sys, time, warnings
from pathlib import Path

import numpy as np, torch, trimesh  # noqa: E401
warnings.filterwarnings("ignore", category=RuntimeWarning)
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments")); sys.path.insert(0, str(ROOT))
import fit_accuracy as fa
from learn_lip_prior import true_params
from liptorch.geometry.contours import contours_from_dict
from liptorch.fitting.fit import FitSettings, fit_speaker
from liptorch.geometry.model import LipConfig, LipModel, default_params, section_planes
from liptorch.sources.ict import ICTModel, face_mesh, ict_contours, lip_region_mask
from liptorch.sources.ict.faces import mouth_scan_settings
from liptorch.sources.scanner import scan_mesh
model = ICTModel.from_npz(fa.DATA.resolve()); lips = lip_region_mask(model)
cfg = LipConfig(control_prior="learned"); fs = FitSettings(prior="learned")
def face(w, expr, k):
    verts = model.face(w, expr); doc = ict_contours(model, verts)
    scan = scan_mesh(face_mesh(model, verts), mouth_scan_settings(doc, noise_mm=0.1, seed=k))
    true = face_mesh(model, verts, regions="all")
    tl = trimesh.Trimesh(true.vertices, true.faces[lips[true.faces].all(1)], process=False)
    c = contours_from_dict(doc)
    fit = fit_speaker(scan, c, cfg, fs)
    return c, scan, true, tl, fit
t0 = time.time(); X, Y = [], []
ids = np.random.default_rng([1, 99]).integers(1, 100000, size=int(sys.argv[1]) if len(sys.argv) > 1 else 6)
for i, ident in enumerate(ids):
    w = fa.identity_in_modes(model.n_identity, (0, 40), int(ident))
    for j, expr in enumerate(fa.FAMILIES.values()):
        c, scan, true, tl, fit = face(w, expr, i * 7 + j)
        with torch.no_grad():
            _, geo, pth, _ = section_planes(c.to(dtype=torch.float64), cfg, default_params(cfg), "thickness")
        pt = true_params(geo, tl, pth[0])
        X.append(np.c_[fit.params.numpy() - fit.start.numpy(), np.ones(len(pt))]); Y.append(pt - fit.start.numpy())
print("train", len(X), "faces", time.time() - t0, flush=True)
X = np.concatenate(X); Y = np.concatenate(Y)
A = np.linalg.solve(X.T @ X + 1e-3 * np.eye(7), X.T @ Y)
def herr(m, c, mesh, st, what):
    with torch.no_grad(): lm = m(c, st)
    v = lm.verts.double().numpy(); r = lm.region.numpy()
    if what == "in": return float(trimesh.proximity.closest_point(mesh, v[r == 1])[1].mean())
    d = trimesh.proximity.closest_point(mesh, v[r == 0])[1]; return float(np.sqrt((d * d).mean()))
rows = []
for i, ident in enumerate(np.random.default_rng([0, 0x1C7]).integers(1, 100000, size=3)):
    w = fa.identity_in_modes(model.n_identity, (40, 50), int(ident))
    for j, (fam, expr) in enumerate(fa.FAMILIES.items()):
        c, scan, true, tl, fit = face(w, expr, 1000 + i * 7 + j)
        p_reg = fit.start.numpy() + np.c_[fit.params.numpy() - fit.start.numpy(), np.ones(len(fit.start))] @ A
        m = LipModel(cfg); out = []
        for p in (fit.params, torch.as_tensor(p_reg)):
            with torch.no_grad(): m.params.copy_(p)
            out.append((herr(m, c, true, "adapted", "in"), herr(m, c, scan, "adapted", "vis")))
        th = herr(m, c, true, "thickness", "in")
        rows.append((th, *out[0], *out[1]))
        print(fam, "thick in %.3f | fit in %.3f vis %.3f | reg in %.3f vis %.3f" % rows[-1], flush=True)
r = np.array(rows)
print("mean", np.round(r.mean(0), 3), "worst+ fit %.3f reg %.3f" % ((r[:, 1] - r[:, 0]).max(), (r[:, 3] - r[:, 0]).max()))
