"""The built-in synthetic speaker: exact ground truth, contours, texture, files."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.interpolate import make_lsq_spline
from scipy.spatial import cKDTree

from liptorch.errors import ConfigError
from liptorch.sources.scanner import ScanSettings, virtual_scan
from liptorch.sources.synth import SpeakerParams, SynthSpeaker, default_scan_settings, make_speaker, write_speaker


@pytest.fixture(scope="module")
def speaker() -> SynthSpeaker:
    return make_speaker(SpeakerParams.from_seed(0))


@pytest.fixture(scope="module")
def tree(speaker) -> cKDTree:
    return cKDTree(speaker.gt.vertices)


def _cyl(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 3) world → r, θ, z about the y axis with θ = 0 toward +z."""
    p = np.asarray(p, dtype=np.float64)
    return np.hypot(p[:, 0], p[:, 2]), np.arctan2(p[:, 0], p[:, 2]), p[:, 1]


def _contour(speaker, key) -> np.ndarray:
    return np.asarray(speaker.contours[key], dtype=np.float64)


def _mouth_region_check(speaker, points: np.ndarray, tol: float) -> tuple[int, int]:
    """(points behind the margin that are not on the back wall, points on the back wall)."""
    r, th, z = _cyl(points)
    lo, hi = speaker.corner_theta
    sel = (th > lo) & (th < hi)
    hs = speaker.contour_heights(th[sel])
    sel[sel] = (z[sel] < hs["outer_upper"]) & (z[sel] > hs["outer_lower"])  # the lip band
    margin, wall = speaker.margin_r(th[sel]), speaker.back_wall_r(th[sel])
    behind = r[sel] < margin - tol
    on_wall = r[sel] <= wall + tol
    return int((behind & ~on_wall).sum()), int(on_wall.sum())


# --------------------------------------------------------------------------- parameters
def test_params_from_seed():
    p0 = SpeakerParams.from_seed(0)
    assert p0 == SpeakerParams()
    assert 2.0 <= p0.opening_mm <= 4.0
    assert SpeakerParams.from_seed(5) == SpeakerParams.from_seed(5)
    draws = [SpeakerParams.from_seed(s) for s in range(1, 60)]
    assert len({p.mouth_width_mm for p in draws}) == len(draws)
    for p in draws:
        assert 45 <= p.mouth_width_mm <= 58 and 75 <= p.head_radius_mm <= 90
        assert 6 <= p.upper_lip_height_mm <= 10 and 8 <= p.lower_lip_height_mm <= 12
        assert 2 <= p.upper_lip_protrusion_mm <= 6 and 2 <= p.lower_lip_protrusion_mm <= 6
        assert 0 <= p.bow_depth_mm <= 2.5 and 0 <= p.opening_mm <= 12
    closed = [p for p in draws if p.opening_mm == 0]
    assert 0 < len(closed) < len(draws) // 2


@pytest.mark.parametrize("kwargs, word", [
    ({"mouth_width_mm": -1.0}, "mouth_width_mm"),
    ({"opening_mm": float("nan")}, "opening_mm"),
    ({"upper_exponent": 1.5}, "upper_exponent"),
    ({"seed": -3}, "seed"),
    ({"head_radius_mm": "big"}, "head_radius_mm"),
])
def test_params_validation(kwargs, word):
    with pytest.raises(ConfigError, match=word) as info:
        SpeakerParams(**kwargs)
    assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match="seed"):
        SpeakerParams.from_seed(-1)


# --------------------------------------------------------------------------- geometry
def test_make_speaker_deterministic(speaker):
    again = make_speaker(SpeakerParams.from_seed(0))
    np.testing.assert_array_equal(again.gt.vertices, speaker.gt.vertices)
    np.testing.assert_array_equal(again.gt.faces, speaker.gt.faces)
    assert again.contours == speaker.contours
    np.testing.assert_array_equal(again.texture, speaker.texture)
    other = make_speaker(SpeakerParams.from_seed(1))
    assert other.contours["outer_upper"] != speaker.contours["outer_upper"]


