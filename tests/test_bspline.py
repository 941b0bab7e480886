import numpy as np
import pytest
import torch
from scipy.interpolate import BSpline

from liptorch.geometry import bspline, curves

from helpers.curves import self_intersects


def test_basis_matches_de_boor_and_scipy():
    rng = np.random.default_rng(0)
    ctrl = rng.normal(size=(5, 3))
    t = np.linspace(0, 1, 101)
    ours = bspline.evaluate(torch.tensor(ctrl), torch.tensor(t)).numpy()
    ref = np.array([bspline.de_boor(ctrl, x) for x in t])
    sp = BSpline(np.array(bspline.KNOTS), ctrl, 3)(t)
    np.testing.assert_allclose(ours, ref, atol=1e-12)
    np.testing.assert_allclose(ours, sp, atol=1e-12)


def test_derivatives_match_scipy():
    ctrl = np.random.default_rng(1).normal(size=(5, 2))
    t = np.linspace(0.01, 0.99, 37)
    sp = BSpline(np.array(bspline.KNOTS), ctrl, 3)
    for d in (1, 2):
        ours = bspline.evaluate(torch.tensor(ctrl), torch.tensor(t), derivative=d).numpy()
        np.testing.assert_allclose(ours, sp(t, nu=d), atol=1e-10)


def test_clamped_ends_and_partition_of_unity():
    t = torch.linspace(0, 1, 50, dtype=torch.float64)
    b = bspline.basis(t)
    torch.testing.assert_close(b.sum(-1), torch.ones_like(t))
    assert b[0, 0] == pytest.approx(1.0) and b[-1, -1] == pytest.approx(1.0)


def test_batched_leading_dims():
    ctrl = torch.randn(4, 3, 5, 2, dtype=torch.float64)
    t = torch.rand(4, 3, 7, dtype=torch.float64)
    out = bspline.evaluate(ctrl, t)
    loop = torch.stack([torch.stack([bspline.evaluate(ctrl[i, j], t[i, j]) for j in range(3)]) for i in range(4)])
    torch.testing.assert_close(out, loop)


def test_gradcheck_spline():
    ctrl = torch.randn(2, 5, 2, dtype=torch.float64, requires_grad=True)
    t = torch.tensor([[0.1, 0.3, 0.7], [0.2, 0.6, 0.9]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(bspline.evaluate, (ctrl, t))


def test_default_profiles_reach_lip_height_and_do_not_self_intersect():
    for p in (curves.DEFAULT_UPPER, curves.DEFAULT_LOWER):
        params = torch.tensor(p, dtype=torch.float64)
        t = curves.extreme_t(params)
        b = curves.curve_points(params, t[None])[0, 1]
        assert abs(b.item() - 1.0) < 2e-3
        pts = curves.curve_points(params, torch.linspace(0, 1, 200, dtype=torch.float64)).numpy()
        assert not self_intersects(pts)


def test_solve_middle_height_hits_target():
    params = torch.tensor([curves.DEFAULT_UPPER] * 3, dtype=torch.float64)
    params[1, 0] = -0.5
    params[2, 4] = 0.6
    out = curves.legacy_solve_middle_height(params, 1.0)
    t = curves.legacy_extreme_t(out)
    b = (bspline.basis(t) * curves.atr_control_polygon(out)[..., 1]).sum(-1)
    torch.testing.assert_close(b, torch.ones(3, dtype=torch.float64), atol=1e-9, rtol=0)


def test_span_polynomials_match_de_boor():
    """b(t) = Σ_j poly[span, j] t^j on each span equals de Boor's recursion (the reference)."""
    rng = np.random.default_rng(4)
    values = rng.normal(size=(6, 5))
    poly = bspline.span_polynomials(torch.from_numpy(values)).numpy()  # (6, 2, 4)
    assert poly.shape == (6, 2, 4)
    for t in (0.0, 0.13, 0.4999, 0.5, 0.77, 1.0):
        got = poly[:, int(t >= 0.5)] @ np.array([1, t, t * t, t ** 3])
        ref = [bspline.de_boor(v[:, None], t)[0] for v in values]
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_extreme_t_is_the_highest_point():
    """t* against scipy: the root of b'(t) (scipy's BSpline derivative, brentq) in the bracket of
    the highest of 2001 dense samples.  Probed: two Newton steps instead of four leave t* off by
    1.1e-8, a b'' with 5 c3 t instead of 6 c3 t by 1.4e-8, both outside 1e-9."""
    from scipy.optimize import brentq

    g = torch.Generator().manual_seed(1)
    base = torch.tensor([curves.DEFAULT_UPPER, curves.DEFAULT_LOWER] * 8, dtype=torch.float64)
    params = base + 0.1 * torch.randn(base.shape, generator=g, dtype=torch.float64)
    t_star = curves.legacy_extreme_t(params).numpy()
    ctrl = curves.atr_control_polygon(params).numpy()
    dense = np.linspace(0, 1, 2001)
    for c, ts in zip(ctrl, t_star):
        b = BSpline(np.array(bspline.KNOTS), c[:, 1], 3)
        i = int(np.argmax(b(dense)))
        assert 0 < i < len(dense) - 1
        ref = brentq(b.derivative(), dense[i - 1], dense[i + 1], xtol=1e-14)
        assert abs(ts - ref) < 1e-9, (ts, ref)
