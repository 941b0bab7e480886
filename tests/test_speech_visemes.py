"""Tests of liptorch.speech.visemes (viseme targets, user tables, projection, extra postures),
liptorch.speech.track (the coefficient track of an utterance) and liptorch.speech.measure.

The ICT checks run on the committed fixture (tests/data/ict_mouth.npz); the utterance is
tests/data/speech/bob_may_fool.TextGrid ("bob may fool a pop, oh": /b b m p p/, /f/, /uw ow/,
/aa aa/, a 0.30 s and a 0.45 s silence).
"""
from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import ICT_NPZ, ict_animation_rig
from liptorch.speech.errors import TranscriptError
from liptorch.speech.measure import lip_metrics
from liptorch.speech.phonesets import VISEMES
from liptorch.speech.track import utterance_track, utterance_tracks
from liptorch.speech.transcripts import Phone, Transcript, read_transcript
from liptorch.speech.visemes import (
    DEFAULT_TABLE, append_visemes, ict_target_faces, load_viseme_table, motion_viseme_coefficients,
    viseme_coefficients, viseme_faces_ict, viseme_faces_synth, viseme_postures, viseme_table,
)

DATA = Path(__file__).parent / "data" / "speech"
BOB = DATA / "bob_may_fool.TextGrid"
LIPS = ("outer_upper", "inner_upper", "inner_lower")


@pytest.fixture(scope="module")
def ict():
    from liptorch.sources.ict import ICTModel
    return ICTModel.from_npz(ICT_NPZ)


@pytest.fixture(scope="module")
def rig():
    return ict_animation_rig(3)


@pytest.fixture(scope="module")
def synth():
    from liptorch.motion.pca import fit_motion
    from liptorch.sources.synth import SpeakerParams, synth_postures

    ps = synth_postures(1, 12)
    return {"params": SpeakerParams.from_seed(1), "postures": ps, "motion": fit_motion(ps, 8)}


@pytest.fixture(scope="module")
def bob():
    return read_transcript(BOB)


def face_metrics(faces: dict, paths: dict, up) -> dict[str, dict[str, float]]:
    """gap and width of each target face."""
    keys = list(faces)
    m = lip_metrics({k: np.stack([faces[c][paths[k]] for c in keys]) for k in LIPS}, up)
    return {c: {"gap": float(g), "width": float(w)}
            for c, g, w in zip(keys, m["gap_mm"], m["width_mm"])}


def middle_frames(track, transcript, cls):
    return [track.grid.nearest_frame(p.centre_s) for p, c in zip(transcript.phones, track.classes)
            if c == cls]


def one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


# --------------------------------------------------------------------------- measure

def test_lip_metrics_on_hand_built_contours():
    """Middle third only: a bump of the inner contours near a corner does not count."""
    x = np.linspace(-20, 20, 41)
    outer = np.stack([x, 5 + 0 * x, 0 * x], 1)
    upper = np.stack([x, 1.0 + 0.01 * x ** 2, 0 * x], 1)   # lowest 1.0 at the middle
    lower = np.stack([x, -0.5 - 0.01 * x ** 2, 0 * x], 1)  # highest −0.5 at the middle
    upper[2, 1] = -9.0                                      # corner points, outside the middle
    lower[38, 1] = 9.0
    m = lip_metrics({"outer_upper": outer, "inner_upper": upper, "inner_lower": lower},
                    [0, 2.0, 0])
    assert m["gap_mm"] == pytest.approx([1.5])
    assert m["width_mm"] == pytest.approx([40.0])
    # at the edge of the middle third (x = ±6.67): upper 1.444, lower −0.944
    upper[26, 1] = 0.0  # x = 6: inside the middle third
    m = lip_metrics({"outer_upper": outer, "inner_upper": upper, "inner_lower": lower}, [0, 1, 0])
    assert m["gap_mm"] == pytest.approx([0.5])
    with pytest.raises(TranscriptError) as e:
        lip_metrics({"outer_upper": outer, "inner_upper": upper}, [0, 1, 0])
    assert "inner_lower" in one_line(e)


# --------------------------------------------------------------------------- default ICT targets

