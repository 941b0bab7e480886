"""Speaker adaptation speed and residual: batched autograd Levenberg–Marquardt vs per-section Nelder–Mead.

    .venv/bin/python experiments/bench_fit.py [--faces 5] [--synthetic 3] [--repeats 5] [--seed 0] [--verbose]

Faces as in experiments/fit_accuracy.py (ICT identities with mouth expressions, virtually scanned
with 0.1 mm noise; synthetic speakers with ``default_scan_settings``).  For every face both
optimisers run on the same scan and contours through ``fit_speaker`` (FitSettings(optimizer=...),
defaults otherwise), and the report's ``targets_s`` / ``optimize_s`` are the timings.  Residual:
``residual_rms_mm`` (seed objective per covered section, RMS point distance in mm): median and
mean over the covered sections.  Note the objectives differ: Nelder–Mead minimises the bare seed
objective per section, autograd adds the smoothness and prior terms (FitSettings w_smooth,
w_prior), so a slightly higher autograd residual does not mean it converged worse.

Autograd's targets / optimisation times are medians over its 1 + ``--repeats`` runs per face,
Nelder–Mead's come from its single run.  Whole-fit time: wall time of ``fit_speaker`` (autograd; section planes, targets, optimisation,
report) over ``--repeats`` runs per face, each on a fresh copy of the scan (no trimesh caches
carried over), median per face, then the median over faces.  One warm-up fit runs first.

Nelder–Mead takes ~20 s per face (62 sections × up to 1200 evaluations): keep the face count small.
Wall-clock numbers on a shared machine are noisy; the load average is printed.

Targets: whole fit < 1 s, optimisation < 0.2 s, ≥ 50× faster than Nelder–Mead at an equal or
lower residual.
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
from fit_accuracy import DATA, code_version, ict_faces, synthetic_faces  # noqa: E402

from liptorch.geometry.contours import contours_from_dict  # noqa: E402
from liptorch.errors import ContourError, ScanError  # noqa: E402
from liptorch.fitting.fit import FitSettings, fit_speaker  # noqa: E402
from liptorch.geometry.model import LipConfig  # noqa: E402


def _load() -> str:
    try:
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average n/a"


def _res(report: dict) -> tuple[float, float]:
    r = np.array([np.nan if v is None else v for v in report["residual_rms_mm"]], float)
    return float(np.nanmedian(r)), float(np.nanmean(r))


def bench_face(face, config: LipConfig, repeats: int) -> dict:
    contours = contours_from_dict(face.doc)
    out = {}
    for opt in ("autograd", "nelder-mead", "bare"):
        fs = FitSettings(w_smooth=0.0, w_prior=0.0) if opt == "bare" else FitSettings(optimizer=opt)
        t0 = time.perf_counter()
        res = fit_speaker(face.scan.copy(), contours, config, fs)
        wall = time.perf_counter() - t0
        med, mean = _res(res.report)
        out[opt] = {"targets_s": res.report["targets_s"], "optimize_s": res.report["optimize_s"], "wall_s": wall,
                    "res_med": med, "res_mean": mean, "residual": res.residual_rms_mm,
                    "covered": res.report["covered_sections"], "sections": res.report["sections"]}
    walls, tg, op = [], [out["autograd"]["targets_s"]], [out["autograd"]["optimize_s"]]
    for _ in range(repeats):
        scan = face.scan.copy()
        t0 = time.perf_counter()
        res = fit_speaker(scan, contours, config, FitSettings())
        walls.append(time.perf_counter() - t0)
        tg.append(res.report["targets_s"])
        op.append(res.report["optimize_s"])
    out["whole_s"] = float(np.median(walls))
    out["whole_all"] = walls
    # autograd stage timings: median over its 1 + repeats runs (Nelder–Mead: its single run)
    out["autograd"]["targets_s"], out["autograd"]["optimize_s"] = float(np.median(tg)), float(np.median(op))
    n = out["nelder-mead"]["residual"]
    for key, opt in (("", "autograd"), ("bare_", "bare")):
        a = out[opt]["residual"]
        ok = np.isfinite(a) & np.isfinite(n)
        excess = a[ok] - n[ok]
        out[key + "sec_le"] = int((excess <= 1e-3).sum())
        out[key + "sec_n"] = int(ok.sum())
        out[key + "excess"] = excess
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=5, help="ICT faces (default 5; 0 to skip)")
    ap.add_argument("--synthetic", type=int, default=3, help="synthetic speakers (default 3; 0 to skip)")
    ap.add_argument("--repeats", type=int, default=5, help="whole-fit repeats per face (default 5)")
    ap.add_argument("--seed", type=int, default=0, help="seeds the faces (as in fit_accuracy.py)")
    ap.add_argument("--verbose", "-v", action="store_true", help="print every whole-fit repeat")
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    t_start = time.perf_counter()
    config = LipConfig()
    print(f"bench_fit: {args.faces} ICT + {args.synthetic} synthetic faces, {args.repeats} whole-fit repeats; "
          f"torch {torch.__version__}, {os.cpu_count()} CPUs, torch threads in fit: 1; {_load()}")

    faces = []
    if args.faces > 0:
        if DATA.resolve().exists():
            faces += list(ict_faces(args.faces, args.seed))
        else:
            print(f"ICT data missing at {DATA.resolve()}: ICT faces skipped")
    if args.synthetic > 0:
        faces += list(synthetic_faces(args.synthetic, 1 + args.seed * args.synthetic))
    if not faces:
        print("no faces")
        return 1

    # warm-up (first torch / scipy calls, lazy imports)
    t0 = time.perf_counter()
    fit_speaker(faces[0].scan.copy(), contours_from_dict(faces[0].doc), config, FitSettings())
    print(f"warm-up fit (first call in the process): {time.perf_counter() - t0:.3f} s")

    rows, labels, refused = [], [], []
    for face in faces:
        try:
            r = bench_face(face, config, args.repeats)
        except (ContourError, ScanError) as e:
            refused.append(f"{face.label}: {type(e).__name__}: {e}")
            continue
        rows.append(r)
        labels.append(face.label)
        if args.verbose:
            print(f"  {face.label}: whole fit {', '.join(f'{w:.3f}' for w in r['whole_all'])} s")
    for line in refused:
        print(f"  refused: {line}")
    if not rows:
        return 1

    w = max(len(lb) for lb in labels)
    print("\n=== per face (s, mm; AG = autograd, NM = Nelder–Mead; residual = residual_rms_mm over covered "
          "sections) ===")
    print(f"{'face':<{w}} | {'sect':>5} | {'targets s':^13} | {'optimise s':^15} | {'res median mm':^15} | "
          f"{'res mean mm':^15} | {'NM/AG':^13} | {'AG/NM res':^9} | {'AG≤NM':>6} | {'whole AG':>8}")
    print(f"{'':<{w}} | {'':>5} | {'AG':>6} {'NM':>6} | {'AG':>6} {'NM':>8} | {'AG':>7} {'NM':>7} | "
          f"{'AG':>7} {'NM':>7} | {'opt':>6} {'all':>6} | {'median':>9} | {'sect':>6} | {'median':>8}")
    print("-" * (w + 130))
    sp_opt, sp_all, rr, rr_mean = [], [], [], []
    for lb, r in zip(labels, rows):
        a, n = r["autograd"], r["nelder-mead"]
        s_opt = n["optimize_s"] / a["optimize_s"]
        s_all = (n["targets_s"] + n["optimize_s"]) / (a["targets_s"] + a["optimize_s"])
        ratio = a["res_med"] / n["res_med"]
        sp_opt.append(s_opt)
        sp_all.append(s_all)
        rr.append(ratio)
        rr_mean.append(a["res_mean"] / n["res_mean"])
        print(f"{lb:<{w}} | {a['covered']:>2}/{a['sections']:<2} | {a['targets_s']:6.3f} {n['targets_s']:6.3f} | "
              f"{a['optimize_s']:6.3f} {n['optimize_s']:8.3f} | {a['res_med']:7.4f} {n['res_med']:7.4f} | "
              f"{a['res_mean']:7.4f} {n['res_mean']:7.4f} | {s_opt:6.0f} {s_all:6.1f} | {ratio:9.3f} | "
              f"{r['sec_le']:>2}/{r['sec_n']:<3} | {r['whole_s']:8.3f}")

    med = lambda k, opt: float(np.median([r[opt][k] for r in rows]))  # noqa: E731
    whole = float(np.median([r["whole_s"] for r in rows]))
    print("-" * (w + 130))
    print(f"{'median over faces':<{w}} | {'':>5} | {med('targets_s', 'autograd'):6.3f} {med('targets_s', 'nelder-mead'):6.3f} | "
          f"{med('optimize_s', 'autograd'):6.3f} {med('optimize_s', 'nelder-mead'):8.3f} | "
          f"{med('res_med', 'autograd'):7.4f} {med('res_med', 'nelder-mead'):7.4f} | "
          f"{med('res_mean', 'autograd'):7.4f} {med('res_mean', 'nelder-mead'):7.4f} | "
          f"{np.median(sp_opt):6.0f} {np.median(sp_all):6.1f} | {np.median(rr):9.3f} | "
          f"{sum(r['sec_le'] for r in rows):>3}/{sum(r['sec_n'] for r in rows):<3}| {whole:8.3f}")
    print("\n  NM/AG opt = Nelder–Mead optimisation time / autograd optimisation time; all = (targets + optimisation);")
    print("  AG/NM res = autograd / Nelder–Mead median residual (< 1: autograd lower); AG≤NM sect = sections where")
    print("  the autograd residual ≤ Nelder–Mead's + 0.001 mm; whole AG = median wall time of a whole autograd fit.")
    ex = np.concatenate([r["excess"] for r in rows])
    bex = np.concatenate([r["bare_excess"] for r in rows])
    worse = ex[ex > 1e-3]
    print("  AG≤NM sect in the median row: totals over faces.  Sections where autograd's residual is above")
    print(f"  Nelder–Mead's: {len(worse)}/{len(ex)}, by median {np.median(worse) if len(worse) else 0:.4f} mm, "
          f"max {ex.max():.4f} mm (autograd minimises the seed objective + smoothness + prior terms).")
    print(f"  autograd with w_smooth = w_prior = 0 (bare seed objective, like Nelder–Mead): residual median over "
          f"faces {med('res_med', 'bare'):.4f} mm, sections ≤ NM + 0.001 mm: {int((bex <= 1e-3).sum())}/{len(bex)}, "
          f"worst excess {bex.max():+.4f} mm, optimisation median {med('optimize_s', 'bare'):.3f} s")
    print(f"  mean-residual ratio AG/NM: median {np.median(rr_mean):.3f}, max {max(rr_mean):.3f}; "
          f"median-residual ratio max {max(rr):.3f}")
    print(f"  speed ratio NM/AG (optimisation): median {np.median(sp_opt):.0f}x, min {min(sp_opt):.0f}x, max {max(sp_opt):.0f}x")

    opt_med = med("optimize_s", "autograd")
    checks = [
        (f"whole fit (autograd) median {whole:.3f} s < 1 s", whole < 1.0),
        (f"optimisation (autograd) median {opt_med:.3f} s < 0.2 s", opt_med < 0.2),
        (f"speed NM/AG (optimisation) median {np.median(sp_opt):.0f}x ≥ 50x", np.median(sp_opt) >= 50),
        (f"residual AG/NM (median over sections) median {np.median(rr):.3f} ≤ 1", np.median(rr) <= 1.0),
        (f"residual AG/NM ≤ 1 on every face (max {max(rr):.3f})", max(rr) <= 1.0),
    ]
    print("\n  targets:")
    for text, ok in checks:
        print(f"  [{'PASS' if ok else 'FAIL'}] {text}")
    print(f"\ntotal run time {time.perf_counter() - t_start:.1f} s; {_load()}")
    print(f"code: {code_version()}")
    return 0


if __name__ == "__main__":
    main()
