"""`liptorch postures / motion / animate` end to end on an ICT speaker, with coefficient and
ARKit inputs, and a synthetic speaker fitted within the scan noise."""
import json

import numpy as np
import pytest
import torch

from liptorch.cli import main
from liptorch.motion.sequences import ARKIT_NAMES
from liptorch.speaking.framesfile import load_frames

from conftest import ict_cli_speaker
from helpers.measure import gap_mid

#: every test runs the command line on the ICT route (ict, scan, fit, postures, motion, then
#: animate or speak): pipelines, left out of make test-fast
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return ict_cli_speaker(tmp_path_factory.mktemp("anim"))


def test_animate_coeffs(files, capsys):
    from liptorch.motion.pca import load_motion

    motion = load_motion(files / "motion.npz")
    rng = np.random.default_rng(0)
    sd = motion.explained_variance.double().sqrt().numpy()
    coeffs = (rng.normal(size=(40, 10)) * sd).astype(np.float32)
    np.savez(files / "seq.npz", coeffs=coeffs, fps=np.array(25.0))
    out, rep = files / "frames.npz", files / "contact.json"
    assert main(["animate", str(files / "speaker.pt"), str(files / "motion.npz"), "--coeffs", str(files / "seq.npz"),
                 "-o", str(out), "--report", str(rep)]) == 0
    ff = load_frames(out)
    assert ff.lips.shape == (40, 992, 3) and ff.coeffs.shape == (40, 10) and ff.n_frames == 40
    assert ff.face_components.shape[0] == 10
    r = json.loads(rep.read_text())
    assert {"frames", "contact_frames", "flagged", "max_penetration_before_mm", "max_penetration_after_mm",
            "frames_per_s"} <= set(r)
    assert r["frames"] == 40 and r["max_penetration_after_mm"] <= 0.1
    assert "frames/s" in capsys.readouterr().out
    # the PyTorch reference gives the same frames (float32: within its rounding)
    ref_out, ref_rep = files / "frames_torch.npz", files / "contact_torch.json"
    assert main(["animate", str(files / "speaker.pt"), str(files / "motion.npz"), "--coeffs", str(files / "seq.npz"),
                 "-o", str(ref_out), "--report", str(ref_rep), "--backend", "torch"]) == 0
    assert json.loads(ref_rep.read_text())["backend"] == "torch" and r["backend"] in ("native", "torch")
    # The two backends' lips differ in float32's last bits, and the slice separation that both
    # run afterwards bins the lateral coordinate (separation.BIN_MM): a vertex next to a bin edge
    # may land in the neighbouring bin on one backend and take that window's contact height.
    # So: every vertex within 0.01 mm but a handful, and those within the contact height's
    # change over one bin (< 0.1 mm), never a different closure.
    diff = np.abs(load_frames(ref_out).lips - ff.lips).max(-1)
    assert diff.max() < 0.1 and (diff > 0.01).sum() <= 3, (diff.max(), int((diff > 0.01).sum()))


def test_animate_arkit(files):
    T = 12
    rows = []
    for k in range(T):
        w = np.zeros(len(ARKIT_NAMES))
        w[ARKIT_NAMES.index("JawOpen")] = 0.3 * k / T
        w[ARKIT_NAMES.index("MouthPressLeft")] = w[ARKIT_NAMES.index("MouthPressRight")] = 0.5
        rows.append(f"00:00:01:{k:02d}.000,52," + ",".join(f"{v:.3f}" for v in w))
    csv = files / "take.csv"
    csv.write_text("Timecode,BlendShapeCount," + ",".join(ARKIT_NAMES) + "\n" + "\n".join(rows) + "\n")
    assert main(["animate", str(files / "speaker.pt"), str(files / "motion.npz"), "--arkit", str(csv),
                 "-o", str(files / "ark.npz")]) == 0
    ff = load_frames(files / "ark.npz")
    assert ff.n_frames == T and ff.fps == 60
    np.testing.assert_allclose(ff.time[1] - ff.time[0], 1 / 60, atol=1e-9)


