"""The virtual laser scanner: known shapes, cuts at depth jumps, range-image files."""
from __future__ import annotations


import numpy as np
import pytest
import trimesh

from liptorch.errors import ConfigError, ScanError
from liptorch.sources.scanner import (
    DEFAULT_MAX_JUMP_MM, RangeImage, ScanSettings, load_range_image, scan_mesh, virtual_scan,
)


def _radial_dot(mesh: trimesh.Trimesh, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    up = np.asarray(up, float)
    c = mesh.triangles_center
    rad = c - (c @ up)[:, None] * up
    return np.einsum("ij,ij->i", mesh.face_normals, rad / np.linalg.norm(rad, axis=1, keepdims=True))


def _cylinder(radius=50.0, height=120.0, sections=720) -> trimesh.Trimesh:
    """A cylinder about the y axis (trimesh builds it about z)."""
    m = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return m


# --------------------------------------------------------------------------- known shapes
def test_cylinder_radius_within_noise():
    s = ScanSettings(noise_mm=0.2, seed=3, dtheta_deg=1.0, dz_mm=1.0, theta_range_deg=(-90, 90), z_range_mm=(-40, 40))
    im = virtual_scan(_cylinder(), s)
    assert im.r.shape == (181, 81)
    assert not np.isnan(im.r).any()
    assert abs(np.mean(im.r) - 50.0) < 0.01  # polygon sag is < 0.001 mm
    assert abs(np.std(im.r) - 0.2) < 0.01


def test_sphere_radius_noise_free():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=60.0)
    s = ScanSettings(noise_mm=0.0, dtheta_deg=2.0, dz_mm=2.0, theta_range_deg=(-180, 180), z_range_mm=(-50, 50))
    im = virtual_scan(sphere, s)
    assert len(im.theta) == 180  # the full turn drops the repeated column
    radius = np.sqrt(im.r ** 2 + im.z[None, :] ** 2)
    assert np.nanmax(radius) <= 60.0 + 1e-9
    assert np.nanmin(radius) > 60.0 - 0.05  # facet sag of a 5× subdivided icosphere


def test_noise_free_box_is_exact():
    box = trimesh.creation.box(extents=(100.0, 100.0, 100.0))
    s = ScanSettings(noise_mm=0.0, theta_range_deg=(-40, 40), z_range_mm=(-40, 40), dtheta_deg=2.0, dz_mm=2.0)
    im = virtual_scan(box, s)
    np.testing.assert_allclose(im.r, 50.0 / np.cos(im.theta)[:, None] * np.ones_like(im.r), atol=1e-6)
    pts = im.points()
    assert pts.shape == im.r.shape + (3,)
    np.testing.assert_allclose(pts[..., 2], 50.0, atol=1e-6)
    np.testing.assert_allclose(pts[..., 1], np.broadcast_to(im.z, im.r.shape), atol=1e-9)


def test_axis_and_front_define_theta():
    box = trimesh.creation.box(extents=(100.0, 100.0, 100.0))
    box.apply_translation([0, 0, 0])
    # axis along z, face toward +x: the front face of the box is x = 50
    s = ScanSettings(axis_direction=(0, 0, 2), front=(1, 0, 0.3), noise_mm=0.0, theta_range_deg=(-10, 10),
                     z_range_mm=(-10, 10), dtheta_deg=5, dz_mm=5)
    assert s.axis_direction == (0.0, 0.0, 1.0) and s.front == (1.0, 0.0, 0.0)
    im = virtual_scan(box, s)
    np.testing.assert_allclose(im.points()[..., 0], 50.0, atol=1e-6)
    # θ > 0 toward axis × front = z × x = +y
    assert im.points()[-1, 0, 1] > 0


def test_first_hit_only_and_max_range():
    outer, inner = _cylinder(80.0, sections=256), _cylinder(50.0, sections=256)
    both = trimesh.util.concatenate([outer, inner])
    s = ScanSettings(noise_mm=0.0, dtheta_deg=5, dz_mm=5, theta_range_deg=(-30, 30), z_range_mm=(-30, 30))
    assert np.nanmin(virtual_scan(both, s).r) > 79.0
    s2 = ScanSettings(noise_mm=0.0, dtheta_deg=5, dz_mm=5, theta_range_deg=(-30, 30), z_range_mm=(-30, 30),
                      max_range_mm=65.0)
    assert np.nanmax(virtual_scan(both, s2).r) < 51.0


def test_no_hits_beyond_the_axis():
    slab = trimesh.creation.box(extents=(100.0, 100.0, 10.0))
    slab.apply_translation([0, 0, 40.0])  # only in front of the axis
    s = ScanSettings(noise_mm=0.0, dtheta_deg=5, dz_mm=5, theta_range_deg=(-180, 180), z_range_mm=(-20, 20))
    im = virtual_scan(slab, s)
    deg = np.degrees(im.theta)
    assert np.isnan(im.r[np.abs(deg) > 120]).all()  # the rays stop at the axis
    np.testing.assert_allclose(im.r[deg == 0], 45.0, atol=1e-6)  # its front face


