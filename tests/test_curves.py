"""The version-2 section curve: a margin knot, a hidden half of its own, the seed's curves kept exactly."""
import numpy as np
import pytest
import torch
from scipy.interpolate import BSpline
from scipy.optimize import brentq

from liptorch.errors import ConfigError
from liptorch.geometry import bspline, curves


def _legacy_params(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    base = torch.tensor([curves.DEFAULT_UPPER, curves.DEFAULT_LOWER] * (n // 2), dtype=torch.float64)
    p = base + 0.1 * torch.randn(base.shape, generator=g, dtype=torch.float64)
    p[0, 1] += 0.5  # a high first control point: this curve's extreme point lies before the seed's knot 0.5
    return p


def _legacy_ctrl(p6: np.ndarray) -> np.ndarray:
    """The seed's five control points (P_o, C1, C2, C3, P_b) of a (6,) parameter row."""
    return np.concatenate([[0.0, 0.0], p6, [1.0, 0.0]]).reshape(5, 2)


def _v2_params(n: int, seed: int, taus=(0.3, 0.5, 0.62, 0.8)) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, curves.N_COORDS, generator=g, dtype=torch.float64) * 1.5 - 0.25
    tau = torch.tensor([taus[i % len(taus)] for i in range(n)], dtype=torch.float64)
    return torch.cat([x, tau[:, None]], -1)


@pytest.mark.slow
def test_legacy_params_reproduce_the_seed_curve_exactly():
    """Old (..., 6) params, upgraded, are the seed's five-point curve: points against scipy's
    BSpline on the seed's knots (float64, within 1e-14), tangents off the margin within 1e-12, and
    τ = the seed curve's extreme point (the root of b′, brentq).  One curve has its extreme point
    before the seed's knot 0.5, the others after it.  Probed: knots without the seed's 0.5 (κ = τ/2
    for every τ: the solve then cannot represent the seed's curve) are off by 6e-5."""
    p6 = _legacy_params(16, 2)
    p = curves.upgrade(p6)
    assert p.shape == (16, curves.N_PARAMS)
    tau = p[:, curves.TAU].numpy()
    assert tau.min() < 0.5 < tau.max()
    t = np.linspace(0, 1, 401)
    ours = curves.curve_points(p, torch.as_tensor(t).expand(16, -1)).numpy()
    dense = np.linspace(0, 1, 4001)
    for k, row in enumerate(p6.numpy()):
        spl = BSpline(np.array(bspline.KNOTS), _legacy_ctrl(row), 3)
        np.testing.assert_allclose(ours[k], spl(t), rtol=0, atol=1e-14)
        off = np.abs(t - tau[k]) > 1e-9
        d = (curves.basis(p[k], torch.as_tensor(t), 1) @ curves.control_polygon(p[k])).numpy()
        np.testing.assert_allclose(d[off], spl(t, nu=1)[off], rtol=0, atol=1e-12)
        hb = BSpline(np.array(bspline.KNOTS), _legacy_ctrl(row)[:, 1], 3)
        i = int(np.argmax(hb(dense)))
        assert abs(tau[k] - brentq(hb.derivative(), dense[i - 1], dense[i + 1], xtol=1e-15)) < 1e-9
    # the (…, 6) params are read as they are, too
    torch.testing.assert_close(curves.curve_points(p6, torch.as_tensor(t).expand(16, -1)), torch.as_tensor(ours),
                               rtol=0, atol=0)


def test_legacy_thickness_solve_is_the_seeds():
    """solve_middle_height on old params = the seed's solve (its b2 raised until the five-point
    curve's extreme height is 1: brentq on scipy's curve), upgraded."""
    p6 = _legacy_params(6, 3).numpy()
    got = curves.solve_middle_height(torch.as_tensor(p6))
    dense = np.linspace(0, 1, 20001)
    for k, row in enumerate(p6):
        def excess(b2):
            q = row.copy()
            q[3] = b2
            return BSpline(np.array(bspline.KNOTS), _legacy_ctrl(q)[:, 1], 3)(dense).max() - 1.0
        q = row.copy()
        q[3] = brentq(excess, -5, 5, xtol=1e-14)
        want = curves.upgrade(torch.as_tensor(q))
        torch.testing.assert_close(got[k], want, rtol=0, atol=1e-7)  # the dense grid's max: ~1e-8 in height


def test_version_2_curve_matches_scipy():
    """curve_points and the basis derivatives of version-2 params against scipy's BSpline on the
    knot vector (0,0,0,0, κ, τ,τ,τ, η, 1,1,1,1), for τ below, at and above 0.5."""
    p = _v2_params(8, 0)
    t = np.linspace(0, 1, 301)
    ours = curves.curve_points(p, torch.as_tensor(t).expand(8, -1)).numpy()
    for k in range(8):
        kn = curves.knots(p[k, curves.TAU]).numpy()
        assert np.all(np.diff(kn) >= 0) and (kn == float(p[k, curves.TAU])).sum() == 3
        spl = BSpline(kn, curves.control_polygon(p[k]).numpy(), 3)
        np.testing.assert_allclose(ours[k], spl(t), rtol=0, atol=1e-14)
        off = np.abs(t - kn[5]) > 1e-9
        for nu in (1, 2):
            d = (curves.basis(p[k], torch.as_tensor(t), nu) @ curves.control_polygon(p[k])).numpy()
            np.testing.assert_allclose(d[off], spl(t, nu=nu)[off], rtol=0, atol=1e-10)


def test_the_hidden_half_has_control_points_of_its_own():
    """Moving C5–C7 (params 8..13) leaves the visible lip t ≤ τ exactly as it was, moving C1–C3
    leaves the hidden half t ≥ τ exactly as it was, and the curve passes through M at τ."""
    p = curves.upgrade(_legacy_params(4, 5))
    tau = curves.extreme_t(p)
    vis = tau[:, None] * torch.linspace(0, 1, 40, dtype=torch.float64)
    hid = tau[:, None] + (1 - tau[:, None]) * torch.linspace(0, 1, 40, dtype=torch.float64)
    q = p.clone()
    q[:, list(curves.HIDDEN)] += 0.3
    assert torch.equal(curves.curve_points(p, vis), curves.curve_points(q, vis))
    assert (curves.curve_points(p, hid) - curves.curve_points(q, hid)).abs().max() > 0.05
    r = p.clone()
    r[:, :6] -= 0.2
    assert torch.equal(curves.curve_points(p, hid), curves.curve_points(r, hid))
    torch.testing.assert_close(curves.curve_points(p, tau[:, None])[:, 0], curves.margin_point(p), rtol=0, atol=1e-15)


def test_version_2_thickness_solve_puts_the_margin_at_the_height_and_keeps_its_tangents():
    p = _v2_params(4, 1)
    out = curves.solve_middle_height(p, 1.0)
    tau = curves.extreme_t(out)
    torch.testing.assert_close(curves.curve_points(out, tau[:, None])[:, 0, 1], torch.ones(4, dtype=torch.float64),
                               rtol=0, atol=1e-15)
    for t in (tau - 1e-12, tau):  # the left and the right tangent at the margin
        slope = lambda q: curves.basis(q, t[:, None], 1) @ curves.control_polygon(q)  # noqa: E731
        torch.testing.assert_close(slope(out), slope(p), rtol=0, atol=1e-9)


def test_upgrade_refuses_other_widths():
    with pytest.raises(ConfigError, match=r"params: expected \(\.\.\., 15\) control parameters .*got shape \(3, 7\)"):
        curves.upgrade(torch.zeros(3, 7))


def test_gradcheck_curve():
    p = _v2_params(2, 4).requires_grad_(False)
    x = p[:, :curves.N_COORDS].clone().requires_grad_(True)
    t = torch.tensor([[0.1, 0.35, 0.7, 0.95], [0.2, 0.49, 0.77, 0.9]], dtype=torch.float64, requires_grad=True)  # off τ (a kink)
    f = lambda x, t: curves.curve_points(torch.cat([x, p[:, curves.TAU:]], -1), t)  # noqa: E731
    assert torch.autograd.gradcheck(f, (x, t))
    assert torch.autograd.gradcheck(lambda x: curves.solve_middle_height(torch.cat([x, p[:, curves.TAU:]], -1)), (x,))


def test_batched_equals_looped():
    p = _v2_params(12, 6).reshape(3, 4, -1)
    t = torch.rand(3, 4, 9, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    out = curves.curve_points(p, t)
    loop = torch.stack([torch.stack([curves.curve_points(p[i, j], t[i, j]) for j in range(4)]) for i in range(3)])
    torch.testing.assert_close(out, loop, rtol=0, atol=1e-15)
