"""Tests of liptorch.motion.pca: the PCA motion model, its file, and `liptorch motion`."""
from __future__ import annotations

import logging

import numpy as np
import pytest
import torch

from conftest import require_ict, rewrite_npz
from liptorch.cli import main
from liptorch.errors import ConfigError, FrameInputError
from liptorch.motion.pca import MOTION_FORMAT, MotionModel, fit_motion, load_motion, save_motion
from liptorch.io.postureset import PATH_KEYS, save_postures
from helpers.postures import one_line_error, toy_postures

N = 12


@pytest.fixture(scope="module")
def toy():
    return toy_postures(n=N, n_v=80)


@pytest.fixture(scope="module")
def toy_model(toy) -> MotionModel:
    return fit_motion(toy, components=6)


@pytest.fixture(scope="module")
def ict_set():
    from liptorch.sources.ict import ICTModel
    from liptorch.motion.postures import ict_postures

    return ict_postures(ICTModel.from_npz(require_ict()), 3, 24)


@pytest.fixture(scope="module")
def ict_model(ict_set) -> MotionModel:
    return fit_motion(ict_set, components=12)


def _recon_error(m: MotionModel, verts: np.ndarray) -> float:
    f = torch.from_numpy(verts).double()
    rec = m.faces_from_coeffs(m.project(f))
    return float((rec - f).norm(dim=-1).max())


# ------------------------------------------------------------------------------ PCA

def test_shapes(toy, toy_model):
    m = toy_model
    assert m.mean.shape == (80, 3) and m.components.shape == (6, 80, 3)
    assert m.explained_variance.shape == (6,) and m.explained_ratio.shape == (6,)
    assert m.n_postures == N and m.n_components == 6 and m.faces.shape == (78, 3)
    assert set(m.paths) == set(PATH_KEYS) and m.has_expression_modes
    np.testing.assert_allclose(m.mean.numpy(), toy.verts.mean(0), atol=1e-4)


def test_components_orthonormal_and_sorted(toy_model):
    c = toy_model.components.reshape(6, -1).double()
    torch.testing.assert_close(c @ c.T, torch.eye(6, dtype=torch.float64), atol=1e-5, rtol=0)
    v = toy_model.explained_variance
    assert bool((v[:-1] >= v[1:]).all()) and bool((v > 0).all())
    assert 0 < float(toy_model.explained_ratio.sum()) <= 1 + 1e-9


def test_reconstruction_improves_and_is_exact(toy):
    errs = [_recon_error(fit_motion(toy, components=p), toy.verts) for p in range(1, N)]
    assert all(a > b for a, b in zip(errs[:-1], errs[1:])), errs
    assert errs[-1] < 1e-3  # P = count - 1: the postures themselves
    full = fit_motion(toy, components=N - 1)
    assert abs(float(full.explained_ratio.sum()) - 1) < 1e-9
    assert full.contour_error_mm["max"] < 1e-3


def test_contour_error_matches_reconstruction(toy, toy_model):
    m = toy_model
    f = torch.from_numpy(toy.verts).double()
    rec = m.faces_from_coeffs(m.project(f))
    idx = torch.from_numpy(toy.contour_vertices())
    err = (rec[:, idx] - f[:, idx]).norm(dim=-1)
    assert m.contour_error_mm["mean"] == pytest.approx(float(err.mean()), rel=1e-3, abs=1e-5)
    assert m.contour_error_mm["max"] == pytest.approx(float(err.max()), rel=1e-3, abs=1e-5)


@pytest.mark.parametrize("k", [0, N, N + 5, 2.0])
def test_bad_component_count(toy, k):
    with pytest.raises(ConfigError) as e:
        fit_motion(toy, components=k)
    one_line_error(e, "components")


def test_rank_deficient_postures_still_orthonormal(caplog):
    ps = toy_postures(n=N, n_v=80, rank=3)
    with caplog.at_level(logging.WARNING, logger="liptorch.motion.pca"):
        m = fit_motion(ps, components=N - 1)
    assert "carry no variance" in caplog.text
    c = m.components.reshape(N - 1, -1).double()
    torch.testing.assert_close(c @ c.T, torch.eye(N - 1, dtype=torch.float64), atol=1e-5, rtol=0)
    assert _recon_error(fit_motion(ps, components=3), ps.verts) < 1e-3


# ------------------------------------------------------------------------------ evaluation

