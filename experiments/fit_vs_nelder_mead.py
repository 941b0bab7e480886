"""The autograd fit against the seed's per-section Nelder–Mead, face by face, on the same scans.

    .venv/bin/python experiments/fit_vs_nelder_mead.py [--faces 14] [--seed 0]
        [--identity-modes 40:50] [--families] [--tolerance 0.001] [--w-learned W] [--w-smooth W]
        [--w-conditional W] [--hidden-anchor start|mean]

Faces: experiments/fit_accuracy.py's ICT faces (``ict_faces``: virtual mouth scans with 0.1 mm range
noise; ``--families`` cycles issue 12's seven expression families per identity, ``--identity-modes
40:50`` draws identities on the modes the learned lip prior never saw).  On every face both
optimisers fit the same scan and contours with the default LipConfig (learned control prior):
``FitSettings(optimizer="nelder-mead")`` (scipy's Nelder–Mead per section on the bare seed
objective, fminsearch's defaults: the ATR method's fit; the hidden half stays at the thickness
start) and ``FitSettings()`` (the defaults; the weights can be overridden to compare settings).

Measures (mm, mean of unsigned closest-point distances, as fit_accuracy.py): ``vis`` = the
adapted visible lip's vertices (region 0) to the true ICT face, ``in`` = the inside of the mouth
(region 1) to the true face; the thickness stage for reference; ``t`` = fit_speaker wall time.
A face passes when autograd is within ``--tolerance`` of Nelder–Mead or better on both.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fit_accuracy import DATA, code_version, evaluate, ict_faces  # noqa: E402

from liptorch.errors import ContourError, ScanError  # noqa: E402
from liptorch.fitting.fit import FitSettings  # noqa: E402
from liptorch.geometry.model import LipConfig  # noqa: E402


def _cells(r: dict, stage: str) -> tuple[float, float]:
    return r[stage]["vis→true"]["mean"], r[stage]["in→true"]["mean"]


def compare(faces, config: LipConfig, ours: FitSettings) -> list[dict]:
    rows = []
    for face in faces:
        try:
            nm = evaluate(face, config, FitSettings(optimizer="nelder-mead"))
            ag = evaluate(face, config, ours)
        except (ContourError, ScanError) as e:
            print(f"  refused: {face.label}: {type(e).__name__}: {e}")
            continue
        row = {"label": face.label, "thick": _cells(nm, "thickness"), "nm": _cells(nm, "adapted"),
               "ag": _cells(ag, "adapted"), "t_nm": nm["t_fit"], "t_ag": ag["t_fit"],
               "res_nm": nm["fit"].report["residual_rms_mm_median"], "res_ag": ag["fit"].report["residual_rms_mm_median"]}
        rows.append(row)
        print(_line(row), flush=True)
    return rows


def _line(r: dict) -> str:
    (tv, ti), (nv, ni), (av, ai) = r["thick"], r["nm"], r["ag"]
    return (f"  {r['label']:<44} {tv:6.3f} {ti:6.3f} | {nv:6.3f} {ni:6.3f} {r['t_nm']:6.2f} | "
            f"{av:6.3f} {ai:6.3f} {r['t_ag']:6.3f} | {av - nv:+7.4f} {ai - ni:+7.4f}")


def summarise(rows: list[dict], tol: float) -> bool:
    dv = np.array([r["ag"][0] - r["nm"][0] for r in rows])
    di = np.array([r["ag"][1] - r["nm"][1] for r in rows])
    mean = lambda k, i: float(np.mean([r[k][i] for r in rows]))  # noqa: E731
    print(f"\n  mean over {len(rows)} faces: thickness vis {mean('thick', 0):.4f} in {mean('thick', 1):.4f}; "
          f"Nelder–Mead vis {mean('nm', 0):.4f} in {mean('nm', 1):.4f}; autograd vis {mean('ag', 0):.4f} "
          f"in {mean('ag', 1):.4f}")
    print(f"  autograd − Nelder–Mead: visible worst {dv.max():+.4f} (mean {dv.mean():+.4f}), inside worst "
          f"{di.max():+.4f} (mean {di.mean():+.4f}) mm")
    t_nm, t_ag = np.median([r["t_nm"] for r in rows]), np.median([r["t_ag"] for r in rows])
    print(f"  fit wall time median: Nelder–Mead {t_nm:.2f} s, autograd {t_ag:.3f} s ({t_nm / t_ag:.0f}× faster); "
          f"median fit residual {np.median([r['res_nm'] for r in rows]):.4f} / {np.median([r['res_ag'] for r in rows]):.4f} mm")
    ok_v, ok_i = int((dv <= tol).sum()), int((di <= tol).sum())
    ok = ok_v == ok_i == len(rows)
    print(f"  [{'PASS' if ok else 'FAIL'}] autograd within {tol:g} mm of Nelder–Mead or better on every face: "
          f"visible {ok_v}/{len(rows)}, inside {ok_i}/{len(rows)}")
    return ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=14)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--identity-modes", default=None, metavar="LO:HI")
    ap.add_argument("--families", action="store_true")
    ap.add_argument("--tolerance", type=float, default=0.001, help="mm (default 0.001)")
    for k in ("w_learned", "w_smooth", "w_conditional"):
        ap.add_argument("--" + k.replace("_", "-"), type=float, default=None, help=f"FitSettings.{k}")
    ap.add_argument("--hidden-anchor", choices=("start", "mean"), default=None, help="FitSettings.hidden_anchor")
    args = ap.parse_args(argv)
    modes = tuple(int(v) for v in args.identity_modes.split(":")) if args.identity_modes else None
    if not DATA.resolve().exists():
        print(f"ICT data missing at {DATA.resolve()}")
        return 1
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    ours = FitSettings(**{k: v for k, v in vars(args).items()
                          if k in ("w_learned", "w_smooth", "w_conditional", "hidden_anchor") and v is not None})
    print(f"fit_vs_nelder_mead: {args.faces} ICT faces, seed {args.seed}, identity modes {modes or 'all'}, "
          f"families {args.families}; autograd settings w_smooth {ours.w_smooth:g} w_learned {ours.w_learned:g} "
          f"w_conditional {ours.w_conditional:g} hidden_anchor {ours.hidden_anchor}; load average "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(f"  {'face':<44} {'thickness':^13} | {'Nelder–Mead vis in t':^20} | {'autograd vis in t':^20} | "
          f"{'Δvis':>7} {'Δin':>7}")
    t0 = time.perf_counter()
    rows = compare(ict_faces(args.faces, args.seed, modes=modes, families=args.families), LipConfig(), ours)
    summarise(rows, args.tolerance)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s; code: {code_version()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