def test_animate_arkit_seals_closures_with_rest_calibration(files):
    """A capture with ARKit closures (MouthClose ≈ JawOpen) and a real capture's resting values:
    the closure frames come out sealed, the open ones open; --arkit-neutral first subtracts the
    rest; contact.json counts the sealed frames; --no-seal leaves them as the PCA puts them."""
    T = 20
    rest = np.zeros(len(ARKIT_NAMES))
    for n, v in (("MouthShrugUpper", 0.2), ("MouthRollLower", 0.15), ("MouthStretchLeft", 0.1),
                 ("MouthStretchRight", 0.1), ("MouthLowerDownLeft", 0.08), ("MouthUpperUpLeft", 0.1)):
        rest[ARKIT_NAMES.index(n)] = v
    rows, shut = [], []
    for k in range(T):
        w = rest.copy()
        jaw = 0.05 + 0.3 * (k % 5) / 4
        w[ARKIT_NAMES.index("JawOpen")] = jaw
        closed = k % 2 == 0 and k > 0
        w[ARKIT_NAMES.index("MouthClose")] = jaw if closed else 0.0
        shut.append(closed)
        rows.append(f"00:00:02:{k:02d}.000,52," + ",".join(f"{v:.3f}" for v in w))
    first = "00:00:01:59.000,52," + ",".join(f"{v:.3f}" for v in rest)
    csv = files / "closures.csv"
    csv.write_text("Timecode,BlendShapeCount," + ",".join(ARKIT_NAMES) + "\n" + first + "\n"
                   + "\n".join(rows) + "\n")
    shut = np.array([False] + shut)
    out, rep = files / "seal.npz", files / "seal.json"
    assert main(["animate", str(files / "speaker.pt"), str(files / "motion.npz"), "--arkit", str(csv),
                 "--arkit-neutral", "first", "-o", str(out), "--report", str(rep)]) == 0
    ff = load_frames(out)
    gap = gap_mid(ff.lips, ff)
    r = json.loads(rep.read_text())
    assert r["sealed_frames"] == int(shut.sum()) and r["backend"] in ("native+torch", "torch")
    assert (gap[shut] <= 0.5).all(), gap[shut]
    assert r["max_penetration_after_mm"] <= 0.1
    openish = ~shut & (np.arange(len(shut)) % 5 >= 3)
    assert (gap[openish] > 2.0).all(), gap[openish]
    assert main(["animate", str(files / "speaker.pt"), str(files / "motion.npz"), "--arkit", str(csv),
                 "--arkit-neutral", "first", "--no-seal", "-o", str(files / "noseal.npz")]) == 0
    raw = gap_mid(load_frames(files / "noseal.npz").lips, ff)
    assert raw[shut].max() > gap[shut].max() + 0.2  # the seal did the closing, not the PCA alone


