"""liptorch.speaking.framesfile + liptorch.render.compose: the frames file, the stitched face + lips mesh, and
rendering it (mouth changes, no gaps, no empty frames).

The frames file is built from an ICT speaker: a motion model fitted to ICT postures, the
speaker's lips (default control parameters, thickness stage) animated with LipAnimator over a
jawOpen ramp.  Without a working EGL/OSMesa backend the GL tests are skipped, except under
``CI=true`` where they fail.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from conftest import rewrite_npz
from helpers.ict_frames import CLOSED, JAW, OPEN, build_ict_frames
from liptorch.errors import FrameInputError

W, H = 160, 120
@pytest.fixture(scope="module")
def ict():
    return build_ict_frames()


@pytest.fixture(scope="module")
def ict_raw():
    """The same speaker with the edge-path contours (the cut along whole triangles)."""
    return build_ict_frames(smooth=False)


def _textured_face_only(ff):
    """The face region alone (no mouth socket, teeth ...), no region names, with a texture:
    the layout of a synthetic speaker (the mouth gets the pouch)."""
    from liptorch.speaking.framesfile import validate_frames

    a, b = ff.face_region
    keep = ((ff.face_faces >= a) & (ff.face_faces < b)).all(1)
    yy, xx = np.mgrid[0:64, 0:128]
    tex = np.where((((yy // 8) + (xx // 8)) % 2)[..., None] == 1, [40, 60, 230],
                   [230, 220, 60]).astype(np.uint8)
    # the smooth contour points (after the model's vertices) come along, renumbered after b
    paths = {k: np.asarray(v, dtype=np.int64) for k, v in ff.paths.items()}
    extra = np.unique(np.concatenate(list(paths.values())))
    extra = extra[extra >= b]
    ids = np.concatenate([np.arange(b), extra])
    remap = np.full(ff.n_face_vertices, -1, dtype=np.int64)
    remap[ids] = np.arange(len(ids))
    return validate_frames(dataclasses.replace(
        ff, face_mean=ff.face_mean[ids], face_components=ff.face_components[:, ids],
        paths={k: remap[v].astype(np.int32) for k, v in paths.items()},
        face_faces=ff.face_faces[keep], regions={}, face_region=(0, b), texture=tex,
        texture_theta_range=(-math.pi / 2, math.pi / 2), texture_z_range=(-100.0, 100.0)))


# ---- frames file -----------------------------------------------------------------------------

def test_frames_file_roundtrip(tmp_path, ict):
    from liptorch.speaking.framesfile import FRAMES_FORMAT, load_frames, save_frames

    ff = ict["ff"]
    assert ff.lips.shape == (len(JAW), 992, 3) and ff.lips.dtype == np.float32
    assert ff.fps == 25 and ff.time[1] == pytest.approx(0.04)
    path = save_frames(ff, tmp_path / "frames.npz")
    with np.load(path) as raw:
        assert str(raw["format"]) == FRAMES_FORMAT
        assert raw["fps"].tolist() == [25, 1] and raw["fps"].dtype == np.int64
        assert raw["lip_faces"].dtype == np.int32 and raw["corrected"].dtype == np.bool_
        assert "texture" not in raw.files
    back = load_frames(path)
    for f in dataclasses.fields(ff):
        if f.name in ("source", "paths"):
            continue
        a, b = getattr(ff, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a == b, f.name
    for k, p in ff.paths.items():
        np.testing.assert_array_equal(p, back.paths[k])
    # faces rebuilt from the coefficients = the motion model's faces
    face = back.face_verts(OPEN, OPEN + 1)[0]
    ref = ict["motion"].faces_from_coeffs(ict["coeffs"][OPEN:OPEN + 1])[0].numpy()
    np.testing.assert_allclose(face, ref, atol=1e-3)
    # a subset: the chosen frames in order, re-timed as consecutive frames
    from liptorch.speaking.framesfile import subset_frames

    sub = subset_frames(ff, [OPEN, 0, OPEN])
    np.testing.assert_array_equal(sub.lips, ff.lips[[OPEN, 0, OPEN]])
    np.testing.assert_allclose(sub.time, [0, 0.04, 0.08])
    with pytest.raises(FrameInputError, match=r"frames: expected indices in 0\.\.5"):
        subset_frames(ff, [9])
    # with a texture
    tex = _textured_face_only(ff)
    back = load_frames(save_frames(tex, tmp_path / "tex.npz"))
    np.testing.assert_array_equal(back.texture, tex.texture)
    assert back.texture_theta_range == pytest.approx((-math.pi / 2, math.pi / 2))
    assert back.regions == {}


def test_frames_file_validation_errors(tmp_path, ict):
    from liptorch.speaking.framesfile import load_frames, save_frames

    good = save_frames(ict["ff"], tmp_path / "good.npz")
    lips = np.load(good)["lips"]
    nan_lips = lips.copy()
    nan_lips[2, 17, 1] = np.nan
    cases = {
        "format": ({"format": np.array("liptorch-frames/2")},
                   r"format must be 'liptorch-frames/1'"),
        "missing": ({"coeffs": None}, r"missing keys \['coeffs'\]"),
        "shape": ({"region": np.zeros(991, np.int32)}, r"region must have shape \(992,\)"),
        "time": ({"time": np.zeros(len(JAW))}, r"time must be strictly increasing"),
        "nan": ({"lips": nan_lips}, r"lips must be finite, got nan at index \(2, 17, 1\)"),
        "coeffs": ({"coeffs": np.zeros((len(JAW) + 1, 8), np.float32)},
                   r"coeffs must have shape \(6, \*\)"),
        "comps": ({"face_components": np.zeros((3, 5, 3), np.float32)},
                  r"face_components must have shape"),
        "texture": ({"texture": np.zeros((4, 4, 3), np.uint8)}, r"must come together"),
        "fps": ({"fps": np.array([25, 0])}, r"fps: expected a frame rate of 1 to 1000 frames/s.*got \[25, 0\]"),
        "faces": ({"lip_faces": np.array([[0, 1, 5000]], np.int32)},
                  r"lip_faces must index vertices 0\.\.991"),
    }
    for name, (change, pattern) in cases.items():
        path = rewrite_npz(good, tmp_path / f"{name}.npz", **change)
        with pytest.raises(FrameInputError, match=pattern) as info:
            load_frames(path)
        msg = str(info.value)
        assert "\n" not in msg and str(path) in msg, (name, msg)
    with pytest.raises(FrameInputError, match="not found"):
        load_frames(tmp_path / "nope.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(FrameInputError, match="not a readable npz"):
        load_frames(tmp_path / "junk.npz")


# ---- the stitched mesh -----------------------------------------------------------------------

def _edge_set(edges):
    return {tuple(e) for e in np.sort(np.asarray(edges), axis=1).tolist()}


@pytest.mark.parametrize("which", ["ict", "ict_raw"])
def test_stitched_mesh_has_no_gap(which, request):
    from liptorch.render.compose import Composer
    from liptorch.render.seams import boundary_edges
    from liptorch.render.junction import junction_gap

    ff = request.getfixturevalue(which)["ff"]
    smooth = which == "ict"
    comp = Composer(ff)
    top = comp.topology
    nf = ff.n_face_vertices
    assert top.cut == ("contour" if smooth else "triangles") and top.lip_rim == smooth
    # along the smooth contour the seam strip is the lips' own rim (lips part)
    assert comp.part_names == ["skin", "lips", *([] if smooth else ["seam"]), "mouth", "teeth",
                               "gums_tongue"]
    assert top.rim is not None and not top.pouch  # ICT: the lips are bridged to the socket rim
    # the cut: the face's own lip region (about 1000 vertices around the mouth) is gone
    assert 1000 < top.removed.sum() < 4000
    outer = np.concatenate([ff.paths["outer_upper"], ff.paths["outer_lower"]])
    outer_edges = _edge_set(np.concatenate([np.stack([p[:-1], p[1:]], 1) for p in
                                            (ff.paths["outer_upper"], ff.paths["outer_lower"])]))
    skin_b = _edge_set(boundary_edges(comp.combined_faces(["skin"])))
    assert outer_edges <= skin_b  # the hole's boundary is the outer contour loop
    m = top.samples
    t1 = set()
    for strip in top.strips:
        ids = nf + np.asarray(strip) * m + m - 1
        t1 |= _edge_set(np.stack([ids[:-1], ids[1:]], 1))
    # skin + seam + lips: open only where the skin itself is open (its boundary away from the
    # contour) and at the lips' t = 1 inner end; nothing open on the contour or the lips' t = 0
    parts = ["skin", "lips"] + ([] if smooth else ["seam"])
    sl = _edge_set(boundary_edges(comp.combined_faces(parts)))
    assert sl == (skin_b - outer_edges) | t1
    t0_ids = set((nf + np.concatenate([np.asarray(s) * m for s in top.strips])).tolist())
    assert not any(a in t0_ids or b in t0_ids for a, b in sl)
    assert not any(a in set(outer.tolist()) or b in set(outer.tolist()) for a, b in sl)
    # with the mouth interior strip too, the mesh is open exactly where the ICT mesh is
    everything = _edge_set(boundary_edges(comp.combined_faces()))
    assert everything == _edge_set(boundary_edges(ff.face_faces))
    # consistently oriented: no directed edge is used twice
    f = comp.combined_faces(parts + ["mouth"])
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)
    # zero width in every frame: the lips' t = 0 points lie on the face's outer contour
    for k in range(ff.n_frames):
        allv = comp.combined_verts(k).astype(np.float64)
        for key, strip in zip(("outer_upper", "outer_lower"), top.strips):
            poly = allv[ff.paths[key]]
            pts = allv[nf + np.asarray(strip) * m]
            a, b = poly[:-1], poly[1:]
            ab = b - a
            t = np.clip(((pts[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
            d = np.linalg.norm(pts[:, None] - (a + t[..., None] * ab), axis=-1).min(1)
            # exactly on it, but for what the lip model's arc-length resampling (64 points)
            # cuts: a few tenths of a mm at the corners of the zigzag edge path, a few hundredths
            # on the smooth contour (probe: 0.03 fails on the smooth contour, it measures 0.044)
            assert d.max() < (0.05 if smooth else 0.3) and np.median(d) < 0.01, (k, key, d.max())
    # the junction gap, read from the parts' boundaries (issue 12: <= 0.1 mm in every frame);
    # the old cut leaves the skin-coloured seam strip, up to 1.8 mm wide, between them
    gap = junction_gap(comp)
    assert (gap <= 0.1).all() if smooth else gap.max() > 1.0, gap
    # per-frame vertices follow the parts
    verts = comp.frame_verts(OPEN)
    assert [v.shape for v in verts] == [(p.n_verts, 3) for p in comp.parts()]
    assert all(v.dtype == np.float32 for v in verts)
    n_chain = len(np.unique(outer)) if smooth else 0
    np.testing.assert_array_equal(verts[1][n_chain:], ff.lips[OPEN])


def test_pouch_and_texture_without_regions(ict):
    from liptorch.render.compose import Composer
    from liptorch.render.seams import boundary_edges, cylindrical_uv

    ff = _textured_face_only(ict["ff"])
    comp = Composer(ff)
    assert comp.topology.pouch and comp.topology.rim is None
    assert comp.part_names == ["skin", "lips", "seam", "mouth"]
    skin, lips = comp.parts()[0], comp.parts()[1]
    assert skin.texture is ff.texture and lips.texture is ff.texture
    np.testing.assert_array_equal(lips.uvs, ff.lip_uv)
    ids = comp.part_vertex_ids[0]
    np.testing.assert_allclose(skin.uvs, cylindrical_uv(ff.face_mean[ids], ff.axis,
                                                        ff.texture_theta_range,
                                                        ff.texture_z_range))
    # the face region + lips + pouch is open only at the face region's outer boundary
    nf = ff.n_face_vertices
    b = _edge_set(boundary_edges(comp.combined_faces()))
    assert all(a < nf and c < nf for a, c in b)
    f = comp.combined_faces(["lips", "mouth"])
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)  # the pouch wound like the lips
    pouch = comp.combined_verts(OPEN)[-1]
    lips_center = ff.lips[OPEN].mean(0)
    assert (lips_center - pouch) @ ff.axis[2] > 10.0  # behind the lips


def test_sparse_paths_are_joined_along_edges_and_bad_ones_reported(ict_raw):
    from liptorch.render.compose import Composer
    from liptorch.render.seams import boundary_edges

    ff = ict_raw["ff"]
    full = Composer(ff).topology
    sparse = dict(ff.paths)
    for key in ("outer_upper", "outer_lower"):  # every other vertex, like a synthetic speaker's
        p = ff.paths[key]
        sparse[key] = np.concatenate([p[:-1:2], p[-1:]])
    comp = Composer(dataclasses.replace(ff, paths=sparse))
    face_edges = _edge_set(np.concatenate([ff.face_faces[:, [0, 1]], ff.face_faces[:, [1, 2]],
                                           ff.face_faces[:, [2, 0]]]))
    for key in ("outer_upper", "outer_lower"):
        dense = comp.topology.outer[key]
        assert np.isin(sparse[key], dense).all() and dense[0] == sparse[key][0]
        assert dense[-1] == sparse[key][-1] and len(dense) == len(full.outer[key])
        assert _edge_set(np.stack([dense[:-1], dense[1:]], 1)) <= face_edges
    # (an equally short detour around a triangle or two is fine)
    assert np.abs(comp.topology.removed.astype(int) - full.removed).sum() <= 10
    assert _edge_set(boundary_edges(comp.combined_faces())) == _edge_set(
        boundary_edges(ff.face_faces))
    bad = dict(ff.paths)
    bad["outer_upper"] = ff.paths["outer_upper"].copy()
    bad["outer_upper"][5] = ff.regions["teeth"][0]  # a vertex off the face region
    with pytest.raises(FrameInputError, match=r"outer_upper: path vertices .* must be joined"):
        Composer(dataclasses.replace(ff, paths=bad))


@pytest.mark.slow
def test_synthetic_speaker_with_texture(gl):
    """The synthetic speaker: contours every third mesh column, the whole mouth (lips, cavity)
    inside the outer contour, a texture, no region names -> densified seam, pouch, UVs."""
    import torch
    from scipy.ndimage import binary_fill_holes

    from liptorch.render.compose import Composer
    from liptorch.render.seams import boundary_edges
    from liptorch.geometry.contours import contours_from_dict
    from liptorch.speaking.framesfile import build_frames
    from liptorch.geometry.model import LipConfig, default_params
    from liptorch.motion.pca import fit_motion
    from liptorch.render.renderer import FaceRenderer, RenderSettings
    from liptorch.fitting.speaker import Speaker
    from liptorch.sources.synth import SpeakerParams, make_speaker, synth_postures

    syn = make_speaker(SpeakerParams.from_seed(0))
    ps = synth_postures(0, 8)
    motion = fit_motion(ps, 4)
    cfg = LipConfig()
    speaker = Speaker(contours_from_dict(syn.contours), cfg, default_params(cfg),
                      default_params(cfg), {}, syn.texture)
    coeffs = motion.project(torch.from_numpy(ps.verts[[0, 3]])).float()
    ff = build_frames(speaker, motion, coeffs, 25)
    assert ff.has_texture and ff.texture.shape == syn.texture.shape
    comp = Composer(ff)
    assert comp.topology.pouch and comp.part_names == ["skin", "lips", "seam", "mouth"]
    assert _edge_set(boundary_edges(comp.combined_faces())) == _edge_set(
        boundary_edges(ff.face_faces))
    center, radius = comp.framing("mouth")
    s = RenderSettings(width=W, height=H, target_center=center, target_radius=radius)
    with FaceRenderer(comp.parts(), s) as r:
        imgs = [r.render(comp.frame_verts(k), frame=k) for k in range(2)]
    for img in imgs:
        fg = np.any(img != s.background_u8, axis=2)
        assert (binary_fill_holes(fg) & ~fg).sum() == 0
    assert np.abs(imgs[0].astype(int) - imgs[1].astype(int)).max(axis=2).mean() > 2


# ---- rendering -------------------------------------------------------------------------------

@pytest.mark.slow
def test_render_mouth_changes_and_no_gaps(gl, ict):
    from scipy.ndimage import binary_fill_holes

    from liptorch.render.compose import Composer
    from liptorch.render.renderer import FaceRenderer, RenderSettings

    ff = ict["ff"]
    comp = Composer(ff)
    center, radius = comp.framing("mouth")
    for camera in ("front", "three-quarter"):
        s = RenderSettings(width=W, height=H, camera=camera, target_center=center,
                           target_radius=radius)
        with FaceRenderer(comp.parts(), s) as r:
            imgs = [r.render(comp.frame_verts(k), frame=k) for k in range(ff.n_frames)]
        bg = s.background_u8
        for k, img in enumerate(imgs):
            fg = np.any(img != bg, axis=2)
            assert fg.mean() > 0.5, (camera, k)          # never an (almost) empty frame
            holes = binary_fill_holes(fg) & ~fg
            assert holes.sum() == 0, (camera, k, int(holes.sum()))  # no gap to see through
        # the mouth region changes between the closed and the open frame, the forehead not
        box = (slice(H // 3, H), slice(W // 4, 3 * W // 4))
        diff = np.abs(imgs[OPEN].astype(int) - imgs[CLOSED].astype(int)).max(axis=2)
        assert (diff[box] > 40).mean() > 0.08, camera
        assert (diff[: H // 8] > 40).mean() < 0.01, camera
        if camera == "front":
            # the open mouth is taller: more lip / tongue red down the middle of the face
            def red(im):  # lips, their inside and the tongue: g/r well below skin's 0.77
                band = im[:, W // 2 - 3:W // 2 + 3].astype(float)
                return int(((band[..., 1] < 0.65 * band[..., 0]) & (band[..., 0] > 60)).sum())

            assert red(imgs[OPEN]) > 1.5 * red(imgs[CLOSED])
    # the textured face-only variant renders its texture (both checker colours on the skin)
    tex = _textured_face_only(ff)
    comp = Composer(tex)
    s = RenderSettings(width=W, height=H, target_center=center, target_radius=radius)
    with FaceRenderer(comp.parts(), s) as r:
        img = r.render(comp.frame_verts(OPEN), frame=OPEN).astype(int)
    blue = (img[..., 2] > img[..., 0] + 40).mean()
    yellow = (img[..., 0] > img[..., 2] + 60).mean()
    assert blue > 0.05 and yellow > 0.05


# ---- the golden image at mouth framing (issue 12, item 4) ---------------------------------------

GW, GH = 320, 240  # issue 12's 960x720 mouth framing, scaled down; the rim still shows


def _mouth_frames(ff, shading="shared"):
    """The closed (0) and open (3) frames side by side at mouth framing, front camera.
    ``shading``: "shared" as composed; "no-keys": the lips' rim not given the face's normals
    (the seam's shading keys dropped); "own": every part lit with its own triangles' normals
    (the keys, the uncut normal triangles and the edge blends dropped)."""
    from liptorch.render.compose import Composer
    from liptorch.render.renderer import FaceRenderer, RenderSettings

    comp = Composer(ff)
    center, radius = comp.framing("mouth")
    s = RenderSettings(width=GW, height=GH, camera="front", target_center=center,
                       target_radius=radius)
    parts = comp.parts()
    if shading == "no-keys":
        parts = [dataclasses.replace(p, normal_keys=None) for p in parts]
    elif shading == "own":
        parts = [dataclasses.replace(p, normal_keys=None, normal_faces=None, normal_blend=None)
                 for p in parts]
    with FaceRenderer(parts, s) as r:
        return np.concatenate([r.render(comp.frame_verts(k), frame=k) for k in (CLOSED, OPEN)], 1)


@pytest.mark.slow
def test_golden_mouth_framing_smooth_border(gl, ict, ict_raw):
    """The fixture's ICT identity 3 composed with the smooth contour cut, closed and open, against
    tests/golden/compose_ict_mouth.png (the comparison of tests/test_render.py).  Probe: the same
    speaker with the old cut (edge-path contours, the face cut along whole triangles, the
    skin-coloured seam) must fail it — measured: 21 314 of 153 600 pixels differ by more than 2
    levels, up to 153, along the upper lip's stepped border and the corners' pale rim; and so
    must the smooth cut with the shading step at the seam: the lips' rim lit with its own
    normals (1 238 pixels, up to 50 levels, all along the lips' border), and every part lit
    with its own triangles' normals, the face's split triangles too (2 606, up to 51)."""
    from helpers.golden import UPDATE, compare_golden, image_mismatch, load_golden

    img = _mouth_frames(ict["ff"])
    compare_golden("compose_ict_mouth", img)
    if UPDATE:
        return
    old = _mouth_frames(ict_raw["ff"])
    assert image_mismatch(load_golden("compose_ict_mouth"), old) is not None
    for shading in ("no-keys", "own"):
        step = _mouth_frames(ict["ff"], shading)
        assert image_mismatch(load_golden("compose_ict_mouth"), step) is not None, shading