def upper_incisor_front_z(ict, verts) -> float:
    """The front (largest z) of the upper front teeth: teeth vertices near the mouth's middle
    and above its line."""
    paths = ict.lip_paths()
    ou = verts[paths["outer_upper"]]
    cx = 0.5 * (ou[0, 0] + ou[-1, 0])
    line = 0.5 * (verts[paths["inner_upper"], 1].min() + verts[paths["inner_lower"], 1].max())
    tv = verts[ict.region_vertices("teeth")]
    return float(tv[(np.abs(tv[:, 0] - cx) < 6) & (tv[:, 1] > line), 2].max())


def lower_lip_front_z(ict, verts) -> float:
    return float(verts[ict.lip_paths()["inner_lower"], 2].max())


@pytest.mark.parametrize("seed", [0, 3])
def test_default_ict_targets_are_phonetically_shaped(ict, seed):
    w = ict.identity_weights(seed)
    faces = viseme_faces_ict(ict, w)
    assert list(faces) == list(VISEMES)
    assert np.array_equal(faces["rest"], ict.face(w, {}))
    m = face_metrics(faces, ict.lip_paths(), [0, 1, 0])
    # bilabial: lips meet and press a little (seed 0 −0.79, seed 3 −0.98 mm; without
    # mouthPress −0.23 / −0.42; probe: without mouthClose +3.0 / +2.8 mm, fails)
    assert -2.0 < m["bilabial"]["gap"] < 0.0
    # open ~12-13 mm, mid ~6 mm, both open vowels well above the 3 mm of the acceptance
    assert m["open"]["gap"] > 10.0
    assert 3.0 < m["mid"]["gap"] < m["open"]["gap"] - 3.0
    # rounded narrower than open (0.88 / 0.86; probe: with mouthPucker 0 it is 1.00, fails)
    assert m["rounded"]["width"] < 0.92 * m["open"]["width"]
    assert m["spread"]["width"] > m["rest"]["width"] + 5.0
    # postalveolar: slightly rounded, between rest and rounded
    assert m["rounded"]["width"] < m["postalveolar"]["width"] < m["rest"]["width"]
    # labiodental: the lower lip's front is tucked behind the upper incisors' front (4.6 / 5.2
    # mm on these identities; probe: without mouthRollLower it is 3.0 / 2.3 mm in front of
    # them, fails), where at rest it lies in front of them (4.6 / 3.9 mm)
    assert lower_lip_front_z(ict, faces["labiodental"]) < upper_incisor_front_z(ict, faces[
        "labiodental"]) - 1.0
    assert lower_lip_front_z(ict, faces["rest"]) > upper_incisor_front_z(ict, faces["rest"])
    # the tongue consonants open less than the mid vowel
    for c in ("dental", "alveolar", "velar"):
        assert 0.0 < m[c]["gap"] < m["mid"]["gap"]


def test_ict_targets_from_the_motion_model_equal_those_posed_on_the_model(ict, rig):
    """The motion model's own neutral / expression modes (what any ICT posture set carries)
    give the faces posed by the ICT model of the same identity."""
    a = ict_target_faces(rig["motion"])
    b = viseme_faces_ict(ict, rig["w"])
    assert list(a) == list(b)
    for k in a:  # (the motion model's faces end with the smooth contour points)
        assert np.abs(a[k][:len(b[k])] - b[k]).max() < 2e-3  # float32 storage of the posture set (mm)


def test_synthetic_targets_follow_its_articulations(synth):
    p = synth["params"]
    faces = viseme_faces_synth(p)
    m = face_metrics(faces, synth["postures"].paths, [0, 1, 0])
    assert m["bilabial"]["gap"] < -0.9          # pressed: opening −1.2 mm at the middle
    assert m["open"]["gap"] > 8.0
    assert m["rounded"]["width"] < 0.92 * m["open"]["width"]
    assert m["spread"]["width"] > m["rest"]["width"]
    # rest is the speaker's own posture: posture 0 of its posture set
    assert np.abs(faces["rest"] - synth["postures"].verts[0]).max() < 1e-4


# --------------------------------------------------------------------------- user tables