def test_animate_bad_inputs(files, capsys):
    np.savez(files / "bad.npz", coeffs=np.zeros((5, 7), np.float32), fps=np.array(30.0))
    assert main(["animate", str(files / "speaker.pt"), str(files / "motion.npz"), "--coeffs", str(files / "bad.npz"),
                 "-o", str(files / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "10" in err
    c = np.zeros((5, 10), np.float32)
    c[2, 3] = np.nan
    np.savez(files / "nan.npz", coeffs=c, fps=np.array(30.0))
    assert main(["animate", str(files / "speaker.pt"), str(files / "motion.npz"), "--coeffs", str(files / "nan.npz"),
                 "-o", str(files / "x.npz")]) == 2
    assert "frame 2 column c3 must be finite" in capsys.readouterr().err
    assert not (files / "x.npz").exists()


def test_synthetic_speaker_recovered_within_noise():
    """On a synthetic speaker the adapted visible lip surface lies on the true one within the
    scan noise (0.1 mm), and the fit beats thickness correction alone by far."""
    import trimesh

    from liptorch.geometry.contours import contours_from_dict
    from liptorch.fitting.fit import fit_speaker
    from liptorch.geometry.model import LipModel
    from liptorch.sources.scanner import scan_mesh
    from liptorch.sources.synth import SpeakerParams, default_scan_settings, make_speaker

    spk = make_speaker(SpeakerParams.from_seed(4))
    scan = scan_mesh(spk.gt, default_scan_settings(spk, noise_mm=0.1))
    contours = contours_from_dict(spk.contours)
    fit = fit_speaker(scan, contours)
    m = LipModel()
    with torch.no_grad():
        m.params.copy_(fit.params)
    dist = {}
    for stage in ("thickness", "adapted"):
        out = m(contours, stage)
        vis = out.region.numpy() == 0
        _, d, _ = trimesh.proximity.closest_point(spk.gt, out.verts.detach().numpy()[vis])
        dist[stage] = d
    assert dist["adapted"].mean() < 0.1 and np.sqrt((dist["adapted"] ** 2).mean()) < 0.15
    assert dist["thickness"].mean() > 3 * dist["adapted"].mean()


def test_speak_textgrid_seals_bilabials(files, tmp_path, capsys):
    """`liptorch speak` on an ARPAbet TextGrid (MFA long format): the frames last the TextGrid,
    every /p b m/ and the long silences are sealed at their middle (gap ≤ 0.5 mm, measured on the
    output), open vowels are open, nothing penetrates; a bad phone is one line and no file."""
    from pathlib import Path

    from liptorch.speech.transcripts import read_transcript

    tg = Path(__file__).parent / "data" / "speech" / "bob_may_fool.TextGrid"
    out, rep = tmp_path / "speak.npz", tmp_path / "speak.json"
    assert main(["speak", str(files / "speaker.pt"), str(files / "motion.npz"), "--textgrid", str(tg),
                 "--fps", "60", "-o", str(out), "--report", str(rep)]) == 0
    ff = load_frames(out)
    tr = read_transcript(tg)
    assert ff.n_frames == int(np.ceil(tr.xmax * 60 - 1e-9)) and ff.fps == 60
    doc = json.loads(rep.read_text())
    assert doc["phoneset"] == "arpabet" and doc["phones"] == len(tr.phones)
    labials = [c for c in doc["closures"] if c["kind"] == "bilabial"]
    assert len(labials) == sum(p.label.rstrip("012").upper() in ("P", "B", "M") for p in tr.phones)
    gap = gap_mid(ff.lips, ff)
    for c in doc["closures"]:
        assert gap[c["middle_frame"]] <= 0.5 and c["gap_mm"] <= 0.5, c
    assert doc["max_penetration_mm"] <= 0.1
    vowels = [p for p in tr.phones if p.label.rstrip("012").upper() in ("AA", "AE", "AO")]
    assert vowels and all(gap[int(round((p.start_s + p.end_s) / 2 * 60))] > 3.0 for p in vowels)
    bad = tmp_path / "bad.TextGrid"
    bad.write_text(tg.read_text().replace('"OW1"', '"QQ9"', 1))
    capsys.readouterr()
    assert main(["speak", str(files / "speaker.pt"), str(files / "motion.npz"), "--textgrid", str(bad),
                 "-o", str(tmp_path / "b.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "QQ9" in err and not (tmp_path / "b.npz").exists()


def test_speak_api_batch_equals_one_by_one(files):
    """The Python API under `speak`: several utterances in one call (one blend, one animation
    run over all their frames) give exactly what each gives alone, each lasting its own xmax."""
    from pathlib import Path

    from liptorch.fitting.speaker import load_speaker
    from liptorch.speaking.utterance import SpeakSettings, speak
    from liptorch.motion.pca import load_motion
    from liptorch.speech.transcripts import read_transcript

    data = Path(__file__).parent / "data" / "speech"
    trs = [read_transcript(data / n) for n in ("bob_may_fool.TextGrid", "mfa_ipa_short.TextGrid",
                                               "hello.pho")]
    spk, mot = load_speaker(files / "speaker.pt"), load_motion(files / "motion.npz")
    st = SpeakSettings(fps=50)
    together = speak(spk, mot, trs, st)
    assert [u.frames.n_frames for u in together] == [int(np.ceil(t.xmax * 50 - 1e-9)) for t in trs]
    for t, u in zip(trs, together):
        (alone,) = speak(spk, mot, [t], st)
        np.testing.assert_allclose(u.lips, alone.lips, atol=1e-4)
        np.testing.assert_array_equal(u.seal, alone.seal)
        assert u.report["closures"] == alone.report["closures"] or all(
            abs(a["gap_mm"] - b["gap_mm"]) < 1e-3 for a, b in zip(u.report["closures"],
                                                                  alone.report["closures"]))
        assert abs(u.report["max_penetration_mm"] - alone.report["max_penetration_mm"]) < 1e-4
    assert together[0].seal.any() and together[0].report["phoneset"] == "arpabet"
    assert together[1].report["phoneset"] == "ipa"


def test_speak_closures_ramp_in_and_out(files):
    """A closure is a gesture: with the default 50 ms seal ramp the lips close over the 3 frames
    (60 fps) before every sealed run and open over the 3 after it: at every edge of a sealed run
    the frame-to-frame change of the gap at the middle of the mouth is less than half the
    one-frame snap of seal_ramp_ms=0 (measured 0.15×: 0.2–0.9 mm against 1.4–6.0 mm), and the
    ramp frames are closer than the snap's; the sealed frames stay sealed and the mixed frames do
    not penetrate.  (The largest change over the whole sentence is no measure of it: a /b/ before
    an open vowel opens by 4.8 mm a frame with the ramp too, the jaw's own speed.)"""
    from pathlib import Path

    from liptorch.fitting.speaker import load_speaker
    from liptorch.speaking.utterance import SpeakSettings, ramp_strength, speak
    from liptorch.motion.pca import load_motion
    from liptorch.speech.transcripts import read_transcript

    s = ramp_strength(np.array([0, 0, 0, 0, 1, 1, 0, 0, 0, 0.0]), 3)
    np.testing.assert_allclose(s, [0, 0.5 - 0.5 * np.cos(np.pi / 4), 0.5, 0.5 + 0.5 * np.cos(np.pi / 4),
                                   1, 1, 0.5 + 0.5 * np.cos(np.pi / 4), 0.5,
                                   0.5 - 0.5 * np.cos(np.pi / 4), 0], atol=1e-12)
    from liptorch.speech.coarticulation import CoarticulationSettings
    from liptorch.speech.gestures import ClosureKinematics

    tr = read_transcript(Path(__file__).parent / "data" / "speech" / "bob_may_fool.TextGrid")
    spk, mot = load_speaker(files / "speaker.pt"), load_motion(files / "motion.npz")
    # the seal ramp alone: without the closure gestures (liptorch.speech.gestures), which bring
    # the unsealed lips near the seal already (snap ≤ 3.1 mm instead of 6.0 mm)
    blend = CoarticulationSettings(closure=ClosureKinematics(enabled=False))
    (snap,) = speak(spk, mot, [tr], SpeakSettings(seal_ramp_ms=0, coarticulation=blend))
    (ramp,) = speak(spk, mot, [tr], SpeakSettings(coarticulation=blend))
    g0, g1 = gap_mid(snap.lips, snap.frames), gap_mid(ramp.lips, ramp.frames)
    assert (g1[ramp.seal] <= 0.5).all()
    np.testing.assert_allclose(g1[ramp.strength == 0], g0[ramp.strength == 0], atol=1e-4)
    edges = np.nonzero(ramp.seal[1:] != ramp.seal[:-1])[0]  # frame i → i + 1 enters or leaves a seal
    assert len(edges) >= 6 and np.array_equal(ramp.seal, snap.seal)
    jump0, jump1 = np.abs(np.diff(g0))[edges], np.abs(np.diff(g1))[edges]
    assert jump0.max() > 4.0 and (jump1 < 0.5 * jump0).all(), (jump0, jump1)
    ramping = (ramp.strength > 0) & (ramp.strength < 1)
    assert ramping.sum() >= 3 * len(edges) and (g1[ramping] < g0[ramping]).all()
    assert ramp.report["ramp_frames"] > 0 and snap.report["ramp_frames"] == 0
    assert ramp.report["max_penetration_mm"] <= 0.1


def test_speak_sealed_surfaces_do_not_cross(files, monkeypatch):
    """The sealed lips' *surfaces* do not cross either: each visible vertex against the other
    lip's triangles at the same lateral position (liptorch.speech.measure, exact on the
    triangles) stays within 0.01 mm on every frame of a sentence (0.000 measured): the
    separation's edge samples.  Probe: with a vertices-only separation the surfaces cross
    (0.029 mm; 0.041 mm with the corner sections sealed too; of the test sentences, "Bob's mom"
    is the one whose closures cross so with the learned control points)."""
    import liptorch.animation.contact as contact_module
    from pathlib import Path

    from liptorch.animation.animator import LipAnimator
    from liptorch.fitting.speaker import load_speaker
    from liptorch.speaking.utterance import SpeakSettings, speak
    from liptorch.motion.pca import load_motion
    from liptorch.speech.measure import overlap_binned_mm, overlap_interpolated_mm
    from liptorch.speech.transcripts import read_transcript

    tr = read_transcript(Path(__file__).parent / "data" / "speech"
                         / "mfa_bob_mom_arpa_long.TextGrid")
    spk, mot = load_speaker(files / "speaker.pt"), load_motion(files / "motion.npz")

    from liptorch.speech.coarticulation import CoarticulationSettings
    from liptorch.speech.gestures import ClosureKinematics

    blend = CoarticulationSettings(closure=ClosureKinematics(enabled=False))

    def worst(coarticulation=None):
        (u,) = speak(spk, mot, [tr], SpeakSettings(coarticulation=coarticulation))
        f = u.frames
        inter = overlap_interpolated_mm(f.lips, f.lip, f.lip_faces, f.axis, f.region, True)
        binned = overlap_binned_mm(f.lips, f.lip, f.axis, region=f.region, visible_only=True)
        assert u.seal.any()
        return float(inter.max()), float(np.nanmax(binned))

    for c in (None, blend):  # with and without the closure gestures (liptorch.speech.gestures)
        inter, binned = worst(c)
        assert inter <= 0.01 and binned <= 1e-6, (inter, binned)
    vertices_only = contact_module.separate
    monkeypatch.setattr(contact_module, "separate", lambda *a, edges=None, **k: vertices_only(*a, **k))
    # the gestures hold the bilabial target, which crosses less; the seals' press keeps the
    # sections off each other where the corner margin applies: with the margin 0 the closures
    # of this sentence cross between vertices (0.03 mm) unless the edges carry samples
    monkeypatch.setattr(LipAnimator, "SEAL_CORNER_MARGIN", 0.0)
    probe = worst(blend)[0]
    assert probe > 0.01, probe