# --------------------------------------------------------------------------- triangulation
def _step_mesh() -> trimesh.Trimesh:
    """Front at z = 50 above y = 0 and at z = 30 below: a 20 mm concave step."""
    a = trimesh.creation.box(extents=(100.0, 50.0, 100.0))
    a.apply_translation([0, 25.0, 0])
    b = trimesh.creation.box(extents=(100.0, 50.0, 60.0))
    b.apply_translation([0, -25.0, 0])
    return trimesh.util.concatenate([a, b])


def test_depth_jump_is_cut():
    s = ScanSettings(noise_mm=0.05, theta_range_deg=(-20, 20), z_range_mm=(-20.3, 20.3), dtheta_deg=1.0, dz_mm=0.5)
    im = virtual_scan(_step_mesh(), s)
    mesh = im.to_mesh()
    assert DEFAULT_MAX_JUMP_MM == 3.0
    r = np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 2])
    spread = np.ptp(r[mesh.faces], axis=1)
    assert spread.max() <= DEFAULT_MAX_JUMP_MM
    comps = trimesh.graph.connected_components(mesh.face_adjacency, min_len=1)
    assert len(comps) == 2
    assert (mesh.vertices[:, 2] > 45).any() and (mesh.vertices[:, 2] < 35).any()
    # a generous threshold bridges the step
    joined = im.to_mesh(max_jump_mm=30.0)
    assert len(trimesh.graph.connected_components(joined.face_adjacency, min_len=1)) == 1
    # scan_mesh uses the settings' threshold
    assert len(scan_mesh(_step_mesh(), s).faces) == len(mesh.faces)


def test_to_mesh_orientation_holes_and_unreferenced():
    s = ScanSettings(noise_mm=0.0, dtheta_deg=2.0, dz_mm=2.0, theta_range_deg=(-60, 60), z_range_mm=(-30, 30))
    im = virtual_scan(_cylinder(), s)
    full = im.to_mesh()
    assert (_radial_dot(full) > 0.99).all()  # toward the scanner
    im.r[10:13, 5:9] = np.nan  # a hole
    holed = im.to_mesh()
    assert len(holed.vertices) == im.r.size - 12  # the NaN nodes are dropped, nothing else
    assert len(np.unique(holed.faces)) == len(holed.vertices)
    assert len(holed.faces) < len(full.faces)
    # one missing corner in a cell still leaves one triangle there
    im2 = virtual_scan(_cylinder(), s)
    im2.r[20, 10] = np.nan
    assert len(im2.to_mesh().faces) == len(full.faces) - 6 + 2


def test_full_turn_is_closed():
    s = ScanSettings(noise_mm=0.0, dtheta_deg=3.0, dz_mm=3.0, theta_range_deg=(-180, 180), z_range_mm=(-30, 30))
    mesh = virtual_scan(_cylinder(), s).to_mesh()
    edges = trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)
    boundary_z = mesh.vertices[mesh.edges_sorted[edges].ravel(), 1]
    np.testing.assert_allclose(np.abs(boundary_z), 30.0, atol=1e-9)  # only top and bottom rims


def test_empty_range_image_cannot_be_triangulated():
    im = RangeImage(r=np.full((4, 5), np.nan), theta=np.linspace(-0.1, 0.1, 4), z=np.arange(5.0))
    with pytest.raises(ScanError, match="triangulate"):
        im.to_mesh()


# --------------------------------------------------------------------------- errors, determinism
def test_bad_meshes_raise_scan_error():
    with pytest.raises(ScanError, match="mesh"):
        virtual_scan(trimesh.Trimesh(), ScanSettings())
    box = trimesh.creation.box()
    v = box.vertices.copy()
    v[3] = np.nan
    with pytest.raises(ScanError, match="NaN"):
        virtual_scan(trimesh.Trimesh(v, box.faces, process=False), ScanSettings())
    with pytest.raises(ScanError, match="trimesh"):
        virtual_scan("box.ply", ScanSettings())


@pytest.mark.parametrize("kwargs, word", [
    ({"axis_direction": (0, 0, 0)}, "axis_direction"),
    ({"front": (0, 2, 0)}, "front"),
    ({"dtheta_deg": 0}, "dtheta_deg"),
    ({"dz_mm": -1}, "dz_mm"),
    ({"noise_mm": -0.1}, "noise_mm"),
    ({"seed": -1}, "seed"),
    ({"theta_range_deg": (10, -10)}, "theta_range_deg"),
    ({"theta_range_deg": (-200, 10)}, "theta_range_deg"),
    ({"z_range_mm": (5, 5)}, "z_range_mm"),
    ({"max_range_mm": 0}, "max_range_mm"),
    ({"max_jump_mm": float("nan")}, "max_jump_mm"),
])
def test_settings_validation(kwargs, word):
    with pytest.raises(ConfigError, match=word) as info:
        ScanSettings(**kwargs)
    assert "\n" not in str(info.value)


