"""Batched animation with contact detection and correction, on an ICT speaker."""
import numpy as np
import pytest
import torch

from liptorch.animation.animator import N_GROUPS, LipAnimator, run_animation
from liptorch.errors import ConfigError
from liptorch.geometry.model import LipConfig, generate

from conftest import ict_animation_rig, require_native


def margin_penetration(verts, an) -> tuple[np.ndarray, np.ndarray]:
    """Independent oracle, numpy only, from the output vertices: how far each upper-lip section's
    margin lies below the lower lip (and each lower section's above the upper lip), mm.

    verts: (T, V, 3).  The margin of a section is its vertex ``visible_samples − 1`` (the extreme
    point, on the inner contour); its (θ, z) come from the animator's cylinder frame
    (θ = atan2(side, front) about ``up``, z along it); the other lip's margin height at that θ is
    interpolated linearly between its margins in section order (corner to corner), θ made
    non-decreasing by a running maximum: a margin that runs back past its neighbour (next to a
    corner, by 0.02 mm with the learned control points) is held at the neighbour's θ, the
    convention of the animator's margin lines; sorting instead would join the corner to the
    second section and see an overlap of 0.005 mm that the section order does not have.
    → (T, Nu+2), (T, Nl+2); −inf where a section lies outside the other lip's θ range, and at
    the two corners (shared by both lips, on both lines).
    """
    v = np.asarray(verts, np.float64)
    o, up, front = (np.asarray(t, np.float64) for t in (an.origin, an.up, an.front))
    rel = v - o
    z, th = rel @ up, np.arctan2(rel @ np.cross(up, front), rel @ front)
    S, M, mv = an.config.layout.n_sections, an.config.samples, an.config.visible_samples
    z, th = z.reshape(len(v), S, M)[..., mv - 1], th.reshape(len(v), S, M)[..., mv - 1]
    up_s, lo_s = an.config.layout.strips()
    pu, pl = [], []
    for f in range(len(v)):
        tu, zu, tl, zl = th[f, up_s], z[f, up_s], th[f, lo_s], z[f, lo_s]
        mu, ml = np.maximum.accumulate(tu), np.maximum.accumulate(tl)
        inside_u = (mu >= ml[0]) & (mu <= ml[-1])
        inside_l = (ml >= mu[0]) & (ml <= mu[-1])
        inside_u[[0, -1]] = inside_l[[0, -1]] = False  # the corners: on both lines
        pu.append(np.where(inside_u, np.interp(mu, ml, zl) - zu, -np.inf))
        pl.append(np.where(inside_l, zl - np.interp(ml, mu, zu), -np.inf))
    return np.array(pu), np.array(pl)


def _without_contact(an, co):
    """The animator's output for ``co`` with contact detection and correction off."""
    an.contact = False
    try:
        return an(co)
    finally:
        an.contact = True


@pytest.fixture(scope="module")
def rig():
    r = ict_animation_rig(3)
    model, w, contours, fit, motion = r["model"], r["w"], r["contours"], r["fit"], r["motion"]
    exprs = [{}, {"mouthPress": 1.0}, {"jawOpen": 0.3, "mouthClose": 0.3}, {"mouthRollUpper": 1.0, "mouthPress": 0.6},
             {"jawOpen": 0.4}, {"jawOpen": 0.25, "mouthFunnel": 0.5}, {"mouthPress": 0.5, "mouthSmile": 0.4}]
    from liptorch.sources.ict.smoothpaths import contour_points

    cp = contour_points(model)  # the motion model's faces end with the smooth contour points
    faces = torch.tensor(np.stack([cp.extend(model.face(w, e)) for e in exprs]), dtype=torch.float64)
    coeffs = motion.project(faces).double()
    # lips driven far into each other, the lower one rolled: the margin step's case (below)
    rolled = [{"mouthRollLower": 1.0, "mouthPress": 1.0}, {"mouthClose": 0.35, "mouthPress": 0.9, "mouthRollUpper": 0.5}]
    rolled = motion.project(torch.tensor(np.stack([cp.extend(model.face(w, e)) for e in rolled]), dtype=torch.float64))
    animator = LipAnimator(fit.params, LipConfig(), contours.frame, motion)
    return {"animator": animator, "coeffs": coeffs, "rolled": rolled.double(), "motion": motion, "params": fit.params,
            "frame": contours.frame}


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
    plain = _without_contact(an, co)
    for k in (4, 5):
        assert not res.corrected[k].any()
        torch.testing.assert_close(res.verts[k], plain.verts[k])


