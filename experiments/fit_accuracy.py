"""Accuracy of the lip model's three stages on virtually scanned faces (the seed's Figures 6-8, in numbers).

    .venv/bin/python experiments/fit_accuracy.py [--faces 10] [--synthetic 5] [--seed 0] [--verbose]

Faces:
  * ICT: random identities (``identity_weights(seed)``, seeds drawn from ``--seed``) posed neutral or
    with mouth expressions (jawOpen ≤ 0.3, mouthSmile 0.5, mouthFunnel, mouthPucker, mixes), scanned
    by the virtual scanner (face region only, 0.1 mm range noise, θ ±60°, z ±40 mm about the mouth
    axis) - the setup of tests/test_fit.py.  Truth: the whole ICT mesh (``regions="all"``: face,
    mouth socket, gums, tongue, teeth).
  * synthetic: ``SpeakerParams.from_seed`` speakers scanned with ``default_scan_settings`` (0.1 mm
    noise).  Truth: ``speaker.gt`` (face, both lip surfaces, mouth cavity).

Stages: ``basic`` and ``thickness`` use the default control points, ``adapted`` the parameters
returned by ``fit_speaker`` (autograd optimiser, default settings).

Measures (mm; unsigned closest-point distances, trimesh.proximity.closest_point):
  vis→scan  region-0 (visible lip) vertices to the scan mesh
  vis→scan~ area-uniform samples of the region-0 triangles to the scan mesh
  vis→true  region-0 vertices to the true face
  vis→true~ area-uniform samples of the region-0 triangles to the true face
  in→true   region-1 (inside of the mouth) vertices to the true face
  in→lip    region-1 vertices to the true LIP surface only (extra, stricter: ICT lip-region
            triangles / synthetic lip_mask triangles; "to the true face" also counts teeth,
            gums and the cavity walls as hits)
Every cell of the aggregate table is the mean over faces of that face's statistic.

Targets (aggregate, adapted stage): vis→scan RMS ≤ 0.25, vis→true mean ≤ 0.2, in→true mean ≤ 1.5,
thickness/adapted ratio of the vis→scan mean ≥ 3.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from liptorch.geometry.contours import contours_from_dict  # noqa: E402
from liptorch.errors import ContourError, ScanError  # noqa: E402
from liptorch.fitting.fit import FitSettings, fit_speaker  # noqa: E402
from liptorch.geometry.model import STAGES, LipConfig, LipModel  # noqa: E402
from liptorch.sources.scanner import scan_mesh  # noqa: E402

DATA = ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz"

# Mouth poses cycled over the ICT faces (mouthRollUpper left out: its rolled lip puts the inner
# contour outside the outer one and the contour validation refuses the face).
EXPRESSIONS = [
    {},
    {"jawOpen": 0.1},
    {"jawOpen": 0.2},
    {"jawOpen": 0.3},
    {"mouthSmile": 0.5},
    {"mouthFunnel": 0.5},
    {"mouthPucker": 0.5},
    {"jawOpen": 0.2, "mouthSmile": 0.3},
    {"jawOpen": 0.15, "mouthFunnel": 0.3},
    {"jawOpen": 0.1, "mouthPucker": 0.3},
]

# The five held-out faces of issue 12 (neutral twice, smile, jawOpen, funnel 0.4, pucker 0.5):
# experiments/bench_fit.py times the fit on these.
ISSUE12_EXPRESSIONS = [
    {},
    {},
    {"jawOpen": 0.25, "mouthSmile": 0.5},
    {"jawOpen": 0.15, "mouthFunnel": 0.4},
    {"mouthPucker": 0.5},
]

# The expression families of issue 12 (one face of each per held-out identity with --families).
FAMILIES = {
    "neutral": {},
    "smile": {"mouthSmile": 0.5},
    "jawOpen": {"jawOpen": 0.25},
    "funnel": {"mouthFunnel": 0.4},
    "pucker": {"mouthPucker": 0.5},
    "jawOpen+smile": {"jawOpen": 0.25, "mouthSmile": 0.5},
    "jawOpen+funnel": {"jawOpen": 0.15, "mouthFunnel": 0.4},
}


def identity_in_modes(n_identity: int, modes: tuple[int, int], seed: int) -> np.ndarray:
    """(I,) identity weights N(0, 1) on modes [lo, hi) only, zero elsewhere (held-out identities:
    a face built from modes a learned prior never saw)."""
    lo, hi = modes
    w = np.zeros(n_identity)
    w[lo:hi] = np.random.default_rng([seed, lo, hi, 0x1D]).standard_normal(hi - lo)
    return w


MEASURES = ("vis→scan", "vis→scan~", "vis→true", "vis→true~", "in→true", "in→lip")
STATS = ("mean", "rms", "p95")
SURFACE_SAMPLES = 4000


@dataclass
class Face:
    """One test face: its scan, contour document and truth meshes."""

    kind: str  # "ict" or "synthetic"
    label: str
    scan: trimesh.Trimesh
    doc: dict
    true: trimesh.Trimesh
    true_lip: trimesh.Trimesh
    info: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- provenance
def code_version() -> str:
    """Git commit of the checkout, the number of tracked liptorch files with uncommitted changes
    (read-only git queries) and a digest of the liptorch modules this process has imported."""
    import hashlib
    import subprocess

    def git(*a: str) -> str:
        try:
            return subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True, text=True, timeout=10).stdout
        except (OSError, subprocess.SubprocessError):
            return "?"

    rev = git("rev-parse", "--short", "HEAD").strip() or "?"
    dirty = sum(1 for line in git("status", "--porcelain", "--untracked-files=no", "--", "liptorch").splitlines()
                if line.strip())
    h = hashlib.sha1()
    files = sorted({m.__file__ for name, m in list(sys.modules.items())
                    if name.split(".")[0] == "liptorch" and getattr(m, "__file__", None)})
    for f in files:
        h.update(Path(f).read_bytes())
    return f"commit {rev} ({dirty} modified liptorch files), {len(files)} liptorch modules imported, digest {h.hexdigest()[:10]}"


# --------------------------------------------------------------------------- faces
def _submesh(mesh: trimesh.Trimesh, vmask: np.ndarray) -> trimesh.Trimesh:
    """Triangles of ``mesh`` with all three vertices in ``vmask``."""
    keep = vmask[mesh.faces].all(1)
    return trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)


def ict_faces(n: int, seed: int, scan_seed0: int = 0, expressions: list | None = None,
              scan: str = "mouth", modes: tuple[int, int] | None = None, families: bool = False):
    """Yield n ICT faces.

    ``expressions``: cycled (default :data:`EXPRESSIONS`); ``families``: face i has identity
    i // 7 and expression family i % 7 of :data:`FAMILIES` instead.  ``modes`` (lo, hi):
    identities drawn on identity modes [lo, hi) only (default: all modes,
    ``identity_weights(seed)``).  scan: "mouth" (``mouth_scan_settings``: θ ±60°, z ±40 mm about
    the contours' axis) or "whole" (the README's route ``liptorch scan face.ply --noise-mm 0.1``:
    ScanSettings' defaults, the whole face)."""
    from liptorch.sources.ict import ICTModel, face_mesh, ict_contours, lip_region_mask
    from liptorch.sources.ict.faces import mouth_scan_settings
    from liptorch.sources.scanner import ScanSettings

    if scan not in ("mouth", "whole"):
        raise ValueError(f"scan: expected 'mouth' or 'whole', got {scan!r}")
    model = ICTModel.from_npz(DATA.resolve())
    lips = lip_region_mask(model)
    ids = np.random.default_rng([seed, 0x1C7]).integers(1, 100_000, size=n)
    fam = list(FAMILIES.items())
    exprs = EXPRESSIONS if expressions is None else expressions
    for i in range(n):
        ident = int(ids[i // len(fam)] if families else ids[i])
        expr = fam[i % len(fam)][1] if families else exprs[i % len(exprs)]
        w = model.identity_weights(ident) if modes is None else identity_in_modes(model.n_identity, modes, ident)
        label = (f"ict id{ident}" + (f"[m{modes[0]}-{modes[1] - 1}] " if modes else " ")
                 + (",".join(f"{k}={v:g}" for k, v in expr.items()) or "neutral"))
        verts = model.face(w, expr)
        doc = ict_contours(model, verts)
        settings = (mouth_scan_settings(doc, noise_mm=0.1, seed=scan_seed0 + i) if scan == "mouth"
                    else ScanSettings(noise_mm=0.1, seed=scan_seed0 + i))
        scanned = scan_mesh(face_mesh(model, verts), settings)
        true = face_mesh(model, verts, regions="all")  # mesh vertex i = model vertex i
        yield Face("ict", label, scanned, doc, true, _submesh(true, lips), {"identity": int(ident), "expr": expr})


def synthetic_faces(n: int, seed: int):
    from liptorch.sources.synth import SpeakerParams, default_scan_settings, make_speaker

    seeds = [seed + k for k in range(n)]
    for s in seeds:
        sp = make_speaker(SpeakerParams.from_seed(s))
        scan = scan_mesh(sp.gt, default_scan_settings(sp, noise_mm=0.1))
        p = sp.params
        label = f"synth seed{s} open={p.opening_mm:.1f}"
        yield Face("synthetic", label, scan, sp.contours, sp.gt, _submesh(sp.gt, sp.lip_mask),
                   {"seed": s, "opening_mm": p.opening_mm})


# --------------------------------------------------------------------------- measures
def dist(mesh: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    if len(pts) == 0:
        return np.full(0, np.nan)
    _, d, _ = trimesh.proximity.closest_point(mesh, pts)
    return np.asarray(d)


def stats(d: np.ndarray) -> dict:
    if d.size == 0:
        return {k: math.nan for k in STATS}
    return {"mean": float(d.mean()), "rms": float(np.sqrt((d * d).mean())), "p95": float(np.percentile(d, 95))}


def surface_samples(verts: np.ndarray, faces: np.ndarray, vmask: np.ndarray, count: int, seed: int) -> np.ndarray:
    keep = vmask[faces].all(1)
    m = trimesh.Trimesh(verts, faces[keep], process=False)
    pts, _ = trimesh.sample.sample_surface(m, count, seed=seed)
    return np.asarray(pts)


def evaluate(face: Face, config: LipConfig, settings: FitSettings, sample_seed: int = 0) -> dict:
    """Fit and measure one face.  → {"fit": FitResult, "t_fit", stage: {measure: stats}}."""
    contours = contours_from_dict(face.doc)  # may raise ContourError
    t0 = time.perf_counter()
    res = fit_speaker(face.scan, contours, config, settings)
    t_fit = time.perf_counter() - t0
    m = LipModel(config)
    with torch.no_grad():
        m.params.copy_(res.params)
    out = {"fit": res, "t_fit": t_fit}
    for stage in STAGES:
        with torch.no_grad():
            mesh = m(contours, stage)
        v = mesh.verts.double().numpy()
        f = mesh.faces.numpy()
        vis = mesh.region.numpy() == 0
        ins = ~vis
        sv = surface_samples(v, f, vis, SURFACE_SAMPLES, sample_seed)
        out[stage] = {
            "vis→scan": stats(dist(face.scan, v[vis])),
            "vis→scan~": stats(dist(face.scan, sv)),
            "vis→true": stats(dist(face.true, v[vis])),
            "vis→true~": stats(dist(face.true, sv)),
            "in→true": stats(dist(face.true, v[ins])),
            "in→lip": stats(dist(face.true_lip, v[ins])),
        }
    return out


# --------------------------------------------------------------------------- printing
def fmt(x: float, w: int = 6) -> str:
    return f"{x:{w}.3f}" if np.isfinite(x) else " " * (w - 3) + "nan"


def print_aggregate(title: str, results: list[dict]) -> dict:
    n = len(results)
    print(f"\n=== {title}: aggregate over {n} faces (mean over faces of each per-face statistic, mm) ===")
    head = f"{'measure':<10}" + "".join(f" | {st:^20}" for st in STAGES)
    sub = f"{'':<10}" + "".join(" | " + " ".join(f"{s:>6}" for s in STATS) for _ in STAGES)
    print(head)
    print(sub)
    print("-" * len(sub))
    agg = {}
    for meas in MEASURES:
        row = f"{meas:<10}"
        for st in STAGES:
            vals = {s: float(np.mean([r[st][meas][s] for r in results])) for s in STATS}
            agg[(st, meas)] = vals
            row += " | " + " ".join(fmt(vals[s]) for s in STATS)
        print(row)
    return agg


def print_faces(results: list[dict], labels: list[str]) -> None:
    print("\n  per face (mean / rms / p95, mm; 'unc' = uncovered sections, 'res' = median fit residual, "
          "'t' = fit wall time)")
    w = max(len(lb) for lb in labels)
    print(f"  {'face':<{w}} {'stage':<9} | {'vis→scan':^20} | {'vis→true':^20} | {'vis→true~':^20} | "
          f"{'in→true':^20} | {'in→lip':^20}")
    for lb, r in zip(labels, results):
        rep = r["fit"].report
        for st in STAGES:
            cells = " | ".join(" ".join(fmt(r[st][meas][s]) for s in STATS)
                               for meas in ("vis→scan", "vis→true", "vis→true~", "in→true", "in→lip"))
            extra = ""
            if st == "adapted":
                extra = (f"  unc={len(rep['uncovered_sections'])} res={rep['residual_rms_mm_median']:.3f} "
                         f"t={r['t_fit']:.2f}s")
            print(f"  {lb if st == 'basic' else '':<{w}} {st:<9} | {cells}{extra}")


def check(name: str, value: float, op: str, limit: float, per_face: list[float]) -> bool:
    ok = value <= limit if op == "<=" else value >= limit
    good = sum((v <= limit) if op == "<=" else (v >= limit) for v in per_face)
    worst = max(per_face) if op == "<=" else min(per_face)
    by = "" if ok else (f"  missed by {value - limit:+.3f}" if op == "<=" else f"  missed by {value - limit:+.2f}")
    print(f"  [{'PASS' if ok else 'FAIL'}] {name:<48} {value:8.3f} {op} {limit:<5g} "
          f"(faces passing {good}/{len(per_face)}, worst {worst:.3f}){by}")
    return ok


def print_hidden(results: list[dict], labels: list[str]) -> None:
    """Issue 12 item 2: the hidden lip's error of the thickness and adapted stages per expression,
    and how much worse adaptation made it (adapted − thickness, mm; acceptance ≤ 0.05)."""
    groups: dict[str, list[dict]] = {}
    for lb, r in zip(labels, results):
        groups.setdefault(lb.split(" ", 2)[-1], []).append(r)
    print("  hidden lip by expression (mean over faces of the per-face mean, mm; 'worst +' = the largest "
          "adapted − thickness of a face):")
    print(f"    {'expression':<28} {'n':>2} | in→true thick  adapt  worst+ | in→lip thick  adapt  worst+")
    for key, rs in groups.items():
        cells = []
        for meas in ("in→true", "in→lip"):
            th = np.array([r["thickness"][meas]["mean"] for r in rs])
            ad = np.array([r["adapted"][meas]["mean"] for r in rs])
            cells.append(f"{th.mean():12.3f} {ad.mean():6.3f} {np.max(ad - th):+7.3f}")
        print(f"    {key:<28} {len(rs):>2} | {cells[0]} | {cells[1]}")
    print("  per face: hidden lip in→true (thickness → adapted, adapted − thickness), adapted vis→scan RMS, "
          "vis→true mean (mm):")
    for lb, r in zip(labels, results):
        th, ad = r["thickness"]["in→true"]["mean"], r["adapted"]["in→true"]["mean"]
        print(f"    {lb:<44} {th:6.3f} → {ad:6.3f} ({ad - th:+.3f})   vis→scan RMS {r['adapted']['vis→scan']['rms']:.3f}"
              f"   vis→true {r['adapted']['vis→true']['mean']:.3f}")
    for meas in ("in→true", "in→lip"):
        worst = max(r["adapted"][meas]["mean"] - r["thickness"][meas]["mean"] for r in results)
        print(f"  [{'PASS' if worst <= 0.05 else 'FAIL'}] adapted never > 0.05 mm worse inside than thickness "
              f"({meas}): worst {worst:+.3f} mm")
    checks = [("every face: hidden lip in→true ≤ 1.5 mm", max(r["adapted"]["in→true"]["mean"] for r in results), 1.5),
              ("every face: visible→scan RMS ≤ 0.20 mm", max(r["adapted"]["vis→scan"]["rms"] for r in results), 0.20),
              ("every face: visible→true mean ≤ 0.15 mm", max(r["adapted"]["vis→true"]["mean"] for r in results), 0.15)]
    for name, worst, limit in checks:
        print(f"  [{'PASS' if worst <= limit else 'FAIL'}] {name}: worst {worst:.3f} mm")


def summarise(title: str, results: list[dict], labels: list[str], verbose: bool) -> dict:
    agg = print_aggregate(title, results)
    ratios = [r["thickness"]["vis→scan"]["mean"] / r["adapted"]["vis→scan"]["mean"] for r in results]
    ratio_agg = agg[("thickness", "vis→scan")]["mean"] / agg[("adapted", "vis→scan")]["mean"]
    ratios_s = [r["thickness"]["vis→scan~"]["mean"] / r["adapted"]["vis→scan~"]["mean"] for r in results]
    print(f"\n  thickness/adapted, vis→scan mean: aggregate {ratio_agg:.2f}x; per face median "
          f"{np.median(ratios):.2f}x, min {min(ratios):.2f}x, max {max(ratios):.2f}x "
          f"(surface samples: median {np.median(ratios_s):.2f}x, min {min(ratios_s):.2f}x)")
    unc = [(lb, r["fit"].report["uncovered_sections"]) for lb, r in zip(labels, results)
           if r["fit"].report["uncovered_sections"]]
    print("  uncovered sections: " + ("none" if not unc else "; ".join(f"{lb}: {u}" for lb, u in unc)))
    worse = []
    for lb, r in zip(labels, results):
        for meas in MEASURES:
            a, t = r["adapted"][meas]["mean"], r["thickness"][meas]["mean"]
            if a > t:
                worse.append(f"{lb} {meas} (adapted {a:.3f} > thickness {t:.3f})")
    print("  adapted worse than thickness (mean): " + ("never" if not worse else "\n    " + "\n    ".join(worse)))
    print_hidden(results, labels)
    print(f"  fit wall time: median {np.median([r['t_fit'] for r in results]):.3f} s, "
          f"median fit residual {np.median([r['fit'].report['residual_rms_mm_median'] for r in results]):.3f} mm")
    print("  targets (adapted stage):")
    ok = [
        check("visible→scan RMS (vertices)", agg[("adapted", "vis→scan")]["rms"], "<=", 0.25,
              [r["adapted"]["vis→scan"]["rms"] for r in results]),
        check("visible→scan RMS (surface samples)", agg[("adapted", "vis→scan~")]["rms"], "<=", 0.25,
              [r["adapted"]["vis→scan~"]["rms"] for r in results]),
        check("visible→true mean (vertices)", agg[("adapted", "vis→true")]["mean"], "<=", 0.2,
              [r["adapted"]["vis→true"]["mean"] for r in results]),
        check("visible→true mean (surface samples)", agg[("adapted", "vis→true~")]["mean"], "<=", 0.2,
              [r["adapted"]["vis→true~"]["mean"] for r in results]),
        check("inside→true mean", agg[("adapted", "in→true")]["mean"], "<=", 1.5,
              [r["adapted"]["in→true"]["mean"] for r in results]),
        check("thickness/adapted, vis→scan mean (aggregate)", ratio_agg, ">=", 3.0, ratios),
    ]
    if verbose:
        print_faces(results, labels)
    return {"ok": all(ok), "agg": agg}


def run_set(title: str, faces, config: LipConfig, settings: FitSettings, verbose: bool) -> dict | None:
    results, labels, refused = [], [], []
    t0 = time.perf_counter()
    for face in faces:
        try:
            r = evaluate(face, config, settings)
        except (ContourError, ScanError) as e:
            refused.append(f"{face.label}: {type(e).__name__}: {e}")
            continue
        results.append(r)
        labels.append(face.label)
    dt = time.perf_counter() - t0
    print(f"\n##### {title}: {len(results)} faces measured, {len(refused)} refused, {dt:.1f} s")
    for line in refused:
        print(f"  refused: {line}")
    if not results:
        return None
    return summarise(title, results, labels, verbose)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=10, help="ICT faces (default 10; 0 to skip)")
    ap.add_argument("--synthetic", type=int, default=5, help="synthetic speakers (default 5; 0 to skip)")
    ap.add_argument("--seed", type=int, default=0, help="seeds the ICT identities and the synthetic speakers")
    ap.add_argument("--identity-modes", default=None, metavar="LO:HI",
                    help="draw ICT identities on identity modes [LO, HI) only (e.g. 40:50, the modes the "
                         "learned lip prior holds out; default: all modes)")
    ap.add_argument("--families", action="store_true",
                    help="ICT faces cycle the expression families of issue 12 (neutral, smile, jawOpen, "
                         "funnel 0.4, pucker 0.5, two mixes), --faces/7 identities")
    ap.add_argument("--control-prior", choices=("seed", "learned"), default=None,
                    help="LipConfig.control_prior: the default control points (default: LipConfig's)")
    ap.add_argument("--fit-prior", choices=("fixed", "learned"), default=None,
                    help="FitSettings.prior: the fit's pull toward the defaults (default: FitSettings')")
    ap.add_argument("--w-learned", type=float, default=None, help="FitSettings.w_learned")
    ap.add_argument("--w-conditional", type=float, default=None, help="FitSettings.w_conditional")
    ap.add_argument("--w-hidden", type=float, default=None, help="FitSettings.w_hidden")
    ap.add_argument("--verbose", "-v", action="store_true", help="per-face lines")
    args = ap.parse_args(argv)
    modes = None
    if args.identity_modes is not None:
        try:
            lo, hi = (int(v) for v in args.identity_modes.split(":"))
        except ValueError:
            ap.error(f"--identity-modes: expected LO:HI (two integers), got {args.identity_modes!r}")
        if not 0 <= lo < hi <= 50:
            ap.error(f"--identity-modes: expected 0 <= LO < HI <= 50, got {args.identity_modes!r}")
        modes = (lo, hi)
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    t0 = time.perf_counter()
    config, settings = LipConfig(), FitSettings()
    if args.control_prior is not None:
        config.control_prior = args.control_prior
    if args.fit_prior is not None:
        settings.prior = args.fit_prior
    if args.w_learned is not None:
        settings.w_learned = args.w_learned
    if args.w_conditional is not None:
        settings.w_conditional = args.w_conditional
    if args.w_hidden is not None:
        settings.w_hidden = args.w_hidden
    print(f"fit_accuracy: control_prior {config.control_prior}, fit prior {settings.prior}"
          f" (w_prior {settings.w_prior:g}, w_learned {settings.w_learned:g}, w_conditional "
          f"{settings.w_conditional:g}, w_hidden {settings.w_hidden:g})")
    print(f"fit_accuracy: {args.faces} ICT faces, {args.synthetic} synthetic speakers, seed {args.seed}; "
          f"torch {torch.__version__}, trimesh {trimesh.__version__}")
    ok = []
    if args.faces > 0:
        if not DATA.resolve().exists():
            print(f"ICT data missing at {DATA.resolve()}: ICT faces skipped")
        else:
            r = run_set("ICT faces", ict_faces(args.faces, args.seed, modes=modes, families=args.families), config, settings, args.verbose)
            ok.append(r is not None and r["ok"])
    if args.synthetic > 0:
        # speaker seeds 1 + seed·N … (seed 0 would be the default speaker; sets of different --seed do not overlap)
        r = run_set("synthetic speakers", synthetic_faces(args.synthetic, 1 + args.seed * args.synthetic), config,
                    settings, args.verbose)
        ok.append(r is not None and r["ok"])
    print(f"\ntotal run time {time.perf_counter() - t0:.1f} s; all targets met: {all(ok)}")
    print(f"code: {code_version()}")
    return 0


if __name__ == "__main__":
    main()
