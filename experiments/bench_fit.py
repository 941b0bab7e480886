"""Speaker adaptation speed and residual: the whole fit, new path vs old, and autograd LM vs Nelder–Mead.

    .venv/bin/python experiments/bench_fit.py [--faces 5] [--synthetic 3] [--repeats 5] [--seed 0]
                                              [--expressions issue12|accuracy] [--no-nelder-mead] [--verbose]

Faces: ICT identities (``identity_weights(seed)``, seeds drawn from ``--seed``) posed with the
expressions of issue 12 (neutral, neutral, jawOpen 0.25 + smile 0.5, jawOpen 0.15 + funnel 0.4,
pucker 0.5; ``--expressions accuracy`` cycles experiments/fit_accuracy.py's list instead),
virtually scanned with 0.1 mm noise (``--scan mouth``: θ ±60°, z ±40 mm about the mouth axis, as
in fit_accuracy.py; ``--scan whole``: the whole face, as the README's ``liptorch scan face.ply
--noise-mm 0.1``); synthetic speakers with ``default_scan_settings``.

**New vs old, side by side.**  On every face the whole fit (``fit_speaker`` wall time: section
planes, targets, optimisation, report) runs ``--repeats`` times with the defaults (batched targets,
closed-form Levenberg–Marquardt Jacobian) and ``--repeats`` times with the old path
(``TargetSettings(method="per-section")``, ``FitSettings(jacobian="autograd")``; it shares the
B-spline evaluation and the scan check, made faster too, with the new one, so the ratio is less
than against the code before issue 12 item 5), alternating, each
on a fresh copy of the scan (no trimesh caches carried over); the report's ``targets_s`` /
``optimize_s`` give the halves.  Per face: medians over the repeats; then medians over faces, the
old/new ratio, and the largest parameter difference of the two paths.  One warm-up fit runs first.

**Autograd vs Nelder–Mead** (skip with ``--no-nelder-mead``): both optimisers on the same scan
and contours (FitSettings(optimizer=...)).  Residual: ``residual_rms_mm`` (seed objective per
covered section, RMS point distance in mm).  The objectives differ: Nelder–Mead minimises the
bare seed objective per section, autograd adds the smoothness and prior terms (w_smooth,
w_prior), so a slightly higher autograd residual does not mean it converged worse; the "bare" row
runs autograd with both weights 0.  Nelder–Mead takes ~20 s per face.

Wall-clock numbers on a shared machine are noisy; the load average is printed.  torch runs
with one thread inside ``fit_speaker``.

Targets: whole fit median ≤ 0.2 s (issue 12 item 5), optimisation < 0.2 s, ≥ 50× faster than
Nelder–Mead at an equal or lower residual.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_accuracy import DATA, EXPRESSIONS, ISSUE12_EXPRESSIONS, code_version, ict_faces, synthetic_faces  # noqa: E402

from liptorch.geometry.contours import contours_from_dict  # noqa: E402
from liptorch.errors import ContourError, ScanError  # noqa: E402
from liptorch.fitting.fit import FitSettings, fit_speaker  # noqa: E402
from liptorch.fitting.targets import TargetSettings  # noqa: E402
from liptorch.geometry.model import LipConfig  # noqa: E402


def _load() -> str:
    try:
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average n/a"


def _res(report: dict) -> tuple[float, float]:
    r = np.array([np.nan if v is None else v for v in report["residual_rms_mm"]], float)
    return float(np.nanmedian(r)), float(np.nanmean(r))


OLD = dict(jacobian="autograd", targets=TargetSettings(method="per-section"))  # the path before issue 12 item 5


#: settings every timed fit shares (``--seed-prior``: the seed's profile and the fixed prior)
BASE: dict = {}


def bench_face(face, config: LipConfig, repeats: int, nelder_mead: bool) -> dict:
    contours = contours_from_dict(face.doc)
    out = {}
    for opt in ("autograd", "nelder-mead", "bare") if nelder_mead else ("autograd",):
        fs = FitSettings(w_smooth=0.0, w_prior=0.0) if opt == "bare" else FitSettings(optimizer=opt)
        t0 = time.perf_counter()
        res = fit_speaker(face.scan.copy(), contours, config, fs)
        wall = time.perf_counter() - t0
        med, mean = _res(res.report)
        out[opt] = {"targets_s": res.report["targets_s"], "optimize_s": res.report["optimize_s"], "wall_s": wall,
                    "res_med": med, "res_mean": mean, "residual": res.residual_rms_mm,
                    "covered": res.report["covered_sections"], "sections": res.report["sections"]}
    runs = {"new": {"whole": [], "targets": [], "optimize": []}, "old": {"whole": [], "targets": [], "optimize": []}}
    params = {}
    for _ in range(repeats):
        for path, fs in (("new", FitSettings(**BASE)), ("old", FitSettings(**BASE, **OLD))):
            scan = face.scan.copy()
            t0 = time.perf_counter()
            res = fit_speaker(scan, contours, config, fs)
            runs[path]["whole"].append(time.perf_counter() - t0)
            runs[path]["targets"].append(res.report["targets_s"])
            runs[path]["optimize"].append(res.report["optimize_s"])
            params[path] = res.params
    for path, r in runs.items():
        out[path] = {k: float(np.median(v)) for k, v in r.items()}
        out[path]["whole_all"] = r["whole"]
    out["dparams"] = float((params["new"] - params["old"]).abs().max())
    if nelder_mead:
        n = out["nelder-mead"]["residual"]
        for key, opt in (("", "autograd"), ("bare_", "bare")):
            a = out[opt]["residual"]
            ok = np.isfinite(a) & np.isfinite(n)
            excess = a[ok] - n[ok]
            out[key + "sec_le"] = int((excess <= 1e-3).sum())
            out[key + "sec_n"] = int(ok.sum())
            out[key + "excess"] = excess
    return out


def print_speed(labels: list, rows: list) -> tuple[float, float]:
    """The new/old table; → (median whole fit new, median targets + optimisation new)."""
    w = max(max(len(lb) for lb in labels), 17)
    print("\n=== whole fit, new (batched targets, closed-form LM Jacobian) vs old (per-section targets, autograd "
          "Jacobian); s, medians over the repeats ===")
    print(f"{'face':<{w}} | {'targets':^15} | {'optimise':^15} | {'whole fit':^15} | {'old/new':^20} | {'max |Δp|':>8}")
    print(f"{'':<{w}} | {'new':>7} {'old':>7} | {'new':>7} {'old':>7} | {'new':>7} {'old':>7} | "
          f"{'targ':>6} {'opt':>6} {'whole':>6} | {'':>8}")
    print("-" * (w + 96))
    keys = ("targets", "optimize", "whole")
    for lb, r in zip(labels, rows):
        n, o = r["new"], r["old"]
        print(f"{lb:<{w}} | " + " | ".join(f"{n[k]:7.3f} {o[k]:7.3f}" for k in keys) + " | "
              + " ".join(f"{o[k] / n[k]:6.1f}" for k in keys) + f" | {r['dparams']:8.1e}")
    med = {p: {k: float(np.median([r[p][k] for r in rows])) for k in keys} for p in ("new", "old")}
    print("-" * (w + 96))
    print(f"{'median over faces':<{w}} | " + " | ".join(f"{med['new'][k]:7.3f} {med['old'][k]:7.3f}" for k in keys)
          + " | " + " ".join(f"{med['old'][k] / med['new'][k]:6.1f}" for k in keys)
          + f" | {max(r['dparams'] for r in rows):8.1e}")
    print("  old/new: ratio of the medians over faces (per face: of that face's medians); max |Δp|: the largest "
          "difference of the fitted parameters (normalised units) between the two paths.")
    return med["new"]["whole"], float(np.median([r["new"]["targets"] + r["new"]["optimize"] for r in rows]))


def print_nelder_mead(labels: list, rows: list) -> list:
    """The autograd-vs-Nelder–Mead table (autograd timings: the new path's medians); → its checks."""
    w = max(len(lb) for lb in labels)
    print("\n=== per face (s, mm; AG = autograd, NM = Nelder–Mead; residual = residual_rms_mm over covered "
          "sections) ===")
    print(f"{'face':<{w}} | {'sect':>5} | {'targets s':^13} | {'optimise s':^15} | {'res median mm':^15} | "
          f"{'res mean mm':^15} | {'NM/AG':^13} | {'AG/NM res':^9} | {'AG≤NM':>6}")
    print(f"{'':<{w}} | {'':>5} | {'AG':>6} {'NM':>6} | {'AG':>6} {'NM':>8} | {'AG':>7} {'NM':>7} | "
          f"{'AG':>7} {'NM':>7} | {'opt':>6} {'all':>6} | {'median':>9} | {'sect':>6}")
    print("-" * (w + 119))
    sp_opt, sp_all, rr, rr_mean = [], [], [], []
    for lb, r in zip(labels, rows):
        a, n, t = r["autograd"], r["nelder-mead"], r["new"]
        s_opt = n["optimize_s"] / t["optimize"]
        s_all = (n["targets_s"] + n["optimize_s"]) / (t["targets"] + t["optimize"])
        ratio = a["res_med"] / n["res_med"]
        sp_opt.append(s_opt)
        sp_all.append(s_all)
        rr.append(ratio)
        rr_mean.append(a["res_mean"] / n["res_mean"])
        print(f"{lb:<{w}} | {a['covered']:>2}/{a['sections']:<2} | {t['targets']:6.3f} {n['targets_s']:6.3f} | "
              f"{t['optimize']:6.3f} {n['optimize_s']:8.3f} | {a['res_med']:7.4f} {n['res_med']:7.4f} | "
              f"{a['res_mean']:7.4f} {n['res_mean']:7.4f} | {s_opt:6.0f} {s_all:6.1f} | {ratio:9.3f} | "
              f"{r['sec_le']:>2}/{r['sec_n']:<3}")
    med = lambda k, opt: float(np.median([r[opt][k] for r in rows]))  # noqa: E731
    print("-" * (w + 119))
    print(f"{'median over faces':<{w}} | {'':>5} | {med('targets', 'new'):6.3f} {med('targets_s', 'nelder-mead'):6.3f} | "
          f"{med('optimize', 'new'):6.3f} {med('optimize_s', 'nelder-mead'):8.3f} | "
          f"{med('res_med', 'autograd'):7.4f} {med('res_med', 'nelder-mead'):7.4f} | "
          f"{med('res_mean', 'autograd'):7.4f} {med('res_mean', 'nelder-mead'):7.4f} | "
          f"{np.median(sp_opt):6.0f} {np.median(sp_all):6.1f} | {np.median(rr):9.3f} | "
          f"{sum(r['sec_le'] for r in rows):>3}/{sum(r['sec_n'] for r in rows):<3}")
    print("\n  NM/AG opt = Nelder–Mead optimisation time / autograd optimisation time; all = (targets + optimisation);")
    print("  AG/NM res = autograd / Nelder–Mead median residual (< 1: autograd lower); AG≤NM sect = sections where")
    print("  the autograd residual ≤ Nelder–Mead's + 0.001 mm (median row: totals over faces).")
    ex = np.concatenate([r["excess"] for r in rows])
    bex = np.concatenate([r["bare_excess"] for r in rows])
    worse = ex[ex > 1e-3]
    print(f"  Sections where autograd's residual is above Nelder–Mead's: {len(worse)}/{len(ex)}, by median "
          f"{np.median(worse) if len(worse) else 0:.4f} mm, max {ex.max():.4f} mm (autograd minimises the seed "
          f"objective + smoothness + prior terms).")
    print(f"  autograd with w_smooth = w_prior = 0 (bare seed objective, like Nelder–Mead): residual median over "
          f"faces {med('res_med', 'bare'):.4f} mm, sections ≤ NM + 0.001 mm: {int((bex <= 1e-3).sum())}/{len(bex)}, "
          f"worst excess {bex.max():+.4f} mm, optimisation median {med('optimize_s', 'bare'):.3f} s")
    print(f"  mean-residual ratio AG/NM: median {np.median(rr_mean):.3f}, max {max(rr_mean):.3f}; "
          f"median-residual ratio max {max(rr):.3f}")
    print(f"  speed ratio NM/AG (optimisation): median {np.median(sp_opt):.0f}x, min {min(sp_opt):.0f}x, "
          f"max {max(sp_opt):.0f}x")
    return [
        (f"speed NM/AG (optimisation) median {np.median(sp_opt):.0f}x ≥ 50x", np.median(sp_opt) >= 50),
        (f"residual AG/NM (median over sections) median {np.median(rr):.3f} ≤ 1", np.median(rr) <= 1.0),
        (f"residual AG/NM ≤ 1 on every face (max {max(rr):.3f})", max(rr) <= 1.0),
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=5, help="ICT faces (default 5; 0 to skip)")
    ap.add_argument("--synthetic", type=int, default=3, help="synthetic speakers (default 3; 0 to skip)")
    ap.add_argument("--repeats", type=int, default=5, help="whole-fit repeats per face and path (default 5)")
    ap.add_argument("--seed", type=int, default=0, help="seeds the faces (as in fit_accuracy.py)")
    ap.add_argument("--expressions", choices=("issue12", "accuracy"), default="issue12",
                    help="the ICT faces' expressions: issue 12's five (default) or fit_accuracy.py's list")
    ap.add_argument("--scan", choices=("mouth", "whole"), default="mouth",
                    help="the ICT faces' virtual scan: the mouth (θ ±60°, z ±40 mm; default) or the whole face "
                         "(the README's liptorch scan route)")
    ap.add_argument("--no-nelder-mead", action="store_true", help="skip the Nelder–Mead comparison (~20 s a face)")
    ap.add_argument("--verbose", "-v", action="store_true", help="print every whole-fit repeat")
    ap.add_argument("--seed-prior", action="store_true",
                    help="the seed's profile: LipConfig(control_prior='seed'), FitSettings(prior='fixed') (default: "
                         "the learned lip prior, the library's defaults)")
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    t_start = time.perf_counter()
    config = LipConfig(control_prior="seed") if args.seed_prior else LipConfig()
    BASE.clear()
    BASE.update({"prior": "fixed"} if args.seed_prior else {})
    nm = not args.no_nelder_mead
    print(f"bench_fit: {args.faces} ICT ({args.expressions} expressions, {args.scan} scans) + {args.synthetic} "
          f"synthetic faces, "
          f"{args.repeats} whole-fit repeats per path; torch {torch.__version__}, {os.cpu_count()} CPUs, torch "
          f"threads in fit: 1; {_load()}")

    faces = []
    if args.faces > 0:
        if DATA.resolve().exists():
            exprs = ISSUE12_EXPRESSIONS if args.expressions == "issue12" else EXPRESSIONS
            faces += list(ict_faces(args.faces, args.seed, expressions=exprs, scan=args.scan))
        else:
            print(f"ICT data missing at {DATA.resolve()}: ICT faces skipped")
    if args.synthetic > 0:
        faces += list(synthetic_faces(args.synthetic, 1 + args.seed * args.synthetic))
    if not faces:
        print("no faces")
        return 1

    # warm-up (first torch / scipy calls, lazy imports), both paths
    t0 = time.perf_counter()
    for fs in (FitSettings(**BASE), FitSettings(**BASE, **OLD)):
        fit_speaker(faces[0].scan.copy(), contours_from_dict(faces[0].doc), config, fs)
    print(f"warm-up fits (first calls in the process, both paths): {time.perf_counter() - t0:.3f} s")

    rows, labels, refused = [], [], []
    for face in faces:
        try:
            r = bench_face(face, config, args.repeats, nm)
        except (ContourError, ScanError) as e:
            refused.append(f"{face.label}: {type(e).__name__}: {e}")
            continue
        rows.append(r)
        labels.append(face.label)
        if args.verbose:
            print(f"  {face.label}: whole fit new {', '.join(f'{w:.3f}' for w in r['new']['whole_all'])} s; "
                  f"old {', '.join(f'{w:.3f}' for w in r['old']['whole_all'])} s")
    for line in refused:
        print(f"  refused: {line}")
    if not rows:
        return 1

    whole, halves = print_speed(labels, rows)
    ict = [r for r, lb in zip(rows, labels) if lb.startswith("ict")]
    whole_ict = float(np.median([r["new"]["whole"] for r in ict])) if ict else float("nan")
    opt_med = float(np.median([r["new"]["optimize"] for r in rows]))
    checks = [
        (f"whole fit (new) median over all faces {whole:.3f} s ≤ 0.2 s", whole <= 0.2),
        (f"whole fit (new) median over the ICT faces {whole_ict:.3f} s ≤ 0.2 s", whole_ict <= 0.2),
        (f"targets + optimisation (new) median {halves:.3f} s ≤ 0.2 s", halves <= 0.2),
        (f"optimisation (new) median {opt_med:.3f} s < 0.2 s", opt_med < 0.2),
        (f"new and old paths fit the same parameters (max |Δp| {max(r['dparams'] for r in rows):.1e} ≤ 1e-8)",
         max(r["dparams"] for r in rows) <= 1e-8),
    ]
    if nm:
        checks += print_nelder_mead(labels, rows)
    print("\n  targets:")
    for text, ok in checks:
        print(f"  [{'PASS' if ok else 'FAIL'}] {text}")
    print(f"\ntotal run time {time.perf_counter() - t_start:.1f} s; {_load()}")
    print(f"code: {code_version()}")
    return 0


if __name__ == "__main__":
    main()