def test_lips_meet_where_corrected(rig, backend, monkeypatch):
    """Checked from the output vertices alone (numpy oracle): the pressed frames overlapped by
    more than 0.1 mm before; after the section correction no margin lies more than 0.1 mm inside
    the other lip anywhere across the mouth, corrected sections are closed, not opened (the lips
    touch there: |gap| ≤ 0.1 mm), and sections not corrected are untouched.  The slice separation
    after it (animation/separation.py) only moves vertices along the up axis, in frames with
    contact, by at most 2 mm (measured 1.51 mm on the rolled upper lip since it also keeps the
    lips apart along the triangles' edges, 1.14 mm at vertices only)."""
    import liptorch.animation.contact as contact_module

    an, co = rig["animator"], rig["coeffs"]
    final = an(co)
    monkeypatch.setattr(contact_module, "separate", lambda verts, *a, **k: (
        verts, torch.zeros(verts.shape[0], dtype=torch.bool)))
    # the section correction alone: the margin step after the separation is off too (on lips not
    # separated it may move sections that the separated lips leave alone)
    monkeypatch.setattr(an, "_part_margins", lambda verts: (verts, torch.zeros(verts.shape[0], dtype=torch.bool)))
    res = an(co)
    plain = _without_contact(an, co)
    pu0, pl0 = margin_penetration(plain.verts, an)
    pu1, pl1 = margin_penetration(res.verts, an)
    before = np.maximum(pu0.max(1), pl0.max(1))
    pressed = [1, 2, 3, 6]
    # the open frames do not overlap (the neutral frame 0 touches: its margins within 0.02 mm)
    assert (before[pressed] > 0.1).all() and (before[[4, 5]] <= 1e-9).all() and before[0] <= 0.02
    assert (np.maximum(pu1.max(1), pl1.max(1)) <= 0.1).all()
    np.testing.assert_allclose(res.penetration_before.numpy(), before.clip(0), atol=1e-9)
    up_s, lo_s = an.config.layout.strips()
    fix_u, fix_l = res.corrected[:, up_s].numpy(), res.corrected[:, lo_s].numpy()
    assert fix_u[pressed].any(1).all() and fix_l[pressed].any(1).all()
    for pen, fix in ((pu1, fix_u), (pl1, fix_l)):
        measured = fix & np.isfinite(pen)
        assert measured.sum() > 20
        assert (np.abs(pen[measured]) <= 0.1).all()
    M = an.config.samples
    same = ~res.corrected.repeat_interleave(M, 1)  # (T, V) vertices of sections not corrected
    assert torch.equal(res.verts[same], plain.verts[same])
    d = (final.verts - res.verts).double()
    up = an.up.double()
    along = d @ up
    assert float((d - along[..., None] * up).abs().max()) <= 1e-9
    assert float(along.abs().max()) <= 2.0 and float(along[[4, 5]].abs().max()) == 0.0
    assert torch.equal(final.corrected | res.corrected, final.corrected)


def test_animator_equals_generate_adapted(rig, backend):
    an, co = rig["animator"], rig["coeffs"]
    an.contact = False
    res = an(co)
    an.contact = True
    c = an.contours(co)
    ref = generate(c, rig["params"], LipConfig(), "adapted").verts
    torch.testing.assert_close(res.verts, ref, atol=1e-8, rtol=0)


@pytest.mark.slow
def test_batched_equals_frame_by_frame_and_chunked(rig, backend):
    an, co = rig["animator"], rig["coeffs"]
    batch = an(co)
    loop = torch.cat([an(co[k:k + 1]).verts for k in range(len(co))])
    torch.testing.assert_close(batch.verts, loop, atol=1e-9, rtol=0)
    small = LipAnimator(rig["params"], LipConfig(), rig["frame"], rig["motion"], chunk=3, backend=backend)
    torch.testing.assert_close(small(co).verts, batch.verts, atol=1e-9, rtol=0)
    torch.testing.assert_close(small(co).corrected, batch.corrected)


