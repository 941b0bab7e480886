"""Tests of liptorch.motion.postures: ICT posture sets and the liptorch-postures/1 file."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import require_ict, rewrite_npz
from helpers.postures import one_line_error, toy_postures
from liptorch.cli import main
from liptorch.errors import ConfigError, FrameInputError
from liptorch.io.postureset import PATH_KEYS, POSTURES_FORMAT, PostureSet, load_postures, save_postures
from liptorch.motion.postures import MOUTH_EXPRESSIONS, ict_postures

COUNT = 24
SEED = 3


@pytest.fixture(scope="module")
def model():
    from liptorch.sources.ict import ICTModel

    return ICTModel.from_npz(require_ict())


@pytest.fixture(scope="module")
def ict_set(model) -> PostureSet:
    return ict_postures(model, SEED, COUNT)


# ------------------------------------------------------------------------------ ICT postures

def test_mouth_expression_names_exist(model):
    names = set(model.expression_names)
    assert set(MOUTH_EXPRESSIONS) <= names and "mouthClose" in names
    assert {"mouthShrugUpper", "mouthShrugLower"} <= names


def test_ict_postures_shapes_and_identity(model, ict_set):
    from liptorch.sources.ict.smoothpaths import contour_points

    ps = ict_set
    cp = contour_points(model)
    v = model.n_vertices + cp.n_points  # the smooth outer contour points come after the model's
    assert ps.verts.shape == (COUNT, v, 3) and ps.verts.dtype == np.float32
    assert ps.faces.shape == model.faces.shape and ps.faces.dtype == np.int32
    assert ps.axis.shape == (3, 3) and ps.axis.dtype == np.float64
    assert ps.expr_weights.shape == (COUNT, model.n_expressions)
    assert ps.expression_modes.shape == (model.n_expressions, v, 3)
    assert ps.expression_names == list(model.expression_names)
    assert ps.face_region == model.regions["face"] and ps.regions == model.regions
    for k in PATH_KEYS:
        np.testing.assert_array_equal(getattr(ps, k), cp.paths[k])
    # posture 0: the neutral face of the `liptorch ict --seed SEED` identity
    neutral = cp.extend(model.face(model.identity_weights(SEED)))
    np.testing.assert_allclose(ps.verts[0], neutral, atol=1e-3)
    np.testing.assert_allclose(ps.neutral, neutral, atol=1e-3)
    assert not np.any(ps.expr_weights[0])
    # every posture is the ICT face of its weights
    faces = cp.extend(model.faces_from_weights(ps.expr_weights.astype(np.float64),
                                               model.identity_weights(SEED)))
    np.testing.assert_allclose(ps.verts, faces, atol=2e-3)
    np.testing.assert_allclose(ps.neutral + np.einsum("e,evc->vc", ps.expr_weights[5],
                                                      ps.expression_modes), ps.verts[5], atol=2e-3)
    np.testing.assert_allclose(ps.axis[1:], [[0, 1, 0], [0, 0, 1]])


def test_ict_posture_weights_rules(model, ict_set):
    names = model.expression_names
    w = ict_set.expr_weights
    j_open, j_close = names.index("jawOpen"), names.index("mouthClose")
    allowed = {names.index(n) for n in (*MOUTH_EXPRESSIONS, "mouthClose")}
    for p in range(1, COUNT):
        active = set(np.flatnonzero(w[p]))
        assert 2 <= len(active) <= 4 and active <= allowed
        assert not {names.index("mouthLeft"), names.index("mouthRight")} <= active
        if w[p, j_close] > 0:
            assert w[p, j_open] > 0 and w[p, j_close] <= w[p, j_open]
    assert w.min() >= 0 and w.max() <= 1 and w[:, j_open].max() <= 0.6


def test_ict_postures_deterministic(model):
    a = ict_postures(model, SEED, 6)
    b = ict_postures(model, SEED, 6)
    c = ict_postures(model, SEED, 6, rng_seed=99)
    np.testing.assert_array_equal(a.expr_weights, b.expr_weights)
    np.testing.assert_array_equal(a.verts, b.verts)
    assert not np.array_equal(a.expr_weights, c.expr_weights)
    np.testing.assert_array_equal(a.verts[0], c.verts[0])  # same identity, neutral


@pytest.mark.parametrize("count", [0, -3, 2.5])
def test_ict_postures_bad_count(model, count):
    with pytest.raises(ConfigError) as e:
        ict_postures(model, SEED, count)
    one_line_error(e, "count")


# ------------------------------------------------------------------------------ files

def test_round_trip_ict(tmp_path, ict_set):
    path = save_postures(ict_set, tmp_path / "postures.npz")
    assert path.is_file() and not list(tmp_path.glob(".*tmp*"))
    back = load_postures(path)
    for k in ("verts", "faces", "axis", *PATH_KEYS, "expr_weights", "neutral", "expression_modes"):
        np.testing.assert_array_equal(getattr(back, k), getattr(ict_set, k))
    assert back.expression_names == ict_set.expression_names
    assert back.regions == ict_set.regions and back.face_region == ict_set.face_region
    with np.load(path) as data:
        assert str(data["format"]) == POSTURES_FORMAT
        assert data["verts"].dtype == np.float32 and data["faces"].dtype == np.int32


def test_round_trip_without_extras(tmp_path):
    ps = toy_postures(extras=False)
    back = load_postures(save_postures(ps, tmp_path / "p.npz"))
    assert back.neutral is None and back.expression_modes is None and back.expression_names == []
    assert back.expr_weights.shape == (ps.n_postures, 0)
    np.testing.assert_array_equal(back.verts, ps.verts)


def _write(tmp_path, **changes):
    """Save a toy set, then rewrite its npz with ``changes`` (None deletes a key)."""
    src = save_postures(toy_postures(), tmp_path / "good.npz")
    return rewrite_npz(src, tmp_path / "bad.npz", **changes)


def _nan_verts():
    v = toy_postures().verts.copy()
    v[3, 7, 1] = np.nan
    return v


@pytest.mark.parametrize("changes, words", [
    ({"format": np.array("liptorch-postures/2")}, ["format", "liptorch-postures/1", "/2"]),
    ({"format": np.array("something-else/1")}, ["format", "something-else/1"]),
    ({"format": None}, ["format"]),
    ({"verts": None}, ["missing keys", "verts"]),
    ({"outer_lower": None}, ["missing keys", "outer_lower"]),
    ({"verts": _nan_verts()}, ["verts", "finite", "(3, 7, 1)"]),
    ({"verts": np.zeros((10, 60, 2), np.float32)}, ["verts", "shape"]),
    ({"expr_weights": np.zeros((9, 9), np.float32)}, ["expr_weights", "shape", "(10, *)"]),
    ({"neutral": np.zeros((59, 3), np.float32)}, ["neutral", "(60, 3)"]),
    ({"inner_upper": np.array([10, 11, 60])}, ["inner_upper", "0..59", "60"]),
    ({"faces": np.array([[0, 1, 99]])}, ["faces", "0..59"]),
    ({"outer_lower": np.array([1, 5, 6, 4])}, ["outer_upper", "outer_lower", "share"]),
    ({"face_region": np.array([0, 99])}, ["face_region", "99"]),
    ({"expression_names": None}, ["neutral", "expression_modes", "expression_names", "together"]),
    ({"verts": np.array(["a", "b"])}, ["verts"]),
])
def test_malformed_files(tmp_path, changes, words):
    path = _write(tmp_path, **changes)
    with pytest.raises(FrameInputError) as e:
        load_postures(path)
    one_line_error(e, str(path), *words)


def test_not_found_and_not_npz(tmp_path):
    with pytest.raises(FrameInputError) as e:
        load_postures(tmp_path / "missing.npz")
    one_line_error(e, "not found")
    bad = tmp_path / "junk.npz"
    bad.write_text("not a zip\n")
    with pytest.raises(FrameInputError) as e:
        load_postures(bad)
    one_line_error(e, "npz")


def test_save_validates(tmp_path):
    ps = toy_postures()
    ps.verts[0, 0, 0] = np.inf
    with pytest.raises(FrameInputError) as e:
        save_postures(ps, tmp_path / "x.npz")
    one_line_error(e, "verts", "finite")
    assert not (tmp_path / "x.npz").exists()


# ------------------------------------------------------------------------------ CLI

def test_cli_postures(tmp_path, capsys):
    npz = require_ict()
    out = tmp_path / "postures.npz"
    assert main(["postures", "--ict-npz", str(npz), "--seed", str(SEED), "--count", "5",
                 "-o", str(out)]) == 0
    assert "5 postures" in capsys.readouterr().out
    ps = load_postures(out)
    assert ps.n_postures == 5 and ps.has_expression_modes


def test_cli_postures_bad_input(tmp_path, capsys):
    bad = tmp_path / "nope.npz"
    bad.write_text("junk")
    assert main(["postures", "--ict-npz", str(bad), "--count", "5",
                 "-o", str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and str(bad) in err
    npz = require_ict()
    assert main(["postures", "--ict-npz", str(npz), "--count", "0",
                 "-o", str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --count") and "\n" not in err


# ------------------------------------------------------------------------------ viseme postures

def test_viseme_postures_named_and_weighted_round_trip(tmp_path, ict_set):
    from liptorch.speech.errors import TranscriptError
    from liptorch.speech.visemes import append_visemes, viseme_postures

    joined = append_visemes(ict_set, viseme_postures(ict_set), 7.5)
    back = load_postures(save_postures(joined, tmp_path / "p.npz"))
    n_v = joined.n_postures - COUNT
    assert n_v == 10
    assert back.names == [""] * COUNT + [f"viseme:{c}" for c in (
        "bilabial", "labiodental", "rounded", "open", "mid", "spread", "dental", "alveolar",
        "postalveolar", "velar")]
    np.testing.assert_array_equal(back.weights, np.r_[np.ones(COUNT), np.full(n_v, 7.5)])
    np.testing.assert_array_equal(back.viseme_indices(), np.arange(COUNT, COUNT + n_v))
    np.testing.assert_array_equal(back.verts, joined.verts)
    # appending the same visemes twice would give two postures of one name
    with pytest.raises(TranscriptError) as e:
        append_visemes(back, viseme_postures(back))
    one_line_error(e, "viseme:bilabial", "already")


def test_files_without_names_or_weights_load(tmp_path, ict_set):
    """Posture files written before posture_names / posture_weights existed."""
    from liptorch.speech.visemes import append_visemes, viseme_postures

    src = save_postures(append_visemes(ict_set, viseme_postures(ict_set), 3.0), tmp_path / "n.npz")
    old = rewrite_npz(src, tmp_path / "old.npz", posture_names=None, posture_weights=None)
    with np.load(old) as d:
        assert "posture_names" not in d.files and "posture_weights" not in d.files
    back = load_postures(old)
    assert back.names == [""] * back.n_postures and back.posture_weights is None
    np.testing.assert_array_equal(back.weights, np.ones(back.n_postures))
    assert len(back.viseme_indices()) == 0


@pytest.mark.parametrize("changes, words", [
    ({"posture_weights": np.r_[np.ones(9), 0.0]}, ["posture_weights[9]", "(0, 1e+06]", "0"]),
    ({"posture_weights": np.r_[-1.0, np.ones(9)]}, ["posture_weights[0]", "-1"]),
    ({"posture_weights": np.r_[np.nan, np.ones(9)]}, ["posture_weights", "finite"]),
    ({"posture_weights": np.ones(9)}, ["posture_weights", "(10,)", "(9,)"]),
    ({"posture_names": np.array(["a"] * 9)}, ["posture_names", "one name per posture", "(9,)"]),
    ({"posture_names": np.array(["", "x", "x"] + [""] * 7)}, ["posture_names", "distinct", "'x'"]),
    ({"posture_names": np.arange(10)}, ["posture_names", "strings"]),
    ({"posture_names": np.array("x")}, ["posture_names", "one name per posture", "()"]),
])
def test_malformed_names_and_weights(tmp_path, changes, words):
    path = _write(tmp_path, **changes)
    with pytest.raises(FrameInputError) as e:
        load_postures(path)
    one_line_error(e, str(path), *words)


def test_cli_postures_visemes(tmp_path, capsys):
    npz = require_ict()
    out = tmp_path / "postures.npz"
    table = tmp_path / "table.json"
    table.write_text('{"phones": {"UW1": {"class": "rounded", "weights": {"mouthPucker": 0.9}}}}')
    assert main(["postures", "--ict-npz", str(npz), "--seed", str(SEED), "--count", "6",
                 "--visemes", str(table), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "6 postures + 11 viseme postures of weight 3" in text      # default 0.5 x --count
    ps = load_postures(out)
    assert ps.n_postures == 17 and ps.names[-1] == "viseme:phone:UW1"
    np.testing.assert_array_equal(ps.weights, np.r_[np.ones(6), np.full(11, 3.0)])
    # the phone's own posture is the neutral face plus its weights, on the same identity
    i = ps.expression_names.index("mouthPucker")
    assert ps.expr_weights[-1, i] == pytest.approx(0.9) and ps.expr_weights[-1].sum() == \
        pytest.approx(0.9)
    assert np.abs(ps.verts[-1] - (ps.neutral + 0.9 * ps.expression_modes[i])).max() < 1e-3
    assert main(["postures", "--ict-npz", str(npz), "--seed", str(SEED), "--count", "6",
                 "--visemes", "--viseme-weight", "40", "-o", str(out)]) == 0
    ps = load_postures(out)
    assert ps.n_postures == 16 and ps.names[6] == "viseme:bilabial"
    assert float(ps.weights[-1]) == 40.0


@pytest.mark.parametrize("args, words", [
    (["--viseme-weight", "5"], ["--viseme-weight", "with --visemes"]),
    (["--visemes", "--viseme-weight", "0"], ["--viseme-weight", "(0, 1e+06]", "0"]),
    (["--visemes", "--viseme-weight", "nan"], ["--viseme-weight", "nan"]),
    (["--visemes", "missing.json"], ["--visemes", "missing.json"]),
])
def test_cli_postures_viseme_errors(tmp_path, capsys, args, words):
    out = tmp_path / "p.npz"
    assert main(["postures", "--ict-npz", str(require_ict()), "--count", "5", *args,
                 "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()
