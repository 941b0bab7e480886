"""liptorch.geometry.contour_smoothing, liptorch.sources.ict.smoothpaths and the face cut along the
smooth contour (liptorch.render.seams.split_along_contour): issue 12, item 4."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import require_ict
from liptorch.errors import ContourError
from liptorch.geometry.contour_smoothing import ContourSmoothing, bspline_basis, evaluate, smooth_curve


def staircase(b: int = 3, n: int = 41, seed: int = 0) -> torch.Tensor:
    """(b, n, 2) paths like an ICT edge path: a smooth arch with steps of 1.2 mm in z every 8 mm
    and small runs back in θ."""
    g = torch.Generator().manual_seed(seed)
    x = torch.linspace(-25, 25, n, dtype=torch.float64)
    out = []
    for _ in range(b):
        shift = float(torch.rand(1, generator=g)) * 8
        z = 8 * (1 - (x / 25) ** 2) + 1.2 * torch.remainder(torch.floor((x + shift) / 8), 2)
        xx = x + 2.0 * (torch.rand(n, generator=g, dtype=torch.float64) - 0.5)
        xx[0], xx[-1] = x[0], x[-1]
        out.append(torch.stack([xx, z], -1))
    return torch.stack(out)


def _turn(p):
    """The largest direction change (radians) between neighbouring segments of ``p (B, N, 2)``."""
    t = p[:, 1:] - p[:, :-1]
    a = torch.atan2(t[..., 1], t[..., 0])
    return float((a[:, 1:] - a[:, :-1]).abs().max())


def _dist_to_curve(q, ctrl):
    from liptorch.geometry.polyline import project_on_polyline

    dense = evaluate(ctrl, 2001)
    return torch.linalg.vector_norm(project_on_polyline(q, dense)[0] - q, dim=-1)


@pytest.mark.slow
def test_basis_partition_of_unity_and_scipy():
    from scipy.interpolate import BSpline

    u = torch.linspace(0, 1, 101, dtype=torch.float64)
    for spans in (1, 4, 9):
        b = bspline_basis(u, spans)
        torch.testing.assert_close(b.sum(-1), torch.ones(101, dtype=torch.float64))
        knots = np.r_[[0.0] * 3, np.linspace(0, 1, spans + 1), [1.0] * 3]
        for k in range(spans + 3):
            c = np.zeros(spans + 3)
            c[k] = 1
            ref = BSpline(knots, c, 3)(u.numpy())
            np.testing.assert_allclose(b[:, k].numpy(), ref, atol=1e-12)


def test_smooth_curve_keeps_corners_monotone_and_within_tolerance():
    q = staircase()
    raw_back = float((torch.cummax(q[..., 0], 1).values - q[..., 0]).max())
    assert raw_back > 0.05  # the input does run back in θ
    ctrl = smooth_curve(q)
    e = evaluate(ctrl, 500)
    torch.testing.assert_close(e[:, 0], q[:, 0], rtol=0, atol=1e-12)   # corners exactly
    torch.testing.assert_close(e[:, -1], q[:, -1], rtol=0, atol=1e-12)
    assert bool((e[:, 1:, 0] - e[:, :-1, 0] > 0).all())                 # θ strictly increasing
    d = _dist_to_curve(q, ctrl)
    assert float(d.max()) <= ContourSmoothing().tolerance_mm
    # and the steps are gone: the curve turns far less between neighbouring samples than the path
    assert _turn(evaluate(ctrl, 41)) < 0.3 * _turn(q)


def test_tolerance_refuses_a_feature():
    q = staircase(1)
    with pytest.raises(ContourError, match=r"expected the curve within 0.2 mm of the path, got"):
        smooth_curve(q, ContourSmoothing(tolerance_mm=0.2))


def test_batched_equals_looped_and_gradcheck():
    q = staircase(4, seed=2)
    spans = 11
    batched = smooth_curve(q, spans=spans)
    looped = torch.cat([smooth_curve(q[i:i + 1], spans=spans) for i in range(len(q))])
    torch.testing.assert_close(batched, looped, rtol=0, atol=1e-10)
    small = staircase(1, n=12, seed=3).requires_grad_(True)
    torch.autograd.gradcheck(lambda x: evaluate(smooth_curve(x, spans=3, check=False), 9), (small,))


def test_settings_are_checked():
    from liptorch.errors import ConfigError

    with pytest.raises(ConfigError, match="knot_spacing_mm"):
        ContourSmoothing(knot_spacing_mm=0.1)
    with pytest.raises(ConfigError, match="enabled"):
        ContourSmoothing(enabled=1)


# ---- on the ICT fixture -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def model():
    from liptorch.sources.ict import ICTModel

    return ICTModel.from_npz(require_ict())


def test_contour_points_lie_on_edges_and_follow_the_smooth_curve(model):
    from liptorch.geometry.contours import contours_from_dict
    from liptorch.sources.ict import ict_contours
    from liptorch.sources.ict.smoothpaths import W_CLAMP, contour_points

    cp = contour_points(model)
    f = model.faces
    e = {tuple(sorted(x)) for x in np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]).tolist()}
    assert all(tuple(sorted(x)) in e for x in cp.edges.tolist())
    assert W_CLAMP <= cp.weights.min() and cp.weights.max() <= 1 - W_CLAMP
    paths = model.lip_paths()
    for k in ("outer_upper", "outer_lower"):  # the corners are the landmark vertices themselves
        assert cp.paths[k][0] == paths[k][0] and cp.paths[k][-1] == paths[k][-1]
    for seed in (3, 4242):
        face = model.face(model.identity_weights(seed), {"jawOpen": 0.2})
        smooth = contours_from_dict(ict_contours(model, face))
        raw = contours_from_dict(ict_contours(model, face, ContourSmoothing(enabled=False)))
        for k in ("outer_upper", "outer_lower"):
            r = float(smooth.frame.to_cyl(getattr(raw, k))[:, 0].mean())

            def q(c):
                cyl = c.frame.to_cyl(getattr(c, k))
                return torch.stack([cyl[:, 1] * r, cyl[:, 2]], -1)

            qs, qr = q(smooth), q(raw)
            assert bool((qs[1:, 0] > qs[:-1, 0]).all()), (seed, k)  # θ never runs back
            from liptorch.geometry.polyline import project_on_polyline
            d = torch.linalg.vector_norm(project_on_polyline(qr, qs)[0] - qr, dim=-1)
            # close to the path: 0.40-0.69 mm here; probe: knot_spacing_mm 8 or 12 (a flattened
            # bow) gives 0.82-0.87 mm and fails
            assert float(d.max()) < 0.75, (seed, k)
            # smoother: the largest turn between neighbouring segments is far below the path's
            # (0.25-0.58 against 0.92-1.73 rad; probe: knot_spacing_mm 0.6, i.e. no smoothing,
            # turns by 1.70-1.76 and runs back in θ: both assertions fail)
            assert _turn(qs[None]) < 0.5 * _turn(qr[None]), (seed, k, _turn(qs[None]), _turn(qr[None]))
        for k in ("inner_upper", "inner_lower"):
            torch.testing.assert_close(getattr(smooth, k), getattr(raw, k))


def test_split_along_contour_is_watertight_and_conserves_area(model):
    from liptorch.render.seams import boundary_edges, split_along_contour
    from liptorch.sources.ict.lippaths import region_faces
    from liptorch.sources.ict.smoothpaths import contour_points

    cp = contour_points(model)
    faces = region_faces(model, ["face"])
    v = cp.extend(model.face(model.identity_weights(3)))
    on_edge = {model.n_vertices + j: (int(a), int(b), float(w))
               for j, ((a, b), w) in enumerate(zip(cp.edges, cp.weights))}
    cut, replaced, parent = split_along_contour(
        faces, v, [cp.paths["outer_upper"], cp.paths["outer_lower"]], on_edge)

    def area(f):
        return np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1) / 2

    pieces = cut[(~replaced).sum():]
    # the pieces tile their parents exactly
    np.testing.assert_allclose(area(pieces).sum(), area(faces[replaced]).sum(), rtol=1e-9)
    for f in np.unique(parent)[:50]:
        np.testing.assert_allclose(area(pieces[parent == f]).sum(), area(faces[f:f + 1])[0], rtol=1e-9)
    assert area(pieces).min() > 1e-6  # no degenerate triangle
    assert len(np.unique(np.sort(cut, 1), axis=0)) == len(cut)  # no duplicate
    # no new boundary: the split mesh is open exactly where the face region is
    assert {tuple(e) for e in boundary_edges(cut).tolist()} == {tuple(e) for e in boundary_edges(faces).tolist()}
    # every contour step is now an edge of the mesh
    edges = {tuple(sorted(e)) for e in np.concatenate([cut[:, [0, 1]], cut[:, [1, 2]], cut[:, [2, 0]]]).tolist()}
    for k in ("outer_upper", "outer_lower"):
        p = cp.paths[k]
        assert all(tuple(sorted(e)) in edges for e in zip(p[:-1].tolist(), p[1:].tolist()))
    # consistently wound: no directed edge twice
    d = np.concatenate([cut[:, [0, 1]], cut[:, [1, 2]], cut[:, [2, 0]]])
    assert len(np.unique(d, axis=0)) == len(d)
