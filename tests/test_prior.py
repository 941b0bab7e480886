"""The learned interior prior (issue 12): its packaged file, its validation, and the fit it drives."""
import numpy as np
import pytest
import torch
import trimesh

from liptorch.errors import ConfigError, LiptorchError
from liptorch.fitting.fit import FitSettings, fit_speaker
from liptorch.geometry.contours import contours_from_dict
from liptorch.geometry.model import LipConfig, LipModel, default_params
from liptorch.geometry.prior import FORMAT, PriorFileError, default_path, load_prior, prior_params, prior_precision
from liptorch.sources.scanner import scan_mesh

from conftest import require_ict, rewrite_npz


def test_packaged_prior_loads_and_records_its_training():
    p = load_prior()
    assert str(p["format"]) == FORMAT
    assert p["train_identity_modes"].tolist() == [0, 40]  # modes 40..49 held out
    assert {"neutral", "smile", "jawOpen", "funnel", "pucker"} <= set(p["families"].tolist())
    assert int(p["n_faces"]) >= 100
    assert str(p["script"]) == "experiments/learn_lip_prior.py"
    cfg = LipConfig()
    S = cfg.layout.n_sections
    assert prior_params(cfg.layout).shape == (S, 15)
    lam = prior_precision(cfg.layout)
    assert lam.shape == (S, 14, 14) and bool((torch.linalg.eigvalsh(lam) > 0).all())
    # another layout is served too (interpolated along each lip)
    assert prior_params(LipConfig(n_upper=12, n_lower=7).layout).shape == (21, 15)


@pytest.mark.parametrize("change, message", [
    ({"format": np.array("liptorch.lip_prior/1")}, "format must be 'liptorch.lip_prior/2'"),
    ({"cov_lower": None}, "missing keys ['cov_lower']"),
    ({"x_upper": lambda x: x[::-1].copy()}, "x_upper must rise strictly from 0 to 1"),
    ({"mean_upper": lambda m: m[:-1]}, "mean_upper must have shape"),
    ({"mean_lower": lambda m: m * 100}, "mean_lower must lie in [-5, 5]"),
    ({"cov_upper": lambda c: -c}, "cov_upper must be positive definite"),
    ({"cov_lower": lambda c: c + np.triu(np.ones((14, 14)), 1)}, "cov_lower must be symmetric"),
    ({"mean_upper": lambda m: np.concatenate([m[:, :-1], np.ones((len(m), 1))], 1)}, "margin knots τ"),
])
def test_bad_prior_file_is_one_line_error(tmp_path, change, message):
    bad = rewrite_npz(default_path(), tmp_path / "bad.npz", **change)
    with pytest.raises(PriorFileError) as e:
        load_prior(bad)
    assert message in str(e.value) and "\n" not in str(e.value) and str(bad) in str(e.value)
    assert isinstance(e.value, LiptorchError)


def test_not_an_npz_is_one_line_error(tmp_path):
    bad = tmp_path / "junk.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PriorFileError) as e:
        load_prior(bad)
    assert "\n" not in str(e.value)


def test_settings_refuse_unknown_priors():
    with pytest.raises(ConfigError, match="control_prior: expected one of seed, learned, got 'mri'"):
        LipConfig(control_prior="mri")
    with pytest.raises(ConfigError, match="prior: expected one of fixed, learned"):
        FitSettings(prior="gaussian")


def test_learned_defaults_replace_the_seed_ones():
    """The learned means are the default control points; the seed's stay one setting away."""
    seed = default_params(LipConfig(control_prior="seed"))
    learned = default_params(LipConfig(control_prior="learned"))
    assert LipConfig().control_prior == "learned" and FitSettings().prior == "learned"
    assert torch.equal(default_params(LipConfig()), learned)
    assert torch.equal(learned, prior_params(LipConfig().layout))
    from liptorch.geometry.curves import upgrade

    assert (learned - upgrade(seed)).abs().max() > 0.05


