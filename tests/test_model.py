
import numpy as np
import pytest
import torch

from liptorch.geometry.contours import contours_from_dict
from liptorch.geometry.polyline import nearest_on_polyline, resample_polyline
from liptorch.errors import ConfigError
from liptorch.geometry.model import LipConfig, LipModel, default_params, generate
from liptorch.geometry.sections import depth_profile, q_coords
from liptorch.geometry.surface import vertex_normals

from conftest import analytic_contours_doc


@pytest.fixture
def contours(contours_doc):
    return contours_from_dict(contours_doc)


def _real_contours(source: str):
    if source.startswith("synth"):
        from liptorch.sources.synth import SpeakerParams, make_speaker

        return contours_from_dict(make_speaker(SpeakerParams.from_seed(int(source[5:]))).contours)
    from conftest import require_ict
    from liptorch.sources.ict import ict_contours

    model = _ict_model(require_ict())
    seed, expr = {"ict0": (0, {}), "ict7": (7, {"jawOpen": 0.25}), "ict4": (4, {"mouthSmile": 0.5})}[source]
    return contours_from_dict(ict_contours(model, model.face(model.identity_weights(seed), expr)))


_ICT = {}


def _ict_model(path):
    from liptorch.sources.ict import ICTModel

    if path not in _ICT:
        _ICT[path] = ICTModel.from_npz(path)
    return _ICT[path]


REAL = ["synth0", "synth3", "synth5", "ict0", "ict7", "ict4"]


