"""The fit's targets (fitting/targets.py) against an independent per-plane oracle.

The oracle cuts the scan with trimesh's own ``trimesh.intersections.mesh_plane``, one plane at a
time, on the crop the targets are defined on (the sphere of ``crop_margin_mm``), joins the
segments by their coincident end points, and does the rest with numpy and scipy alone: the
shortest path from the cut point nearest P_o to the cut point nearest P_i in (θ, z), the cut where
it comes nearest P_i, and equal arc-length samples.  liptorch's targets (the batched pass with its
tighter crop, and the per-section loop) must give the same sections, curves and targets.
"""
import numpy as np
import pytest
import torch
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from liptorch.fitting.targets import TargetSettings, extract_targets, q_function
from liptorch.geometry.contours import contours_from_dict
from liptorch.geometry.cylinder import CylinderFrame
from liptorch.geometry.model import LipConfig, default_params, section_planes
from liptorch.sources.scanner import scan_mesh

from conftest import require_ict

# Targets agree with the oracle to 1e-6 mm (float64 round-off between two ways of interpolating
# the same edge crossing is ~1e-13 mm).  Probed: the batched pass with its edge crossings taken
# at the edges' midpoints instead of interpolated fails this by 0.93 mm; with a 1 mm box margin
# instead of 8 its crop cuts some sections' curves short (the jawOpen and funnel faces fail by ~1 mm).
ATOL_MM = 1e-6


def _case(expr, noise_seed=1, holed=False):
    from liptorch.sources.ict import ICTModel, face_mesh, ict_contours
    from liptorch.sources.ict.faces import mouth_scan_settings

    model = ICTModel.from_npz(require_ict())
    verts = model.face(model.identity_weights(3), expr)
    doc = ict_contours(model, verts)
    scan = scan_mesh(face_mesh(model, verts), mouth_scan_settings(doc, noise_mm=0.1, seed=noise_seed))
    if holed:  # a vertical band through the lips: those sections are uncovered
        c = scan.triangles_center
        scan = trimesh.Trimesh(scan.vertices, scan.faces[~((c[:, 0] > 4) & (c[:, 0] < 9))], process=False)
    config = LipConfig()
    c64 = contours_from_dict(doc).to(dtype=torch.float64)
    with torch.no_grad():
        _, geo, _, q_i = section_planes(c64, config, default_params(config), "thickness")
    frame = {k: getattr(geo.frame, k)[0].numpy() for k in ("origin", "up", "front")}
    return {"scan": scan, "p_o": geo.p_o[0].numpy(), "e_d": geo.e_d[0].numpy(), "e_h": geo.e_h[0].numpy(),
            "q_inner": q_i[0].numpy(), "frame": frame, "r_ref": float(geo.r_ref[0]), "mv": config.visible_samples,
            "to_q": q_function(CylinderFrame(geo.frame.origin[0], geo.frame.up[0], geo.frame.front[0]),
                               float(geo.r_ref[0]))}


def _q(frame, r_ref, p):
    """numpy (θ, z) mm about the scanner axis: θ = atan2(side, front), q = (r_ref θ, z)."""
    side = np.cross(frame["up"], frame["front"])
    d = p - frame["origin"]
    return np.stack([r_ref * np.arctan2(d @ side, d @ frame["front"]), d @ frame["up"]], 1)


def _nearest_on_segments(q, poly):
    """(index of segment, parameter) of the point of polyline ``poly`` nearest q (first on ties)."""
    a, b = poly[:-1], poly[1:]
    d = b - a
    t = np.clip(((q - a) * d).sum(1) / np.maximum((d * d).sum(1), 1e-18), 0, 1)
    e = a + t[:, None] * d - q
    i = int(np.argmin((e * e).sum(1)))
    return i, float(t[i])


def _equal_arc(poly, n):
    s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))]
    u = np.linspace(0, s[-1], n)
    return np.stack([np.interp(u, s, poly[:, k]) for k in range(3)], 1)


