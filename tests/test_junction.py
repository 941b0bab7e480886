"""The face/lip junction of the cut along the smooth contour (issue 12, item 4): the outer contour
never runs back in θ in any frame (its points slide along their mesh edges), and the shading
normals across the junction.

The ICT frames are those of tests/test_compose.py (identity 3 of the fixture, a jawOpen ramp to
0.5, under which the lower contour's points near the corners run back by 0.02 mm).
"""
from __future__ import annotations

import numpy as np
import pytest

from helpers.ict_frames import build_ict_frames


@pytest.fixture(scope="module")
def ict():
    return build_ict_frames()


# ---- θ never runs back -----------------------------------------------------------------------

AXIS = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # origin, up, front: θ = atan2(x, z)


def _chain_on_edges(xs, z=50.0):
    """A chain corner, points, corner at x = ``xs`` (r = z = 50 mm, so r·θ ≈ x), each point the
    middle of its own edge along x (±1 mm), one row of y each: verts, chain, edges, w."""
    n = len(xs)
    verts = [[-10.0, 0.0, z]]
    edges = []
    for i, x in enumerate(xs):
        verts += [[x - 1.0, -i, z], [x + 1.0, -i, z]]
        edges.append((len(verts) - 2, len(verts) - 1))
    verts.append([10.0, -n, z])
    start = len(verts)
    verts += [[x, -i, z] for i, x in enumerate(xs)]  # the points themselves, ids start..
    chain = np.r_[0, np.arange(start, start + n), start - 1]
    return np.asarray(verts), chain, np.asarray(edges), np.full(n, 0.5)


def _run_back(v, chain):
    th = np.arctan2(v[chain, 0], v[chain, 2]) * 50.0
    return float((np.maximum.accumulate(th) - th).max())


def test_slide_monotone_pools_the_points_that_run_back():
    from liptorch.render.seams import edge_slide_bounds, slide_monotone

    xs = [-6.0, -3.0, 0.0, -0.05, 2.0, 5.0]  # the third and fourth points run back by 0.05 mm
    v, chain, e, w = _chain_on_edges(xs)
    lo, hi = edge_slide_bounds(e, w)
    assert _run_back(v, chain) > 0.04
    before = v.copy()
    left = slide_monotone(v, chain, e, lo, hi, AXIS)
    assert left == 0.0 and _run_back(v, chain) == 0.0
    th = np.arctan2(v[chain, 0], v[chain, 2]) * 50.0
    assert (np.diff(th) > 0).all()  # strictly: a step of at least MIN_STEP_MM
    # the two meet half-way (least squares: both move 0.025 mm, by hand), the others stay
    moved = np.linalg.norm(v - before, axis=1)
    np.testing.assert_allclose(v[chain[3:5], 0], [-0.025, -0.025], atol=2e-4)
    assert moved[chain[[0, 1, 2, 5, 6, 7]]].max() < 1e-9
    # every point is still on its edge (y and z unchanged: the edges run along x)
    np.testing.assert_array_equal(v[chain[1:-1], 1:], before[chain[1:-1], 1:])


def test_slide_monotone_keeps_points_on_their_edges_and_reports_what_is_left():
    from liptorch.render.seams import edge_slide_bounds, slide_monotone

    # the points may not slide at all: nothing moves and the run-back is reported
    v, chain, e, w = _chain_on_edges([-6.0, 0.0, -0.05, 5.0])
    left = slide_monotone(v, chain, e, w.copy(), w.copy(), AXIS)
    assert left == pytest.approx(0.05, abs=2e-3)
    # a run-back of 1.5 mm on edges of ±1 mm (2 % kept from the ends: 0.96 mm of travel each
    # way): the two meet at 0, by hand
    v, chain, e, w = _chain_on_edges([-6.0, 0.75, -0.75, 5.0])
    lo, hi = edge_slide_bounds(e, w)
    assert slide_monotone(v, chain, e, lo, hi, AXIS) == 0.0
    np.testing.assert_allclose(v[chain[2:4], 0], [0.0, 0.0], atol=2e-4)
    # 2.5 mm: each stops at its bound (1.25 − 0.96 = 0.29, −0.29), pinned; 0.58 mm is left
    # (r·θ with r the chain's mean radius, 50.4 mm: 0.585)
    v, chain, e, w = _chain_on_edges([-6.0, 1.25, -1.25, 5.0])
    lo, hi = edge_slide_bounds(e, w)
    left = slide_monotone(v, chain, e, lo, hi, AXIS)
    np.testing.assert_allclose(v[chain[2:4], 0], [0.29, -0.29], atol=1e-9)
    assert left == pytest.approx(0.585, abs=1e-3)