def test_user_table_overrides_a_class_and_maps_phones(tmp_path, ict):
    path = tmp_path / "v.json"
    path.write_text(json.dumps({
        "format": "liptorch-visemes/1",
        "classes": {"open": {"jawOpen": 0.3}},
        "phones": {"XX": "rounded", "M": {"class": "bilabial", "weights": {"jawOpen": 0.4}}},
        "synthetic": {"open": {"opening_mm": 12.0, "jaw_mm": 6.0}}}), encoding="utf-8-sig")
    t = load_viseme_table(path)
    assert dict(t.classes["open"]) == {"jawOpen": 0.3}         # replaced, not merged
    assert dict(t.classes["rounded"]) == DEFAULT_TABLE["rounded"]
    assert t.mapping() == {"XX": "rounded", "M": "bilabial"}
    assert t.key_of("M", "bilabial") == "phone:M" and t.key_of("B", "bilabial") == "bilabial"
    assert t.key_of("", "silence") == "rest"
    faces = viseme_faces_ict(ict, None, t)
    assert np.abs(faces["phone:M"] - ict.face(None, {"jawOpen": 0.4})).max() < 1e-9
    assert np.abs(faces["open"] - ict.face(None, {"jawOpen": 0.3})).max() < 1e-9


@pytest.mark.parametrize("doc, words", [
    ({"classes": {"open": {"jawOpn": 0.3}}}, ["classes['open']", "'jawOpn'"]),
    ({"classes": {"open": {"jawOpen": 1.5}}}, ["classes['open']['jawOpen']", "[0, 1]", "1.5"]),
    ({"classes": {"open": {"jawOpen": -0.01}}}, ["[0, 1]", "-0.01"]),
    ({"classes": {"open": {"jawOpen": "0.3"}}}, ["[0, 1]", "'0.3'"]),
    ({"classes": {"open": {"jawOpen": True}}}, ["[0, 1]", "True"]),
    ({"classes": {"open": {"jawOpen": float("nan")}}}, ["[0, 1]", "nan"]),
    ({"classes": {"open": {"mouthSmile": 0.2, "mouthSmile_L": 0.1}}}, ["mouthSmile_L", "twice"]),
    ({"classes": {"opn": {"jawOpen": 0.3}}}, ["classes", "'opn'", "bilabial"]),
    ({"classes": {"silence": {}}}, ["classes", "'silence'"]),
    ({"phones": {"W": "roundd"}}, ["phones['W']", "'roundd'"]),
    ({"phones": {"W": {"weights": {"jawOpen": 0.1}}}}, ["phones['W']", "class"]),
    ({"phones": {"W": {"class": "rounded", "weight": {}}}}, ["phones['W']", "'weight'"]),
    ({"phones": {"W": 3}}, ["phones['W']", "int"]),
    ({"synthetic": {"open": {"opening_mm": 99}}}, ["synthetic['open']", "opening_mm", "99"]),
    ({"synthetic": {"open": {"jaw": 1}}}, ["synthetic['open']", "'jaw'"]),
    ({"visemes": {}}, ["'visemes'", "classes"]),
    ({"format": "liptorch-visemes/2"}, ["format", "liptorch-visemes/2"]),
    ([1, 2], ["JSON object", "list"]),
])
def test_bad_tables_are_one_line_errors_naming_the_entry(doc, words):
    with pytest.raises(TranscriptError) as e:
        viseme_table(doc, "v.json")
    msg = one_line(e)
    for w in words:
        assert w in msg, msg


def test_bad_table_files(tmp_path):
    p = tmp_path / "v.json"
    p.write_text('{"classes": {\n  "open": {"jawOpen": 0.3,}}}')
    with pytest.raises(TranscriptError) as e:
        load_viseme_table(p)
    assert "line 2" in one_line(e) and str(p) in one_line(e)
    p.write_bytes(b'{"classes": {"\xff": {}}}')
    with pytest.raises(TranscriptError) as e:
        load_viseme_table(p)
    assert "UTF-8" in one_line(e)
    with pytest.raises(TranscriptError) as e:
        load_viseme_table(tmp_path / "missing.json")
    assert "cannot be read" in one_line(e)


def test_expression_names_missing_from_the_model_are_named(ict, synth):
    t = viseme_table({"classes": {"open": {"eyeBlink_L": 0.5}}})  # an ICT name, not in the fixture
    with pytest.raises(TranscriptError) as e:
        viseme_faces_ict(ict, None, t)
    assert "'eyeBlink_L'" in one_line(e) and "open" in one_line(e)
    with pytest.raises(TranscriptError) as e:
        motion_viseme_coefficients(synth["motion"])  # no expression modes, no params
    assert "params=" in one_line(e)


# --------------------------------------------------------------------------- projection