def oracle(case, settings=TargetSettings()):
    """Per plane: trimesh.intersections.mesh_plane on the sphere crop, then numpy/scipy."""
    p_o, S = case["p_o"], len(case["p_o"])
    scan = case["scan"]
    center = p_o.mean(0)
    radius = 0.5 * np.linalg.norm(p_o.max(0) - p_o.min(0)) + settings.crop_margin_mm
    keep = np.linalg.norm(scan.vertices - center, axis=1) < radius
    crop = trimesh.Trimesh(scan.vertices, scan.faces[keep[scan.faces].all(1)], process=False)
    normals = np.cross(case["e_d"], case["e_h"])
    points, valid, curves = np.full((S, case["mv"], 3), np.nan), np.zeros(S, bool), [None] * S
    for s in range(S):
        segs = trimesh.intersections.mesh_plane(crop, normals[s], p_o[s])  # (n, 2, 3)
        if len(segs) == 0:
            continue
        ends = segs.reshape(-1, 3)
        pairs = cKDTree(ends).query_pairs(1e-7, output_type="ndarray")  # the same crossing, from both triangles
        n = len(ends)
        same = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), (n, n))
        _, node = connected_components(same, directed=False)
        pos = np.zeros((node.max() + 1, 3))
        pos[node] = ends
        u, v = node[0::2], node[1::2]
        w = np.linalg.norm(pos[u] - pos[v], axis=1) + 1e-9
        m = len(pos)
        graph = coo_matrix((np.r_[w, w], (np.r_[u, v], np.r_[v, u])), (m, m)).tocsr()
        d0 = np.linalg.norm(pos - p_o[s], axis=1)
        start = int(np.argmin(d0))
        if d0[start] > settings.start_tol_mm:
            continue
        dist, pred = dijkstra(graph, indices=start, return_predecessors=True)
        d1 = np.linalg.norm(_q(case["frame"], case["r_ref"], pos) - case["q_inner"][s], axis=1)
        d1[~np.isfinite(dist)] = np.inf
        end = int(np.argmin(d1))
        if d1[end] > settings.end_tol_mm:
            continue
        chain = [end]
        while chain[-1] != start:
            chain.append(pred[chain[-1]])
        path = pos[chain[::-1]]
        poly = np.vstack([p_o[s], path[1:] if len(path) > 1 else path])  # the curve starts at P_o itself
        i, t = _nearest_on_segments(case["q_inner"][s], _q(case["frame"], case["r_ref"], poly))
        poly = np.vstack([poly[: i + 1], poly[i] + t * (poly[i + 1] - poly[i])])
        curves[s], points[s], valid[s] = poly, _equal_arc(poly, case["mv"]), True
    return points, valid, curves


@pytest.fixture(scope="module", params=[({"jawOpen": 0.15}, False), ({"mouthSmile": 0.5}, False),
                                        ({"jawOpen": 0.15, "mouthFunnel": 0.4}, False), ({}, True)],
                ids=["jawOpen", "smile", "funnel", "holed"])
def case_and_oracle(request):
    expr, holed = request.param
    case = _case(expr, holed=holed)
    return case, oracle(case)


@pytest.mark.parametrize("method", ["batched", "per-section"])
def test_targets_match_the_per_plane_oracle(case_and_oracle, method):
    case, (points, valid, curves) = case_and_oracle
    got = extract_targets(case["scan"], case["p_o"], case["e_d"], case["e_h"], case["q_inner"], case["to_q"],
                          case["mv"], TargetSettings(method=method))
    assert valid.sum() >= 40  # the oracle found most sections (the holed face: all but the band)
    np.testing.assert_array_equal(got.valid, valid)
    np.testing.assert_allclose(got.points[valid], points[valid], rtol=0, atol=ATOL_MM)
    for s in np.flatnonzero(valid):
        assert got.curves[s].shape == curves[s].shape, s
        np.testing.assert_allclose(got.curves[s], curves[s], rtol=0, atol=ATOL_MM)
    assert all(got.curves[s] is None for s in np.flatnonzero(~valid))


def test_holed_scan_leaves_the_band_uncovered():
    case = _case({}, holed=True)
    got = extract_targets(case["scan"], case["p_o"], case["e_d"], case["e_h"], case["q_inner"], case["to_q"],
                          case["mv"])
    band = (case["p_o"][:, 0] > 4.5) & (case["p_o"][:, 0] < 8.5)
    assert band.any() and not got.valid[band].any()
    assert got.valid[case["p_o"][:, 0] < 0].all()