def test_edge_slide_bounds_keep_the_order_on_a_shared_edge():
    from liptorch.render.seams import edge_slide_bounds

    # three points on edge (3, 7) (two given from 7), one alone on (1, 2)
    e = np.array([[3, 7], [7, 3], [3, 7], [1, 2]])
    w = np.array([0.2, 0.3, 0.9, 0.5])  # fractions from 3: 0.2, 0.7, 0.9
    lo, hi = edge_slide_bounds(e, w)
    # from 3: [0.02, 0.45], [0.45, 0.8], [0.8, 0.98]; the second one in its own fraction from 7
    np.testing.assert_allclose(lo, [0.02, 0.2, 0.8, 0.02])
    np.testing.assert_allclose(hi, [0.45, 0.55, 0.98, 0.98])


@pytest.mark.slow
def test_outer_contour_never_runs_back_in_any_frame(ict):
    from liptorch.render.compose import Composer
    from liptorch.render.junction import junction_gap, theta_reversal

    ff = ict["ff"]
    comp = Composer(ff)
    top = comp.topology
    assert set(top.slide) == {"outer_upper", "outer_lower"}
    rev = theta_reversal(comp)
    assert all((r == 0).all() for r in rev.values()), rev
    # probe: without the slide the jaw-open frames' lower contour runs back (0.02 mm measured)
    plain = Composer(ff)
    plain.topology.slide = None
    assert theta_reversal(plain)["outer_lower"].max() > 0.01
    # the points stay on their edges (the face's split triangles stay exact), moved a little,
    # and the lips still meet the hole exactly
    for k in range(ff.n_frames):
        v = comp.combined_verts(k).astype(np.float64)
        v0 = plain.combined_verts(k).astype(np.float64)
        for chain, edges, lo, hi in top.slide.values():
            p, a, b = v[chain[1:-1]], v[edges[:, 0]], v[edges[:, 1]]
            ab = b - a
            t = ((p - a) * ab).sum(1) / (ab * ab).sum(1)
            assert np.linalg.norm(a + t[:, None] * ab - p, axis=1).max() < 1e-4
            assert (t >= lo - 1e-4).all() and (t <= hi + 1e-4).all()
        assert np.linalg.norm(v - v0, axis=1).max() < 0.05
    assert (junction_gap(comp) == 0).all()


# ---- the shading normals across the junction -----------------------------------------------

def _hinge():
    """Two triangles meeting along the edge (0,0,0)-(1,0,0), each its own part (the edge's two
    vertices drawn in both, keys 0 and 1): A in the plane z = 0, its normal 2·area·n = (0, 0, 1);
    B continuing beyond the edge, folded up by 45°: (1,0,0) × (0,−1,1) = (0, −1, −1) (wound
    against A)."""
    va = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    vb = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 1.0]])
    f = np.array([[0, 1, 2]])
    return va, f, vb, f.copy()


