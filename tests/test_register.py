"""liptorch register: units, landmark files, identity files, refusals, and registration of held-out
ICT faces (posed, in random units, noisy, holed) against their true lip contours."""
from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from liptorch.errors import ConfigError, ScanError
from liptorch.geometry.contours import UNITS
from liptorch.registration.landmarks import read_landmarks
from liptorch.registration.scan import ScanCloud, detect_units


@pytest.fixture(scope="module")
def model():
    from liptorch.sources.ict.packaged import load_packaged

    return load_packaged()


@pytest.fixture(scope="module")
def template(model):
    from liptorch.registration.template import FaceTemplate

    return FaceTemplate.from_model(model)


def _cap(radii, rng, noise=0.3):
    """The front of an ellipsoid (radii mm), noisy: a sphere or the back of a head."""
    s = trimesh.creation.icosphere(subdivisions=6, radius=1.0)
    v = s.vertices * np.asarray(radii, dtype=np.float64)
    keep = v[:, 2] > -0.2 * radii[2]
    m = trimesh.Trimesh(v, s.faces[keep[s.faces].all(1)], process=False)
    m.remove_unreferenced_vertices()
    m.vertices = m.vertices + rng.normal(0, noise, m.vertices.shape)
    return m


# ----------------------------------------------------------------------------- units
@pytest.mark.parametrize("units", ["mm", "cm", "m"])
def test_units_detected_from_a_face_sized_scan(model, units):
    v = model.face(None)[model.region_vertices("face")] / UNITS[units]
    assert detect_units(v) == units


def test_units_refused_when_no_unit_gives_a_face():
    v = np.random.default_rng(0).uniform(0, 3000, (1000, 3))  # 3 m in mm, 3 km in m
    with pytest.raises(ScanError, match="--units"):
        detect_units(v)


# ----------------------------------------------------------------------------- landmarks
def _pts(n):
    return np.arange(n * 3, dtype=np.float64).reshape(n, 3) / 10.0


def test_landmarks_npy_txt_json(tmp_path):
    pts = _pts(68)
    np.save(tmp_path / "a.npy", pts)
    (tmp_path / "a.txt").write_text("# iBUG 68\n" + "\n".join(", ".join(map(str, r)) for r in pts))
    (tmp_path / "a.json").write_text(json.dumps({"landmarks": pts.tolist()}))
    for name in ("a.npy", "a.txt", "a.json"):
        got = read_landmarks(tmp_path / name, scale=10.0)
        assert sorted(got) == list(range(68))
        np.testing.assert_allclose(got[30], pts[30] * 10.0)


def test_landmarks_51_subset_and_missing_points(tmp_path):
    pts = _pts(51)
    pts[3] = np.nan
    np.save(tmp_path / "b.npy", pts)
    got = read_landmarks(tmp_path / "b.npy")
    assert min(got) == 17 and max(got) == 67 and 20 not in got and len(got) == 50
    np.testing.assert_allclose(got[30], pts[13])


def test_landmarks_meshlab_pickpoints(tmp_path):
    pts = _pts(68)
    rows = "\n".join(f'  <point x="{x}" y="{y}" z="{z}" active="{0 if i == 5 else 1}" name="{i + 1}"/>'
                     for i, (x, y, z) in enumerate(pts))
    (tmp_path / "c.pp").write_text(f"<!DOCTYPE PickedPoints>\n<PickedPoints>\n{rows}\n</PickedPoints>\n")
    got = read_landmarks(tmp_path / "c.pp")
    assert 5 not in got and len(got) == 67
    np.testing.assert_allclose(got[67], pts[67])


@pytest.mark.parametrize("content, match", [
    (lambda p: np.save(p.with_suffix(".npy"), _pts(30)), "68 or 51"),
    (lambda p: p.with_suffix(".txt").write_text("1 2\n3 4\n"), "3 numbers"),
    (lambda p: p.with_suffix(".json").write_text("{\"x\": 1}"), "not readable"),
])
def test_landmarks_refused_in_one_line(tmp_path, content, match):
    content(tmp_path / "bad")
    path = next(tmp_path.glob("bad.*"))
    with pytest.raises(ConfigError, match=match) as exc:
        read_landmarks(path)
    assert "--landmarks" in str(exc.value) and "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- refusals
def test_too_few_points_refused():
    with pytest.raises(ScanError, match="at least 500 vertices"):
        ScanCloud.from_mesh(trimesh.creation.icosphere(subdivisions=2, radius=100.0))


@pytest.mark.slow
@pytest.mark.parametrize("radii", [(100, 100, 100), (75, 95, 90)], ids=["sphere", "back_of_head"])
def test_not_a_face_refused(template, radii):
    from liptorch.registration.register import register_scan

    scan = ScanCloud.from_mesh(_cap(radii, np.random.default_rng(1)))
    with pytest.raises(ScanError, match="expected a") as exc:
        register_scan(scan, template)
    assert "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- registration
