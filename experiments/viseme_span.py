"""Do the viseme postures make the motion model span the visemes?  The ICT route of the README
(``ict``, ``scan --noise-mm 0.1``, ``fit``, ``postures --count 200 [--visemes]``, ``motion
--components 12``), measured per viseme and on an utterance, before and after the seal.

For each identity, the motion models of the postures without and with ``--visemes`` (files made
by the route, passed as ``DIR`` holding ``ict<S>/speaker.pt``, ``m<S>.npz`` and ``mv<S>.npz``):

* each viseme's projection error (RMS / max over the lip contour vertices, mm:
  ``viseme_projection_mm`` of speak's report);
* on a TextGrid (default ``tests/data/speech/bob_may_fool.TextGrid``, 60 fps), at every
  requested closure's middle frame: the gap of the raw track's contours
  (``speech.measure.lip_metrics``; no contact correction, no seal), of the animated lip surface
  with contact correction but without the seal (``surface_gap_mm``), and with the seal (what
  ``speak`` writes); the max penetration with the seal;
* at the labiodental frames: the lower lip's top relative to the upper incisors' edge
  (``animation.labiodental``: under / behind / distance, mm) without and with the labiodental
  correction, how far the upper lip moves, and the correction's time.

    PYTHONPATH=. .venv/bin/python experiments/viseme_span.py DIR [--seeds 3,4242]
        [--textgrid FILE] [--fps 60]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
TEXTGRID = ROOT / "tests" / "data" / "speech" / "bob_may_fool.TextGrid"


def closure_gaps(speaker, motion, transcript, fps):
    from liptorch.animation.animator import LipAnimator, run_animation
    from liptorch.speech.measure import lip_metrics, surface_gap_mm
    from liptorch.speech.track import utterance_track

    animator = LipAnimator.from_speaker(speaker, motion)
    tr = utterance_track(transcript, motion, fps)
    coeffs = tr.coeffs.detach().to(torch.float32)
    mids = [(r.first_frame + r.last_frame) // 2 for r in tr.requests.closures]
    kinds = [r.kind for r in tr.requests.closures]
    raw = lip_metrics(motion.contours_from_coeffs(coeffs), motion.axis[1])["gap_mm"][mids]
    gaps = {}
    pen = None
    for name, seal in (("contact", None), ("sealed", torch.as_tensor(tr.requests.sealed))):
        lips, _, rep = run_animation(animator, coeffs, seal=seal)
        gaps[name] = surface_gap_mm(lips, animator.lip,
                                    (animator.origin, animator.up, animator.front),
                                    region=animator.region, frames=mids)
        if seal is not None:
            pen = rep["max_penetration_after_mm"]
    return tr.report["viseme_projection_mm"], kinds, raw, gaps, pen


def labiodental(speaker, motion, transcript, fps):
    import time

    from liptorch.animation.animator import LipAnimator, run_animation
    from liptorch.animation.labiodental import LabiodentalTuck
    from liptorch.speech.track import utterance_track

    animator = LipAnimator.from_speaker(speaker, motion)
    tr = utterance_track(transcript, motion, fps)
    req = tr.requests.labiodental
    frames = np.flatnonzero(req)
    coeffs = tr.coeffs.detach().to(torch.float32)
    t0 = time.perf_counter()
    tuck = LabiodentalTuck(animator, motion)
    tucked = tuck.tuck(coeffs, torch.as_tensor(req))
    took = time.perf_counter() - t0
    before = run_animation(animator, coeffs)[0][frames]
    after = run_animation(animator, tucked)[0][frames]
    upper = animator.lip.numpy() == 0
    moved = float(np.linalg.norm(after[:, upper] - before[:, upper], axis=-1).max())
    return tuck.edge_offset(before), tuck.edge_offset(after), moved, took


def main(argv=None):
    from liptorch.fitting.speaker import load_speaker
    from liptorch.motion.pca import load_motion
    from liptorch.speech import read_transcript

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("--seeds", default="3,4242")
    ap.add_argument("--textgrid", default=str(TEXTGRID))
    ap.add_argument("--fps", type=float, default=60)
    a = ap.parse_args(argv)
    d = Path(a.dir)
    transcript = read_transcript(a.textgrid)
    fmt = lambda xs: " ".join(f"{x:5.2f}" for x in xs)  # noqa: E731
    for seed in (int(s) for s in a.seeds.split(",")):
        speaker = load_speaker(d / f"ict{seed}" / "speaker.pt")
        for label, name in (("200 postures", f"m{seed}.npz"), ("+ visemes", f"mv{seed}.npz")):
            motion = load_motion(d / name)
            proj, kinds, raw, gaps, pen = closure_gaps(speaker, motion, transcript, a.fps)
            print(f"identity {seed}, {label}:")
            print("  projection RMS/max mm: " + ", ".join(
                f"{k} {e['rms_mm']:.2f}/{e['max_mm']:.2f}" for k, e in proj.items()))
            bil = [i for i, k in enumerate(kinds) if k == "bilabial"]
            sil = [i for i, k in enumerate(kinds) if k == "silence"]
            for what, v in (("raw track", raw), ("contact, no seal", gaps["contact"]),
                            ("sealed", gaps["sealed"])):
                v = np.asarray(v)
                print(f"  {what:17s} bilabial gaps {fmt(v[bil])} | silences {fmt(v[sil])} mm")
            print(f"  max penetration (sealed) {pen:.3f} mm")
            if "teeth" in motion.regions:
                b, t, moved, took = labiodental(speaker, motion, transcript, a.fps)
                rng = lambda x: f"{x.min():.2f} … {x.max():.2f}"  # noqa: E731
                print(f"  labiodental frames: lower lip's top to the incisor edge {rng(b[:, 2])} mm "
                      f"without, {rng(t[:, 2])} mm with the correction (under {rng(t[:, 0])}, "
                      f"behind {rng(t[:, 1])} mm); upper lip moves {moved:.2f} mm; {took:.3f} s")


if __name__ == "__main__":
    main()