@pytest.fixture(scope="module")
def ict_faces():
    """Fixture faces (identity modes 0..9 only: training modes of the prior, so this checks the
    mechanism, not the held-out accuracy, which experiments/fit_accuracy.py measures) with their
    scans and true faces (all regions: lips, mouth socket, teeth)."""
    from liptorch.sources.ict import ICTModel, face_mesh, ict_contours
    from liptorch.sources.ict.faces import mouth_scan_settings

    model = ICTModel.from_npz(require_ict())
    out = []
    for k, (seed, expr) in enumerate([(5, {}), (7, {"mouthFunnel": 0.4}), (11, {"jawOpen": 0.2, "mouthSmile": 0.4})]):
        verts = model.face(model.identity_weights(seed), expr)
        doc = ict_contours(model, verts)
        scan = scan_mesh(face_mesh(model, verts), mouth_scan_settings(doc, noise_mm=0.1, seed=k))
        out.append((contours_from_dict(doc), scan, face_mesh(model, verts, regions="all")))
    return out


def _hidden_error(model, contours, true, stage):
    with torch.no_grad():
        mesh = model(contours, stage)
    v = mesh.verts.double().numpy()[mesh.region.numpy() == 1]
    return float(trimesh.proximity.closest_point(true, v)[1].mean())


def _fit(contours, scan, cfg, **kw):
    fit = fit_speaker(scan, contours, cfg, FitSettings(prior="learned", **kw))
    m = LipModel(cfg)
    with torch.no_grad():
        m.params.copy_(fit.params)
    return fit, m


def test_learned_prior_fit_never_hurts_the_inside(ict_faces):
    """Adapted with the learned prior (the hidden half at its conditional mean given the fitted
    visible side): the hidden lip (mean distance to the true ICT face) is never more than
    0.05 mm worse than the thickness stage's, and adaptation brings the visible lip closer to the
    scan than thickness alone.  (The bound held on these faces with the old five-point curve
    only with the hidden hold w_hidden = 3, at the price of the visible fit; probed here:
    replacing the fitted hidden half by the start's plus a 0.1 (normalised) push of C5–C7 makes
    a face 0.05 mm worse, see test_the_inside_bound_is_tight_enough.)"""
    cfg = LipConfig(control_prior="learned")
    for contours, scan, true in ict_faces:
        fit, m = _fit(contours, scan, cfg)
        thick = _hidden_error(m, contours, true, "thickness")
        adapted = _hidden_error(m, contours, true, "adapted")
        assert adapted <= thick + 0.05, (thick, adapted)
        assert adapted < 1.5
        rep = fit.report
        assert rep["residual_rms_mm_median"] < 0.75 * rep["residual_rms_mm_thickness_median"], rep


def test_the_inside_bound_is_tight_enough(ict_faces):
    """The probe of the 0.05 mm bound above: the same fits with the hidden half C5–C7 pushed by
    0.1 (normalised units) make at least one face's hidden lip more than 0.05 mm worse than the
    thickness stage's, so the bound does guard the hidden half."""
    from liptorch.geometry.curves import HIDDEN

    cfg = LipConfig(control_prior="learned")
    worst = -1.0
    for contours, scan, true in ict_faces:
        _, m = _fit(contours, scan, cfg)
        with torch.no_grad():
            m.params[:, list(HIDDEN)] += 0.1
        worst = max(worst, _hidden_error(m, contours, true, "adapted") - _hidden_error(m, contours, true, "thickness"))
    assert worst > 0.05


