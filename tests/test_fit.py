"""Speaker adaptation on a real ICT face (virtually scanned) and its failure modes."""
import json

import numpy as np
import pytest
import torch
import trimesh

from liptorch.cli import main
from liptorch.geometry.contours import contours_from_dict
from liptorch.errors import ScanError, SpeakerFileError
from liptorch.fitting.fit import FitSettings, build_problem, fit_speaker, optimize_autograd, optimize_nelder_mead, seed_residual
from liptorch.geometry.model import LipModel
from liptorch.sources.scanner import scan_mesh
from liptorch.fitting.speaker import Speaker, load_speaker, save_speaker

from conftest import require_ict


@pytest.fixture(scope="module")
def ict_case():
    from liptorch.sources.ict import ICTModel, face_mesh, ict_contours
    from liptorch.sources.ict.faces import mouth_scan_settings

    model = ICTModel.from_npz(require_ict())
    verts = model.face(model.identity_weights(3), {"jawOpen": 0.15})
    doc = ict_contours(model, verts)
    settings = mouth_scan_settings(doc, noise_mm=0.1, seed=1)
    scan = scan_mesh(face_mesh(model, verts), settings)
    return {"contours": contours_from_dict(doc), "doc": doc, "scan": scan, "true": face_mesh(model, verts, regions="all")}


@pytest.fixture(scope="module")
def ict_fit(ict_case):
    return fit_speaker(ict_case["scan"], ict_case["contours"])


def _distances(mesh_true, verts, mask):
    _, d, _ = trimesh.proximity.closest_point(mesh_true, verts[mask])
    return d


def test_adapted_ict_face_accuracy(ict_case, ict_fit):
    m = LipModel()
    with torch.no_grad():
        m.params.copy_(ict_fit.params)
    res = {}
    for stage in ("thickness", "adapted"):
        out = m(ict_case["contours"], stage)
        v = out.verts.detach().numpy()
        vis = out.region.numpy() == 0
        res[stage] = (_distances(ict_case["true"], v, vis).mean(), _distances(ict_case["scan"], v, vis),
                      _distances(ict_case["true"], v, ~vis).mean())
    assert res["adapted"][0] < 0.2  # visible surface, mean distance to the true face (mm)
    assert np.sqrt((res["adapted"][1] ** 2).mean()) < 0.25  # RMS to the scan
    assert res["adapted"][2] < 1.5  # inside of the mouth, mean to the true face
    assert res["thickness"][0] > 3 * res["adapted"][0]
    assert ict_fit.report["uncovered_sections"] == []


@pytest.mark.slow
def test_autograd_never_worse_than_nelder_mead(ict_case, ict_fit):
    t = ict_fit.targets
    g = {k: torch.as_tensor(v) for k, v in ict_fit.geometry.items()}
    sel = np.zeros_like(t.valid)
    sel[[1, 9, 20, 30, 41, 45, 51, 58]] = True
    sub = type(t)(t.points, t.valid & sel, t.curves)
    from liptorch.geometry.model import LipConfig

    prob, _ = build_problem(sub, g["p_o"], g["e_d"], g["e_h"], g["depth"], g["height"], ict_fit.start, LipConfig().layout)
    ours = optimize_autograd(prob, FitSettings(w_smooth=0.0, w_prior=0.0))
    nm = optimize_nelder_mead(prob)
    rms = lambda p: torch.sqrt((seed_residual(p, prob) ** 2).sum(-1).mean(-1))  # noqa: E731
    assert (rms(ours) <= rms(nm) + 1e-3).all(), (rms(ours), rms(nm))


def test_holes_are_reported_and_the_rest_fits(ict_case):
    scan = ict_case["scan"].copy()
    centers = scan.triangles_center
    keep = ~((centers[:, 0] > 4) & (centers[:, 0] < 9))  # a vertical band through the lips
    holed = trimesh.Trimesh(scan.vertices, scan.faces[keep], process=False)
    res = fit_speaker(holed, ict_case["contours"])
    unc = res.report["uncovered_sections"]
    assert 2 <= len(unc) <= 20
    p_o = res.geometry["p_o"]
    assert all(3 < p_o[s, 0] < 10 for s in unc)
    torch.testing.assert_close(res.params[unc], res.start[unc])
    assert np.nanmedian(res.residual_rms_mm) < 0.2


def test_scan_errors(ict_case):
    c = ict_case["contours"]
    far = ict_case["scan"].copy()
    far.apply_translation([0, 300, 0])
    with pytest.raises(ScanError, match="does not cover the mouth"):
        fit_speaker(far, c)
    with pytest.raises(ScanError, match="expected a mesh with triangles"):
        fit_speaker(trimesh.Trimesh(), c)
    bad = ict_case["scan"].copy()
    v = bad.vertices.copy()
    v[5] = np.nan
    with pytest.raises(ScanError, match="NaN"):
        fit_speaker(trimesh.Trimesh(v, bad.faces, process=False), c)
    # triangles without area: refused; a surface after 1024 degenerate triangles still counts
    scan = ict_case["scan"]
    flat = np.repeat(scan.faces[:, :1], 3, axis=1)  # every triangle one vertex three times
    with pytest.raises(ScanError, match="of zero area"):
        fit_speaker(trimesh.Trimesh(scan.vertices, flat, process=False), c)
    late = np.vstack([flat[:2000], scan.faces])
    assert fit_speaker(trimesh.Trimesh(scan.vertices, late, process=False), c).report["covered_sections"] > 40