@pytest.mark.slow
def test_boxes_never_miss_an_overlap(rig, backend):
    """Property test: over random frames, every section whose margin lies inside the other lip
    (numpy oracle on the uncorrected lips) is in a flagged (upper group, lower group) pair."""
    an, motion = rig["animator"], rig["motion"]
    gen = torch.Generator().manual_seed(0)
    sd = motion.explained_variance[:12].double().sqrt()
    co = torch.randn(400, 12, generator=gen, dtype=torch.float64) * sd * 0.8
    flagged = an(co).flagged
    plain = _without_contact(an, co)
    pen_u, pen_l = margin_penetration(plain.verts, an)
    gu, gl = an.group_upper, an.group_lower  # (Nu+2, G), (Nl+2, G) memberships
    n_overlap = 0
    for f in range(len(co)):
        for s in np.nonzero(pen_u[f] > 0)[0].tolist():
            n_overlap += 1
            assert flagged[f][gu[s]].any(), (f, s)
        for s in np.nonzero(pen_l[f] > 0)[0].tolist():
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
    """The report describes the lips returned: counts and penetrations from the numpy oracle on
    those lips (and on the uncorrected ones), the backend that ran, and a throughput no faster
    than the wall time of the call allows."""
    import time

    an, co = rig["animator"], rig["coeffs"].float()
    t0 = time.perf_counter()
    lips, corrected, rep = run_animation(an, co)
    wall = time.perf_counter() - t0
    assert lips.shape == (7, 992, 3) and lips.dtype == np.float32
    res = an(co)
    np.testing.assert_array_equal(lips, res.verts.numpy())
    np.testing.assert_array_equal(corrected, res.corrected.any(1).numpy())
    plain = _without_contact(an, co)
    pu0, pl0 = margin_penetration(plain.verts, an)
    pu1, pl1 = margin_penetration(lips, an)
    before, after = np.maximum(pu0.max(1), pl0.max(1)), np.maximum(pu1.max(1), pl1.max(1))
    assert rep["frames"] == 7
    # the pressed four, and the neutral frame 0 where its margins touch (with the seed's control points)
    assert rep["contact_frames"] == int((before > 1e-6).sum()) >= 4 and (before[[1, 2, 3, 6]] > 0.1).all()
    assert rep["max_penetration_before_mm"] == pytest.approx(before.max(), abs=1e-5)
    assert rep["max_penetration_after_mm"] == pytest.approx(after.max(), abs=1e-5)
    assert rep["max_penetration_after_mm"] <= 0.1 < rep["max_penetration_before_mm"]
    assert corrected[[1, 2, 3, 6]].all() and not corrected[[4, 5]].any()
    assert rep["corrected_frames"] == int(corrected.sum())
    fl = res.flagged
    assert rep["flagged"]["frames"] == int(fl.flatten(1).any(1).sum()) >= rep["contact_frames"]
    assert rep["flagged"]["upper_groups"] == fl.any(2).sum(0).tolist()
    assert rep["flagged"]["lower_groups"] == fl.any(1).sum(0).tolist()
    assert rep["groups"] == N_GROUPS and rep["backend"] == backend
    assert 7 / wall <= rep["frames_per_s"] < float("inf")  # the module's own time is within the call's


def _mid_gap(verts, an) -> np.ndarray:
    """Independent measure of a seal, from the vertices alone (numpy): over the middle third of
    the mouth in θ, the upper lip's lowest visible point minus the lower lip's highest (mm along
    the cylinder axis; ≤ 0: the lips meet or press), per frame."""
    v = np.asarray(verts, np.float64)
    o, up, front = (np.asarray(t, np.float64) for t in (an.origin, an.up, an.front))
    rel = v - o
    z, th = rel @ up, np.arctan2(rel @ np.cross(up, front), rel @ front)
    vis = an.region.numpy() == 0
    upper = an.lip.numpy() == 0
    lo_t, hi_t = np.quantile(th[0, vis], [0.0, 1.0])
    mid = (th > lo_t + (hi_t - lo_t) / 3) & (th < hi_t - (hi_t - lo_t) / 3) & vis
    out = []
    for f in range(len(v)):
        zu = z[f, mid[f] & upper]
        zl = z[f, mid[f] & ~upper]
        out.append(zu.min() - zl.max())
    return np.array(out)