def test_viseme_coefficients_are_least_squares_with_the_contour_error(rig):
    motion = rig["motion"]
    faces = ict_target_faces(motion)
    vc = viseme_coefficients(motion, faces)
    assert vc.keys == list(VISEMES) and vc.coeffs.shape == (len(VISEMES), motion.n_components)
    # oracle: least squares of the flattened faces over the components, then the contour
    # vertices' distances, computed here in numpy
    A = motion.components.double().reshape(motion.n_components, -1).numpy().T
    mean = motion.mean.double().reshape(-1).numpy()
    idx = np.concatenate([p.numpy() for p in motion.paths.values()])
    for i, k in enumerate(vc.keys):
        c = np.linalg.lstsq(A, faces[k].reshape(-1) - mean, rcond=None)[0]
        assert np.abs(vc.coeffs[i].numpy() - c).max() < 1e-6 * (1 + np.abs(c).max())
        rec = (mean + A @ c).reshape(-1, 3)
        d = np.linalg.norm(rec[idx] - faces[k][idx], axis=1)
        assert vc.error_max_mm[i] == pytest.approx(d.max(), abs=1e-6)
        assert vc.error_mean_mm[i] == pytest.approx(d.mean(), abs=1e-6)
    # a face the model spans exactly is found with no error
    c0 = torch.linspace(-3, 3, motion.n_components, dtype=torch.float64)[None]
    inside = viseme_coefficients(motion, {"x": motion.faces_from_coeffs(c0)[0]})
    assert torch.allclose(inside.coeffs, c0, atol=1e-8) and inside.error_max_mm[0] < 1e-9
    with pytest.raises(TranscriptError) as e:
        viseme_coefficients(motion, {"x": np.zeros((5, 3))})
    assert "faces['x']" in one_line(e)


def test_viseme_postures_join_the_posture_set(rig, ict):
    from liptorch.motion.pca import fit_motion
    from liptorch.motion.postures import ict_postures

    ps = ict_postures(ict, 3, 40)
    vp = viseme_postures(ps)
    assert vp.names == [f"viseme:{c}" for c in VISEMES if c != "rest"]
    assert vp.verts.shape == (len(VISEMES) - 1, ps.n_vertices, 3)
    # the weights are in the posture set's expression order: neutral + w @ modes is the posture
    rebuilt = ps.neutral[None] + np.einsum("ce,evk->cvk", vp.expr_weights, ps.expression_modes)
    assert np.abs(rebuilt - vp.verts).max() < 1e-3
    assert np.abs(vp.verts[vp.names.index("viseme:open")][:ict.n_vertices]
                  - ict.face(ict.identity_weights(3), {"jawOpen": 0.42})).max() < 1e-3
    joined = append_visemes(ps, vp)
    assert joined.n_postures == 40 + len(vp.names) and joined.expr_weights.shape[0] == 50
    assert np.array_equal(joined.verts[:40], ps.verts)
    # a model fitted with the visemes among its postures spans them better (the mean over
    # the visemes of the max contour error: 0.62 -> 0.45 mm here)
    before = viseme_coefficients(rig["motion"], ict_target_faces(ps)).error_max_mm
    after = viseme_coefficients(fit_motion(joined, 12), ict_target_faces(ps)).error_max_mm
    assert after.mean() < 0.8 * before.mean()


def test_track_reports_the_motion_models_own_viseme_errors(ict, bob):
    """speak's viseme_projection_mm says which targets the motion model was fitted with, and
    its RMS is the motion file's viseme_error_mm (the same faces, projected the same way)."""
    from liptorch.motion.pca import fit_motion
    from liptorch.motion.postures import ict_postures

    ps = ict_postures(ict, 3, 30)
    motion = fit_motion(append_visemes(ps, viseme_postures(ps), 15.0), 12)
    proj = utterance_track(bob, motion, 60).report["viseme_projection_mm"]
    for key, e in proj.items():
        assert e["in_postures"] == (key != "rest")
        if key != "rest":
            own = motion.viseme_error_mm[f"viseme:{key}"]
            assert e["rms_mm"] == pytest.approx(own["rms_mm"], abs=2e-3)
            assert e["max_mm"] == pytest.approx(own["max_mm"], abs=2e-3)
    plain = utterance_track(bob, fit_motion(ps, 12), 60).report["viseme_projection_mm"]
    assert not any(e["in_postures"] for e in plain.values())
    # bilabial max 1.23 mm without the visemes, 0.25 mm with them at weight 15 (probe: weight 1
    # gives 0.97 mm and fails)
    assert plain["bilabial"]["max_mm"] > 2 * proj["bilabial"]["max_mm"]