def _seg_dist(p, poly):
    """Distance of points p (N, 3) to a polyline (R, 3)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    t = (((p[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)).clamp(0, 1)
    proj = a[None] + t[..., None] * ab[None]
    return (proj - p[:, None]).norm(dim=-1).min(-1).values


def test_layout_counts(contours):
    m = LipModel()
    out = m(contours, "basic")
    assert m.config.layout.n_sections == 62
    assert out.verts.shape == (62 * 16, 3)
    assert int((m.region == 0).sum()) == 62 * 8


@pytest.mark.parametrize("stage", ["basic", "thickness"])
def test_end_points_on_outer_contour_and_at_depth(contours, stage):
    cfg = LipConfig()
    out = LipModel(cfg)(contours, stage)
    V = out.verts.reshape(62, 16, 3)
    ou = resample_polyline(contours.outer_upper, cfg.resample)
    ol = resample_polyline(contours.outer_lower, cfg.resample)
    lip = out.lip.reshape(62, 16)[:, 0]
    d_u = _seg_dist(V[lip == 0, 0], ou)
    d_l = _seg_dist(V[lip == 1, 0], ol)
    assert max(d_u.max(), d_l.max()) < 1e-4
    cyl0 = contours.frame.to_cyl(V[:, 0])
    cyl1 = contours.frame.to_cyl(V[:, -1])
    x = cfg.layout.x()
    torch.testing.assert_close(cyl0[:, 0] - cyl1[:, 0], depth_profile(x, 12.0), atol=1e-4, rtol=0)
    torch.testing.assert_close(cyl0[:, 1:], cyl1[:, 1:], atol=1e-6, rtol=0)


@pytest.mark.slow
@pytest.mark.parametrize("source", REAL)
def test_thickness_reaches_inner_contour_real(source):
    test_thickness_reaches_inner_contour(_real_contours(source))


@pytest.mark.parametrize("source", REAL)
def test_end_points_real(source):
    test_end_points_on_outer_contour_and_at_depth(_real_contours(source), "thickness")


def test_thickness_reaches_inner_contour(contours):
    cfg = LipConfig()
    out = LipModel(cfg)(contours, "thickness")
    V = out.verts.reshape(62, 16, 3)
    geo = out.geometry
    q_ext = q_coords(geo.frame.to_cyl(V[None, :, cfg.visible_samples - 1]), geo.r_ref)[0]
    assert (q_ext - out.q_inner[0]).norm(dim=-1).max() < 1e-3  # exact on the smoothed P_i
    # and within 0.2 mm of the raw nearest inner-contour point
    iu = contours.inner_upper  # the raw inner contour, as the file gives it
    il = contours.inner_lower
    q_o = q_coords(geo.frame.to_cyl(V[None, :, 0]), geo.r_ref)
    qiu = q_coords(geo.frame.to_cyl(iu[None]), geo.r_ref)
    qil = q_coords(geo.frame.to_cyl(il[None]), geo.r_ref)
    lip = out.lip.reshape(62, 16)[:, 0]
    raw = torch.where((lip == 1)[None, :, None], nearest_on_polyline(q_o, qil), nearest_on_polyline(q_o, qiu))[0]
    corners = [0, cfg.layout.corner_b]
    raw[corners[0]] = 0.5 * (qiu[0, 0] + qil[0, 0])
    raw[corners[1]] = 0.5 * (qiu[0, -1] + qil[0, -1])
    assert (q_ext - raw).norm(dim=-1).max() < 0.2


def test_corners_shared_no_gap(contours):
    m = LipModel()
    out = m(contours, "thickness")
    faces = out.faces.numpy()
    sec = out.section.numpy()
    for s in (0, m.config.layout.corner_b):
        tri = np.flatnonzero(np.isin(faces, np.flatnonzero(sec == s)).any(1))
        other = sec[faces[tri]].ravel()
        # triangles touching a corner section reach into both lips
        assert (out.lip.numpy()[np.isin(sec, other)] == 0).any() and (out.lip.numpy()[np.isin(sec, other)] == 1).any()
    import trimesh
    tm = trimesh.Trimesh(out.verts.detach().numpy(), faces, process=False)
    assert tm.is_winding_consistent
    # the only open boundary is the outer contour (t = 0) and the interior boundary (t = 1)
    edges = tm.edges_sorted[trimesh.grouping.group_rows(tm.edges_sorted, require_count=1)]
    t = out.t.numpy()
    m_idx = np.arange(len(t)) % 16
    assert np.isin(m_idx[edges.ravel()], [0, 15]).all()


def test_outward_normals(contours):
    out = LipModel()(contours, "thickness")
    n = vertex_normals(out.verts[None], out.faces)[0]
    radial = contours.frame.radial(out.verts)
    vis = (out.region == 0) & (out.t > 0.05)
    frac = ((n[vis] * radial[vis]).sum(-1) > 0).double().mean()
    assert frac > 0.9


def test_section_curves_do_not_self_intersect(contours):
    out = LipModel()(contours, "thickness")
    g = out.geometry
    V = out.verts.reshape(62, 16, 3)
    for s in range(62):
        rel = V[s] - g.p_o[0, s]
        pts = torch.stack([(rel * g.e_d[0, s]).sum(-1), (rel * g.e_h[0, s]).sum(-1)], -1).numpy()
        from helpers.curves import self_intersects
        assert not self_intersects(pts), s


def test_uv_continuous_at_inner_contour(contours):
    cfg = LipConfig()
    out = LipModel(cfg)(contours, "thickness")
    uv = out.uv.reshape(62, 16, 2)
    mv = cfg.visible_samples
    jump = (uv[:, mv] - uv[:, mv - 1]).norm(dim=-1)
    step = (uv[:, mv - 1] - uv[:, mv - 2]).norm(dim=-1)
    assert (jump <= 1.01 * step + 1e-9).all()
    # the inside folds back toward the outer contour: its last sample maps half way back
    assert ((uv[:, -1] - uv[:, mv - 1]).norm(dim=-1) > 0.15 * (uv[:, 0] - uv[:, mv - 1]).norm(dim=-1)).all()


def test_batched_equals_looped():
    docs = [analytic_contours_doc(half_width=w, gap=g) for w, g in ((22, 0.5), (25, 1.5), (28, 4.0))]
    cs = [contours_from_dict(d) for d in docs]
    batch = cs[0].with_polylines(*(torch.stack([getattr(c, k) for c in cs]) for k in
                                   ("outer_upper", "outer_lower", "inner_upper", "inner_lower")))
    m = LipModel()
    for stage in ("basic", "thickness", "adapted"):
        out = m(batch, stage).verts
        loop = torch.stack([m(c, stage).verts for c in cs])
        torch.testing.assert_close(out, loop, atol=1e-9, rtol=0)


def test_float32_and_leading_dims(contours):
    m = LipModel()
    c32 = contours.to(dtype=torch.float32)
    out = m(c32, "thickness")
    assert out.verts.dtype == torch.float32
    ref = m(contours, "thickness").verts
    assert (out.verts.double() - ref).abs().max() < 1e-2
    two = contours.with_polylines(*(t.expand(2, 3, *t.shape) for t in contours.tensors()))
    assert m(two, "thickness").verts.shape == (2, 3, 992, 3)


@pytest.mark.slow
def test_gradcheck_contours_to_vertices():
    cfg = LipConfig(n_upper=4, n_lower=3, samples=6, visible_samples=3, resample=16)
    c = contours_from_dict(analytic_contours_doc(n=9))
    params = default_params(cfg)
    tensors = [t.clone().requires_grad_(True) for t in c.tensors()]

    def f(ou, ol, iu, il):
        return generate(c.with_polylines(ou, ol, iu, il), params, cfg, "thickness").verts

    assert torch.autograd.gradcheck(f, tuple(tensors), atol=1e-5, rtol=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("control_prior", ["seed", "learned"])
def test_gradcheck_params(control_prior):
    # seed: the (S, 6) five-point params through the upgrade; learned: (S, 15), the margin knot τ
    # included (its knots were once detached: the τ column's gradient was off by up to 30 mm)
    cfg = LipConfig(n_upper=4, n_lower=3, samples=6, visible_samples=3, resample=16, control_prior=control_prior)
    c = contours_from_dict(analytic_contours_doc(n=9))
    p = default_params(cfg).clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda q: generate(c, q, cfg, "adapted").verts, (p,), atol=1e-5, rtol=1e-4)


def test_depth_range_refused():
    with pytest.raises(ConfigError, match="depth_mm"):
        LipConfig(depth_mm=25)
    LipConfig(depth_mm=25, allow_any_depth=True)


def test_module_buffers_and_parameters():
    m = LipModel()
    assert [n for n, _ in m.named_parameters()] == ["params"]
    assert {"faces", "region", "lip", "section", "x", "default_params"} <= {n for n, _ in m.named_buffers()}
    with torch.no_grad():  # a fitted speaker: params away from the defaults
        m.params.add_(torch.linspace(-0.05, 0.05, m.params.numel(), dtype=m.params.dtype).reshape(m.params.shape))
    m2 = LipModel()
    assert not torch.equal(m2.params, m.params)
    m2.load_state_dict(m.state_dict())
    for name, value in m.state_dict().items():
        assert torch.equal(m2.state_dict()[name], value), name
    c = contours_from_dict(analytic_contours_doc())
    torch.testing.assert_close(m2(c, "adapted").verts, m(c, "adapted").verts, atol=0, rtol=0)
    # another layout's state dict (other S, V) is refused, and so is one with a key missing
    other = LipModel(LipConfig(n_upper=30))
    with pytest.raises(RuntimeError, match="size mismatch for params"):
        other.load_state_dict(m.state_dict())
    missing = {k: v for k, v in m.state_dict().items() if k != "params"}
    with pytest.raises(RuntimeError, match='Missing key.*"params"'):
        LipModel().load_state_dict(missing)
    assert torch.equal(other.params, LipModel(LipConfig(n_upper=30)).params)  # the refused load changed nothing