@pytest.mark.slow
def test_requested_seal_closes_open_lips(rig):
    """A requested closure (``seal``) rebuilds both lips to meet across the mouth: open frames
    become sealed (gap ≤ 0.5 mm over the middle third, measured independently), no penetration
    beyond 0.1 mm, frames without a request are bit-identical to an unsealed run."""
    an, co = rig["animator"], rig["coeffs"]
    open_frames = [4, 5]  # jawOpen 0.4; jawOpen 0.25 + funnel
    plain = an(co)
    gap0 = _mid_gap(plain.verts, an)
    assert (gap0[open_frames] > 3.0).all()  # really open before
    seal = torch.zeros(len(co), dtype=torch.bool)
    seal[open_frames] = True
    res = an(co, seal=seal)
    gap1 = _mid_gap(res.verts, an)
    assert (gap1[open_frames] <= 0.5).all(), gap1[open_frames]
    pu, pl = margin_penetration(res.verts, an)
    assert (np.maximum(pu.max(1), pl.max(1)) <= 0.1).all()
    others = [k for k in range(len(co)) if k not in open_frames]
    # sealed frames run on the PyTorch path, the others where "auto" puts them (both agree to
    # float rounding)
    torch.testing.assert_close(res.verts[others], plain.verts[others], rtol=0, atol=1e-9)
    assert res.corrected[open_frames].any(1).all()
    # batched == frame by frame
    for k in open_frames:
        one = an(co[k:k + 1], seal=seal[k:k + 1])
        torch.testing.assert_close(one.verts[0], res.verts[k], rtol=0, atol=1e-9)
    lips, corrected, rep = run_animation(an, co, seal=seal)
    assert rep["sealed_frames"] == 2
    assert rep["backend"] == ("native+torch" if an.resolved_backend(co) == "native" else "torch")
    np.testing.assert_allclose(lips, res.verts.float().numpy(), atol=1e-5)


def test_seal_refusals(rig):
    an, co = rig["animator"], rig["coeffs"]
    with pytest.raises(ConfigError, match=r"seal: expected \(7,\) bool"):
        an(co, seal=torch.ones(3, dtype=torch.bool))
    old = an.backend
    an.backend = "native"
    try:
        with pytest.raises(ConfigError, match="requested closures"):
            an(co, seal=torch.ones(len(co), dtype=torch.bool))
        # no seal requested: the native kernel still applies
        an(co, seal=torch.zeros(len(co), dtype=torch.bool))
    finally:
        an.backend = old


def _heights_and_lateral(verts, an):
    """numpy: the frames (T, V, 3), heights along up and lateral coordinates along up × front
    (T, V), and the upper-lip mask (V,)."""
    v = np.asarray(verts, np.float64)
    o, up, front = (np.asarray(t, np.float64) for t in (an.origin, an.up, an.front))
    side = np.cross(up, front)
    side /= np.linalg.norm(side)
    return v, (v - o) @ up, (v - o) @ side, np.asarray(an.lip) == 0


def slice_overlap_oracle(verts, an, width: float) -> np.ndarray:
    """Independent oracle, numpy only: (T,) the largest amount by which the lower lip's highest
    vertex lies above the upper lip's lowest in a vertical slice ``width`` mm wide across the
    mouth (lateral coordinate along up × front), over slices starting at 8 offsets."""
    v, h, x, upper = _heights_and_lateral(verts, an)
    worst = np.zeros(len(v))
    for f in range(len(v)):
        for off in np.linspace(0, width, 8, endpoint=False):
            b = np.floor((x[f] - off) / width).astype(int)
            for k in np.intersect1d(b[upper], b[~upper]):
                worst[f] = max(worst[f], h[f, ~upper & (b == k)].max() - h[f, upper & (b == k)].min())
    return worst


