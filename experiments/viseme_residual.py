"""How much residual the lip seal has to close: viseme tracks from a TextGrid, with and without
the viseme targets among the postures of the motion PCA.

For each ICT identity (default: the test fixture's identities 3 and 4242, or the full ICT Face
Model Light with ``--full``): N random postures (``liptorch.motion.postures.ict_postures``), a
K-component motion PCA of them, and the same PCA of the postures plus the 10 viseme postures
(``liptorch.speech.visemes.viseme_postures``).  A TextGrid (default
``tests/data/speech/bob_may_fool.TextGrid``: /b b m p p/, /f/, /uw ow/, /aa aa/) becomes a
coefficient track (``liptorch.speech.track.utterance_track``, 60 fps), the lip contours of the
motion model give, at each phone's middle frame (``liptorch.speech.measure.lip_metrics``, ICT
axis y up): the gap at each bilabial, the open-vowel apertures, and the rounded / open mouth
width ratio (medians).  Also printed: each viseme's projection error and the gap of the target
faces themselves (before any PCA) and the gaps of the exact targets blended the same way (no
PCA; the blend is linear, so this row minus the PCA rows is the projection's share), so the
residual splits into table, blending and projection.
No contact correction or seal is applied: these are the raw coefficient tracks.

    PYTHONPATH=. .venv/bin/python experiments/viseme_residual.py [--seeds 3,4242]
        [--postures 200] [--components 12] [--textgrid FILE] [--fps 60] [--full]

Measured (fixture, 60 fps, 12 components; gap at the 5 bilabials' middle frames, mm):

=========  ========  ====================  ==================  ==================  ==========
identity   postures  exact targets, blend  PCA of postures     + viseme postures   open vowels
=========  ========  ====================  ==================  ==================  ==========
3          40        −0.54 … 0.57          −0.47 … 0.59        −0.60 … 0.47        11.9-12.2
3          200       −0.54 … 0.57          0.56 … 1.61         0.51 … 1.56         12.0-12.2
4242       40        0.87 … 1.98           2.17 … 3.10         1.74 … 2.72         12.7-13.6
4242       200       0.87 … 1.98           1.98 … 3.08         1.91 … 3.00         13.5-13.7
=========  ========  ====================  ==================  ==================  ==========

Rounded / open mouth width 0.86-0.88 in every row.  The full ICT Face Model Light (``--full``,
200 postures) gives 0.40 … 1.42 (identity 3) and 2.66 … 3.76 mm (4242) without the viseme
postures, 0.36 … 1.38 and 2.58 … 3.68 mm with them: 10 viseme postures among 200 barely move a
12-component PCA (the bilabial's projection error stays 1.2 mm max), among 40 they halve it.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "data" / "ict_mouth.npz"
FULL = ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz"
TEXTGRID = ROOT / "tests" / "data" / "speech" / "bob_may_fool.TextGrid"


def measure(motion, transcript, fps, up):
    from liptorch.speech.measure import lip_metrics
    from liptorch.speech.track import utterance_track

    tr = utterance_track(transcript, motion, fps)
    m = lip_metrics(motion.contours_from_coeffs(tr.coeffs), up)
    g = tr.grid
    mid = {c: [g.nearest_frame(p.centre_s) for p, k in zip(transcript.phones, tr.classes)
               if k == c] for c in ("bilabial", "open", "rounded", "labiodental")}
    return {
        "bilabial_gap_mm": m["gap_mm"][mid["bilabial"]],
        "open_gap_mm": m["gap_mm"][mid["open"]],
        "labiodental_gap_mm": m["gap_mm"][mid["labiodental"]],
        "width_ratio": float(np.median(m["width_mm"][mid["rounded"]])
                             / np.median(m["width_mm"][mid["open"]])),
        "projection": tr.report["viseme_projection_mm"],
    }


def main(argv=None):
    from liptorch.sources.ict import ICTModel
    from liptorch.motion.pca import fit_motion
    from liptorch.motion.postures import ict_postures
    from liptorch.speech import FrameGrid, read_transcript
    from liptorch.speech.coarticulation import blend, segments
    from liptorch.speech.measure import lip_metrics
    from liptorch.speech.visemes import (append_visemes, as_table, expression_weights,
                                         ict_target_faces, viseme_postures)

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="3,4242")
    ap.add_argument("--postures", type=int, default=200)
    ap.add_argument("--components", type=int, default=12)
    ap.add_argument("--textgrid", default=str(TEXTGRID))
    ap.add_argument("--fps", type=float, default=60)
    ap.add_argument("--full", action="store_true", help="the full ICT Face Model Light")
    a = ap.parse_args(argv)
    model = ICTModel.from_npz(FULL if a.full else FIXTURE)
    transcript = read_transcript(a.textgrid)
    fmt = lambda xs: " ".join(f"{x:6.2f}" for x in xs)  # noqa: E731
    for seed in (int(s) for s in a.seeds.split(",")):
        ps = ict_postures(model, seed, a.postures)
        vp = viseme_postures(ps)
        faces = ict_target_faces(ps)
        paths = ps.paths
        tm = lip_metrics({k: np.stack([faces[c][paths[k]] for c in ("bilabial", "open")])
                          for k in ("outer_upper", "inner_upper", "inner_lower")}, ps.axis[1])
        print(f"identity {seed}: {a.postures} postures, {a.components} components; target faces "
              f"(no PCA): bilabial gap {tm['gap_mm'][0]:.2f} mm, open gap {tm['gap_mm'][1]:.2f} mm")
        # the same blend of the exact targets (no PCA): the blend is linear in the targets, so
        # this splits the residual into blending and projection
        table = as_table(None)
        centres, classes = segments(transcript)
        keys = [table.key_of(p.label, c) for p, c in zip(transcript.phones, classes)]
        w = torch.as_tensor(expression_weights(table, ps.expression_names, keys)[1])
        grid = FrameGrid.for_duration(transcript.xmax, a.fps)
        wt = blend(centres, classes, w, torch.from_numpy(grid.times())).numpy()
        mids = {c: [grid.nearest_frame(p.centre_s) for p, k in zip(transcript.phones, classes)
                    if k == c] for c in ("bilabial", "open", "rounded")}
        modes = ps.expression_modes.reshape(len(ps.expression_names), -1).astype(np.float64)
        fr = {k: (ps.neutral[None].astype(np.float64) + (wt @ modes).reshape(len(wt), -1, 3))[:, ps.paths[k]]
              for k in ("outer_upper", "inner_upper", "inner_lower")}
        bm = lip_metrics(fr, ps.axis[1])
        print(f"  {'exact targets':18s} bilabial gaps {fmt(bm['gap_mm'][mids['bilabial']])} mm | open "
              f"{fmt(bm['gap_mm'][mids['open']])} mm | rounded/open width "
              f"{np.median(bm['width_mm'][mids['rounded']]) / np.median(bm['width_mm'][mids['open']]):.3f}"
              f" (blended, no PCA)")
        for name, postures in (("random postures", ps), ("+ viseme postures",
                                                         append_visemes(ps, vp))):
            motion = fit_motion(postures, a.components)
            r = measure(motion, transcript, a.fps, ps.axis[1])
            proj = r["projection"]
            print(f"  {name:18s} bilabial gaps {fmt(r['bilabial_gap_mm'])} mm | open {fmt(r['open_gap_mm'])}"
                  f" mm | f {fmt(r['labiodental_gap_mm'])} mm | rounded/open width "
                  f"{r['width_ratio']:.3f} | projection max mm: bilabial "
                  f"{proj['bilabial']['max_mm']:.2f}, labiodental {proj['labiodental']['max_mm']:.2f}, "
                  f"rounded {proj['rounded']['max_mm']:.2f}, open {proj['open']['max_mm']:.2f}")


if __name__ == "__main__":
    main()
