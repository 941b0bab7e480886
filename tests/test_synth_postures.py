"""Articulated synthetic speaker: fixed topology, posture sets, the syllable track."""
from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import torch

from liptorch.errors import ConfigError
from liptorch.motion.pca import fit_motion
from liptorch.io.postureset import PATH_KEYS, check_paths, load_postures, save_postures
from liptorch.sources.synth import (
    ARTICULATION_NAMES, Articulation, SpeakerParams, articulation_faces, make_speaker, synth_face, synth_postures, syllable_track,
)
from liptorch.sources.synth.syllables import CONSONANTS

ARTS = [
    Articulation(),
    Articulation(opening_mm=-2.0),
    Articulation(opening_mm=-1.0, spread=0.1, protrusion_mm=2.0, jaw_mm=0.5),
    Articulation(opening_mm=0.5, spread=-0.15, protrusion_mm=4.0, jaw_mm=0.3),
    Articulation(opening_mm=4.0, spread=0.15, jaw_mm=1.5),
    Articulation(opening_mm=11.0, jaw_mm=5.5),
    Articulation(opening_mm=15.0, spread=-0.05, protrusion_mm=1.0, jaw_mm=11.0),
]


@pytest.fixture(scope="module")
def params() -> SpeakerParams:
    return SpeakerParams.from_seed(0)


def _middle(verts, path) -> int:
    """Index (into the path) of the path vertex at the middle of the mouth (x = 0)."""
    return int(np.argmin(np.abs(verts[path, 0])))


# --------------------------------------------------------------------------- topology
@pytest.mark.parametrize("seed", [0, 3])
def test_topology_fixed_across_articulations(seed):
    p = SpeakerParams.from_seed(seed)
    v0, f0, paths0, axis0 = synth_face(p, Articulation.from_params(p))
    sp = make_speaker(p)
    np.testing.assert_array_equal(v0, sp.gt.vertices)  # make_speaker is the speaker's own articulation
    np.testing.assert_array_equal(f0, sp.gt.faces)
    np.testing.assert_array_equal(axis0, [[0, 0, 0], [0, 1, 0], [0, 0, 1]])
    for art in ARTS:
        v, f, paths, axis = synth_face(p, art)
        assert v.shape == v0.shape and v.dtype == np.float64 and np.isfinite(v).all()
        np.testing.assert_array_equal(f, f0)
        for k in PATH_KEYS:
            np.testing.assert_array_equal(paths[k], paths0[k])
        np.testing.assert_array_equal(axis, axis0)
    posed = make_speaker(p, ARTS[5])  # a posed speaker has the same mesh as synth_face
    np.testing.assert_array_equal(posed.gt.vertices, synth_face(p, ARTS[5])[0])
    assert posed.gt.is_winding_consistent


def test_topology_same_for_all_speakers():
    faces = [synth_face(SpeakerParams.from_seed(s), Articulation())[1] for s in (0, 1, 2)]
    assert all(np.array_equal(faces[0], f) for f in faces[1:])


def test_paths_valid(params):
    sp = make_speaker(params)
    v, f, paths, _ = synth_face(params, Articulation.from_params(params))
    checked = check_paths("synth", paths, len(v))  # validates the shared outer corners too
    ou, ol, iu, il = (checked[k] for k in PATH_KEYS)
    assert ou[0] == ol[0] and ou[-1] == ol[-1]
    assert iu[0] == il[0] and iu[-1] == il[-1]
    assert len(ou) == len(ol) and len(iu) == len(il) and 40 <= len(iu) <= 80
    for path in checked.values():  # right corner (−x) → left corner, strictly
        theta = np.arctan2(v[path, 0], v[path, 2])
        assert np.all(np.diff(theta) > 0)
        assert sp.lip_mask[path].all() and not sp.lip_inside_mask[path].any()
    # the paths are the contours of make_speaker: outer = vermilion border, inner = lip margin
    np.testing.assert_allclose(v[ou], sp.contours["outer_upper"], atol=1e-6)
    np.testing.assert_allclose(v[ol], sp.contours["outer_lower"], atol=1e-6)
    np.testing.assert_array_equal(v[iu], sp.true_inner_upper)
    np.testing.assert_allclose(v[il], sp.true_inner_lower, atol=1e-9)  # the inner corners: the upper vertex
    # every path vertex is used by a triangle
    assert np.isin(np.concatenate(list(checked.values())), f).all()


# --------------------------------------------------------------------------- geometry
@pytest.mark.parametrize("art", ARTS + [Articulation(opening_mm=o, jaw_mm=j) for o, j in ((-0.5, 0), (2.0, 0), (6, 8))],
                         ids=lambda a: f"o{a.opening_mm:g}_s{a.spread:g}_p{a.protrusion_mm:g}_j{a.jaw_mm:g}")