@pytest.mark.slow
def test_no_vertical_overlap_in_any_slice(rig, backend, monkeypatch):
    """After contact correction the lips never overlap in a vertical slice up to 1 mm wide
    (checked by the numpy oracle at 0.25, 0.5 and 1 mm and 8 slice offsets), also on lips driven
    into each other (mouthPress 1, rolled upper lip), and no margin lies inside the other lip's
    margin line by more than 0.001 mm; the report's penetration says the same.  Probes: without
    the margin step some is left, without the slice separation the pressed frames overlap by
    more than 0.1 mm in 1 mm slices.  (The margin step is needed where the slices hold vertices
    only: 0.026 mm are left without it on the rolled lower lip; with the edge samples nothing is
    left on this rig, and the seed's control points left 0.05 / 0.06 mm on ICT 4242 / 3 pressed
    lips, measured with margin lines sorted by θ.)"""
    import liptorch.animation.contact as contact_module

    an, co = rig["animator"], torch.cat([rig["coeffs"], rig["rolled"]])
    res = an(co)
    for width in (0.25, 0.5, 1.0):
        assert slice_overlap_oracle(res.verts, an, width).max() <= 1e-6, width
    pu, pl = margin_penetration(res.verts, an)  # the margin lines too (numpy oracle)
    assert np.maximum(pu.max(1), pl.max(1)).max() <= 1e-3
    assert float(res.penetration_after.max()) <= 1e-3
    vertices_only = contact_module.separate  # probe: without the margin step (and without the
    monkeypatch.setattr(an, "MARGIN_PASSES", 0)  # edge samples, which part these margins alone)
    monkeypatch.setattr(contact_module, "separate", lambda *a, edges=None, **k: vertices_only(*a, **k))
    assert float(an(co).penetration_after.max()) > 1e-3
    monkeypatch.setattr(contact_module, "separate", lambda verts, *a, **k: (
        verts, torch.zeros(verts.shape[0], dtype=torch.bool)))
    raw = an(co)
    assert slice_overlap_oracle(raw.verts, an, 1.0)[[1, 2, 3, 6]].max() > 0.1


@pytest.mark.slow
def test_separation_gradcheck_and_batching():
    """float64 gradcheck of the separation, and a batch equals its frames one by one."""
    from liptorch.animation.separation import separate

    g = torch.Generator().manual_seed(0)
    n = 24
    x = torch.linspace(-6, 6, n, dtype=torch.float64)
    up_l = torch.stack([x, 0.3 * torch.sin(x) + 0.05 * torch.rand(n, generator=g, dtype=torch.float64),
                        torch.zeros(n, dtype=torch.float64)], -1)
    lo_l = up_l.clone()
    lo_l[:, 1] = 0.3 * torch.sin(x + 0.1) + 0.2  # above the upper lip: overlapping
    lo_l[:, 0] += 0.13
    verts = torch.cat([up_l, lo_l])[None].repeat(3, 1, 1)
    verts[1, :, 1] += 0.1 * verts[1, :, 0]  # another slope
    verts[2, n:, 1] -= 1.0                   # apart: nothing moves
    lip = torch.cat([torch.zeros(n, dtype=torch.long), torch.ones(n, dtype=torch.long)])
    o = torch.zeros(3, dtype=torch.float64)
    up = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    front = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    out, moved = separate(verts, lip, o, up, front)
    assert moved.tolist() == [True, True, False] and torch.equal(out[2], verts[2])
    for f in range(3):
        one, _ = separate(verts[f:f + 1], lip, o, up, front)
        torch.testing.assert_close(one[0], out[f], rtol=0, atol=0)
    v = verts[:2].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: separate(t, lip, o, up, front)[0], (v,), eps=1e-7, atol=1e-6)
    # with edge samples (each lip a chain, 0.52 mm apart: one sample per edge)
    chain = torch.arange(n - 1)
    edges = torch.cat([torch.stack([chain, chain + 1], 1), torch.stack([chain, chain + 1], 1) + n])
    out_e, moved_e = separate(verts, lip, o, up, front, edges=edges)
    assert moved_e.tolist() == [True, True, False] and torch.equal(out_e[2], verts[2])
    for f in range(3):
        one, _ = separate(verts[f:f + 1], lip, o, up, front, edges=edges)
        torch.testing.assert_close(one[0], out_e[f], rtol=0, atol=0)
    assert torch.autograd.gradcheck(lambda t: separate(t, lip, o, up, front, edges=edges)[0], (v,),
                                    eps=1e-7, atol=1e-6)


