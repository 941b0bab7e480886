"""Articulation of ICT speakers measured from the frames files alone: closures, open vowels,
rounding, silences, lip overlap, speed (issue 11's acceptance), and a Praat-like figure.

    PYTHONPATH=. .venv/bin/python experiments/articulation.py [--identity 4242 --identity 3]
        [--out DIR] [--textgrid FILE ...] [--capture CSV] [--figure PNG] [--fps 60]

For every identity it builds the speaker the README's way, through the command line (cached in
``--out DIR/ict<seed>/`` when given, else in a temporary folder):
``liptorch ict --npz ../shared/data/ict/ict_face_dev.npz --seed N``, ``scan --noise-mm 0.1``,
``fit``, ``postures --ict-npz ... --seed N --count 200 --visemes``, ``motion --components 12``.  Then

* ``liptorch speak`` on each TextGrid (default: the realistic MFA-style ones of
  ``tests/data/speech``, the 27 s Harvard paragraph among them), a subprocess whose wall clock
  includes Python's and liptorch's start-up;
* ``liptorch animate --arkit CAPTURE --arkit-neutral first`` on a Live Link Face CSV (default
  ``tests/data/speech/livelink_capture_328.csv``);

and measures each frames file with :mod:`liptorch.speech.measure` only (``lips``, ``lip``,
``region``, ``lip_faces``, ``axis``, ``time``, ``fps`` of the file; heights along the ICT axis):
the acceptance gap (upper lip's lowest minus lower lip's highest vertex over the middle third
of the mouth) at the middle of every /p b m/ ≥ 40 ms (sealed: ≤ 0.5 mm; beside it, "track
gap", the median gap of the coefficient track itself there, before contact and seals, from the
file's ``coeffs`` and motion model) and of every silence ≥ 400 ms; at the middle of the open
vowels ≥ 80 ms the gap (≥ 3 mm); the rounded vowels' median mouth width over the open vowels'
(≤ 0.92; in brackets the widest rounded vowel's); the largest vertical overlap of any frame by
both measures (0.25 mm lateral bins; each vertex against the other lip's surface; visible lip
vertices, ≤ 0.1 mm); the fastest change of the lip aperture at the centre between two frames
(mm/s; not a criterion: real lips move at a few hundred mm/s at most, so a seal that switches
on or off within one frame shows as a jump); whether the animation lasts the TextGrid;
frames/s (speak's report), the wall clock and the CPU time of the subprocess (the fastest of
``--repeat`` runs for TextGrids of 20 s or more; on a shared machine the wall clock includes
waiting for a core).  For the capture: the share of the frames with MouthClose ≥ 0.9·JawOpen
and JawOpen > 0.03 (read from the CSV here) whose gap is ≤ 0.5 mm (≥ 90 %).

``--figure`` (default ``renders/figures/articulation.png``) draws, for the first TextGrid
(``--figure-textgrid``) on the first identity, the lip aperture at the mouth's centre, the
acceptance gap and the mouth width over time above the word and phone tiers (labelled boxes,
as Praat shows them), closures shaded.

Measured (``--threads 1``, an otherwise idle 2-core machine; medians over the five TextGrids;
every criterion met on both identities; README "Measured" has the discussion):

========  ==========  ==================  =========  =====  =====  ===========  ===========  =======
identity  closures    gap at closures     track gap  open   width  overlap      capture      27 s
                      (median / max)      (median)   gap    ratio  bin/interp   sealed       wall s
========  ==========  ==================  =========  =====  =====  ===========  ===========  =======
4242      44/44       0.00 / 0.00 mm      2.87 mm    13.7   0.874  0.000/0.014  190/190      2.19
3         44/44       0.00 / 0.00 mm      0.61 mm    11.1   0.876  0.000/0.032  190/190      2.16
========  ==========  ==================  =========  =====  =====  ===========  ===========  =======
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from liptorch.io.outputs import atomic_path  # noqa: E402
from liptorch.speaking.framesfile import load_frames  # noqa: E402
from liptorch.speech import read_transcript, viseme_classes as visemes  # noqa: E402
from liptorch.speech.articulation import ArticulationCriteria, evaluate_articulation  # noqa: E402
from liptorch.speech.measure import (  # noqa: E402
    aperture_mm, lip_metrics, middle_gap_mm, mouth_width_mm, overlap_binned_mm,
    overlap_interpolated_mm,
)

ICT = (ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz").resolve()
SPEECH = ROOT / "tests" / "data" / "speech"
TEXTGRIDS = [SPEECH / n for n in (
    "mfa_bob_mom_arpa_long.TextGrid", "mfa_move_map_ipa_short_utf16.TextGrid",
    "mfa_warm_coat_ipa_long_utf8bom.TextGrid", "mfa_pam_moon_arpa_short_crlf.TextGrid",
    "mfa_harvard_list1_27s.TextGrid")]
CAPTURE = SPEECH / "livelink_capture_328.csv"
FIGURE = ROOT / "renders" / "figures" / "articulation.png"
SEAL_RATIO, SEAL_MIN_JAW = 0.9, 0.03        # ARKit: sealed when MouthClose ≈ JawOpen
SPEAK_WALL_LIMIT_S, LONG_S = 5.0, 20.0      # the acceptance's limit for a 27 s TextGrid


#: environment of the CLI subprocesses (``--threads`` sets OMP_NUM_THREADS there)
CHILD_ENV: dict[str, str] = {}


def cli(*args) -> tuple[float, float]:
    """Run ``python -m liptorch.cli ARGS`` from the repository root: (wall s, CPU s of the
    child, user + system).  On a loaded machine the wall clock includes waiting for a core;
    the CPU time does not."""
    env = {**os.environ, **CHILD_ENV,
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "liptorch.cli", *map(str, args)], cwd=ROOT,
                       env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"liptorch {args[0]} failed ({r.returncode}): "
                         f"{(r.stderr or r.stdout).strip()}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def build_speaker(seed: int, folder: Path) -> tuple[Path, Path]:
    spk, motion = folder / "speaker.pt", folder / "motion.npz"
    if spk.is_file() and motion.is_file():
        return spk, motion
    folder.mkdir(parents=True, exist_ok=True)
    cli("ict", "--npz", ICT, "--seed", seed, "-o", folder / "ict")
    cli("scan", folder / "ict" / "face.ply", "-o", folder / "scan.ply", "--noise-mm", 0.1)
    cli("fit", "--scan", folder / "scan.ply", "--contours", folder / "ict" / "contours.json",
        "-o", spk)
    cli("postures", "--ict-npz", ICT, "--seed", seed, "--count", 200, "--visemes", "-o",
        folder / "postures.npz")
    cli("motion", folder / "postures.npz", "-o", motion, "--components", 12)
    return spk, motion


def track_gap(f) -> np.ndarray:
    """(T,) the gap of the coefficient track itself, before contact correction and seals: the
    motion model's face of every frame (``face_mean + coeffs @ face_components`` of the frames
    file) measured on its inner lip contours (:func:`lip_metrics`)."""
    keys = ("outer_upper", "inner_upper", "inner_lower")
    idx = {k: np.asarray(f.paths[k]) for k in keys}
    cont = {k: f.face_mean[i][None].astype(np.float64)
            + np.einsum("tp,pvc->tvc", f.coeffs.astype(np.float64),
                        f.face_components[:, i].astype(np.float64)) for k, i in idx.items()}
    return lip_metrics(cont, f.axis[1])["gap_mm"]


def measure_textgrid(frames_path: Path, textgrid: Path, report: dict, wall: float,
                     cpu: float) -> dict:
    f = load_frames(frames_path)
    t = read_transcript(textgrid)
    r = evaluate_articulation(t, f.lips, f.lip, f.lip_faces, f.axis, f.region, f.time, f.fps)
    every = dict(overlap_all_binned=float(np.nanmax(overlap_binned_mm(f.lips, f.lip, f.axis))),
                 overlap_all_interp=float(np.max(overlap_interpolated_mm(
                     f.lips, f.lip, f.lip_faces, f.axis))))
    ap = aperture_mm(f.lips, f.lip, f.lip_faces, f.axis)
    speed = float(np.abs(np.diff(ap)).max() * float(f.fps)) if f.n_frames > 1 else None
    raw = track_gap(f)
    open_w = statistics.median(m.width_mm for m in r.width_open_vowels) \
        if r.width_open_vowels else None
    worst = max((m.width_mm / open_w for m in r.rounded_vowels), default=None) \
        if open_w else None
    cg = [m.gap_mm for m in r.closures]
    og = [m.gap_mm for m in r.open_vowels]
    return dict(
        name=textgrid.stem, phones=len(t), xmax=t.xmax, result=r,
        closures=f"{sum(m.ok for m in r.closures)}/{len(r.closures)}",
        seal_rate=r.closure_seal_rate, gap_med=statistics.median(cg) if cg else None,
        gap_max=max(cg) if cg else None,
        track_med=statistics.median(raw[m.frame] for m in r.closures) if cg else None,
        open_med=statistics.median(og) if og else None, open_rate=r.open_vowel_rate,
        ratio=r.width_ratio, worst=worst,
        silences=f"{sum(m.ok for m in r.silences)}/{len(r.silences)}",
        silence_max=max((m.gap_mm for m in r.silences), default=None),
        ob=r.overlap_binned_mm, oi=r.overlap_interpolated_mm, lasts=r.passes["duration"],
        fps=report.get("frames_per_s"), wall=wall, cpu=cpu, speed=speed, **every)


def capture_seal(frames_path: Path, capture: Path) -> dict:
    with capture.open(newline="", encoding="utf-8-sig") as fh:
        rows = [r for r in csv.reader(fh) if r]
    head, body = rows[0], rows[1:]
    jaw = np.array([float(r[head.index("JawOpen")]) for r in body])
    close = np.array([float(r[head.index("MouthClose")]) for r in body])
    sealed = (close >= SEAL_RATIO * jaw) & (jaw > SEAL_MIN_JAW)
    f = load_frames(frames_path)
    if f.n_frames != len(body):
        raise SystemExit(f"{frames_path}: {f.n_frames} frames for {len(body)} capture rows")
    gap = middle_gap_mm(f.lips, f.lip, f.axis)
    ob = overlap_binned_mm(f.lips, f.lip, f.axis, region=f.region, visible_only=True)
    oi = overlap_interpolated_mm(f.lips, f.lip, f.lip_faces, f.axis, f.region, True)
    g = gap[sealed]
    return dict(frames=len(body), sealed=int(sealed.sum()), ok=int((g <= 0.5).sum()),
                share=float((g <= 0.5).mean()) if g.size else None,
                gap_med=float(np.median(g)) if g.size else None,
                gap_max=float(g.max()) if g.size else None,
                open_gap_med=float(np.median(gap[~sealed])) if (~sealed).any() else None,
                ob=float(np.nanmax(ob)), oi=float(oi.max()))


# --------------------------------------------------------------------------- table

def num(x, fmt="{:.2f}"):
    return "—" if x is None else fmt.format(x)


def pct(x):
    return "—" if x is None else f"{100 * x:.0f}%"


COLUMNS = [("file", 34), ("phones", 6), ("closures sealed", 16), ("gap@closure med/max", 19),
           ("track gap", 9),
           ("open ≥3 mm", 11), ("open gap med", 12), ("round/open w (max)", 18),
           ("silence ≤0.5", 12),
           ("overlap bin/interp", 18), ("max mm/s", 8), ("lasts", 5), ("frames/s", 8),
           ("wall s", 6), ("cpu s", 5)]


def row_cells(r: dict) -> list[str]:
    return [r["name"][:34], str(r["phones"]), f"{r['closures']} {pct(r['seal_rate'])}",
            f"{num(r['gap_med'])} / {num(r['gap_max'])}", num(r["track_med"]),
            pct(r["open_rate"]),
            num(r["open_med"], "{:.1f}"),
            f"{num(r['ratio'], '{:.3f}')} ({num(r['worst'], '{:.3f}')})",
            f"{r['silences']} ({num(r['silence_max'])})", f"{r['ob']:.3f} / {r['oi']:.3f}",
            num(r["speed"], "{:.0f}"),
            "yes" if r["lasts"] else "NO", num(r["fps"], "{:.0f}"), f"{r['wall']:.2f}",
            f"{r['cpu']:.2f}"]


def print_table(seed: int, rows: list[dict], cap: dict, crit: ArticulationCriteria) -> None:
    print(f"\nICT identity {seed} (200 postures, 12 components; heights along the ICT axis)")
    print("  ".join(name.ljust(w) for name, w in COLUMNS))
    for r in rows:
        print("  ".join(c.ljust(w) for c, (_, w) in zip(row_cells(r), COLUMNS)))

    def med(key):
        vals = [r[key] for r in rows if r[key] is not None]
        return statistics.median(vals) if vals else None

    n_ok = sum(int(r["closures"].split("/")[0]) for r in rows)
    n_all = sum(int(r["closures"].split("/")[1]) for r in rows)
    gap_max = max((r["gap_max"] for r in rows if r["gap_max"] is not None), default=None)
    med_row = ["median (all files)", "", f"{n_ok}/{n_all} {pct(n_ok / n_all if n_all else None)}",
               f"{num(med('gap_med'))} / {num(gap_max)}", num(med("track_med")),
               pct(med("open_rate")), num(med("open_med"), "{:.1f}"),
               num(med("ratio"), "{:.3f}"), "", f"max {max(r['ob'] for r in rows):.3f} / "
               f"{max(r['oi'] for r in rows):.3f}", num(med("speed"), "{:.0f}"), "",
               num(med("fps"), "{:.0f}"),
               num(med("wall")), num(med("cpu"))]
    print("  ".join(c.ljust(w) for c, (_, w) in zip(med_row, COLUMNS)))
    print(f"  overlap over all lip vertices (the inside of the mouth too): binned max "
          f"{max(r['overlap_all_binned'] for r in rows):.3f} mm, interpolated max "
          f"{max(r['overlap_all_interp'] for r in rows):.3f} mm")
    print(f"  Live Link capture ({cap['frames']} frames): {cap['ok']}/{cap['sealed']} of the "
          f"MouthClose ≈ JawOpen frames sealed ({pct(cap['share'])}; gap median "
          f"{num(cap['gap_med'])}, max {num(cap['gap_max'])} mm; other frames' gap median "
          f"{num(cap['open_gap_med'])} mm); overlap {cap['ob']:.3f} / {cap['oi']:.3f} mm")
    verdict = acceptance(rows, cap, crit)
    print("  acceptance: " + "; ".join(f"{k} {v}" for k, v in verdict.items()))


def acceptance(rows, cap, crit) -> dict[str, str]:
    def fmt(ok):
        return "n/a" if ok is None else ("pass" if ok else "FAIL")

    n_ok = sum(int(r["closures"].split("/")[0]) for r in rows)
    n_all = sum(int(r["closures"].split("/")[1]) for r in rows)
    opens = [m for r in rows for m in r["result"].open_vowels]
    long = [r for r in rows if r["xmax"] >= LONG_S]
    return {
        "closures ≥95%": fmt(n_all and n_ok / n_all >= crit.closure_share),
        "overlap ≤0.1": fmt(all(r["result"].passes["overlap"] for r in rows)
                            and max(cap["ob"], cap["oi"]) <= crit.overlap_max_mm),
        "open ≥90%": fmt(opens and sum(m.ok for m in opens) / len(opens) >= crit.open_share),
        "width ≤0.92": fmt(all(r["result"].passes["width_ratio"] is not False for r in rows)),
        "silences": fmt(all(r["result"].passes["silences"] is not False for r in rows)),
        "lasts": fmt(all(r["lasts"] for r in rows)),
        "27 s ≤5 s": fmt(None if not long else all(r["wall"] <= SPEAK_WALL_LIMIT_S
                                                     for r in long)),
        "capture ≥90%": fmt(None if cap["share"] is None else cap["share"] >= 0.9),
    }


# --------------------------------------------------------------------------- figure

def figure(frames_path: Path, textgrid: Path, out: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    f = load_frames(frames_path)
    t = read_transcript(textgrid)
    classes = visemes(t)
    try:
        words = read_transcript(textgrid, tier="words").phones
    except (ValueError, OSError):
        words = ()
    ap = aperture_mm(f.lips, f.lip, f.lip_faces, f.axis)
    gap = middle_gap_mm(f.lips, f.lip, f.axis)
    width = mouth_width_mm(f.lips, f.lip, f.axis)
    tt = f.time
    fig = plt.figure(figsize=(12, 6.2), dpi=110)
    grid = fig.add_gridspec(4, 1, height_ratios=[3, 2.2, 0.55, 0.55], hspace=0.06)
    a1, a2, a3, a4 = (fig.add_subplot(grid[i]) for i in range(4))
    closures = [p for p, c in zip(t.phones, classes) if c == "bilabial"]
    for ax in (a1, a2):
        for p in closures:
            ax.axvspan(p.start_s, p.end_s, color="#f4c7c3", lw=0, zorder=0)
        for p in t.phones:
            ax.axvline(p.start_s, color="#dddddd", lw=0.6, zorder=0)
        ax.set_xlim(t.xmin, t.xmax)
        ax.tick_params(labelbottom=False)
    a1.plot(tt, ap, color="#1f4e9c", lw=1.6, label="lip aperture at the centre")
    a1.plot(tt, gap, color="#d07a00", lw=1.0, ls="--",
            label="gap (upper lowest − lower highest, middle third)")
    a1.axhline(0.5, color="#b22222", lw=0.8, ls=":")
    a1.axhline(3.0, color="#2e7d32", lw=0.8, ls=":")
    a1.text(t.xmax, 0.5, " 0.5 mm (sealed)", va="center", fontsize=7, color="#b22222")
    a1.text(t.xmax, 3.0, " 3 mm (open)", va="center", fontsize=7, color="#2e7d32")
    mids = [int(np.argmin(np.abs(tt - p.centre_s))) for p in closures]
    a1.plot(tt[mids], gap[mids], "o", ms=3.5, color="#b22222", label="closure middles")
    a1.set_ylabel("aperture (mm)")
    a1.set_ylim(min(-1.0, float(gap.min()) - 0.5), 1.22 * float(max(ap.max(), gap.max(), 3.5)))
    a1.legend(loc="upper left", fontsize=7, frameon=False, ncol=3)
    a1.set_title(title, fontsize=10)
    a2.plot(tt, width, color="#6a1b9a", lw=1.5)
    a2.set_ylabel("mouth width (mm)")
    for ax, tier, name in ((a3, words, "words"), (a4, t.phones, "phones")):
        ax.set_xlim(t.xmin, t.xmax)
        ax.set_ylim(0, 1)
        ax.set_yticks([])
        ax.set_ylabel(name, rotation=0, ha="right", va="center", fontsize=8)
        for k, p in enumerate(tier):
            shaded = name == "phones" and classes[k] == "bilabial"
            ax.add_patch(Rectangle((p.start_s, 0), p.duration_s, 1, fill=shaded,
                                   fc="#f4c7c3", ec="#555555", lw=0.6))
            if p.label and p.duration_s > 0.02:
                ax.text(p.centre_s, 0.5, p.label, ha="center", va="center",
                        fontsize=7 if name == "phones" else 8, clip_on=True)
        if ax is a3:
            ax.tick_params(labelbottom=False)
    a4.set_xlabel("time (s)")
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)


# --------------------------------------------------------------------------- main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--identity", type=int, action="append",
                    help="ICT identity seed (repeat for several; default 4242 and 3)")
    ap.add_argument("--out", type=Path, help="folder for the speakers and frames files (kept; "
                                             "a speaker already there is reused)")
    ap.add_argument("--textgrid", type=Path, action="append", help="TextGrids (default: "
                    "the realistic ones of tests/data/speech)")
    ap.add_argument("--capture", type=Path, default=CAPTURE, help="Live Link Face CSV")
    ap.add_argument("--fps", default="60")
    ap.add_argument("--repeat", type=int, default=3, help="runs of speak on TextGrids of 20 s "
                    "or more; the fastest is reported (default 3)")
    ap.add_argument("--threads", type=int, help="OMP_NUM_THREADS of the liptorch subprocesses "
                    "(default: as inherited); on a loaded machine 1 thread is faster")
    ap.add_argument("--figure", type=Path, default=FIGURE)
    ap.add_argument("--figure-textgrid", type=Path, help="default: the first TextGrid")
    ap.add_argument("--no-figure", action="store_true")
    args = ap.parse_args(argv)
    seeds = args.identity or [4242, 3]
    if args.threads is not None:
        CHILD_ENV["OMP_NUM_THREADS"] = str(args.threads)
    textgrids = args.textgrid or TEXTGRIDS
    crit = ArticulationCriteria()
    tmp = None
    if args.out is None:
        tmp = Path(tempfile.mkdtemp(prefix="liptorch-articulation-"))
    base = args.out or tmp
    try:
        for n, seed in enumerate(seeds):
            folder = base / f"ict{seed}"
            spk, motion = build_speaker(seed, folder)
            rows = []
            for tg in textgrids:
                out, rep = folder / f"{tg.stem}.npz", folder / f"{tg.stem}.json"
                runs = [cli("speak", spk, motion, "--textgrid", tg, "--fps", args.fps, "-o", out,
                            "--report", rep)
                        for _ in range(args.repeat if read_transcript(tg).xmax >= LONG_S else 1)]
                wall, cpu = min(runs)
                rows.append(measure_textgrid(out, tg, json.loads(rep.read_text()), wall, cpu))
            cap_out = folder / "capture.npz"
            cli("animate", spk, motion, "--arkit", args.capture, "--arkit-neutral", "first",
                "-o", cap_out, "--report", folder / "capture.json")
            cap = capture_seal(cap_out, args.capture)
            print_table(seed, rows, cap, crit)
            if n == 0 and not args.no_figure:
                tg = args.figure_textgrid or textgrids[0]
                out = folder / f"{tg.stem}.npz"
                if not out.is_file():
                    cli("speak", spk, motion, "--textgrid", tg, "--fps", args.fps, "-o", out)
                figure(out, tg, args.figure, f"{tg.stem}: ICT identity {seed}, speak at "
                       f"{args.fps} fps (closures /p b m/ shaded)")
                print(f"  wrote {args.figure}")
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