def test_fit_moves_the_hidden_half_only_as_the_prior_says(ict_faces):
    """On a fixture face the scan moves the visible side and, with a strong conditional term
    (w_conditional = 1, hidden_shift "hold": the conditional term itself),
    the hidden half follows the learned conditional mean given it: the fitted C5–C7 equal
    μ_h + B (v − μ_v) to 0.03 (normalised).  Probed: without the conditional term
    (w_conditional = 0) the hidden half stays near the start, 0.21 from the conditional mean."""
    from liptorch.geometry.curves import HIDDEN, VISIBLE
    from liptorch.geometry.prior import prior_conditional

    cfg = LipConfig(control_prior="learned")
    contours, scan, _ = ict_faces[1]
    fit, _ = _fit(contours, scan, cfg, w_conditional=1.0, hidden_shift="hold")
    idx = torch.as_tensor(np.flatnonzero(fit.targets.valid))
    cond = {k: v[idx] for k, v in prior_conditional(cfg.layout).items()}
    v, h = list(VISIBLE), list(HIDDEN)
    p, p0 = fit.params[idx], fit.start[idx]
    want = cond["mean"][:, h] + (cond["gain"] @ (p[:, v] - cond["mean"][:, v]).unsqueeze(-1)).squeeze(-1)
    assert float((p[:, h] - want).abs().max()) < 0.03
    assert float((p[:, v] - p0[:, v]).abs().mean()) > 0.01  # the scan did move the visible side


def test_the_conditional_brings_the_inside_closer_to_the_truth(ict_faces):
    """Behaviour of the opt-in conditional (the defaults before issue 20 item 3: w_conditional
    0.0001, the smoothness on the hidden half too): over the fixture faces, the adapted hidden lip
    is on average more than 0.019 mm closer to the true ICT face than the thickness stage's
    (measured 0.026: the hidden half moves as the visible fit says about it).  Probed: without the
    conditional term (w_conditional = 0, the hidden half held by the smoothness term alone) the
    gain is 0.013 mm, and with the defaults (the hidden half at the start) 0.008."""
    cfg = LipConfig(control_prior="learned")
    gain = []
    for contours, scan, true in ict_faces:
        _, m = _fit(contours, scan, cfg, w_conditional=0.0001, w_smooth_hidden=0.002, w_learned=0.002,
                    hidden_shift="hold")
        gain.append(_hidden_error(m, contours, true, "thickness") - _hidden_error(m, contours, true, "adapted"))
    assert float(np.mean(gain)) > 0.019, gain


@pytest.mark.slow
def test_learned_mean_curves_do_not_fold():
    """The packaged prior's mean curves (margin solved, as the thickness stage makes them) never
    cross themselves in any section: the hidden half returns to P_b without looping over the lip.
    Probed: the prior rebuilt without learn_lip_prior.py's bend penalty (BEND = 0, one training
    identity) folds 58 of the 62 sections."""
    from liptorch.geometry import curves
    from helpers.curves import self_intersects

    p = curves.solve_middle_height(prior_params(LipConfig().layout))
    t = torch.linspace(0, 1, 200, dtype=torch.float64).expand(len(p), -1)
    pts = curves.curve_points(p, t).numpy()
    assert [s for s in range(len(p)) if self_intersects(pts[s])] == []


def test_the_shrunk_shift_brings_the_inside_closer_to_the_truth(ict_faces):
    """hidden_shift "shrunk" (the hidden half moved by the learned conditional's shift B (v − v⁰),
    shrunk toward the start where it is small; opt-in): over the fixture faces the adapted
    hidden lip is on average more than 0.02 mm closer to the true ICT face than the thickness
    stage's (measured 0.031; the conditional term before issue 20: 0.026).  Probed: hidden_shift
    "hold" (the default: the hidden half left at the start) gains 0.008 mm."""
    cfg = LipConfig(control_prior="learned")
    gain = []
    for contours, scan, true in ict_faces:
        _, m = _fit(contours, scan, cfg, hidden_shift="shrunk")
        gain.append(_hidden_error(m, contours, true, "thickness") - _hidden_error(m, contours, true, "adapted"))
    assert float(np.mean(gain)) > 0.02, gain
