"""The autograd fit against the seed's per-section Nelder–Mead, face by face, on the same scans.

    .venv/bin/python experiments/fit_vs_nelder_mead.py [--faces 14] [--seed 0]
        [--identity-modes 40:50] [--families] [--tolerance 0.001] [--no-before] [--w-learned W]
        [--w-smooth W] [--w-smooth-hidden W] [--w-conditional W] [--hidden-anchor start|mean]
        [--hidden-shift hold|shrunk] [--shift-threshold K]

Faces: experiments/fit_accuracy.py's ICT faces (``ict_faces``: virtual mouth scans with 0.1 mm range
noise; ``--families`` cycles issue 12's seven expression families per identity, ``--identity-modes
40:50`` draws identities on the modes the learned lip prior never saw).  On every face both
optimisers fit the same scan and contours with the default LipConfig (learned control prior):
``FitSettings(optimizer="nelder-mead")`` (scipy's Nelder–Mead per section on the bare seed
objective, fminsearch's defaults: the ATR method's fit; the hidden half stays at the thickness
start), ``FitSettings(**BEFORE)`` ("before": the defaults before issue 20 item 3, the learned
pulls on both halves) and ``FitSettings()`` ("after": the defaults; its weights can be overridden
to compare settings).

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


#: the defaults before issue 20 item 3 (the learned pulls on the visible side and the hidden half)
BEFORE = dict(w_smooth_hidden=0.002, w_learned=0.002, w_conditional=0.0001, hidden_anchor="mean", hidden_shift="hold")


def _cells(r: dict, stage: str) -> tuple[float, float]:
    return r[stage]["vis→true"]["mean"], r[stage]["in→true"]["mean"]


def compare(faces, config: LipConfig, fits: dict) -> list[dict]:
    """Nelder–Mead and every autograd settings of ``fits`` ({name: FitSettings}) on each face."""
    rows = []
    for face in faces:
        try:
            nm = evaluate(face, config, FitSettings(optimizer="nelder-mead"))
            ag = {k: evaluate(face, config, fs) for k, fs in fits.items()}
        except (ContourError, ScanError) as e:
            print(f"  refused: {face.label}: {type(e).__name__}: {e}")
            continue
        row = {"label": face.label, "thickness": _cells(nm, "thickness"), "nelder-mead": _cells(nm, "adapted"),
               "t": {"nelder-mead": nm["t_fit"], **{k: r["t_fit"] for k, r in ag.items()}}}
        row.update({k: _cells(r, "adapted") for k, r in ag.items()})
        rows.append(row)
        print(_line(row, list(fits)), flush=True)
    return rows


def _line(r: dict, names: list[str]) -> str:
    cells = [f"{r['thickness'][0]:6.3f} {r['thickness'][1]:6.3f}"]
    for k in ["nelder-mead", *names]:
        cells.append(f"{r[k][0]:6.4f} {r[k][1]:6.4f} {r['t'][k]:6.3f}")
    d = [f"{r[k][0] - r['nelder-mead'][0]:+7.4f} {r[k][1] - r['nelder-mead'][1]:+7.4f}" for k in names]
    return f"  {r['label']:<44} " + " | ".join(cells + d)


def summarise(rows: list[dict], names: list[str], tol: float) -> bool:
    mean = lambda k, i: float(np.mean([r[k][i] for r in rows]))  # noqa: E731
    print(f"\n  mean over {len(rows)} faces (vis / in, mm): "
          + "; ".join(f"{k} {mean(k, 0):.4f} / {mean(k, 1):.4f}" for k in ["thickness", "nelder-mead", *names]))
    t_nm = np.median([r["t"]["nelder-mead"] for r in rows])
    ok = True
    for k in names:
        dv = np.array([r[k][0] - r["nelder-mead"][0] for r in rows])
        di = np.array([r[k][1] - r["nelder-mead"][1] for r in rows])
        t = np.median([r["t"][k] for r in rows])
        n_v, n_i = int((dv <= tol).sum()), int((di <= tol).sum())
        passed = n_v == n_i == len(rows)
        ok = ok and (passed or k != names[-1])
        print(f"  {k}: − Nelder–Mead, visible worst {dv.max():+.4f} (mean {dv.mean():+.4f}), inside worst "
              f"{di.max():+.4f} (mean {di.mean():+.4f}) mm; fit median {t:.3f} s (Nelder–Mead {t_nm:.2f} s, "
              f"{t_nm / t:.0f}×)")
        print(f"  [{'PASS' if passed else 'FAIL'}] {k} within {tol:g} mm of Nelder–Mead or better on every face: "
              f"visible {n_v}/{len(rows)}, inside {n_i}/{len(rows)}")
    return ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--faces", type=int, default=14)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--identity-modes", default=None, metavar="LO:HI")
    ap.add_argument("--families", action="store_true")
    ap.add_argument("--tolerance", type=float, default=0.001, help="mm (default 0.001)")
    ap.add_argument("--no-before", action="store_true", help="skip the fit with the defaults before issue 20")
    for k in ("w_learned", "w_smooth", "w_smooth_hidden", "w_conditional"):
        ap.add_argument("--" + k.replace("_", "-"), type=float, default=None, help=f"FitSettings.{k} of 'after'")
    ap.add_argument("--hidden-anchor", choices=("start", "mean"), default=None, help="FitSettings.hidden_anchor")
    ap.add_argument("--hidden-shift", choices=("hold", "shrunk"), default=None, help="FitSettings.hidden_shift")
    ap.add_argument("--shift-threshold", type=float, default=None, help="FitSettings.shift_threshold")
    args = ap.parse_args(argv)
    modes = tuple(int(v) for v in args.identity_modes.split(":")) if args.identity_modes else None
    if not DATA.resolve().exists():
        print(f"ICT data missing at {DATA.resolve()}")
        return 1
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    ours = FitSettings(**{k: v for k, v in vars(args).items()
                          if k in ("w_learned", "w_smooth", "w_smooth_hidden", "w_conditional", "hidden_anchor",
                                   "hidden_shift", "shift_threshold")
                          and v is not None})
    fits = ({} if args.no_before else {"before": FitSettings(**BEFORE)}) | {"after": ours}
    print(f"fit_vs_nelder_mead: {args.faces} ICT faces, seed {args.seed}, identity modes {modes or 'all'}, "
          f"families {args.families}; load average " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    for k, fs in fits.items():
        print(f"  {k}: w_smooth {fs.w_smooth:g} w_smooth_hidden {fs.w_smooth_hidden:g} w_learned {fs.w_learned:g} "
              f"w_conditional {fs.w_conditional:g} hidden_anchor {fs.hidden_anchor} hidden_shift {fs.hidden_shift} "
              f"shift_threshold {fs.shift_threshold:g}")
    print(f"  {'face':<44} {'thickness':^13} | " + " | ".join(f"{k + ' vis in t':^22}" for k in ["nelder-mead", *fits])
          + " | " + " | ".join(f"{k + ' − NM':^15}" for k in fits))
    t0 = time.perf_counter()
    rows = compare(ict_faces(args.faces, args.seed, modes=modes, families=args.families), LipConfig(), fits)
    summarise(rows, list(fits), args.tolerance)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s; code: {code_version()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
