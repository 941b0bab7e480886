"""A visual /ba/ → /da/ continuum on an ICT speaker: the lip aperture at /b/'s middle per step.

For an ICT identity (default 3): the face's virtual scan, the speaker fitted to it, a
K-component motion PCA of N random postures (``liptorch.motion.postures.ict_postures``), then
``liptorch.speaking.utterance.speak_continuum`` of ``tests/data/speech/ba.TextGrid`` (token A)
with ``da.TextGrid`` (B) at w = 0, 0.25, 0.5, 0.75, 1 (60 fps).  Printed per step: the lip gap at
/b/'s middle frame (``liptorch.speech.measure.surface_gap_mm``: the upper lip's lowest minus
the lower lip's highest visible vertex over the middle third of the mouth, mm; ≤ 0 sealed), the
closure strength there, the open vowel's gap at its middle, the max penetration, and plain
``speak`` of /ba/ and /da/ for comparison (/da/ at its own /d/'s middle).

    PYTHONPATH=. .venv/bin/python experiments/continuum.py [--seed 3] [--postures 200]
        [--components 12] [--full] [--fps 60]

Measured (2-core CPU; gap at /b/'s middle frame, mm):

==================================  =====  =====  =====  =====  =====  ================
speaker (postures / components)     w = 0  0.25   0.5    0.75   1      /da/ at its /d/
==================================  =====  =====  =====  =====  =====  ================
full model, identity 3 (200 / 12)   −0.23  0.23   1.38   2.95   5.01   4.84
fixture, identity 3 (40 / 12)       −0.37  0.27   1.50   3.28   5.55   5.38
==================================  =====  =====  =====  =====  =====  ================

The open vowel stays 12.7-13.4 mm open at every step; penetration ≤ 0.047 mm; w = 0 is plain
``speak`` of /ba/ (−0.23 / −0.37 mm).  The full-model row takes 19 s wall (7.7 s CPU), most of
it the fit.  (tests/test_stimuli_transcripts.py measures the same continuum on an unfitted
fixture speaker with 8 components of 30 postures: −0.63, −0.01, 0.90, 2.32, 3.83 mm.)
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "data" / "ict_mouth.npz"
FULL = ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz"
SPEECH = ROOT / "tests" / "data" / "speech"
STEPS = (0.0, 0.25, 0.5, 0.75, 1.0)


def rig(npz: Path, seed: int, postures: int, components: int):
    """An ICT identity's fitted speaker and its motion model."""
    from liptorch.fitting.fit import fit_speaker
    from liptorch.fitting.speaker import Speaker
    from liptorch.geometry.contours import contours_from_dict
    from liptorch.geometry.model import LipConfig
    from liptorch.motion.pca import fit_motion
    from liptorch.motion.postures import ict_postures
    from liptorch.sources.ict import ICTModel, face_mesh, ict_contours
    from liptorch.sources.ict.faces import mouth_scan_settings
    from liptorch.sources.scanner import scan_mesh

    model = ICTModel.from_npz(npz)
    verts = model.face(model.identity_weights(seed), {})
    doc = ict_contours(model, verts)
    contours = contours_from_dict(doc)
    fit = fit_speaker(scan_mesh(face_mesh(model, verts), mouth_scan_settings(doc)), contours)
    speaker = Speaker(contours, LipConfig(), fit.params, fit.start, fit.report)
    return speaker, fit_motion(ict_postures(model, seed, postures), components)


def main() -> None:
    from liptorch.animation.animator import LipAnimator
    from liptorch.speaking.utterance import SpeakSettings, speak, speak_continuum
    from liptorch.speech.measure import surface_gap_mm
    from liptorch.speech.transcripts import read_transcript

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--postures", type=int, default=200)
    ap.add_argument("--components", type=int, default=12)
    ap.add_argument("--fps", type=int, default=60)
    ap.add_argument("--full", action="store_true", help="the whole ICT Face Model Light")
    a = ap.parse_args()
    speaker, motion = rig(FULL if a.full else FIXTURE, a.seed, a.postures, a.components)
    anim = LipAnimator.from_speaker(speaker, motion)
    ba, da = (read_transcript(SPEECH / f"{n}.TextGrid") for n in ("ba", "da"))
    st = SpeakSettings(fps=a.fps)

    def gap(u, t):
        k = int(round(t * a.fps))
        return surface_gap_mm(u.lips, anim.lip, (anim.origin, anim.up, anim.front),
                              region=anim.region, frames=[k])[0], k

    b_mid = 0.5 * (ba.phones[1].start_s + ba.phones[1].end_s)
    v_mid = 0.5 * (ba.phones[2].start_s + ba.phones[2].end_s)
    print(f"identity {a.seed}, {'full model' if a.full else 'fixture'}, {a.postures} postures, "
          f"{a.components} components, {a.fps} fps")
    for u in speak_continuum(speaker, motion, [(ba, da, w) for w in STEPS], st, animator=anim):
        g, k = gap(u, b_mid)
        print(f"w = {u.report['continuum']['weight']:.2f}: gap at /b/ {g:6.2f} mm (strength "
              f"{u.strength[k]:.2f}), vowel {gap(u, v_mid)[0]:5.2f} mm, penetration "
              f"{u.report['max_penetration_mm']:.3f} mm, {u.report['continuum']['alignment']}")
    (pb, pd) = speak(speaker, motion, [ba, da], st, animator=anim)
    d_mid = 0.5 * (da.phones[1].start_s + da.phones[1].end_s)
    print(f"speak /ba/: gap at /b/ {gap(pb, b_mid)[0]:.2f} mm; /da/: gap at /d/ "
          f"{gap(pd, d_mid)[0]:.2f} mm; sealed frames /ba/ {int(np.sum(pb.seal))}")


if __name__ == "__main__":
    main()