def test_opening_on_mesh(params, art):
    v, f, paths, _ = synth_face(params, art)
    iu, il = v[paths["inner_upper"]], v[paths["inner_lower"]]
    mid = _middle(v, paths["inner_upper"])
    assert abs(iu[mid, 0]) < 1e-9
    gap = iu[mid, 1] - il[mid, 1]
    if art.opening_mm >= 0:
        assert gap == pytest.approx(art.opening_mm, abs=0.3)
        assert (iu[:, 1] >= il[:, 1] - 1e-9).all()  # the margins never cross
    else:  # pressed: the upper margin lies below the lower one by |opening|
        assert -gap == pytest.approx(-art.opening_mm, abs=0.3)
    # the margins share their depth (closed lips touch), the middle margins lie in front of the axis
    np.testing.assert_allclose(np.hypot(iu[:, 0], iu[:, 2]), np.hypot(il[:, 0], il[:, 2]), atol=1e-9)
    # width: corner to corner
    ou = v[paths["outer_upper"]]
    width = float(np.linalg.norm(ou[-1] - ou[0]))
    assert width == pytest.approx(params.mouth_width_mm * (1 + art.spread), abs=0.05)
    # no degenerate triangles
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert area.min() > 0


def test_articulation_effects(params):
    def mid_points(art):
        v, _, paths, _ = synth_face(params, art)
        return {k: v[paths[k][_middle(v, paths[k])]] for k in PATH_KEYS}, v

    base, v_base = mid_points(Articulation(opening_mm=2.0, jaw_mm=1.0))
    pushed, _ = mid_points(Articulation(opening_mm=2.0, jaw_mm=1.0, protrusion_mm=3.0))
    for k in PATH_KEYS:  # the protrusion pushes the borders and margins forward by about its size
        assert 2.5 < pushed[k][2] - base[k][2] < 4.0, k
    jaw, v_jaw = mid_points(Articulation(opening_mm=2.0, jaw_mm=9.0))
    for k in ("inner_lower", "inner_upper", "outer_lower"):  # the lower lip and the margins drop
        assert jaw[k][1] - base[k][1] == pytest.approx(-8.0, abs=1e-6), k

    def chin_tip(v):  # the most forward point of the chin in the middle
        sel = np.flatnonzero((np.abs(v[:, 0]) < 1.0) & (v[:, 1] < -25) & (v[:, 1] > -60))
        return v[sel[np.argmax(v[sel, 2])]]

    drop = chin_tip(v_jaw) - chin_tip(v_base)
    assert -8.5 < drop[1] < -6.5 and abs(drop[2]) < 0.2  # the chin moves down with the jaw

    def profile(v, lo, hi):  # the middle column's face between heights lo and hi: z at 1 mm steps
        col = v[(v[:, 0] == 0.0) & (v[:, 1] > lo - 2) & (v[:, 1] < hi + 2)]
        col = col[np.argsort(col[:, 1])]
        return np.interp(np.arange(lo, hi), col[:, 1], col[:, 2])

    # the nose and forehead stay (their vertices may slide along the surface)
    np.testing.assert_allclose(profile(v_jaw, 30, 95), profile(v_base, 30, 95), atol=0.05)


def test_articulation_validation(params):
    for kwargs, word in (({"opening_mm": 30.0}, "opening_mm"), ({"spread": "wide"}, "spread"),
                         ({"jaw_mm": -1.0}, "jaw_mm"), ({"protrusion_mm": float("nan")}, "protrusion_mm"),
                         ({"opening_mm": True}, "opening_mm")):
        with pytest.raises(ConfigError, match=word) as info:
            Articulation(**kwargs)
        assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match="art"):
        synth_face(params, {"opening_mm": 1.0})
    with pytest.raises(ConfigError, match="params"):
        synth_face("seed 0", Articulation())
    with pytest.raises(ConfigError, match=r"articulations\[1\]"):
        articulation_faces(params, [Articulation(), 3.0])
    assert Articulation.from_array(ARTS[2].as_array()) == ARTS[2]
    assert Articulation.from_params(params) == Articulation(opening_mm=params.opening_mm,
                                                            jaw_mm=params.opening_mm / 2)


# --------------------------------------------------------------------------- posture sets
def test_synth_postures_round_trip(tmp_path, params):
    ps = synth_postures(0, 6)
    assert ps.verts.shape == (6, len(make_speaker(params).gt.vertices), 3) and ps.verts.dtype == np.float32
    np.testing.assert_array_equal(ps.verts[0], make_speaker(params).gt.vertices.astype(np.float32))
    assert ps.expr_weights.shape == (6, len(ARTICULATION_NAMES))
    np.testing.assert_array_equal(ps.expr_weights[0], Articulation.from_params(params).as_array().astype(np.float32))
    for row, verts in zip(ps.expr_weights[1:], ps.verts[1:]):  # each row is the posture's articulation
        np.testing.assert_allclose(verts, synth_face(params, Articulation.from_array(row))[0], atol=1e-3)
    assert not ps.has_expression_modes and ps.expression_names == []
    assert ps.face_region == (0, ps.n_vertices)
    again = synth_postures(0, 6)
    np.testing.assert_array_equal(again.verts, ps.verts)
    assert not np.array_equal(synth_postures(0, 6, rng_seed=5).expr_weights, ps.expr_weights)
    path = save_postures(ps, tmp_path / "postures.npz")
    back = load_postures(path)
    for name in ("verts", "faces", "axis", "expr_weights", *PATH_KEYS):
        np.testing.assert_array_equal(getattr(back, name), getattr(ps, name), err_msg=name)
    assert back.face_region == ps.face_region and back.regions == ps.regions
    with pytest.raises(ConfigError, match="count"):
        synth_postures(0, 0)
    with pytest.raises(ConfigError, match="rng_seed"):
        synth_postures(0, 3, rng_seed=-1)