def test_part_normals_share_one_area_weighted_normal_at_keyed_vertices():
    from liptorch.render.lighting import part_normals, vertex_normals

    va, fa, vb, fb = _hinge()
    ka, kb = np.array([0, 1, -1]), np.array([0, 1, -1])
    own_a, own_b = vertex_normals(va, fa), vertex_normals(vb, fb)
    na, nb = part_normals([va, vb], [fa, fb], [ka, kb])
    # by hand: B's (0, −1, −1) turned to A's side, (0, 1, 1), plus A's (0, 0, 1): (0, 1, 2)/√5
    e = np.array([0.0, 1.0, 2.0]) / np.sqrt(5.0)
    np.testing.assert_allclose(na[:2], [e, e], atol=1e-6)
    np.testing.assert_allclose(nb[:2], [-e, -e], atol=1e-6)  # in B's own orientation
    # the vertex without a key keeps its own part's normal, exactly
    np.testing.assert_array_equal(na[2], own_a[2])
    np.testing.assert_array_equal(nb[2], own_b[2])
    # B wound the other way round: the same normal, now on A's side for both
    na2, nb2 = part_normals([va, vb], [fa, fb[:, ::-1]], [ka, kb])
    np.testing.assert_allclose(na2[:2], [e, e], atol=1e-6)
    np.testing.assert_allclose(nb2[:2], [e, e], atol=1e-6)
    # B not a source: its keyed vertices take A's normal (in B's orientation), A keeps its own
    na3, nb3 = part_normals([va, vb], [fa, fb], [ka, kb], [True, False])
    np.testing.assert_allclose(nb3[:2], [[0, 0, -1], [0, 0, -1]], atol=1e-6)
    np.testing.assert_array_equal(na3, own_a)
    # without keys, each part's own normals
    n4 = part_normals([va, vb], [fa, fb], [None, None])
    np.testing.assert_array_equal(n4[0], own_a)
    np.testing.assert_array_equal(n4[1], own_b)


def test_part_normals_blend_a_point_on_an_edge_from_its_ends():
    from liptorch.render.lighting import part_normals, vertex_normals

    # a tent: two triangles sharing the edge 0-1, their normals (0, −1, 1)/√2 and (0, 1, 1)/√2
    # at vertices 2 and 3; vertex 4 (unused by any triangle) blended 1/4 of the way from 2 to 3
    v = np.array([[0.0, 0, 1], [1.0, 0, 1], [0.0, -1, 0], [0.0, 1, 0], [0.0, -0.5, 0.25]])
    f = np.array([[0, 2, 1], [0, 1, 3]])
    own = vertex_normals(v, f)
    np.testing.assert_allclose(own[2], [0, -1 / np.sqrt(2), 1 / np.sqrt(2)], atol=1e-6)
    (n,) = part_normals([v], [f], [None], None, [(np.array([4]), np.array([2]), np.array([3]),
                                                 np.array([0.25]))])
    m = 0.75 * own[2] + 0.25 * own[3]
    np.testing.assert_allclose(n[4], m / np.linalg.norm(m), atol=1e-6)
    np.testing.assert_array_equal(n[:4], own[:4])  # the others as vertex_normals gives them


def test_render_part_refuses_bad_normal_inputs():
    from liptorch.errors import ConfigError
    from liptorch.render.renderer import FaceRenderer, RenderPart

    f = np.array([[0, 1, 2]])
    for kw, word in ((dict(normal_keys=np.zeros(2, dtype=np.int64)), "normal_keys"),
                     (dict(normal_faces=np.array([[0, 1, 5]])), "normal_faces"),
                     (dict(normal_blend=np.array([[0.0, 1.0, 9.0, 0.5]])), "normal_blend"),
                     (dict(normal_blend=np.array([[0.0, 1.0, 2.0, 1.5]])), "normal_blend")):
        with pytest.raises(ConfigError, match=word):
            FaceRenderer([RenderPart(faces=f, n_verts=3, **kw)])


@pytest.mark.slow
def test_no_shading_step_across_the_junction_in_any_frame(ict):
    """The lips' rim and the face's boundary are lit with one normal (the face's) in every
    frame; the geometric crease (each part's own normals) is what the renderer's shared normals
    blend over.  Probe: without the parts' shading keys the step is the crease (median 37° in
    the middle of the fixture's mouth, measured)."""
    import dataclasses

    from liptorch.render.compose import Composer
    from liptorch.render.junction import junction_crease, junction_normals

    comp = Composer(ict["ff"])
    step = junction_normals(comp)
    assert step.shape[0] == ict["ff"].n_frames
    assert step.max() < 0.1, step.max()  # float32 rounding only
    crease = junction_crease(comp)
    assert np.median(crease) > 5.0  # the lip model meets the face at an angle
    plain = Composer(ict["ff"])
    plain._parts = [dataclasses.replace(p, normal_keys=None, normal_faces=None, normal_blend=None)
                    for p in plain._parts]
    np.testing.assert_allclose(junction_normals(plain), crease, atol=1e-3)
    assert np.median(junction_normals(plain)) > 5.0
