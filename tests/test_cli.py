"""The issue-2 commands end to end through liptorch.cli.main."""
import json

import numpy as np
import pytest
import trimesh

from liptorch.cli import main
from liptorch.io.meshes import read_lip_ply

from conftest import require_ict


@pytest.mark.slow
def test_lips_ply_and_obj(tmp_path, contours_doc, capsys):
    c = tmp_path / "c.json"
    c.write_text(json.dumps(contours_doc))
    assert main(["lips", "--contours", str(c), "-o", str(tmp_path / "lips.ply")]) == 0
    a = read_lip_ply(tmp_path / "lips.ply")
    assert a["verts"].shape == (992, 3) and a["faces"].shape == (1860, 3)
    assert set(np.unique(a["lip"])) == {0, 1} and a["t"].min() == 0 and a["t"].max() == pytest.approx(1)
    assert main(["lips", "--contours", str(c), "--stage", "basic", "--depth-mm", "15", "-o", str(tmp_path / "lips.obj")]) == 0
    text = (tmp_path / "lips.obj").read_text()
    assert text.count("\nvt ") == 992 and text.count("\nf ") == 1860
    assert "wrote" in capsys.readouterr().out


def test_lips_refuses_bad_input_with_one_line(tmp_path, contours_doc, capsys):
    doc = dict(contours_doc, outer_lower=contours_doc["outer_lower"][:2])
    c = tmp_path / "c.json"
    c.write_text(json.dumps(doc))
    assert main(["lips", "--contours", str(c), "-o", str(tmp_path / "x.ply")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: outer_lower: expected at least 3 points") and err.count("\n") == 1
    assert not (tmp_path / "x.ply").exists() and not list(tmp_path.glob(".x.ply*"))
    c.write_text(json.dumps(contours_doc))
    assert main(["lips", "--contours", str(c), "--depth-mm", "25", "-o", str(tmp_path / "x.ply")]) == 2
    assert "depth_mm" in capsys.readouterr().err
    assert main(["lips", "--contours", str(c), "-o", str(tmp_path / "x.stl")]) == 2


@pytest.mark.slow
def test_synth_scan_and_fit_chain(tmp_path):
    out = tmp_path / "spk"
    assert main(["synth", "--seed", "2", "-o", str(out)]) == 0
    for name in ("scan.ply", "gt.ply", "contours.json", "texture.png"):
        assert (out / name).stat().st_size > 0
    assert main(["lips", "--contours", str(out / "contours.json"), "-o", str(tmp_path / "lips.ply")]) == 0
    assert main(["scan", str(out / "gt.ply"), "-o", str(tmp_path / "rescan.npz"), "--dtheta-deg", "1.5",
                 "--dz-mm", "1.5", "--noise-mm", "0"]) == 0
    assert main(["fit", "--scan", str(tmp_path / "rescan.npz"), "--contours", str(out / "contours.json"),
                 "--texture", str(out / "texture.png"), "-o", str(tmp_path / "s.pt")]) == 0
    from PIL import Image

    from liptorch.geometry.contours import load_contours
    from liptorch.geometry.model import LipConfig
    from liptorch.fitting.scanio import load_scan
    from liptorch.fitting.speaker import load_speaker

    sp = load_speaker(tmp_path / "s.pt")
    assert sp.config == LipConfig() and tuple(sp.params.shape) == (62, 15)
    assert sp.texture.shape == np.asarray(Image.open(out / "texture.png")).shape[:2] + (3,)
    rep = sp.report
    assert rep["sections"] == 62 and rep["covered_sections"] >= 56 and not set(rep["uncovered_sections"]) - set(range(62))
    fitted = [v for v in rep["residual_rms_mm"] if v is not None]
    assert len(fitted) == rep["covered_sections"] and rep["residual_rms_mm_median"] == pytest.approx(np.median(fitted))
    # the fit, measured here against the scan it was fitted to and the true face: the visible lip
    # (region 0) of the covered sections lies on the scan, much nearer than the thickness-corrected
    # start (medians 0.06 vs 0.47 mm to the scan; probe: the thickness stage fails both bounds)
    contours = load_contours(out / "contours.json")
    scan, truth = load_scan(tmp_path / "rescan.npz"), trimesh.load(out / "gt.ply", process=False)
    model = sp.model()
    dist = {}
    for stage in ("thickness", "adapted"):
        mesh = model(contours, stage)
        covered = ~np.isin(mesh.section.numpy(), rep["uncovered_sections"])
        vis = mesh.verts.detach().numpy()[(mesh.region.numpy() == 0) & covered]
        dist[stage] = {name: trimesh.proximity.closest_point(m, vis)[1] for name, m in (("scan", scan), ("true", truth))}
    assert float(np.sqrt(np.mean(dist["adapted"]["scan"] ** 2))) < 0.2
    assert float(np.mean(dist["adapted"]["true"])) < 0.2
    assert np.mean(dist["adapted"]["scan"]) * 3 < np.mean(dist["thickness"]["scan"])
    lips = read_lip_ply(tmp_path / "lips.ply")
    assert lips["verts"].shape == (992, 3)


def test_scan_command_mesh_output(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=3, radius=80.0)
    m.export(tmp_path / "ball.ply")
    assert main(["scan", str(tmp_path / "ball.ply"), "-o", str(tmp_path / "s.ply"), "--dtheta-deg", "3",
                 "--dz-mm", "3", "--noise-mm", "0"]) == 0
    s = trimesh.load(tmp_path / "s.ply", process=False)
    r = np.linalg.norm(s.vertices[:, [0, 2]], axis=1)
    np.testing.assert_allclose(np.linalg.norm(s.vertices, axis=1), 80.0, atol=1.0)
    assert r.max() <= 80.01


def test_ict_command(tmp_path, capsys):
    npz = require_ict()
    assert main(["ict", "--npz", str(npz), "--seed", "4", "--expr", "jawOpen=0.2", "mouthSmile=0.3",
                 "-o", str(tmp_path / "f")]) == 0
    doc = json.loads((tmp_path / "f" / "contours.json").read_text())
    assert doc["format"] == "liptorch-contours/1" and doc["units"] == "mm"
    assert main(["lips", "--contours", str(tmp_path / "f" / "contours.json"), "-o", str(tmp_path / "l.ply")]) == 0
    capsys.readouterr()
    assert main(["ict", "--npz", str(npz), "--expr", "jawOpn=0.2", "-o", str(tmp_path / "g")]) == 2
    assert "jawOpen" in capsys.readouterr().err
