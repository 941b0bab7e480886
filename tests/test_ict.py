"""Tests of liptorch.sources.ict on the real ICT Face Model Light: its mouth, cropped from
ict_face_dev.npz into tests/data/ict_mouth.npz (tests/data/README.md)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from conftest import require_ict
from liptorch.errors import ConfigError, LiptorchError, ScanError
from liptorch.sources.ict import (
    CONTOUR_FORMAT, ICTModel, LIP_LANDMARK_SEQUENCES, face_mesh, ict_contours, lip_masks,
    lip_region_mask, read_obj, scanner_axis, write_ict,
)

N_IDENTITY = 10  # identity modes kept in the test data


@pytest.fixture(scope="module")
def model() -> ICTModel:
    return ICTModel.from_npz(require_ict())


@pytest.fixture(scope="module")
def neutral_mm(model) -> np.ndarray:
    return model.face()


def _y_at(points: np.ndarray, x: float | np.ndarray) -> np.ndarray:
    """y of a contour ``points: (n, 3)`` at ``x``, by linear interpolation in x."""
    order = np.argsort(points[:, 0])
    return np.interp(x, points[order, 0], points[order, 1])


def _mid_gap(model, verts) -> float:
    p = model.lip_paths()
    return float(_y_at(verts[p["inner_upper"]], 0.0) - _y_at(verts[p["inner_lower"]], 0.0))


# ------------------------------------------------------------------------------ loading, units

def test_shapes_and_units(model, neutral_mm):
    v = model.n_vertices
    assert model.units == "cm"
    assert model.neutral.dtype == np.float32 and model.neutral.shape == (v, 3)
    assert model.faces.shape[1] == 3 and model.faces.max() < v
    # the test data keep the first 10 of the 50 identity modes (tests/data/README.md)
    assert model.identity_modes.shape == (N_IDENTITY, v, 3)
    assert model.expression_modes.shape == (len(model.expression_names), v, 3)
    assert model.landmarks68.shape == (68,)
    # ... and no head_neck (nothing of it lies within 120 mm of the mouth)
    assert set(model.regions) == {"face", "mouth_socket", "gums_tongue", "teeth"}
    assert model.regions["face"][0] == 0
    assert neutral_mm.dtype == np.float64 and neutral_mm.shape == (v, 3)
    np.testing.assert_allclose(neutral_mm, model.neutral * 10.0, rtol=0, atol=1e-4)
    lm = model.landmarks68
    width = np.linalg.norm(neutral_mm[lm[54]] - neutral_mm[lm[48]])
    assert 40.0 < width < 65.0, width
    # the speaker's right corner is at -x
    assert neutral_mm[lm[48], 0] < 0 < neutral_mm[lm[54], 0]


def test_from_npz_missing_file(tmp_path):
    with pytest.raises(ScanError, match="not found"):
        ICTModel.from_npz(tmp_path / "nope.npz")


# ------------------------------------------------------------------------------ expressions

def test_expression_names_with_and_without_side(model):
    both = model.face(expressions={"mouthSmile": 0.5})
    sided = model.face(expressions={"mouthSmile_L": 0.5, "mouthSmile_R": 0.5})
    np.testing.assert_array_equal(both, sided)
    left = model.face(expressions={"mouthSmile_L": 0.5})
    assert not np.allclose(left, both)
    assert "jawOpen" in model.expression_names
    with pytest.raises(ConfigError, match="set twice"):
        model.face(expressions={"mouthSmile": 0.5, "mouthSmile_L": 0.2})


def test_unknown_expression(model):
    with pytest.raises(ConfigError) as err:
        model.face(expressions={"jawOpn": 0.3})
    msg = str(err.value)
    assert "jawOpn" in msg and "jawOpen" in msg and "\n" not in msg
    with pytest.raises(ConfigError):
        model.face(expressions={"jawOpen": float("nan")})
    with pytest.raises(ConfigError):
        model.face(expressions={"jawOpen": "0.3"})


def test_identity_seed(model, neutral_mm):
    np.testing.assert_array_equal(model.identity_weights(0), np.zeros(N_IDENTITY))
    np.testing.assert_array_equal(model.identity_weights(None), np.zeros(N_IDENTITY))
    np.testing.assert_array_equal(model.face(model.identity_weights(0)), neutral_mm)
    w1 = model.identity_weights(1)
    assert w1.shape == (N_IDENTITY,)
    # the first N_IDENTITY numbers of the full 50-mode model's draw: a seed gives the same
    # person as on the full model, truncated to the modes kept
    np.testing.assert_array_equal(w1, np.random.default_rng(1).standard_normal(50)[:N_IDENTITY])
    other = model.face(w1)
    assert np.abs(other - neutral_mm).max() > 1.0  # mm
    assert not np.allclose(model.face(model.identity_weights(2)), other)
    with pytest.raises(ConfigError, match="seed"):
        model.identity_weights(-1)
    with pytest.raises(ConfigError, match="identity_weights"):
        model.face(np.zeros(3))


def test_faces_from_weights_numpy_and_torch(model):
    e = len(model.expression_names)
    w = np.zeros((2, e))
    w[1, model.expression_names.index("jawOpen")] = 0.3
    out = model.faces_from_weights(w)
    assert out.shape == (2, model.n_vertices, 3) and out.dtype == np.float64
    np.testing.assert_allclose(out[1], model.face(expressions={"jawOpen": 0.3}), atol=1e-9)
    wt = torch.tensor(w, dtype=torch.float32, requires_grad=True)
    out_t = model.faces_from_weights(wt)
    assert isinstance(out_t, torch.Tensor) and out_t.shape == (2, model.n_vertices, 3)
    np.testing.assert_allclose(out_t.detach().numpy(), out, atol=1e-3)
    out_t[1, :, 1].sum().backward()
    assert wt.grad is not None and torch.isfinite(wt.grad).all()
    with pytest.raises(ConfigError, match="expr_weights"):
        model.faces_from_weights(np.zeros((2, e + 1)))


# ------------------------------------------------------------------------------ lip contours

def _face_edge_set(model) -> set:
    f = model.faces[(model.faces < model.regions["face"][1]).all(axis=1)]
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    return set(map(tuple, e.tolist()))


def test_lip_paths_endpoints_and_connectivity(model):
    paths = model.lip_paths()
    assert set(paths) == {"outer_upper", "outer_lower", "inner_upper", "inner_lower"}
    lm = model.landmarks68
    edges = _face_edge_set(model)
    face_stop = model.regions["face"][1]
    for key, seq in LIP_LANDMARK_SEQUENCES.items():
        p = paths[key]
        assert p.dtype.kind == "i" and len(p) > len(seq)
        assert p[0] == lm[seq[0]] and p[-1] == lm[seq[-1]]
        assert np.all(p < face_stop)
        assert len(set(p.tolist())) == len(p)  # simple path
        pos = [int(np.flatnonzero(p == lm[i])[0]) for i in seq]  # every landmark, in order
        assert pos == sorted(pos)
        for a, b in zip(p[:-1], p[1:]):
            assert (min(a, b), max(a, b)) in edges
    assert paths["outer_upper"][0] == paths["outer_lower"][0] == lm[48]
    assert paths["outer_upper"][-1] == paths["outer_lower"][-1] == lm[54]
    assert paths["inner_upper"][0] == paths["inner_lower"][0] == lm[60]
    assert paths["inner_upper"][-1] == paths["inner_lower"][-1] == lm[64]


@pytest.mark.parametrize("expressions", [{}, {"jawOpen": 0.3}])
def test_contour_geometry(model, expressions):
    v = model.face(expressions=expressions)
    p = {k: v[i] for k, i in model.lip_paths().items()}
    # right (-x) to left (+x)
    for key in p:
        assert p[key][0, 0] < p[key][-1, 0]
    # upper above lower in the middle
    assert _y_at(p["outer_upper"], 0.0) > _y_at(p["outer_lower"], 0.0) + 10.0
    assert _y_at(p["inner_upper"], 0.0) > _y_at(p["inner_lower"], 0.0)
    # the inner contour lies inside the outer one in the front (x, y) view
    x_lo, x_hi = p["outer_upper"][0, 0], p["outer_upper"][-1, 0]
    for key in ("inner_upper", "inner_lower"):
        q = p[key]
        assert np.all((q[:, 0] > x_lo) & (q[:, 0] < x_hi))
        assert np.all(q[:, 1] <= _y_at(p["outer_upper"], q[:, 0]) + 1e-6)
        assert np.all(q[:, 1] >= _y_at(p["outer_lower"], q[:, 0]) - 1e-6)


def test_jaw_open_opens_inner_contour(model, neutral_mm):
    closed = _mid_gap(model, neutral_mm)
    opened = _mid_gap(model, model.face(expressions={"jawOpen": 0.3}))
    assert 0.0 < closed < 2.0
    assert opened - closed > 5.0


def test_contours_format_and_axis(model, neutral_mm):
    c = ict_contours(model, neutral_mm)
    assert list(c) == ["format", "units", "axis", "outer_upper", "outer_lower", "inner_upper",
                       "inner_lower"]
    assert c["format"] == CONTOUR_FORMAT == "liptorch-contours/1" and c["units"] == "mm"
    lm = model.landmarks68
    y_mouth = neutral_mm[lm[48:60], 1].mean()
    assert c["axis"] == scanner_axis(model, neutral_mm)
    assert c["axis"]["direction"] == [0.0, 1.0, 0.0] and c["axis"]["front"] == [0.0, 0.0, 1.0]
    np.testing.assert_allclose(c["axis"]["origin"], [0.0, y_mouth, 0.0])
    np.testing.assert_allclose(c["outer_upper"][0], neutral_mm[lm[48]])
    json.dumps(c)  # plain JSON types
    with pytest.raises(ConfigError, match="verts_mm"):
        ict_contours(model, neutral_mm[:10])


# ------------------------------------------------------------------------------ meshes, masks

def test_face_mesh_regions(model, neutral_mm):
    face = face_mesh(model, neutral_mm)
    start, stop = model.regions["face"]
    assert len(face.vertices) == stop - start
    np.testing.assert_array_equal(face.vertices, neutral_mm[start:stop])
    full = face_mesh(model, neutral_mm, "all")
    assert len(full.vertices) == model.n_vertices and len(full.faces) == len(model.faces)
    socket = face_mesh(model, neutral_mm, ("mouth_socket", "teeth"))
    assert socket.vertices[:, 2].max() < face.vertices[:, 2].max()
    with pytest.raises(ConfigError, match="region"):
        face_mesh(model, neutral_mm, ("nose",))


def test_lip_masks(model, neutral_mm):
    lips = lip_region_mask(model)
    masks = lip_masks(model)
    vis, ins = masks["visible"], masks["inside"]
    assert lips.shape == (model.n_vertices,) and lips.dtype == bool
    assert vis.sum() > 100 and ins.sum() > 100
    assert not (vis & ins).any()
    np.testing.assert_array_equal(vis | ins, lips)
    assert np.all(np.flatnonzero(lips) < model.regions["face"][1])
    paths = model.lip_paths()
    assert vis[np.concatenate(list(paths.values()))].all()  # contours are visible
    lm = model.landmarks68
    assert not lips[lm[30]] and not lips[lm[8]]  # nose tip, chin
    # the inside rolls into the mouth: behind the visible part
    assert neutral_mm[ins, 2].mean() < neutral_mm[vis, 2].mean() - 2.0
    # lips lie within the outer contour's x range
    x = neutral_mm[lips, 0]
    assert x.min() >= neutral_mm[lm[48], 0] - 1.0 and x.max() <= neutral_mm[lm[54], 0] + 1.0


def test_write_ict(model, tmp_path):
    paths = write_ict(model, tmp_path / "out", seed=3, expressions={"jawOpen": 0.2})
    assert set(paths) == {"face", "gt", "contours"}
    for p in paths.values():
        assert p.is_file()
    assert sorted(x.name for x in (tmp_path / "out").iterdir()) == [
        "contours.json", "face.ply", "gt.ply"]
    c = json.loads(paths["contours"].read_text())
    assert set(c) == {"format", "units", "axis", "outer_upper", "outer_lower", "inner_upper",
                      "inner_lower"}
    assert set(c["axis"]) == {"origin", "direction", "front"}
    assert c["format"] == "liptorch-contours/1" and c["units"] == "mm"
    verts = model.face(model.identity_weights(3), {"jawOpen": 0.2})
    np.testing.assert_allclose(c["inner_lower"], verts[model.lip_paths()["inner_lower"]])
    face = trimesh.load(paths["face"], process=False)
    gt = trimesh.load(paths["gt"], process=False)
    assert len(face.vertices) == model.regions["face"][1]
    assert len(gt.vertices) == model.n_vertices
    np.testing.assert_allclose(face.vertices, verts[: len(face.vertices)], atol=1e-4)


# ------------------------------------------------------------------------------ OBJ, facekit

def test_read_obj_keeps_order_and_splits_quads(tmp_path):
    p = tmp_path / "q.obj"
    p.write_text("o a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt .5 .5\n"
                 "f 1/1 2/2 3/3 4/4\no b\nv 2 0 0\nf 2/4 5/1 -3/2\nv 9 9 9\n")
    v, f = read_obj(p)
    np.testing.assert_array_equal(v[:, 0], [0, 1, 1, 0, 2, 9])
    np.testing.assert_array_equal(f, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nf 1 2 3\n")
    with pytest.raises(ScanError, match="bad.obj"):
        read_obj(bad)


def _write_obj(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    with open(path, "w") as fh:
        fh.write("# test\n")
        np.savetxt(fh, verts, fmt="v %.6f %.6f %.6f")
        np.savetxt(fh, faces + 1, fmt="f %d %d %d")


def test_from_facekit_with_template(model, tmp_path):
    fx = tmp_path / "FaceXModel"
    fx.mkdir()
    names = ["jawOpen", "mouthClose", "mouthSmile_L"]
    _write_obj(fx / "generic_neutral_mesh.obj", model.neutral, model.faces)
    for i in range(2):
        _write_obj(fx / f"identity{i:03d}.obj", model.neutral + model.identity_modes[i],
                   model.faces)
    for n in names:
        j = model.expression_names.index(n)
        _write_obj(fx / f"{n}.obj", model.neutral + model.expression_modes[j], model.faces)
    (fx / "vertex_indices.json").write_text(json.dumps({"expressions": names}))
    kit = ICTModel.from_facekit(tmp_path, template=model)
    assert kit.expression_names == names and kit.units == "cm"
    assert kit.identity_modes.shape == (2, model.n_vertices, 3)
    np.testing.assert_array_equal(kit.faces, model.faces)
    np.testing.assert_allclose(kit.identity_modes, model.identity_modes[:2], atol=2e-5)
    j = model.expression_names.index("jawOpen")
    np.testing.assert_allclose(kit.expression_modes[0], model.expression_modes[j], atol=2e-5)
    np.testing.assert_array_equal(kit.landmarks68, model.landmarks68)
    assert kit.regions == model.regions
    for k, p in kit.lip_paths().items():
        np.testing.assert_array_equal(p, model.lip_paths()[k])
    (fx / "mouthClose.obj").unlink()
    with pytest.raises(ScanError, match="mouthClose.obj"):
        ICTModel.from_facekit(fx, template=model)
    with pytest.raises(LiptorchError, match="generic_neutral_mesh"):
        ICTModel.from_facekit(tmp_path / "nothing")


@pytest.mark.slow
def test_facekit_checkout_through_the_cli_and_packed(model, tmp_path, capsys):
    """`liptorch ict --facekit DIR --pack X.npz` and `postures --facekit DIR`: a checkout is usable
    as it is, and its packed npz loads back to the same model (and the same face)."""
    from liptorch.cli import main

    fx = tmp_path / "kit" / "FaceXModel"
    fx.mkdir(parents=True)
    names = ["jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthSmile_L", "mouthSmile_R"]
    _write_obj(fx / "generic_neutral_mesh.obj", model.neutral, model.faces)
    for i in range(3):
        _write_obj(fx / f"identity{i:03d}.obj", model.neutral + model.identity_modes[i], model.faces)
    for n in names:
        j = model.expression_names.index(n)
        _write_obj(fx / f"{n}.obj", model.neutral + model.expression_modes[j], model.faces)
    (fx / "vertex_indices.json").write_text(json.dumps({
        "expressions": names, "idx_to_landmark_verts": model.landmarks68.tolist()}))
    # the ICT Light region conventions do not fit the fixture's crop: a template gives them
    packed = tmp_path / "kit.npz"
    kit = ICTModel.from_facekit(tmp_path / "kit", template=model)
    kit.save_npz(packed)
    again = ICTModel.from_npz(packed)
    np.testing.assert_array_equal(again.faces, kit.faces)
    np.testing.assert_array_equal(again.identity_modes, kit.identity_modes)
    np.testing.assert_array_equal(again.expression_modes, kit.expression_modes)
    assert again.expression_names == names and again.regions == kit.regions
    assert again.identity_names == ["identity000", "identity001", "identity002"]
    np.testing.assert_array_equal(again.landmarks68, model.landmarks68)

    assert main(["ict", "--npz", str(packed), "--seed", "2", "--expr", "jawOpen=0.2",
                 "-o", str(tmp_path / "a"), "--pack", str(tmp_path / "b.npz")]) == 0
    assert ICTModel.from_npz(tmp_path / "b.npz").expression_names == names
    capsys.readouterr()
    assert main(["postures", "--facekit", str(tmp_path / "nothing"), "--count", "4",
                 "-o", str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err
    assert "generic_neutral_mesh.obj" in err and err.count("\n") == 1
    assert main(["ict", "--npz", str(packed), "-o", str(tmp_path / "c"),
                 "--pack", str(tmp_path / "c.txt")]) == 2
    assert "--pack" in capsys.readouterr().err and not (tmp_path / "c").exists()
