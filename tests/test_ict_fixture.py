"""The ICT test data (tests/data/ict_mouth.npz) and the script that makes it.

The script is run here on the test data itself (a crop of a crop), so these tests need nothing
outside the repository; the oracle of the crop is the virtual scanner on the uncropped model.
"""
from __future__ import annotations

import importlib.util
import json
import time
import zipfile

import numpy as np
import pytest

from conftest import ROOT, require_ict
from liptorch.sources.ict import ICTModel, face_mesh, ict_contours, lip_masks
from liptorch.sources.ict.faces import mouth_scan_settings
from liptorch.sources.scanner import virtual_scan

DATA = ROOT / "tests" / "data"
LAYOUT = ("faces", "neutral", "identity_modes", "identity_names", "expression_modes",
          "expression_names", "landmarks68", "regions", "region_names", "units")


@pytest.fixture(scope="module")
def mk():
    spec = importlib.util.spec_from_file_location("make_ict_fixture", DATA / "make_ict_fixture.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def model():
    return ICTModel.from_npz(require_ict())


def test_test_data_layout_and_size():
    assert sum(p.stat().st_size for p in DATA.iterdir() if p.is_file()) <= 2_000_000
    assert (DATA / "LICENSE-ICT-FaceKit").read_text().startswith("MIT License")
    with zipfile.ZipFile(require_ict()) as zf:
        assert [i.filename for i in zf.infolist()] == [f"{k}.npy" for k in LAYOUT] + [
            "source_vertex_ids.npy"]
    with np.load(require_ict()) as d:
        n_v = len(d["neutral"])
        regions = d["regions"]
        # contiguous ranges, one after the other, covering every vertex
        assert regions[0, 0] == 0 and regions[-1, 1] == n_v
        np.testing.assert_array_equal(regions[1:, 0], regions[:-1, 1])
        assert (regions[:, 1] > regions[:, 0]).all()
        assert d["identity_modes"].dtype == d["expression_modes"].dtype == np.float16
        assert d["neutral"].dtype == np.float32 and str(d["units"]) == "cm"
        src = d["source_vertex_ids"]
        assert src.shape == (n_v,) and (np.diff(src) > 0).all()  # original order kept
        assert d["faces"].min() == 0 and d["faces"].max() < n_v


def test_crop_keeps_what_the_mouth_scan_sees(mk, model):
    """Cropping the test data again with no margin over two identities: the virtual scan of
    the mouth is the same on the crop as on its input.  (Probed: the script's window shrunk to
    z ±35 mm misses 277 of 23048 rays here, to θ ±57° 22 of them.)"""
    arrays = mk.crop(model, identity_modes=4, expressions=mk.default_expressions(model),
                     identities=2, margin_deg=0.0, margin_mm=0.0, teeth_mm=15.0,
                     tongue_mm=30.0)
    assert len(arrays["neutral"]) < model.n_vertices  # it did cut something
    small = ICTModel(**{k: arrays[k] for k in ("faces", "neutral", "identity_modes",
                                               "expression_modes", "expression_names",
                                               "landmarks68", "identity_names")},
                     regions=dict(zip(arrays["region_names"].tolist(), arrays["regions"])))
    ids = arrays["source_vertex_ids"]
    # the landmarks, lip paths and lip masks are the input's
    np.testing.assert_array_equal(ids[small.landmarks68], model.landmarks68)
    for key, path in small.lip_paths().items():
        np.testing.assert_array_equal(ids[path], model.lip_paths()[key])
    for key, mask in lip_masks(small).items():
        np.testing.assert_array_equal(mask, lip_masks(model)[key][ids])
    for seed, expr in ((1, {"jawOpen": 0.6}), (0, {"mouthLeft": 1.0})):
        w = model.identity_weights(seed)[:4]
        big = model.identity_weights(seed)
        big[4:] = 0.0
        v_in = model.face(big, expr)
        v_out = small.face(w, expr)
        np.testing.assert_allclose(v_out, v_in[ids], rtol=0, atol=1e-9)
        settings = mouth_scan_settings(ict_contours(model, v_in), noise_mm=0.0)
        r_in = virtual_scan(face_mesh(model, v_in), settings).r
        r_out = virtual_scan(face_mesh(small, v_out), settings).r
        np.testing.assert_array_equal(np.isnan(r_out), np.isnan(r_in))
        np.testing.assert_allclose(r_out, r_in, rtol=0, atol=1e-6, equal_nan=True)


def test_written_file_is_the_same_bytes_at_another_time(mk, model, tmp_path, monkeypatch):
    """numpy.savez_compressed would stamp its zip entries with the clock; the script must not."""
    arrays = mk.crop(model, 2, ["jawOpen", "mouthClose"], 1, 0.0, 0.0, 15.0, 15.0)
    a = mk.write_npz(tmp_path / "a.npz", arrays)
    monkeypatch.setattr(time, "time", lambda: 2_000_000_000.0)  # 2033
    b = mk.write_npz(tmp_path / "b.npz", arrays)
    assert a.read_bytes() == b.read_bytes()
    back = ICTModel.from_npz(b)
    np.testing.assert_array_equal(back.neutral, arrays["neutral"])
    assert back.expression_names == ["jawOpen", "mouthClose"] and back.n_identity == 2
    assert sorted(back.regions) == ["face", "gums_tongue", "mouth_socket", "teeth"]


def _write_obj(path, verts, faces):
    with open(path, "w") as fh:
        np.savetxt(fh, verts, fmt="v %.6f %.6f %.6f")
        np.savetxt(fh, faces + 1, fmt="f %d %d %d")


@pytest.mark.slow
def test_facekit_checkout_gives_the_same_crop(mk, model, tmp_path, capsys):
    fx = tmp_path / "kit" / "FaceXModel"
    fx.mkdir(parents=True)
    names = ["jawOpen", "mouthClose", "mouthSmile_L"]
    _write_obj(fx / "generic_neutral_mesh.obj", model.neutral, model.faces)
    for i in range(2):
        _write_obj(fx / f"identity{i:03d}.obj", model.neutral + model.identity_modes[i],
                   model.faces)
    for n in names:
        _write_obj(fx / f"{n}.obj", model.neutral + model.expression_modes[
            model.expression_names.index(n)], model.faces)
    (fx / "vertex_indices.json").write_text(json.dumps({"expressions": names}))
    common = ["--identity-modes", "2", "--poses-identities", "2", "--expressions", *names]
    assert mk.main(["--facekit", str(fx.parent), "--template", str(require_ict()),
                    "-o", str(tmp_path / "kit.npz"), *common]) == 0
    assert mk.main(["--npz", str(require_ict()), "-o", str(tmp_path / "npz.npz"), *common]) == 0
    assert "wrote" in capsys.readouterr().out
    with np.load(tmp_path / "kit.npz") as a, np.load(tmp_path / "npz.npz") as b:
        assert a.files == b.files
        for k in a.files:
            if a[k].dtype.kind == "f":  # the OBJ text keeps 1e-6 cm (probed: %.4f fails)
                np.testing.assert_allclose(a[k].astype(np.float64), b[k], atol=1e-5, err_msg=k)
            else:
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert mk.main(["--npz", str(require_ict()), "-o", str(tmp_path / "x.npz"),
                    "--expressions", "jawOpn"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --expressions") and err.count("\n") == 1
    assert not (tmp_path / "x.npz").exists()