def test_contours_equal_gathered_faces(toy_model):
    c = torch.randn(9, 6, generator=torch.Generator().manual_seed(0)) * 3
    faces = toy_model.faces_from_coeffs(c)
    assert faces.shape == (9, 80, 3)
    cont = toy_model.contours_from_coeffs(c)
    for k, idx in toy_model.paths.items():
        assert cont[k].shape == (9, len(idx), 3)
        torch.testing.assert_close(cont[k], faces[:, idx], atol=1e-4, rtol=1e-5)


def test_project_inverts_faces_from_coeffs(toy_model):
    c = torch.randn(7, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(toy_model.project(toy_model.faces_from_coeffs(c)), c,
                               atol=1e-9, rtol=0)
    c32 = c.float()
    torch.testing.assert_close(toy_model.project(toy_model.faces_from_coeffs(c32)), c32,
                               atol=1e-4, rtol=0)


def test_project_is_least_squares(toy_model):
    rng = np.random.default_rng(2)
    f = torch.from_numpy(rng.normal(size=(4, 80, 3)) * 5)
    c = toy_model.project(f)
    resid = (f - toy_model.faces_from_coeffs(c)).reshape(4, -1)
    comps = toy_model.components.reshape(6, -1).double()
    assert float((resid @ comps.T).abs().max()) < 1e-6


def test_chunked_equals_unchunked(toy_model):
    c = torch.randn(1000, 6, generator=torch.Generator().manual_seed(3))
    whole = toy_model.contours_from_coeffs(c)
    parts = [toy_model.contours_from_coeffs(c[i:i + 128]) for i in range(0, 1000, 128)]
    for k in whole:
        torch.testing.assert_close(torch.cat([p[k] for p in parts]), whole[k], atol=1e-5, rtol=0)
    torch.testing.assert_close(
        torch.cat([toy_model.faces_from_coeffs(c[i:i + 300]) for i in range(0, 1000, 300)]),
        toy_model.faces_from_coeffs(c), atol=1e-5, rtol=0)


def test_dtype_follows_input_and_numpy_accepted(toy_model):
    c64 = torch.zeros(2, 6, dtype=torch.float64)
    assert toy_model.faces_from_coeffs(c64).dtype == torch.float64
    assert toy_model.contours_from_coeffs(c64)["outer_upper"].dtype == torch.float64
    out = toy_model.contours_from_coeffs(np.zeros((3, 6), np.float32))
    assert out["inner_lower"].dtype == torch.float32
    torch.testing.assert_close(toy_model.faces_from_coeffs(np.zeros((1, 6)))[0].float(),
                               toy_model.mean)


def test_wrong_coeff_shape(toy_model):
    with pytest.raises(FrameInputError) as e:
        toy_model.contours_from_coeffs(torch.zeros(4, 5))
    one_line_error(e, "coeffs", "(*, 6)", "(4, 5)")
    with pytest.raises(FrameInputError) as e:
        toy_model.project(torch.zeros(2, 79, 3))
    one_line_error(e, "faces", "(*, 80, 3)")


# ------------------------------------------------------------------------------ ICT

def test_ict_motion_model(ict_set, ict_model):
    m = ict_model
    assert m.components.shape == (12, ict_set.n_vertices, 3)
    assert m.expression_names == ict_set.expression_names
    assert 0 < m.contour_error_mm["mean"] <= m.contour_error_mm["max"] < 5.0
    assert float(m.cumulative_ratio()[-1]) > 0.9
    # T = 100 000 frames of contours in one go: a (T, N_k, 3) per path
    c = torch.randn(100_000, 12)
    out = m.contours_from_coeffs(c)
    assert out["outer_upper"].shape == (100_000, len(m.paths["outer_upper"]), 3)


# ------------------------------------------------------------------------------ files

def test_round_trip(tmp_path, toy_model):
    path = save_motion(toy_model, tmp_path / "motion.npz")
    back = load_motion(path)
    for k in ("mean", "components", "explained_variance", "explained_ratio", "faces", "axis",
              "neutral", "expression_modes"):
        torch.testing.assert_close(getattr(back, k), getattr(toy_model, k).to(getattr(back, k).dtype))
    for k in PATH_KEYS:
        torch.testing.assert_close(back.paths[k], toy_model.paths[k])
    assert back.contour_error_mm == pytest.approx(toy_model.contour_error_mm)
    assert back.expression_names == toy_model.expression_names
    assert back.regions == toy_model.regions and back.face_region == toy_model.face_region
    assert back.n_postures == N
    with np.load(path) as d:
        assert str(d["format"]) == MOTION_FORMAT


def test_round_trip_without_extras(tmp_path):
    m = fit_motion(toy_postures(n=6, extras=False), components=3)
    back = load_motion(save_motion(m, tmp_path / "m.npz"))
    assert back.neutral is None and not back.has_expression_modes


def _bad_file(tmp_path, model, **changes):
    src = save_motion(model, tmp_path / "good.npz")
    return rewrite_npz(src, tmp_path / "bad.npz", **changes)


def _with_nan(a):
    a = a.copy()
    a[2, 5, 0] = np.nan
    return a


@pytest.mark.parametrize("changes, words", [
    ({"format": np.array("liptorch-motion/9")}, ["format", "liptorch-motion/1"]),
    ({"format": np.array("liptorch-postures/1")}, ["format", "liptorch-motion/1"]),
    ({"components": None}, ["missing keys", "components"]),
    ({"components": _with_nan}, ["components", "finite", "(2, 5, 0)"]),
    ({"components": lambda a: a * 2}, ["orthonormal"]),
    ({"components": lambda a: a[:, :70]}, ["components", "(*, 80, 3)"]),
    ({"explained_variance": lambda a: a[:3]}, ["explained_variance", "(6,)"]),
    ({"outer_upper": lambda a: np.r_[a, 80]}, ["outer_upper", "0..79", "80"]),
    ({"n_postures": np.array(3)}, ["n_postures"]),
])
def test_malformed_files(tmp_path, toy_model, changes, words):
    path = _bad_file(tmp_path, toy_model, **changes)
    with pytest.raises(FrameInputError) as e:
        load_motion(path)
    one_line_error(e, str(path), *words)


# ------------------------------------------------------------------------------ CLI

def test_cli_motion(tmp_path, capsys, toy):
    src = save_postures(toy, tmp_path / "postures.npz")
    out = tmp_path / "motion.npz"
    assert main(["motion", str(src), "-o", str(out), "--components", "4"]) == 0
    text = capsys.readouterr().out
    assert "4 components" in text and "cumulative explained variance" in text
    assert "contour reconstruction error" in text and "mm" in text
    m = load_motion(out)
    assert m.n_components == 4
    assert f"{100 * float(m.cumulative_ratio()[-1]):.1f}%" in text


def test_cli_motion_errors(tmp_path, capsys, toy):
    bad = tmp_path / "bad.npz"
    np.savez(bad, format=np.array("liptorch-postures/0"))
    assert main(["motion", str(bad), "-o", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and "format" in err
    src = save_postures(toy, tmp_path / "postures.npz")
    assert main(["motion", str(src), "-o", str(tmp_path / "m.npz"), "--components", "50"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: components") and "\n" not in err
    assert not (tmp_path / "m.npz").exists()


def test_cli_ict_end_to_end(tmp_path, capsys):
    npz = require_ict()
    p, m = tmp_path / "postures.npz", tmp_path / "motion.npz"
    assert main(["postures", "--ict-npz", str(npz), "--seed", "2", "--count", "10", "-o", str(p)]) == 0
    assert main(["motion", str(p), "-o", str(m), "--components", "5"]) == 0
    model = load_motion(m)
    assert model.n_components == 5 and model.has_expression_modes
    capsys.readouterr()


# ------------------------------------------------------------------------------ weights, visemes

def test_weighted_pca_equals_repeated_postures():
    """A posture of weight w fits like w copies of it (the oracle: the unweighted PCA of the
    repeated postures)."""
    from dataclasses import replace

    ps = toy_postures(n=9, n_v=50, seed=4)
    w = np.array([1, 3, 1, 2, 1, 1, 5, 1, 1], dtype=np.float64)
    weighted = fit_motion(replace(ps, posture_weights=w), components=5)
    rep = np.repeat(np.arange(9), w.astype(int))
    copies = fit_motion(replace(ps, verts=ps.verts[rep], expr_weights=ps.expr_weights[rep]),
                        components=5)
    plain = fit_motion(ps, components=5)
    torch.testing.assert_close(weighted.mean, copies.mean, atol=1e-5, rtol=0)
    # same components (their signs are normalised alike) and variance shares
    torch.testing.assert_close(weighted.components, copies.components, atol=1e-4, rtol=0)
    torch.testing.assert_close(weighted.explained_ratio, copies.explained_ratio, atol=1e-9, rtol=0)
    # the variance: Σw · n / (n - 1) normalisation, the sample variance at unit weights
    n, n_rep = 9, len(rep)
    torch.testing.assert_close(weighted.explained_variance * (w.sum() * (n - 1) / n),
                               copies.explained_variance * (n_rep - 1), rtol=1e-9, atol=0)
    # and the weights matter (probe of the tolerances above: unit weights are 1e-1 away)
    assert float((plain.mean - copies.mean).abs().max()) > 1e-1


def test_viseme_projection_errors_of_the_motion_model(ict_set, ict_model, tmp_path):
    from liptorch.speech.visemes import append_visemes, viseme_postures

    joined = append_visemes(ict_set, viseme_postures(ict_set), 12.0)
    m = fit_motion(joined, components=12)
    assert list(m.viseme_error_mm) == joined.names[24:] and len(m.viseme_error_mm) == 10
    assert ict_model.viseme_error_mm == {}
    # oracle: least squares of each whole face over the components in numpy, then the
    # distances at the contour vertices (each once)
    A = m.components.double().reshape(12, -1).numpy().T
    mean = m.mean.double().reshape(-1).numpy()
    cv = joined.contour_vertices()
    for i, name in zip(joined.viseme_indices(), m.viseme_error_mm):
        x = joined.verts[i].astype(np.float64).reshape(-1)
        rec = (mean + A @ np.linalg.lstsq(A, x - mean, rcond=None)[0]).reshape(-1, 3)
        d = np.linalg.norm(rec[cv] - joined.verts[i][cv], axis=1)
        assert m.viseme_error_mm[name]["rms_mm"] == pytest.approx(np.sqrt((d ** 2).mean()), abs=1e-4)
        assert m.viseme_error_mm[name]["max_mm"] == pytest.approx(d.max(), abs=1e-4)
    # the motion file keeps them; files without them (older ones) load with none
    path = save_motion(m, tmp_path / "m.npz")
    back = load_motion(path).viseme_error_mm
    assert list(back) == list(m.viseme_error_mm)
    for name, e in m.viseme_error_mm.items():
        assert back[name] == pytest.approx(e, abs=1e-12)
    old = rewrite_npz(path, tmp_path / "old.npz", viseme_names=None, viseme_error_mm=None)
    assert load_motion(old).viseme_error_mm == {}
    half = rewrite_npz(path, tmp_path / "half.npz", viseme_error_mm=None)
    with pytest.raises(FrameInputError) as e:
        load_motion(half)
    one_line_error(e, "viseme_names", "viseme_error_mm", "together")
    neg = rewrite_npz(path, tmp_path / "neg.npz", viseme_error_mm=lambda a: -a)
    with pytest.raises(FrameInputError) as e:
        load_motion(neg)
    one_line_error(e, "viseme_error_mm", ">= 0")


def test_weighted_viseme_postures_are_spanned():
    """The point of `postures --visemes`: with the visemes among 40 postures at the default
    weight (0.5 × 40 = 20), a 12-component model spans them.  Measured on the fixture, identity
    4242 (bilabial, max over the contour vertices): 2.19 mm without them, 1.65 mm appended with
    weight 1, 0.15 mm with weight 20 (probe: fit_motion ignoring posture_weights fails both
    bounds below, 1.65 mm)."""
    from liptorch.sources.ict import ICTModel
    from liptorch.motion.postures import ict_postures
    from liptorch.speech.visemes import (append_visemes, ict_target_faces, viseme_coefficients,
                                         viseme_postures)

    ps = ict_postures(ICTModel.from_npz(require_ict()), 4242, 40)
    faces = ict_target_faces(ps)
    before = viseme_coefficients(fit_motion(ps, 12), faces)
    after = viseme_coefficients(fit_motion(append_visemes(ps, viseme_postures(ps), 20.0), 12), faces)
    b = before.row("bilabial")
    assert after.error_max_mm[b] < 0.4 and after.error_max_mm[b] < 0.2 * before.error_max_mm[b]
    others = [i for i, k in enumerate(after.keys) if k != "rest"]
    assert after.error_max_mm[others].max() < 0.6 * before.error_max_mm[others].max()
    assert set(after.in_postures) == set(after.keys) - {"rest"} and not before.in_postures


def test_cli_motion_reports_viseme_errors(tmp_path, capsys):
    p, m = tmp_path / "postures.npz", tmp_path / "motion.npz"
    assert main(["postures", "--ict-npz", str(require_ict()), "--seed", "3", "--count", "20",
                 "--visemes", "-o", str(p)]) == 0
    assert main(["motion", str(p), "-o", str(m), "--components", "12"]) == 0
    text = capsys.readouterr().out
    model = load_motion(m)
    e = model.viseme_error_mm["viseme:bilabial"]
    assert f"bilabial {e['rms_mm']:.2f}/{e['max_mm']:.2f}" in text
    assert "viseme projection error (contour vertices, RMS / max mm)" in text