# --------------------------------------------------------------------------- tracks

def test_track_lasts_the_textgrid_and_reports_its_phones(rig, bob):
    tr = utterance_track(bob, rig["motion"], 60)
    assert bob.xmax == pytest.approx(2.3)
    assert tr.coeffs.shape == (138, rig["motion"].n_components)     # ⌈2.3 · 60⌉
    assert tr.coeffs.dtype == rig["motion"].mean.dtype
    assert tr.time[-1] < bob.xmax <= tr.time[-1] + 1 / 60 + 1e-12
    assert np.allclose(tr.time, np.arange(138) / 60)
    r = tr.report
    assert r["phoneset"] == "arpabet" and r["phones"] == 15
    assert [c for _, c in r["visemes"]].count("bilabial") == 5
    assert r["visemes"][6] == ["F", "labiodental"] and r["visemes"][7] == ["UW1", "rounded"]
    assert r["closures_requested"] == 7            # 5 bilabials + 2 silences ≥ 250 ms
    assert r["labiodentals_requested"] == 1
    assert set(r["viseme_projection_mm"]) == {"rest", "bilabial", "open", "spread",
                                              "labiodental", "rounded", "alveolar", "mid"}
    assert tr.requests.sealed.shape == (138,)
    assert json.loads(json.dumps(r)) == r           # plain JSON types, for speak.json
    ntsc = utterance_track(bob, rig["motion"], Fraction(30000, 1001))
    assert ntsc.coeffs.shape[0] == 69                                # ⌈2.3 · 29.97⌉


def test_track_articulates_closures_vowels_and_rest(rig, bob):
    motion = rig["motion"]
    tr = utterance_track(bob, motion, 60)
    m = lip_metrics(motion.contours_from_coeffs(tr.coeffs), motion.axis[1])
    gap, width = m["gap_mm"], m["width_mm"]
    bil = middle_frames(tr, bob, "bilabial")
    opn = middle_frames(tr, bob, "open")
    rnd = middle_frames(tr, bob, "rounded")
    # raw track, no seal yet: bilabials −0.5 … 0.6 mm (the residual the seal closes; probe: a
    # bilabial dominance α 0.3 instead of 1.0 gives up to 2.8 mm, fails), open vowels 12 mm
    # (probe: an open target of jawOpen 0.1 gives 3.3 mm, fails), rounded/open width 0.86
    # (probe: rounded without mouthPucker 1.00, fails)
    assert gap[bil].max() < 1.0
    assert gap[opn].min() > 3.0 + 2.5
    assert np.median(width[rnd]) < 0.92 * np.median(width[opn])
    # the labiodental /f/ is between the bilabials and the vowels
    f = middle_frames(tr, bob, "labiodental")[0]
    assert gap[bil].max() < gap[f] < gap[opn].min()
    # silences settle to the rest target (the middle of the 0.45 s final one: 0.04 mm; probe:
    # a silence dominance α 0.05 instead of 0.5 leaves 0.41 mm, fails)
    rest = motion.contours_from_coeffs(
        motion_viseme_coefficients(motion).coeffs[[VISEMES.index("rest")]].float())
    k = tr.grid.nearest_frame(2.075)
    here = motion.contours_from_coeffs(tr.coeffs[[k]])
    assert max(float((here[p] - rest[p]).norm(dim=-1).max()) for p in here) < 0.1


def test_user_phone_weights_change_that_phone_only(rig, bob):
    motion = rig["motion"]
    table = {"phones": {"M": {"class": "bilabial", "weights": {"jawOpen": 0.42}}}}
    a = utterance_track(bob, motion, 60)
    b = utterance_track(bob, motion, 60, table=table)
    ga = lip_metrics(motion.contours_from_coeffs(a.coeffs), motion.axis[1])["gap_mm"]
    gb = lip_metrics(motion.contours_from_coeffs(b.coeffs), motion.axis[1])["gap_mm"]
    m = b.grid.nearest_frame(bob.phones[4].centre_s)           # M
    assert b.keys[4] == "phone:M" and ga[m] < 2.5 and gb[m] > 5.0
    assert b.report["closures_requested"] == 7                 # still a bilabial
    far = b.grid.nearest_frame(bob.phones[11].centre_s)        # the second AA, 0.8 s later
    assert abs(ga[far] - gb[far]) < 1e-3