def test_gt_mesh_is_clean(speaker):
    gt = speaker.gt
    assert gt.is_winding_consistent
    assert np.isfinite(gt.vertices).all()
    assert len(np.unique(gt.faces)) == len(gt.vertices)
    assert (gt.area_faces > 0).all()
    # the face (away from the lips) faces away from the axis
    face_only = ~(speaker.lip_mask | speaker.cavity_mask)[gt.faces].any(1)
    c = gt.triangles_center[face_only]
    radial = c * [1, 0, 1] / np.linalg.norm(c * [1, 0, 1], axis=1, keepdims=True)
    assert (np.einsum("ij,ij->i", gt.face_normals[face_only], radial) > 0).mean() > 0.999
    # masks
    assert speaker.lip_mask.shape == speaker.lip_inside_mask.shape == (len(gt.vertices),)
    assert not (speaker.lip_inside_mask & ~speaker.lip_mask).any()
    assert not (speaker.cavity_mask & speaker.lip_mask).any()
    assert speaker.lip_inside_mask.sum() > 1000 and speaker.cavity_mask.sum() > 1000


def test_outer_corners_coincide(speaker):
    for seed in (0, 1, 2, 3):
        sp = speaker if seed == 0 else make_speaker(SpeakerParams.from_seed(seed))
        ou, ol = _contour(sp, "outer_upper"), _contour(sp, "outer_lower")
        iu, il = _contour(sp, "inner_upper"), _contour(sp, "inner_lower")
        assert 40 <= len(ou) <= 80 and len(ou) == len(ol) and 40 <= len(iu) <= 80
        np.testing.assert_array_equal(ou[[0, -1]], ol[[0, -1]])
        np.testing.assert_array_equal(iu[[0, -1]], il[[0, -1]])
        assert ou[0, 0] < 0 < ou[-1, 0]  # right corner (−x) first
        assert np.all(np.diff(_cyl(ou)[1]) > 0) and np.all(np.diff(_cyl(iu)[1]) > 0)


def test_contour_file_format(speaker):
    doc = json.loads(json.dumps(speaker.contours))
    assert doc["format"] == "liptorch-contours/1" and doc["units"] == "mm"
    assert doc["axis"] == {"origin": [0.0, 0.0, 0.0], "direction": [0.0, 1.0, 0.0], "front": [0.0, 0.0, 1.0]}
    assert set(doc["texture"]) == {"theta_range_deg", "z_range_mm"}
    assert doc["texture"] == speaker.texture_map
    from liptorch.geometry.contours import contours_from_dict

    contours_from_dict(doc)  # passes the loader's own validation


def test_contours_on_gt(speaker, tree):
    for key in ("outer_upper", "outer_lower"):
        d, _ = tree.query(_contour(speaker, key))
        assert d.max() < 1e-3, key  # a mesh vertex: the distance to the surface is even smaller
    for true in (speaker.true_inner_upper, speaker.true_inner_lower):
        d, _ = tree.query(true)
        assert d.max() < 1e-9
    # the true margins are lip vertices, not inside ones
    _, idx = tree.query(speaker.true_inner_upper)
    assert speaker.lip_mask[idx].all() and not speaker.lip_inside_mask[idx].any()


def test_inner_contour_noise_is_mostly_in_depth(speaker):
    for key, true in (("inner_upper", speaker.true_inner_upper), ("inner_lower", speaker.true_inner_lower)):
        noisy = _contour(speaker, key)
        rn, tn, zn = _cyl(noisy)
        rt, tt, zt = _cyl(true)
        dr, dtz = rn - rt, np.hypot((tn - tt) * rt, zn - zt)
        assert 0.4 < np.std(dr) < 1.1
        assert np.sqrt(np.mean(dtz ** 2)) < 0.25
        assert np.abs(dr).mean() > 3 * np.abs(dtz).mean()


