"""Accuracy and time of ``liptorch register`` on held-out ICT faces and on the real-derived scans.

    .venv/bin/python experiments/register_accuracy.py [--faces 8] [--seed 0] [--real] [--figure]

ICT faces (scans made from ``../shared/data/ict/ict_face_dev.npz``, the full model with its
head and neck; registered with the model shipped with liptorch, which never sees them):
identity ~ N(0, 1), a mild mouth expression (two of jawOpen, mouthSmile, mouthFunnel, mouthPucker,
mouthLowerDown at 0..0.4), yaw ±30°, pitch ±15°, roll ±5°, translation ±300 mm, units drawn
from mm/cm/m (found by ``--units auto``), virtual cylindrical scan (0.7° × 0.6 mm, θ ±100°)
with 0.15 mm range noise and three 4..10 mm holes (:func:`liptorch.registration.synthetic.posed_ict_scan`).
Measure: distances of the registered contours to the true lip paths (both ways, all four
contours; :func:`~liptorch.registration.synthetic.contour_distances`), mean and 95th
percentile per face, and the registration time (scan file read to contours, one process).
Acceptance: mean ≤ 0.6 mm, p95 ≤ 1.5 mm, ≤ 60 s per scan on 2 cores.

``--real``: the three faces of ``../shared/data/scans`` (mm), and example_face scaled to metres:
no truth, so the residuals per region, the pose, the time and how far the contours moved
from the model's fit.  ``--figure``: ``renders/figures/register_example_face.png``, the
registered example face with its contours over the scan.

Measured (``--faces 8 --seed 0 --real --figure``; 2 shared cores, load average 18-30):
8/8 faces within the acceptance, contour mean 0.151 mm (worst 0.203), p95 median 0.351 mm
(worst 0.684), 31-67 s per scan wall clock under that load; real scans core RMS 0.058 / 0.058 /
0.094 mm (f26, m36, example_face in mm and m), 13-21 s.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"


def ict_faces(n: int, seed: int) -> list[dict]:
    from liptorch.errors import ScanError
    from liptorch.registration.pipeline import register_file
    from liptorch.registration.synthetic import contour_distances, posed_ict_scan
    from liptorch.sources.ict import ICTModel
    from liptorch.sources.ict.packaged import load_packaged

    source = ICTModel.from_npz(SHARED / "ict" / "ict_face_dev.npz")
    model = load_packaged()
    rng = np.random.default_rng(seed)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(n):
            held = posed_ict_scan(source, rng)
            path = Path(tmp) / f"face{k}.ply"
            held.mesh.export(path)
            t0 = time.perf_counter()
            try:
                res = register_file(path, model)
            except ScanError as exc:  # a held-out face refused counts as a failure
                print(f"face {k}: REFUSED ({exc})", flush=True)
                rows.append({"face": k, "units": held.units, "found_units": None, "mean": np.inf,
                             "p95": np.inf, "max": np.inf, "time": time.perf_counter() - t0})
                continue
            dt = time.perf_counter() - t0
            from liptorch.geometry.contours import UNITS

            f = UNITS[res.units]
            found = {key: np.asarray(res.contours[key]) * f for key in held.truth}
            d = contour_distances(found, held.truth)
            yaw, pitch = (held.pose.to_json()[a] for a in ("yaw_deg", "pitch_deg"))
            rows.append({"face": k, "units": held.units, "found_units": res.units, "yaw": yaw,
                         "pitch": pitch, "mean": float(d.mean()), "p95": float(np.percentile(d, 95)),
                         "max": float(d.max()), "time": dt, "expr": held.expressions})
            r = rows[-1]
            print(f"face {k}: {r['units']:>2} (found {r['found_units']}), yaw {yaw:+5.1f}°, pitch "
                  f"{pitch:+5.1f}°  contours mean {r['mean']:.3f} mm, p95 {r['p95']:.3f}, max "
                  f"{r['max']:.2f}  {dt:.1f} s", flush=True)
    return rows


def real_scans(figure: bool) -> None:
    import trimesh

    from liptorch.registration.pipeline import register_file
    from liptorch.sources.ict.packaged import load_packaged

    model = load_packaged()
    scans = [SHARED / "scans" / n for n in ("composite_f26.ply", "composite_m36.ply", "example_face.obj")]
    with tempfile.TemporaryDirectory() as tmp:
        m = trimesh.load(scans[2], process=False, force="mesh")
        metres = Path(tmp) / "example_face_m.obj"
        trimesh.Trimesh(np.asarray(m.vertices) * 0.001, m.faces, process=False).export(metres)
        for path in scans + [metres]:
            t0 = time.perf_counter()
            res = register_file(path, model)
            r = res.report
            reg = {k: f"{v['rms_mm']:.3f}/{100 * v['coverage']:.0f}%" for k, v in r["regions"].items()}
            print(f"{path.name}: {res.units}, {time.perf_counter() - t0:.1f} s, core RMS "
                  f"{r['core_rms_mm']:.3f} mm, per region RMS/coverage {reg}, yaw "
                  f"{r['pose']['yaw_deg']:+.1f}° pitch {r['pose']['pitch_deg']:+.1f}° scale "
                  f"{r['pose']['scale']:.3f}, identity mean square {r['identity_mean_square']:.2f}, "
                  f"contours moved {r['contours']['moved_from_model_fit_mm']['mean']:.3f} mm "
                  f"(max {r['contours']['moved_from_model_fit_mm']['max']:.2f})", flush=True)
            if figure and path == scans[2]:
                draw_figure(path, res, ROOT / "renders" / "figures" / "register_example_face.png")


def draw_figure(scan_path: Path, res, out: Path) -> None:
    """The scan in the registered face's frame (front view, shaded by depth) with the contours."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from liptorch.geometry.contours import KEYS, UNITS
    from liptorch.registration.pipeline import read_scan

    mesh, units = read_scan(scan_path, res.units)
    pose = res.registration.pose
    v = pose.invert(np.asarray(mesh.vertices))
    f = UNITS[res.units]
    cont = {k: pose.invert(np.asarray(res.contours[k]) * f) for k in KEYS}
    fig, axes = plt.subplots(1, 2, figsize=(11, 6))
    mouth = np.concatenate(list(cont.values())).mean(0)
    for ax, half in zip(axes, (110.0, 30.0)):
        sel = (np.abs(v[:, 0] - mouth[0]) < half) & (np.abs(v[:, 1] - mouth[1]) < half * 0.9)
        ax.tripcolor(v[:, 0], v[:, 1], mesh.faces[sel[mesh.faces].all(1)], v[:, 2], cmap="gray",
                     shading="gouraud")
        for k, c in cont.items():
            ax.plot(c[:, 0], c[:, 1], "-", lw=1.2, color="tab:red" if k.startswith("outer") else "tab:cyan",
                    label=k)
        ax.set_xlim(mouth[0] - half, mouth[0] + half)
        ax.set_ylim(mouth[1] - half * 0.9, mouth[1] + half * 0.9)
        ax.set_aspect("equal")
        ax.set_xlabel("x (mm, registered frame)")
    axes[1].legend(loc="lower right", fontsize=8)
    r = res.report
    fig.suptitle(f"liptorch register {scan_path.name}: core RMS {r['core_rms_mm']:.2f} mm, lips RMS "
                 f"{r['regions']['lips']['rms_mm']:.2f} mm, {r['time_s']:.0f} s")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90, bbox_inches="tight")
    print(f"figure: {out}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--faces", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--real", action="store_true")
    ap.add_argument("--figure", action="store_true")
    a = ap.parse_args(argv)
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (shared machine)")
    if a.faces:
        rows = ict_faces(a.faces, a.seed)
        mean = np.array([r["mean"] for r in rows])
        p95 = np.array([r["p95"] for r in rows])
        t = np.array([r["time"] for r in rows])
        print(f"ICT faces ({len(rows)}): contour mean {mean.mean():.3f} mm (median {np.median(mean):.3f}, "
              f"worst {mean.max():.3f}), p95 median {np.median(p95):.3f} (worst {p95.max():.3f}); "
              f"time median {np.median(t):.1f} s (max {t.max():.1f}); units found "
              f"{sum(r['units'] == r['found_units'] for r in rows)}/{len(rows)}; within acceptance "
              f"(mean ≤ 0.6, p95 ≤ 1.5): {int(((mean <= 0.6) & (p95 <= 1.5)).sum())}/{len(rows)}")
    if a.real or a.figure:
        real_scans(a.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