def test_unknown_phone_is_an_error_unless_the_table_maps_it(rig):
    phones = (Phone("", 0.0, 0.3, 1), Phone("B", 0.3, 0.4, 2), Phone("QX", 0.4, 0.6, 3),
              Phone("", 0.6, 1.0, 4))
    t = Transcript(phones, 0.0, 1.0, "u.TextGrid", "phones")
    with pytest.raises(TranscriptError) as e:
        utterance_track(t, rig["motion"], 25)
    assert "'QX'" in one_line(e) and "line 3" in one_line(e)
    tr = utterance_track(t, rig["motion"], 25, table={"phones": {"QX": "open"}})
    assert tr.classes == ["silence", "bilabial", "open", "silence"] and tr.coeffs.shape[0] == 25


def test_batched_tracks_equal_single_ones_and_hold_their_last_frame(rig, bob):
    motion = rig["motion"]
    short = Transcript((Phone("", 0.0, 0.2, 1), Phone("M", 0.2, 0.3, 2), Phone("AA1", 0.3, 0.5, 3),
                        Phone("", 0.5, 0.7, 4)), 0.0, 0.7, "s.TextGrid", "phones")
    batch = utterance_tracks([bob, short], motion, 60)
    assert batch.coeffs.shape == (2, 138, motion.n_components)
    assert batch.lengths.tolist() == [138, 42]
    assert batch.mask.sum(1).tolist() == [138, 42]
    for b, t in enumerate((bob, short)):
        one = utterance_track(t, motion, 60)
        assert torch.allclose(batch.tracks[b].coeffs, one.coeffs, atol=1e-6)
        assert torch.allclose(batch.coeffs[b, :len(one.coeffs)], one.coeffs, atol=1e-6)
    assert torch.equal(batch.coeffs[1, 42:], batch.coeffs[1, 41].expand(96, -1))
    with pytest.raises(TranscriptError) as e:
        utterance_tracks([], motion, 60)
    assert "at least one" in one_line(e)
    with pytest.raises(TranscriptError) as e:
        utterance_tracks([bob, "x.TextGrid"], motion, 60)
    assert "transcripts[1]" in one_line(e)


def test_track_dtype_follows_the_motion_model(rig, bob):
    m64 = rig["motion"].to(dtype=torch.float64)
    tr = utterance_track(bob, m64, 30)
    assert tr.coeffs.dtype == torch.float64 and tr.coeffs.shape == (69, m64.n_components)


def test_synthetic_speaker_track_closes_and_opens(synth, bob):
    motion, p = synth["motion"], synth["params"]
    tr = utterance_track(bob, motion, 60, params=p)
    m = lip_metrics(motion.contours_from_coeffs(tr.coeffs), motion.axis[1])
    # bilabials −0.65 … +0.2 mm, open vowels 9 mm (probe: a bilabial target of opening +3 mm
    # gives 2.8 … 3.3 mm, fails)
    assert m["gap_mm"][middle_frames(tr, bob, "bilabial")].max() < 1.0
    assert m["gap_mm"][middle_frames(tr, bob, "open")].min() > 3.0
    w = m["width_mm"]
    assert np.median(w[middle_frames(tr, bob, "rounded")]) < 0.92 * np.median(
        w[middle_frames(tr, bob, "open")])
    with pytest.raises(TranscriptError) as e:
        utterance_track(bob, motion, 60, params="seed 1")
    assert "params" in one_line(e)


def test_synthetic_viseme_postures_carry_their_articulations(synth):
    from liptorch.sources.synth import Articulation, synth_face

    ps, p = synth["postures"], synth["params"]
    vp = viseme_postures(None, params=p)
    assert vp.expr_weights.shape == (len(VISEMES) - 1, 4)
    # each posture is the synthetic face of the articulation its weights row holds
    k = vp.names.index("viseme:rounded")
    art = Articulation.from_array(vp.expr_weights[k])
    assert art.protrusion_mm > 0 and art.spread < 0
    assert np.abs(vp.verts[k] - synth_face(p, art)[0]).max() < 1e-3  # float32 storage
    joined = append_visemes(ps, vp)
    assert joined.expr_weights.shape == (12 + len(vp.names), 4)
    assert np.array_equal(joined.expr_weights[12:], vp.expr_weights)