def test_speaker_file_roundtrip_and_versions(tmp_path, ict_case, ict_fit):
    from liptorch.geometry.model import LipConfig

    path = tmp_path / "s.pt"
    save_speaker(path, Speaker(ict_case["contours"], LipConfig(), ict_fit.params, ict_fit.start, ict_fit.report))
    sp = load_speaker(path)
    torch.testing.assert_close(sp.params, ict_fit.params.double())
    doc = torch.load(path, weights_only=True)
    for version, needle in ((3, "newer"), (0, "version 1 or 2")):
        doc["version"] = version
        torch.save(doc, tmp_path / "v.pt")
        with pytest.raises(SpeakerFileError, match=needle):
            load_speaker(tmp_path / "v.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a speaker")
    with pytest.raises(SpeakerFileError):
        load_speaker(tmp_path / "junk.pt")


def _check_fit_plot(path):
    """fit.png: 990 × 675 px (11 × 7.5 in at 90 dpi); the top half holds the residual curves of
    both lips (tab:red upper, tab:blue lower), each quarter of the bottom half one section plot
    with its fitted curve (tab:red) and control polygon (tab:green)."""
    from PIL import Image

    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    assert img.shape == (675, 990, 3)
    H, W = img.shape[:2]

    def count(region, rgb):
        return int((np.abs(region - np.asarray(rgb)).max(-1) < 40).sum())

    red, blue, green = (214, 39, 40), (31, 119, 180), (44, 160, 44)
    top = img[: H // 2]
    assert count(top, red) > 300 and count(top, blue) > 300, (count(top, red), count(top, blue))
    for i in range(4):
        panel = img[H // 2:, i * W // 4:(i + 1) * W // 4]
        assert count(panel, red) > 40 and count(panel, green) > 30, (i, count(panel, red), count(panel, green))
    assert count(img[: H // 2], green) < 50  # no control polygon in the residual panel


@pytest.mark.slow
def test_cli_fit_export_end_to_end(tmp_path, ict_case, capsys):
    ict_case["scan"].export(tmp_path / "scan.ply")
    (tmp_path / "c.json").write_text(json.dumps(ict_case["doc"]))
    rc = main(["fit", "--scan", str(tmp_path / "scan.ply"), "--contours", str(tmp_path / "c.json"),
               "-o", str(tmp_path / "speaker.pt"), "--report", str(tmp_path / "fit.json"), "--plot", str(tmp_path / "fit.png")])
    assert rc == 0
    rep = json.loads((tmp_path / "fit.json").read_text())
    assert {"optimizer", "targets_s", "optimize_s", "residual_rms_mm", "uncovered_sections"} <= set(rep)
    assert len(rep["residual_rms_mm"]) == 62
    _check_fit_plot(tmp_path / "fit.png")
    for stage in ("basic", "thickness", "adapted"):
        assert main(["export", str(tmp_path / "speaker.pt"), "--stage", stage, "-o", str(tmp_path / f"{stage}.ply")]) == 0
    from liptorch.io.meshes import read_lip_ply

    a = read_lip_ply(tmp_path / "adapted.ply")
    assert set(np.unique(a["region"])) == {0, 1} and a["section"].max() == 61
    capsys.readouterr()
    doc = torch.load(tmp_path / "speaker.pt", weights_only=True)
    doc["version"] = 7
    torch.save(doc, tmp_path / "future.pt")
    assert main(["export", str(tmp_path / "future.pt"), "-o", str(tmp_path / "x.ply")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "version" in err
    assert not (tmp_path / "x.ply").exists()


@pytest.mark.slow
def test_cli_fit_prior_choice(tmp_path, ict_case, capsys):
    """``fit --prior``: the learned prior by default, the seed's profile on request; the speaker
    file keeps the choice, and the two fits differ inside the mouth, not on the visible lip."""
    ict_case["scan"].export(tmp_path / "scan.ply")
    (tmp_path / "c.json").write_text(json.dumps(ict_case["doc"]))
    sp = {}
    for prior in ("learned", "seed"):
        extra = [] if prior == "learned" else ["--prior", "seed"]
        assert main(["fit", "--scan", str(tmp_path / "scan.ply"), "--contours", str(tmp_path / "c.json"),
                     "-o", str(tmp_path / f"{prior}.pt")] + extra) == 0
        assert f"{prior} prior" in capsys.readouterr().out
        sp[prior] = load_speaker(tmp_path / f"{prior}.pt")
        assert sp[prior].config.control_prior == prior
    with torch.no_grad():
        v = {k: s.model()(s.contours, "adapted") for k, s in sp.items()}
    d = (v["learned"].verts - v["seed"].verts).norm(dim=-1)
    visible = v["learned"].region == 0
    assert float(d[~visible].max()) > 0.5  # the inside of the mouth differs
    assert float(d[visible].median()) < 0.1  # the scan pins the visible lip in both
    assert main(["fit", "--scan", str(tmp_path / "scan.ply"), "--contours", str(tmp_path / "c.json"),
                 "-o", str(tmp_path / "x.pt"), "--prior", "mri"]) == 2
    assert "--prior" in capsys.readouterr().err


def test_seed_jacobian_matches_autograd_and_finite_differences():
    """The closed-form Levenberg–Marquardt Jacobian (by the 14 control coordinates; τ fixed)
    against autograd and central differences of seed_residual, on curves whose margin lies
    before and after the seed's knot 0.5.  Probed: with the columns shifted by one control point
    (n0 = basis[..., 0:-2]) it is off by 8 mm per unit."""
    from liptorch.fitting.fit import SectionProblem, seed_jacobian
    from liptorch.geometry.curves import DEFAULT_LOWER, DEFAULT_UPPER, N_COORDS, TAU, upgrade

    g = torch.Generator().manual_seed(0)
    base = torch.tensor([DEFAULT_UPPER, DEFAULT_LOWER] * 4, dtype=torch.float64)
    base[0, 1] += 0.5  # margin before 0.5
    params = upgrade(base)
    params[:, :N_COORDS] += 0.08 * torch.randn(len(params), N_COORDS, generator=g, dtype=torch.float64)
    assert bool((params[:, TAU] < 0.5).any()) and bool((params[:, TAU] > 0.5).any())
    C, mv = len(params), 9
    prob = SectionProblem(torch.rand(C, mv, 2, generator=g, dtype=torch.float64),
                          2 + 6 * torch.rand(C, 2, generator=g, dtype=torch.float64),
                          params.clone(), torch.arange(C), torch.arange(C))
    J = seed_jacobian(params, prob)
    assert J.shape == (C, 2 * mv, N_COORDS)
    tau = params[:, TAU:]
    res = lambda x: seed_residual(torch.cat([x, tau], -1), prob).reshape(C, -1)  # noqa: E731
    x = params[:, :N_COORDS]
    auto = torch.autograd.functional.jacobian(res, x)
    auto = torch.stack([auto[c, :, c] for c in range(C)])  # sections are independent: the diagonal blocks
    torch.testing.assert_close(J, auto, rtol=0, atol=1e-7)
    h = 1e-6
    fd = torch.stack([(res(x + h * e) - res(x - h * e)) / (2 * h) for e in torch.eye(N_COORDS, dtype=torch.float64)], -1)
    torch.testing.assert_close(J, fd, rtol=0, atol=1e-6)
    assert float(J[..., 8:].abs().max()) == 0.0  # the hidden half never enters the visible residual


def test_analytic_and_autograd_jacobians_fit_alike(ict_case, ict_fit):
    """The fit with the autograd reference Jacobian and the per-section reference targets lands
    on the same parameters as the default fit (to 1e-8 in normalised units).  Probed: with the
    closed-form Jacobian missing its ∂t*/∂b term the fit ends 1.2 units away."""
    from liptorch.fitting.targets import TargetSettings

    ref = fit_speaker(ict_case["scan"], ict_case["contours"],
                      settings=FitSettings(jacobian="autograd", targets=TargetSettings(method="per-section")))
    assert ref.report["covered_sections"] == ict_fit.report["covered_sections"]
    torch.testing.assert_close(ict_fit.params, ref.params, rtol=0, atol=1e-8)


def test_version_1_speaker_file_loads_with_its_old_lips():
    """tests/data/speaker_v1.pt was written by liptorch f71599d (the seed's five-point curves,
    params (62, 6)); speaker_v1_lips.npz holds the lips that code made of it (basic, thickness,
    adapted).  Read now, its params are mapped to (62, 15) and every stage's vertices are the
    old ones to float64 rounding (1e-9 mm; probed: knots without the seed's 0.5, κ = τ/2 for
    every τ, so that the seed's curves are no longer represented exactly, move them by 0.001 mm)."""
    from pathlib import Path

    data = Path(__file__).parent / "data"
    sp = load_speaker(data / "speaker_v1.pt")
    assert sp.params.shape == (62, 15) and sp.start_params.shape == (62, 15)
    old = np.load(data / "speaker_v1_lips.npz")
    m = sp.model()
    for stage in ("basic", "thickness", "adapted"):
        with torch.no_grad():
            v = m(sp.contours, stage).verts.double().numpy()
        np.testing.assert_allclose(v, old[stage], rtol=0, atol=1e-9, err_msg=stage)