def test_postures_cover_the_space():
    w = synth_postures(1, 60).expr_weights[1:]
    opening, spread, protrusion, jaw = w.T
    assert opening.min() < -1.0 and opening.max() > 10.0 and (opening < 0).sum() >= 5
    assert spread.min() < -0.1 and spread.max() > 0.1
    assert protrusion.max() > 3.0 and jaw.max() > 5.0 and (jaw >= 0).all()


@pytest.mark.slow
def test_motion_reconstructs_syllable_track(params):
    ps = synth_postures(0, 40)
    model = fit_motion(ps, 8)
    arts, _, _ = syllable_track("ba mi pu mo pe", params=params)
    faces = articulation_faces(params, arts)
    rec = model.contours_from_coeffs(model.project(torch.from_numpy(faces)))
    for k in PATH_KEYS:
        err = (rec[k].numpy() - faces[:, ps.paths[k]]).reshape(-1, 3)
        assert np.linalg.norm(err, axis=1).max() < 1.0, k


# --------------------------------------------------------------------------- the syllable track
def test_syllable_track(params):
    arts, times, bursts = syllable_track("ba ma pa", fps=Fraction(30), params=params)
    arts2, times2, bursts2 = syllable_track("ba ma pa", fps=30, params=params)
    assert arts == arts2 and bursts == bursts2
    np.testing.assert_array_equal(times, times2)
    duration = 0.3 + 3 * 0.4 + 0.3
    assert len(arts) == len(times) == int(np.ceil(duration * 30 - 1e-9))
    np.testing.assert_allclose(times, np.arange(len(times)) / 30)
    opening = np.array([a.opening_mm for a in arts])
    rest = Articulation.from_params(params)
    assert arts[0] == rest and arts[-1] == rest
    assert (opening[times < 0.3] == rest.opening_mm).all()  # silence at the start
    assert len(bursts) == 3
    last_stop = 0.0
    for (start, stop), c in zip(bursts, "bmp"):
        assert last_stop < start < stop and stop - start > 0.08
        before = (times > start - 0.16) & (times < start)
        assert before.any() and opening[before].min() <= 0  # a closure right before the burst
        closed = times[before][opening[before] <= 0]
        assert start - closed.max() < 0.06  # the burst right after the closure
        during = (times > start + 0.02) & (times < stop)
        assert (opening[during] > 2.0).all()  # the mouth is open for the vowel
        last_stop = stop
    # the closures are pressed, p and b more than m
    assert CONSONANTS["p"][0] < CONSONANTS["b"][0] < CONSONANTS["m"][0] < 0
    closures = [opening[(times > s - 0.16) & (times < s)].min() for s, _ in bursts]
    assert closures[1] > closures[0] and closures[1] > closures[2]
    # vowels: a open, i spread, u protruded
    arts_v, times_v, bursts_v = syllable_track("bi pu", params=params)
    mid = [arts_v[int(np.argmin(np.abs(times_v - 0.5 * (s + e))))] for s, e in bursts_v]
    assert mid[0].spread > 0.05 and 3.0 <= mid[0].opening_mm <= 5.0
    assert mid[1].protrusion_mm > 2.0 and mid[1].spread < 0
    assert max(a.opening_mm for a in arts) == pytest.approx(11.0, abs=1.0)


def test_syllable_track_options(params):
    arts, times, _ = syllable_track("pa", fps="30000/1001", params=params, syllable_s=0.5)
    assert len(arts) == int(np.ceil(1.1 * 30000 / 1001))
    np.testing.assert_allclose(times[1], 1001 / 30000)
    for text in ("ka", "bab", "", 3):
        with pytest.raises(ConfigError, match="text"):
            syllable_track(text)
    with pytest.raises(ConfigError, match="syllable_s"):
        syllable_track("ba", syllable_s=0.1)
    with pytest.raises(ConfigError, match="fps"):
        syllable_track("ba", fps=-5)


def test_articulation_faces_batched_equals_single(params):
    arts, _, _ = syllable_track("ba", params=params)
    articulation_faces(params, arts[:2])  # warm the cached topology
    faces = articulation_faces(params, arts)
    assert faces.shape == (len(arts), len(synth_face(params, arts[0])[0]), 3) and faces.dtype == np.float32
    np.testing.assert_allclose(faces[5], synth_face(params, arts[5])[0], atol=1e-4)
