"""Batched animation with contact detection and correction, on an ICT speaker."""
import numpy as np
import pytest
import torch

from liptorch.animate import N_GROUPS, LipAnimator, run_animation
from liptorch.errors import ConfigError
from liptorch.model import LipConfig, generate

from conftest import ict_animation_rig, require_native


@pytest.fixture(scope="module")
def rig():
    r = ict_animation_rig(3)
    model, w, contours, fit, motion = r["model"], r["w"], r["contours"], r["fit"], r["motion"]
    exprs = [{}, {"mouthPress": 1.0}, {"jawOpen": 0.3, "mouthClose": 0.3}, {"mouthRollUpper": 1.0, "mouthPress": 0.6},
             {"jawOpen": 0.4}, {"jawOpen": 0.25, "mouthFunnel": 0.5}, {"mouthPress": 0.5, "mouthSmile": 0.4}]
    faces = torch.tensor(np.stack([model.face(w, e) for e in exprs]), dtype=torch.float64)
    coeffs = motion.project(faces).double()
    animator = LipAnimator(fit.params, LipConfig(), contours.frame, motion)
    return {"animator": animator, "coeffs": coeffs, "motion": motion, "params": fit.params, "frame": contours.frame}


@pytest.fixture(params=["torch", "native"])
def backend(request, rig):
    """Run the test on the PyTorch reference and on the native kernel."""
    if request.param == "native":
        require_native()
    an = rig["animator"]
    old, an.backend = an.backend, request.param
    yield request.param
    an.backend = old


def test_contact_found_and_corrected(rig, backend):
    an, co = rig["animator"], rig["coeffs"]
    res = an(co)
    pressed = [1, 2, 3, 6]
    assert (res.penetration_before[pressed] > 0.1).all()
    assert (res.penetration_after <= 0.1).all()
    assert res.corrected[pressed].any(1).all()
    # open-mouth frames are untouched
    an.contact = False
    plain = an(co)
    an.contact = True
    for k in (4, 5):
        assert not res.corrected[k].any()
        torch.testing.assert_close(res.verts[k], plain.verts[k])


def test_lips_meet_where_corrected(rig, backend):
    """Corrected sections are closed, not opened: the lips touch (gap ≤ 0.1 mm) there."""
    an, co = rig["animator"], rig["coeffs"]
    res = an(co[[1]])
    geo_frames = an.contours(co[[1]])
    from liptorch.model import section_planes

    _, geo, _, _ = section_planes(geo_frames, an.config, an.params, "adapted")
    q = an._margins(res.verts, geo)
    pen_u, pen_l, _, _ = an._overlap(q)
    fix_u = res.corrected[0, an.strip_upper]
    assert fix_u.any()
    assert (pen_u[0, fix_u].abs() <= 0.1).all()


def test_animator_equals_generate_adapted(rig, backend):
    an, co = rig["animator"], rig["coeffs"]
    an.contact = False
    res = an(co)
    an.contact = True
    c = an.contours(co)
    ref = generate(c, rig["params"], LipConfig(), "adapted").verts
    torch.testing.assert_close(res.verts, ref, atol=1e-8, rtol=0)


def test_batched_equals_frame_by_frame_and_chunked(rig, backend):
    an, co = rig["animator"], rig["coeffs"]
    batch = an(co)
    loop = torch.cat([an(co[k:k + 1]).verts for k in range(len(co))])
    torch.testing.assert_close(batch.verts, loop, atol=1e-9, rtol=0)
    small = LipAnimator(rig["params"], LipConfig(), rig["frame"], rig["motion"], chunk=3, backend=backend)
    torch.testing.assert_close(small(co).verts, batch.verts, atol=1e-9, rtol=0)
    torch.testing.assert_close(small(co).corrected, batch.corrected)


def test_boxes_never_miss_an_overlap(rig):
    """Property test: over random frames, every overlap of the per-section test lies in a
    flagged (upper group, lower group) pair."""
    an, motion = rig["animator"], rig["motion"]
    gen = torch.Generator().manual_seed(0)
    sd = motion.explained_variance[:12].double().sqrt()
    co = torch.randn(400, 12, generator=gen, dtype=torch.float64) * sd * 0.8
    c = an.contours(co)
    from liptorch.model import section_planes
    from liptorch.surface import vertices

    _, geo, _, _ = section_planes(c, an.config, an.params, "adapted")
    verts = vertices(geo.p_o, geo.e_d, geo.e_h, geo.depth, geo.height, an.ab_fit.expand(len(co), -1, -1, -1))
    q = an._margins(verts, geo)
    flagged = an._boxes(q)
    pen_u, pen_l, _, _ = an._overlap(q)
    gu, gl = an.group_upper, an.group_lower  # (Nu+2, G), (Nl+2, G) memberships
    n_overlap = 0
    for f in range(len(co)):
        for s in torch.nonzero(pen_u[f] > 0).flatten().tolist():
            n_overlap += 1
            assert flagged[f][gu[s]].any(), (f, s)
        for s in torch.nonzero(pen_l[f] > 0).flatten().tolist():
            n_overlap += 1
            assert flagged[f][:, gl[s]].any(), (f, s)
    assert n_overlap > 50  # the random frames do overlap
    assert flagged.shape[1:] == (N_GROUPS, N_GROUPS)


def test_gradcheck_through_module(rig):
    an = rig["animator"]
    co = rig["coeffs"][[1, 4]].clone().requires_grad_(True)  # a corrected and an open frame
    assert torch.autograd.gradcheck(lambda x: an(x).verts[:, ::37], (co,), atol=1e-5, rtol=1e-4, fast_mode=True)


def test_bad_input(rig):
    an = rig["animator"]
    with pytest.raises(ConfigError, match="coeffs"):
        an(torch.zeros(3, 5, dtype=torch.float64))
    with pytest.raises(ConfigError, match="at least one frame"):
        an(torch.zeros(0, 12, dtype=torch.float64))


def test_run_animation_report(rig, backend):
    lips, corrected, rep = run_animation(rig["animator"], rig["coeffs"].float())
    assert lips.shape == (7, 992, 3) and lips.dtype == np.float32
    assert rep["frames"] == 7 and rep["contact_frames"] >= 4
    assert rep["max_penetration_after_mm"] <= 0.1 < rep["max_penetration_before_mm"]
    assert corrected[[1, 2, 3, 6]].all() and not corrected[[4, 5]].any()
    assert len(rep["flagged"]["upper_groups"]) == N_GROUPS and rep["frames_per_s"] > 0