@pytest.mark.parametrize("seed", [0, 1, 2, 6])
def test_inner_contour_inside_outer(seed, speaker):
    sp = speaker if seed == 0 else make_speaker(SpeakerParams.from_seed(seed))
    _, tou, zou = _cyl(_contour(sp, "outer_upper"))
    _, tol, zol = _cyl(_contour(sp, "outer_lower"))
    for pts in (sp.true_inner_upper, sp.true_inner_lower, _contour(sp, "inner_upper"), _contour(sp, "inner_lower")):
        _, th, z = _cyl(pts)
        assert th.min() > tou[0] and th.max() < tou[-1]
        assert (z < np.interp(th, tou, zou)).all() and (z > np.interp(th, tol, zol)).all()
    _, _, ziu = _cyl(_contour(sp, "inner_upper"))
    _, _, zil = _cyl(_contour(sp, "inner_lower"))
    assert (ziu >= zil).all()


def test_speakers_vary_and_width_in_range():
    widths, openings = [], []
    for seed in range(8):
        sp = make_speaker(SpeakerParams.from_seed(seed))
        ou = _contour(sp, "outer_upper")
        w = float(np.linalg.norm(ou[-1] - ou[0]))
        assert w == pytest.approx(sp.params.mouth_width_mm, abs=1e-5)
        assert 45 <= w <= 58
        widths.append(w)
        openings.append(float(np.max(sp.true_inner_upper[:, 1] - sp.true_inner_lower[:, 1])))
    assert np.ptp(widths) > 2.0
    assert min(openings) == pytest.approx(0.0, abs=1e-9)  # seed 1 is closed: the lips touch
    assert max(openings) > 5.0


def test_closed_lips_touch():
    seed = next(k for k in range(1, 50) if SpeakerParams.from_seed(k).opening_mm == 0)
    sp = make_speaker(SpeakerParams.from_seed(seed))
    np.testing.assert_allclose(sp.true_inner_upper, sp.true_inner_lower, atol=1e-9)