def surface_overlap_oracle(verts, an) -> np.ndarray:
    """Independent oracle, numpy brute force: (T,) the largest amount by which the lower lip's
    surface (linear along its edges between two lower-lip vertices) lies above an upper-lip
    vertex at the same lateral position, or a lower-lip vertex above the upper lip's surface."""
    v, h, x, upper = _heights_and_lateral(verts, an)
    f = np.asarray(an.faces)
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1), axis=0)
    worst = np.full(len(v), -np.inf)
    for t in range(len(v)):
        for edges, query, sign in ((e[~upper[e].any(1)], np.flatnonzero(upper), 1.0),
                                   (e[upper[e].all(1)], np.flatnonzero(~upper), -1.0)):
            xa, xb = x[t, edges[:, 0]], x[t, edges[:, 1]]
            ha, hb = h[t, edges[:, 0]], h[t, edges[:, 1]]
            xq = x[t, query][:, None]
            inside = (np.minimum(xa, xb) <= xq) & (xq <= np.maximum(xa, xb)) & (xa != xb)
            w = np.where(inside, (xq - xa) / np.where(xa != xb, xb - xa, 1.0), 0.0)
            surf = ha + w * (hb - ha)  # (Q, E)
            d = sign * (surf - h[t, query][:, None])
            if inside.any():
                worst[t] = max(worst[t], float(d[inside].max()))
    return worst


@pytest.mark.slow
def test_no_overlap_along_the_triangles(rig, backend, monkeypatch):
    """No upper-lip vertex lies below the lower lip's surface at the same lateral position (nor
    a lower-lip vertex above the upper surface), by the brute-force oracle: the separation's
    edge samples.  Probe: without them (vertices only) the pressed frames cross by > 0.05 mm."""
    import liptorch.animation.contact as contact_module

    an, co = rig["animator"], rig["coeffs"]
    assert surface_overlap_oracle(an(co).verts, an).max() <= 1e-6
    vertices_only = contact_module.separate
    monkeypatch.setattr(contact_module, "separate", lambda *a, edges=None, **k: vertices_only(*a, **k))
    assert surface_overlap_oracle(an(co).verts, an).max() > 0.05


def _contact_line_gap(verts, an) -> np.ndarray:
    from liptorch.speech.measure import contact_line_gap_mm

    axis = np.stack([an.origin.numpy(), an.up.numpy(), an.front.numpy()])
    return contact_line_gap_mm(verts.detach().numpy(), an.lip.numpy(), axis, an.region.numpy(),
                               an.section.numpy())


def test_seal_presses_the_margins_together(rig):
    """A requested closure presses each section onto the meeting line (``LipSeals._press``): the
    gap along the contact line over the middle two thirds (each lip's margin linear between its
    sections) shrinks from the section correction's (the lips' curves run on past their margins
    and the slice separation parted them) to ≤ 0.1 mm, and penetration stays 0.  Measured on this
    rig's two open frames: 0.34 / 0.37 mm without the press (probe: ``_press`` returning its input
    fails here), 0.010 / 0.003 mm with it."""
    an, co = rig["animator"], rig["coeffs"]
    open_frames = [4, 5]
    seal = torch.zeros(len(co), dtype=torch.bool)
    seal[open_frames] = True
    res = an(co, seal=seal)
    gap = _contact_line_gap(res.verts, an)[open_frames]
    assert (gap <= 0.1).all(), gap
    assert float(res.penetration_after[open_frames].max()) <= 1e-9
    pu, pl = margin_penetration(res.verts, an)
    assert (np.maximum(pu.max(1), pl.max(1)) <= 0.1).all()


def test_seal_gradcheck(rig):
    """float64 gradcheck through a requested closure (section correction, press, separation)."""
    an = rig["animator"]
    co = rig["coeffs"][[4]].clone().requires_grad_(True)
    seal = torch.ones(1, dtype=torch.bool)
    assert torch.autograd.gradcheck(lambda x: an(x, seal=seal).verts[:, ::37], (co,), atol=1e-5,
                                    rtol=1e-4, fast_mode=True)


def _arkit_sweep(motion, frames: int = 61):
    """JawOpen 0.15 held, MouthClose swept 0 → 0.15 over ``frames`` frames (a second at 60 fps)."""
    from liptorch.motion.arkit import arkit_to_coeffs, arkit_to_ict

    names = ["JawOpen", "MouthClose"]
    w = np.zeros((frames, 2), np.float32)
    w[:, 0] = 0.15
    w[:, 1] = np.linspace(0.0, 0.15, frames)
    ict = arkit_to_ict(w, names, motion.expression_names)
    return w, names, arkit_to_coeffs(motion, torch.from_numpy(np.ascontiguousarray(ict))).float()