@pytest.mark.slow
def test_registration_recovers_the_true_contours(model, template):
    """A held-out ICT face (identity N(0, 1), a mild mouth expression, yaw/pitch within range,
    random translation and units, 0.15 mm range noise, three holes): its registered contours
    lie within the acceptance (mean 0.6 mm, p95 1.5 mm) of the true lip paths."""
    from liptorch.registration.lipcontours import registered_contours
    from liptorch.registration.register import register_scan
    from liptorch.registration.synthetic import contour_distances, posed_ict_scan

    held = posed_ict_scan(model, np.random.default_rng(7), units="m")
    scan = ScanCloud.from_mesh(trimesh.Trimesh(np.asarray(held.mesh.vertices) * UNITS["m"],
                                               held.mesh.faces, process=False))
    reg = register_scan(scan, template)
    d = contour_distances(registered_contours(reg, scan), held.truth)
    assert d.mean() < 0.6 and np.percentile(d, 95) < 1.5, (d.mean(), np.percentile(d, 95))
    # the pose itself: within a degree and a millimetre of the drawn one
    assert np.degrees(np.arccos(np.clip((np.trace(reg.pose.R.T @ held.pose.R) - 1) / 2, -1, 1))) < 1.0
    nose = template.neutral[template.nose]
    assert np.linalg.norm(reg.pose.apply(nose) - held.pose.apply(nose)) < 1.5


@pytest.mark.slow
def test_register_cli_writes_what_fit_and_postures_read(tmp_path, model):
    """The CLI on a scan in cm: four files; contours.json in the scan's units loads as contours
    in mm; identity.json reads back; a sphere is refused in one line with no output."""
    from liptorch.cli import main
    from liptorch.geometry.contours import load_contours
    from liptorch.registration.files import read_identity
    from liptorch.registration.synthetic import posed_ict_scan

    held = posed_ict_scan(model, np.random.default_rng(3), units="cm")
    held.mesh.export(tmp_path / "scan.ply")
    assert main(["register", str(tmp_path / "scan.ply"), "-o", str(tmp_path / "reg")]) == 0
    names = sorted(p.name for p in (tmp_path / "reg").iterdir())
    assert names == ["contours.json", "face.ply", "identity.json", "register.json"]
    doc = json.loads((tmp_path / "reg" / "contours.json").read_text())
    assert doc["units"] == "cm"
    c = load_contours(tmp_path / "reg" / "contours.json")
    true_corner = held.truth["outer_upper"][0]
    assert np.linalg.norm(c.outer_upper[0].numpy() - true_corner) < 1.5
    ident = read_identity(tmp_path / "reg" / "identity.json", model)
    assert ident.units == "cm" and np.isfinite(ident.identity).all()
    rep = json.loads((tmp_path / "reg" / "register.json").read_text())
    assert set(rep["regions"]) == {"lips", "nose", "eyes", "rest"} and rep["time_s"] > 0

    _cap((100, 100, 100), np.random.default_rng(2)).export(tmp_path / "sphere.ply")
    assert main(["register", str(tmp_path / "sphere.ply"), "-o", str(tmp_path / "sph")]) != 0
    assert not (tmp_path / "sph").exists() or not any((tmp_path / "sph").iterdir())


@pytest.mark.slow
def test_postures_and_fit_run_on_the_registered_talker(tmp_path, model):
    """register → fit (the scan's units read from contours.json) → postures --identity-file: the
    posture set lives in the scan's frame: its neutral face plus the registered expression is
    face.ply (scan units → mm), and fit's residual on the scan is small."""
    from liptorch.cli import main
    from liptorch.io.postureset import load_postures
    from liptorch.registration.synthetic import posed_ict_scan

    held = posed_ict_scan(model, np.random.default_rng(5), units="cm")
    held.mesh.export(tmp_path / "scan.ply")
    reg = tmp_path / "reg"
    assert main(["register", str(tmp_path / "scan.ply"), "-o", str(reg)]) == 0
    assert main(["fit", "--scan", str(tmp_path / "scan.ply"), "--contours", str(reg / "contours.json"),
                 "--report", str(tmp_path / "fit.json"), "-o", str(tmp_path / "speaker.pt")]) == 0
    assert json.loads((tmp_path / "fit.json").read_text())["residual_rms_mm_median"] < 0.3
    assert main(["postures", "--identity-file", str(reg / "identity.json"), "--count", "4",
                 "-o", str(tmp_path / "postures.npz")]) == 0
    ps = load_postures(tmp_path / "postures.npz")
    e = np.asarray(json.loads((reg / "identity.json").read_text())["expression"])
    face = np.asarray(trimesh.load(reg / "face.ply", process=False).vertices) * UNITS["cm"]
    posed = ps.neutral[:model.n_vertices] + np.tensordot(e, ps.expression_modes[:, :model.n_vertices], 1)
    np.testing.assert_allclose(posed, face, atol=0.02)
    # the axis is the contour file's
    doc = json.loads((reg / "contours.json").read_text())
    np.testing.assert_allclose(ps.axis[1], doc["axis"]["direction"], atol=1e-6)


@pytest.mark.slow
def test_registration_with_a_51_point_landmark_file(tmp_path, model):
    """--landmarks: the 51-point iBUG subset of the true face as .txt (scan units) is used (the
    report lists it) and the contours stay within the acceptance."""
    from liptorch.registration.pipeline import register_file
    from liptorch.registration.synthetic import contour_distances, posed_ict_scan

    held = posed_ict_scan(model, np.random.default_rng(11), units="m")
    held.mesh.export(tmp_path / "scan.ply")
    full = model.faces_from_weights(model.expression_vector(held.expressions)[None], held.identity)[0]
    lm = held.pose.apply(full[model.landmarks68[17:]]) / UNITS["m"]
    np.savetxt(tmp_path / "lm.txt", lm)
    res = register_file(tmp_path / "scan.ply", model, landmarks_path=tmp_path / "lm.txt")
    assert res.report["landmarks_used"] == list(range(17, 68))
    found = {k: np.asarray(res.contours[k]) * UNITS["m"] for k in held.truth}
    d = contour_distances(found, held.truth)
    assert d.mean() < 0.6 and np.percentile(d, 95) < 1.5, (d.mean(), np.percentile(d, 95))