def test_lip_inside_is_deep(speaker):
    v = speaker.gt.vertices
    r, th, _ = _cyl(v)
    ou = _contour(speaker, "outer_upper")
    r_outer = np.interp(0.0, _cyl(ou)[1], _cyl(ou)[0])
    middle = speaker.lip_inside_mask & (np.abs(th) < 0.02)
    assert r_outer - r[middle].min() > 8.0
    for lip in ("upper", "lower"):
        prof = speaker.true_profile(lip, 0.0, 50)
        pr, _, _ = _cyl(prof)
        assert prof.shape == (50, 3)
        assert pr[0] - pr[-1] > 8.0  # from the outer contour to the deepest point
        outer = _contour(speaker, f"outer_{lip}")
        assert np.linalg.norm(prof[0] - outer[len(outer) // 2]) < 1e-6  # starts on the outer contour


def test_lips_do_not_cross(speaker):
    for th in np.linspace(*speaker.corner_theta, 41)[1:-1]:
        hs = speaker.contour_heights(np.array([th]))
        up = speaker.true_profile("upper", th, 300)[:, 1]
        lo = speaker.true_profile("lower", th, 300)[:, 1]
        gap = np.nan_to_num(hs["inner_upper"][0] - hs["inner_lower"][0])
        assert lo.max() <= up.min() + 1e-9
        assert up.min() - lo.max() == pytest.approx(gap, abs=0.02)


def test_profile_is_not_a_cubic_bspline(speaker):
    for lip in ("upper", "lower"):
        for th in (0.0, 0.15):
            p = speaker.true_profile(lip, th, 200)
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
            s /= s[-1]
            knots = np.r_[[0.0] * 4, 0.5, [1.0] * 4]  # clamped cubic, 5 control points
            fit = make_lsq_spline(s, p, knots, k=3)
            assert np.abs(fit(s) - p).max() > 1e-3 * 50  # misses by far more than 1e-3 mm


def test_true_profile_validation(speaker):
    with pytest.raises(ConfigError, match="lip"):
        speaker.true_profile("middle", 0.0)
    with pytest.raises(ConfigError, match="theta"):
        speaker.true_profile("upper", 1.0)
    with pytest.raises(ConfigError, match="n"):
        speaker.true_profile("upper", 0.0, n=1)


# --------------------------------------------------------------------------- texture
def test_texture(speaker):
    tex, tm = speaker.texture, speaker.texture_map
    assert tex.dtype == np.uint8 and tex.ndim == 3 and tex.shape[2] == 3
    H, W = tex.shape[:2]

    def pixel(theta_deg, z):
        lo, hi = tm["theta_range_deg"]
        zlo, zhi = tm["z_range_mm"]
        u, v = (theta_deg - lo) / (hi - lo), (z - zlo) / (zhi - zlo)
        return tex[int((1 - v) * H), int(u * W)].astype(float)

    hs = speaker.contour_heights(np.array([0.0]))
    lip = pixel(0.0, 0.5 * (hs["outer_upper"][0] + hs["inner_upper"][0]))
    skin = pixel(5.0, 18.0)
    mouth = pixel(0.0, 0.5 * (hs["inner_upper"][0] + hs["inner_lower"][0]))
    assert lip[0] / lip[1] > 1.5 * skin[0] / skin[1]  # the lips are redder
    assert mouth.sum() < 0.4 * skin.sum()  # the opening is dark
    assert skin.min() > 100


# --------------------------------------------------------------------------- scans and files
def test_scan_sees_no_inner_lip(speaker):
    s = ScanSettings(noise_mm=0.0, dtheta_deg=0.7, dz_mm=0.3, theta_range_deg=(-20, 20), z_range_mm=(-20, 20))
    pts = virtual_scan(speaker.gt, s).points().reshape(-1, 3)
    pts = pts[~np.isnan(pts).any(1)]
    hidden, wall = _mouth_region_check(speaker, pts, tol=0.05)
    assert hidden == 0
    assert wall > 50  # seen through the 3 mm opening
    # the check does see the hidden inner lip when it is there
    assert _mouth_region_check(speaker, speaker.gt.vertices[speaker.lip_inside_mask], tol=0.05)[0] > 1000
    seed = next(k for k in range(1, 50) if SpeakerParams.from_seed(k).opening_mm == 0)
    closed = make_speaker(SpeakerParams.from_seed(seed))
    pts = virtual_scan(closed.gt, s).points().reshape(-1, 3)
    assert _mouth_region_check(closed, pts[~np.isnan(pts).any(1)], tol=0.05) == (0, 0)


def test_write_speaker(tmp_path, speaker):
    paths = write_speaker(speaker, tmp_path / "a")
    assert set(paths) == {"scan", "gt", "contours", "texture"}
    assert all(p.exists() and p.parent == tmp_path / "a" for p in paths.values())
    assert not list((tmp_path / "a").glob(".*tmp*"))
    scan = trimesh.load(paths["scan"], process=False)
    gt = trimesh.load(paths["gt"], process=False)
    assert len(gt.vertices) == len(speaker.gt.vertices)
    np.testing.assert_allclose(gt.vertices, speaker.gt.vertices, rtol=0, atol=1e-4)  # PLY stores float32
    # the scan: the default 0.1 mm noise, nothing seen behind the lip margins but the back wall
    hidden, wall = _mouth_region_check(speaker, scan.vertices, tol=0.6)
    assert hidden == 0 and wall > 20
    d, _ = cKDTree(speaker.gt.vertices).query(scan.vertices)
    assert np.median(d) < 1.0
    from liptorch.geometry.contours import load_contours

    load_contours(paths["contours"])
    from PIL import Image

    assert np.asarray(Image.open(paths["texture"])).shape == speaker.texture.shape
    # same seed, same bytes
    again = write_speaker(make_speaker(SpeakerParams.from_seed(0)), tmp_path / "b")
    for k in paths:
        assert paths[k].read_bytes() == again[k].read_bytes(), k


def test_write_speaker_settings(tmp_path, speaker):
    s = default_scan_settings(speaker, noise_mm=0.0)
    assert s.dtheta_deg == 0.7 and s.dz_mm == 0.6 and s.seed == speaker.params.seed
    small = ScanSettings(dtheta_deg=2.0, dz_mm=2.0, theta_range_deg=(-30, 30), z_range_mm=(-20, 20), noise_mm=0.3)
    paths = write_speaker(speaker, tmp_path, scan_settings=small, noise_mm=0.0)
    scan = trimesh.load(paths["scan"], process=False)
    assert len(scan.vertices) <= 31 * 21
    with pytest.raises(ConfigError, match="speaker"):
        write_speaker("speaker", tmp_path)