def test_same_seed_same_scan():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=40.0)
    s = dict(dtheta_deg=3.0, dz_mm=3.0, z_range_mm=(-30, 30), noise_mm=0.1)
    a = virtual_scan(sphere, ScanSettings(seed=7, **s))
    b = virtual_scan(sphere, ScanSettings(seed=7, **s))
    c = virtual_scan(sphere, ScanSettings(seed=8, **s))
    np.testing.assert_array_equal(a.r, b.r)
    assert not np.allclose(a.r, c.r, equal_nan=True)
    assert np.nanstd(a.r - virtual_scan(sphere, ScanSettings(seed=7, **{**s, "noise_mm": 0.0})).r) == pytest.approx(0.1, rel=0.2)


def test_scan_full_turn_ray_count():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=90.0)
    s = ScanSettings(theta_range_deg=(-180, 180), z_range_mm=(-85, 85))  # 514 × 284 ≈ 146k rays
    im = virtual_scan(sphere, s)
    assert im.r.size > 140_000
    # every ray hits the sphere: cylindrical r and z put each hit 90 mm from the centre (within
    # the mesh's faceting and the 0.1 mm range noise)
    assert np.isfinite(im.r).all()
    dist = np.hypot(im.r, im.z[None, :])
    assert np.abs(dist - 90.0).max() < 1.0


# --------------------------------------------------------------------------- files
def test_npz_round_trip(tmp_path):
    s = ScanSettings(noise_mm=0.1, dtheta_deg=3.0, dz_mm=3.0, theta_range_deg=(-60, 60), z_range_mm=(-30, 30),
                     axis_origin=(1.0, 2.0, 3.0))
    im = virtual_scan(_cylinder(), s)
    im.r[0, 0] = np.nan
    path = im.save_npz(tmp_path / "scan.npz")
    back = load_range_image(path)
    np.testing.assert_array_equal(back.r, im.r)
    np.testing.assert_array_equal(back.theta, im.theta)
    np.testing.assert_array_equal(back.z, im.z)
    for k in ("axis_origin", "axis_direction", "front"):
        np.testing.assert_array_equal(getattr(back, k), getattr(im, k))
    # another suffix is kept as given (no ".npz" appended)
    other = im.save_npz(tmp_path / "scan.range")
    assert other.exists() and load_range_image(other).r.shape == im.r.shape


def test_npz_in_centimetres_with_axis_pair(tmp_path):
    r = np.full((3, 4), 8.0)
    r[1, 2] = np.nan
    path = tmp_path / "cm.npz"
    np.savez(path, r=r, theta=np.radians([-10.0, 0.0, 10.0]), z=np.array([-1.0, 0.0, 1.0, 2.0]),
             axis=np.array([[0.0, 0.5, 0.0], [0.0, 1.0, 0.0]]), units=np.array("cm"))
    im = load_range_image(path)
    assert np.nanmax(im.r) == pytest.approx(80.0)
    assert np.isnan(im.r[1, 2])
    np.testing.assert_allclose(im.z, [-10.0, 0.0, 10.0, 20.0])
    np.testing.assert_allclose(im.axis_origin, [0.0, 5.0, 0.0])
    np.testing.assert_allclose(im.front, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(im.points()[1, 0], [0.0, -5.0, 80.0])


@pytest.mark.parametrize("content, word", [
    ({"theta": [0.0], "z": [0.0], "axis": np.eye(2, 3)}, "'r'"),
    ({"r": np.ones((2, 2)), "theta": [0.0, 0.1], "z": [0.0, 1.0]}, "axis"),
    ({"r": np.ones((2, 3)), "theta": [0.0, 0.1], "z": [0.0, 1.0], "axis": np.eye(2, 3)}, "shape"),
    ({"r": np.ones((2, 2)), "theta": [0.1, 0.0], "z": [0.0, 1.0], "axis": np.eye(2, 3)}, "increasing"),
    ({"r": np.ones((2, 2)), "theta": [0.0, 0.1], "z": [0.0, 1.0], "axis": np.ones((4, 3))}, "axis"),
    ({"r": np.ones((2, 2)), "theta": [0.0, 0.1], "z": [0.0, 1.0], "axis": [[0, 0, 0], [0, 0, 0]]}, "axis_direction"),
    ({"r": np.ones((2, 2)), "theta": [0.0, 0.1], "z": [0.0, 1.0], "axis": np.eye(2, 3), "units": "inch"}, "units"),
    ({"r": -np.ones((2, 2)), "theta": [0.0, 0.1], "z": [0.0, 1.0], "axis": np.eye(2, 3)}, ">= 0"),
])
def test_bad_npz_files(tmp_path, content, word):
    path = tmp_path / "bad.npz"
    np.savez(path, **{k: np.asarray(v) for k, v in content.items()})
    with pytest.raises(ScanError, match=word) as info:
        load_range_image(path)
    assert "\n" not in str(info.value)


def test_unreadable_npz(tmp_path):
    path = tmp_path / "junk.npz"
    path.write_text("this is not a zip file\n")
    with pytest.raises(ScanError, match="npz"):
        load_range_image(path)
    with pytest.raises(ScanError, match="not found"):
        load_range_image(tmp_path / "missing.npz")
