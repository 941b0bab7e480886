"""The default autograd fit is at least as accurate as the seed's per-section Nelder–Mead (issue 20
item 3), on the visible lip and on the inside of the mouth, measured against the true ICT face."""
import pytest
import torch
import trimesh

from liptorch.fitting.fit import FitSettings, fit_speaker
from liptorch.geometry.contours import contours_from_dict
from liptorch.geometry.model import LipModel

from conftest import require_ict

#: mm; Nelder–Mead stops within xatol = 1e-4 (normalised units, about 1e-3 mm per control
#: coordinate) of its optimum, which moves a face's mean distance by a few 1e-5 mm
TOLERANCE_MM = 0.0005


@pytest.fixture(scope="module")
def funnel_face():
    """A funnelled fixture face (identity 7, mouthFunnel 0.4: where the defaults before issue 20
    moved the inside away from the truth), its 0.1 mm-noise mouth scan and its true face."""
    from liptorch.sources.ict import ICTModel, face_mesh, ict_contours
    from liptorch.sources.ict.faces import mouth_scan_settings
    from liptorch.sources.scanner import scan_mesh

    model = ICTModel.from_npz(require_ict())
    verts = model.face(model.identity_weights(7), {"mouthFunnel": 0.4})
    doc = ict_contours(model, verts)
    scan = scan_mesh(face_mesh(model, verts), mouth_scan_settings(doc, noise_mm=0.1, seed=1))
    return contours_from_dict(doc), scan, face_mesh(model, verts, regions="all")


def _to_truth(contours, true, params) -> tuple[float, float]:
    """Mean distance (mm) of the adapted visible lip's vertices and of the inside's to the true face."""
    m = LipModel()
    with torch.no_grad():
        m.params.copy_(params)
        mesh = m(contours, "adapted")
    v = mesh.verts.double().numpy()
    vis = mesh.region.numpy() == 0
    d = lambda p: float(trimesh.proximity.closest_point(true, p)[1].mean())  # noqa: E731
    return d(v[vis]), d(v[~vis])


@pytest.fixture(scope="module")
def nelder_mead(funnel_face):
    contours, scan, true = funnel_face
    return _to_truth(contours, true, fit_speaker(scan, contours, settings=FitSettings(optimizer="nelder-mead")).params)


def test_autograd_fit_is_as_accurate_as_nelder_mead(funnel_face, nelder_mead):
    """Visible and inside, the default fit is within 0.0005 mm of Nelder–Mead's distance to the
    truth or nearer (measured: visible 0.0009 mm nearer, inside equal to 1e-5 mm).  Probed: the
    defaults before issue 20 (w_learned 0.002, w_conditional 0.0001, w_smooth_hidden 0.002) are
    0.0025 mm further on the visible lip and 0.0146 mm further inside; w_learned 0.002 alone
    0.0024 mm on the visible lip; w_smooth_hidden 0.002 alone 0.0062 mm inside."""
    contours, scan, true = funnel_face
    vis, ins = _to_truth(contours, true, fit_speaker(scan, contours).params)
    nm_vis, nm_ins = nelder_mead
    assert vis <= nm_vis + TOLERANCE_MM, (vis, nm_vis)
    assert ins <= nm_ins + TOLERANCE_MM, (ins, nm_ins)


def test_shrunk_hidden_shift_follows_the_evidence():
    """solvers.shrunk_hidden_shift: threshold 0 moves the hidden half by the full conditional shift
    B (v − v⁰); a shift whose Mahalanobis size m² is below the threshold leaves the start; between,
    the shift is scaled by 1 − k / m² (per section)."""
    from liptorch.fitting.problem import SectionProblem
    from liptorch.fitting.solvers import shrunk_hidden_shift
    from liptorch.geometry import curves

    g = torch.Generator().manual_seed(0)
    C = 3
    start = torch.rand(C, curves.N_PARAMS, generator=g, dtype=torch.float64)
    gain = torch.randn(C, 6, 8, generator=g, dtype=torch.float64)
    prob = SectionProblem(torch.zeros(C, 8, 2, dtype=torch.float64), torch.ones(C, 2, dtype=torch.float64), start,
                          torch.arange(C), torch.arange(C), cond_gain=gain,
                          cond_precision=torch.eye(6, dtype=torch.float64).expand(C, 6, 6))
    x = start.clone()
    x[:, :8] += 0.1 * torch.randn(C, 8, generator=g, dtype=torch.float64)
    shift = (gain @ (x[:, :8] - start[:, :8]).unsqueeze(-1)).squeeze(-1)
    m2 = (shift * shift).sum(-1)
    full = shrunk_hidden_shift(prob, x, FitSettings(shift_threshold=0.0))
    torch.testing.assert_close(full[:, 8:14], start[:, 8:14] + shift)
    torch.testing.assert_close(full[:, :8], x[:, :8])  # the visible side is the fit's
    k = float(m2.median())
    mid = shrunk_hidden_shift(prob, x, FitSettings(shift_threshold=k))
    want = start[:, 8:14] + (1 - k / m2).clamp_min(0).unsqueeze(-1) * shift
    torch.testing.assert_close(mid[:, 8:14], want)
    assert bool((mid[m2 <= k, 8:14] == start[m2 <= k, 8:14]).all())