def test_arkit_seal_strength():
    """1 where ARKit calls the frame sealed, 0 up to the onset ratio and with the jaw shut, a
    raised cosine between (continuous, rising with MouthClose)."""
    from liptorch.motion.arkit import (SEAL_MIN_JAW, SEAL_ONSET_RATIO, SEAL_RATIO,
                                       arkit_seal_frames, arkit_seal_strength)

    close = np.linspace(0.0, 0.2, 401)
    w = np.stack([np.full_like(close, 0.15), close], 1)
    names = ["JawOpen", "MouthClose"]
    s = arkit_seal_strength(w, names)
    r = close / 0.15
    assert (s[arkit_seal_frames(w, names)] == 1).all() and (s[r >= SEAL_RATIO] == 1).all()
    assert (s[r <= SEAL_ONSET_RATIO] == 0).all()
    assert (np.diff(s) >= 0).all() and np.abs(np.diff(s)).max() < 0.02  # continuous, rising
    mid = np.argmin(np.abs(r - 0.5 * (SEAL_ONSET_RATIO + SEAL_RATIO)))
    assert s[mid] == pytest.approx(0.5, abs=0.02)
    shut = np.array([[SEAL_MIN_JAW * 0.5, SEAL_MIN_JAW * 0.5]])
    assert arkit_seal_strength(shut, names).tolist() == [0.0]


def test_arkit_sweep_closes_without_snaps(rig):
    """Sweeping MouthClose to JawOpen closes the lips monotonically once the closure's strength
    rises, with no frame step over 0.5 mm, and sealed (≤ 0.5 mm) at MouthClose = JawOpen.
    Measured on this rig: largest step 0.80 mm with the frames switched to sealed where
    MouthClose / JawOpen crosses 0.9 (the probe: ``run_animation`` with ``arkit_seal_frames``
    fails the step test), 0.18 mm with the strength."""
    from liptorch.animation.strength import run_with_strength
    from liptorch.motion.arkit import arkit_seal_strength

    an = rig["animator"]
    w, names, coeffs = _arkit_sweep(rig["motion"])
    s = arkit_seal_strength(w, names)
    lips, _, rep = run_with_strength(an, coeffs, s)
    gap = _mid_gap(torch.from_numpy(lips).double(), an)
    steps = np.diff(gap)
    assert np.abs(steps).max() <= 0.5, np.abs(steps).max()
    closing = s[1:] > 0
    assert (steps[closing] <= 0.02).all(), steps[closing].max()
    assert gap[-1] <= 0.5
    assert rep["partial_frames"] == int(((s > 0) & (s < 1)).sum()) > 5
    assert rep["max_penetration_after_mm"] <= 0.1


def test_run_with_strength_mixes_sealed_and_unsealed(rig):
    """σ = 1 / 0 frames are the sealed / plain run's; a σ = 0.3 frame is 0.3·sealed + 0.7·plain;
    a bool strength is the plain requested closure; bad strengths are refused in one line."""
    from liptorch.animation.strength import run_with_strength

    an, co = rig["animator"], rig["coeffs"]
    co = co[[4, 4, 4]].float()
    plain = run_animation(an, co)[0]
    sealed = run_animation(an, co, seal=torch.ones(3, dtype=torch.bool))[0]
    lips, _, rep = run_with_strength(an, co, np.array([0.0, 0.3, 1.0]))
    np.testing.assert_allclose(lips[0], plain[0], atol=1e-5)
    np.testing.assert_allclose(lips[2], sealed[2], atol=1e-5)
    np.testing.assert_allclose(lips[1], 0.3 * sealed[1] + 0.7 * plain[1], atol=1e-4)
    assert rep["frames"] == 3 and rep["sealed_frames"] == 1 and rep["partial_frames"] == 1
    lips_b, _, rep_b = run_with_strength(an, co, np.array([False, False, True]))
    np.testing.assert_allclose(lips_b[2], sealed[2], atol=1e-5)
    assert rep_b["partial_frames"] == 0
    with pytest.raises(ConfigError, match=r"strength: expected values in \[0, 1\]") as e:
        run_with_strength(an, co, np.array([0.0, 1.5, 0.0]))
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match=r"strength: expected \(3,\)"):
        run_with_strength(an, co, np.zeros(2))
