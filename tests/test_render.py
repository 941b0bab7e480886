"""liptorch.render.renderer: golden images per camera, determinism, in-place vertex updates, errors.

Golden images live in tests/golden/render_<camera>.png (160x120) and compose_mouth.png (200x150).  Regenerate them only with
``LIPTORCH_UPDATE_GOLDEN=1``; a missing golden file fails the test.  Without a working EGL/OSMesa
backend the GL tests are skipped, except under ``CI=true`` where they fail.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from liptorch.errors import ConfigError, RenderError
from liptorch.render.lighting import vertex_normals
from liptorch.render.renderer import FaceRenderer, RenderPart, RenderSettings, select_backend

from helpers.golden import UPDATE, compare_golden, image_mismatch, load_golden

ROOT = Path(__file__).resolve().parents[1]
W, H = 160, 120


# ---- a small deterministic scene: a vertex-coloured icosphere and a textured box -------------

def _look_at(eye, target, up=(0.0, 1.0, 0.0)):
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = (eye - target) / np.linalg.norm(eye - target)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, np.cross(z, x), z, eye
    return pose


def _texture() -> np.ndarray:
    """(16, 16, 3) uint8: 4x4-pixel checker, a red mark in the top-left corner (orientation)."""
    yy, xx = np.mgrid[0:16, 0:16]
    checker = ((yy // 4 + xx // 4) % 2).astype(bool)
    tex = np.where(checker[..., None], np.array([235, 205, 60]), np.array([40, 90, 200]))
    tex[0:4, 0:4] = (220, 30, 30)
    return tex.astype(np.uint8)


def make_scene():
    """parts and their rest vertices: [sphere (162 verts), box (36 verts)]."""
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=2, radius=28.0)
    sv = np.asarray(sphere.vertices, dtype=np.float64)
    scol = np.clip(0.5 + 0.4 * sv / 28.0, 0.0, 1.0)          # per-vertex colours, float
    sv = sv + np.array([-26.0, 0.0, 0.0])

    box = trimesh.creation.box(extents=(36.0, 36.0, 36.0))
    box.unmerge_vertices()                                    # 36 verts: per-face UVs
    bv = np.asarray(box.vertices, dtype=np.float64)
    fn = np.asarray(box.face_normals)
    uv = np.zeros((len(bv), 2))
    for f, tri in enumerate(np.asarray(box.faces)):
        axis = int(np.argmax(np.abs(fn[f])))
        a, b = [i for i in range(3) if i != axis]
        uv[tri] = bv[tri][:, [a, b]] / 36.0 + 0.5
    ang = np.radians(30.0)
    rot = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    bv = bv @ rot.T + np.array([34.0, 0.0, 0.0])
    parts = [
        RenderPart(faces=np.asarray(sphere.faces), colors=scol, name="sphere"),
        RenderPart(faces=np.asarray(box.faces), colors=(255, 255, 255), uvs=uv,
                   texture=_texture(), n_verts=len(bv), name="box"),
    ]
    return parts, [sv, bv]


CAMERAS = {
    "front": "front",
    "three-quarter": "three-quarter",
    "profile": "profile",
    "custom": _look_at((90.0, 110.0, 160.0), (4.0, 0.0, 0.0)),
}


def settings(camera="front", **kw) -> RenderSettings:
    base = dict(width=W, height=H, camera=camera, target_center=(4.0, 0.0, 0.0),
                target_radius=62.0, background=(0.2, 0.2, 0.25))
    base.update(kw)
    return RenderSettings(**base)


# ---- tests -------------------------------------------------------------------------------------

@pytest.mark.parametrize("cam", list(CAMERAS))
def test_golden_cameras(gl, cam):
    parts, verts = make_scene()
    with FaceRenderer(parts, settings(CAMERAS[cam])) as r:
        img = r.render(verts, frame=0)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    compare_golden(f"render_{cam}", img)


@pytest.mark.skipif(UPDATE, reason="goldens are being regenerated")
@pytest.mark.parametrize("cam", list(CAMERAS))
def test_golden_comparison_rejects_small_changes(gl, cam):
    """The sphere moved 2 mm along x, y or z, its colours inverted, the box texture inverted:
    each fails the golden comparison, from every camera."""
    parts, verts = make_scene()
    golden = load_golden(f"render_{cam}")
    with FaceRenderer(parts, settings(CAMERAS[cam])) as r:
        moved = {axis: r.render([verts[0] + 2.0 * np.eye(3)[i], verts[1]], frame=0)
                 for i, axis in enumerate("xyz")}
        assert image_mismatch(golden, r.render(verts, frame=0)) is None  # the renderer is reusable
    sphere, box = parts
    inverted = {
        "sphere colours": [RenderPart(faces=sphere.faces, colors=1.0 - sphere.colors, name="sphere"), box],
        "box texture": [sphere, RenderPart(faces=box.faces, colors=(255, 255, 255), uvs=box.uvs,
                                           texture=255 - box.texture, n_verts=box.n_verts, name="box")],
    }
    probes = {f"sphere moved 2 mm along {a}": img for a, img in moved.items()}
    for what, p in inverted.items():
        with FaceRenderer(p, settings(CAMERAS[cam])) as r:
            probes[f"{what} inverted"] = r.render(verts, frame=0)
    for what, img in probes.items():
        assert image_mismatch(golden, img) is not None, f"{cam}: {what} passes the golden comparison"


@pytest.fixture(scope="module")
def synth_frames():
    """One open-mouth frame of the built-in synthetic speaker (with its texture)."""
    import torch

    from liptorch.geometry.contours import contours_from_dict
    from liptorch.speaking.framesfile import build_frames
    from liptorch.geometry.model import LipConfig, default_params
    from liptorch.motion.pca import fit_motion
    from liptorch.fitting.speaker import Speaker
    from liptorch.sources.synth import SpeakerParams, make_speaker, synth_postures

    syn = make_speaker(SpeakerParams.from_seed(0))
    ps = synth_postures(0, 8)
    motion = fit_motion(ps, 4)
    cfg = LipConfig()
    speaker = Speaker(contours_from_dict(syn.contours), cfg, default_params(cfg), default_params(cfg), {},
                      syn.texture)
    return build_frames(speaker, motion, motion.project(torch.from_numpy(ps.verts[[3]])).float(), 25)


CW, CH = 200, 150  # the composed-face golden


def _mouth_settings(comp) -> RenderSettings:
    """What :func:`liptorch.stimuli.one_video.render_video` uses for ``framing="mouth"``, front camera."""
    center, radius = comp.framing("mouth")
    return RenderSettings(width=CW, height=CH, camera="front", target_center=center, target_radius=radius)


@pytest.mark.slow
def test_golden_composed_mouth(gl, synth_frames, tmp_path):
    """The synthetic speaker's face with its lips stitched in, mouth framing (the stimulus
    path: render_video's PNG output), against tests/golden/compose_mouth.png; and the probes: a
    lip vertex moved 0.5 mm (toward the camera, or up), the mouth or the inner-lip colour
    inverted — each fails the comparison."""
    import dataclasses

    from PIL import Image

    from liptorch.render.compose import Colors, Composer
    from liptorch.stimuli.one_video import VideoSettings, render_video

    render_video(synth_frames, None, VideoSettings(width=CW, height=CH, framing="mouth", png_dir=tmp_path / "png"))
    img = np.asarray(Image.open(tmp_path / "png" / "frame_000000.png").convert("RGB"))
    assert img.shape == (CH, CW, 3)
    compare_golden("compose_mouth", img)
    if UPDATE:
        return
    golden = load_golden("compose_mouth")
    ff = dataclasses.replace(synth_frames, lips=synth_frames.lips.copy())  # its lips are moved below
    comp = Composer(ff)
    M, s_mid = 16, 20  # the middle section of the upper lip; its sample 0 is on the outer contour
    probes = {}
    with FaceRenderer(comp.parts(), _mouth_settings(comp)) as r:
        assert image_mismatch(golden, r.render(comp.frame_verts(0), frame=0)) is None  # same as render_video
        for what, sample, d in (("toward the camera", 3, (0, 0, 0.5)), ("up", 0, (0, 0.5, 0))):
            ff.lips[0] = synth_frames.lips[0]
            ff.lips[0, s_mid * M + sample] += np.asarray(d, np.float32)  # the composer reads the lips per frame
            probes[f"lip vertex moved 0.5 mm {what}"] = r.render(comp.frame_verts(0), frame=0)
    base = Colors()
    for name in ("mouth", "lips_inside_textured"):
        colors = dataclasses.replace(base, **{name: tuple(1.0 - v for v in getattr(base, name))})
        c = Composer(synth_frames, colors=colors)
        with FaceRenderer(c.parts(), _mouth_settings(c)) as r:
            probes[f"{name} colour inverted"] = r.render(c.frame_verts(0), frame=0)
    for what, probe in probes.items():
        assert image_mismatch(golden, probe) is not None, f"{what} passes the golden comparison"


def test_image_is_shaded_and_textured(gl):
    parts, verts = make_scene()
    s = settings("front")
    with FaceRenderer(parts[:1], s) as r:
        lit = r.render(verts[:1]).astype(float)
    with FaceRenderer(parts[:1], settings("front", shading="unlit")) as r:
        flat = r.render(verts[:1]).astype(float)
    mask = np.any(lit != s.background_u8, axis=2)
    ys, xs = np.nonzero(mask)
    cy, cx = int(ys.mean()), int(xs.mean())
    q = max(3, (xs.max() - xs.min()) // 5)
    # The key light comes from the upper right (camera space (0.35, 0.45, 1)): that side of the
    # sphere is brighter than the lower left; the unlit render has no such gradient.
    upper_right = lit[cy - 2 * q:cy - q, cx + q:cx + 2 * q].mean()
    lower_left = lit[cy + q:cy + 2 * q, cx - 2 * q:cx - q].mean()
    assert upper_right > lower_left + 25
    assert not np.array_equal(lit, flat)
    # The textured box shows both checker colours.
    with FaceRenderer(parts[1:], s) as r:
        box = r.render(verts[1:]).astype(float)
    fg = np.any(box != s.background_u8, axis=2)
    blue = fg & (box[..., 2] > box[..., 0] + 40)
    yellow = fg & (box[..., 0] > box[..., 2] + 60)
    assert blue.sum() > 30 and yellow.sum() > 30


def test_determinism(gl):
    parts, verts = make_scene()
    with FaceRenderer(parts, settings("three-quarter")) as r:
        a = r.render(verts)
        moved = [verts[0] + np.array([0.0, 5.0, 0.0]), verts[1]]
        r.render(moved)
        b = r.render(verts)
    with FaceRenderer(parts, settings("three-quarter")) as r2:
        c = r2.render(verts)
    assert np.array_equal(a, b)
    assert np.array_equal(a, c)


def test_vertex_update_in_place(gl, monkeypatch):
    import pyrender

    parts, verts = make_scene()
    with FaceRenderer(parts, settings("front")) as r:
        first = r.render(verts, frame=0)
        nodes = set(r._scene.nodes)
        prims = list(r.mesh.primitives)
        vbos = [p._buffers[0] for p in prims]

        counts = {"mesh": 0, "prim": 0, "ctx": 0}
        orig_mesh, orig_prim = pyrender.Mesh.__init__, pyrender.Primitive.__init__
        orig_ctx = pyrender.Primitive._add_to_context

        def count(key, fn):
            def wrapped(*a, **k):
                counts[key] += 1
                return fn(*a, **k)
            return wrapped

        monkeypatch.setattr(pyrender.Mesh, "__init__", count("mesh", orig_mesh))
        monkeypatch.setattr(pyrender.Primitive, "__init__", count("prim", orig_prim))
        monkeypatch.setattr(pyrender.Primitive, "_add_to_context", count("ctx", orig_ctx))

        frames = []
        for k in range(1, 4):
            jaw = verts[0].copy()
            jaw[jaw[:, 1] < 0, 1] -= 4.0 * k          # open the "mouth": lower half moves down
            frames.append(r.render([jaw, verts[1]], frame=k))
        assert counts == {"mesh": 0, "prim": 0, "ctx": 0}
        assert set(r._scene.nodes) == nodes and len(nodes) == 2      # mesh node + camera node
        assert list(r.mesh.primitives) == prims
        assert [p._buffers[0] for p in prims] == vbos
        assert all(st.uploads == 3 for st in r._states)
        for a, b in zip([first] + frames, frames):
            assert not np.array_equal(a, b)

        # The GPU buffer holds exactly our interleaved [x y z (u v) r g b a] rows.
        from OpenGL import GL

        r._renderer._platform.make_current()
        for st in r._states:
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, st.primitive._buffers[0])
            raw = GL.glGetBufferSubData(GL.GL_ARRAY_BUFFER, 0, st.buf.nbytes)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
            gpu = np.frombuffer(bytes(raw), dtype=np.float32).reshape(st.buf.shape)
            assert np.array_equal(gpu, st.buf)
        np.testing.assert_array_equal(r._states[0].buf[:, :3], jaw.astype(np.float32))

        back = r.render(verts, frame=9)
    assert np.array_equal(back, first)


def test_background_only_frame_raises(gl):
    parts, verts = make_scene()
    with FaceRenderer(parts, settings("front")) as r:
        r.render(verts, frame=0)
        away = [v + np.array([0.0, 0.0, 5000.0]) for v in verts]   # behind the camera
        with pytest.raises(RenderError, match=r"frame 7.*background only"):
            r.render(away, frame=7)
        r.render(verts, frame=8)  # still usable


def test_gl_error_names_the_frame(gl):
    parts, verts = make_scene()
    with FaceRenderer(parts, settings("front")) as r:
        r.render(verts, frame=0)
        # sabotage the draw with a GL call that is an error in every profile and context
        # (GL_INVALID_ENUM: no such capability), whether PyOpenGL raises it at once or the flag
        # waits for glGetError.  (A never-generated VBO name was not enough: binding it is an
        # error in a core profile only, and the suite's order sometimes gave a context where it
        # was not.)
        real = r._renderer.render

        def broken(*a, **k):  # after the draw, so nothing in pyrender can clear the flag
            from OpenGL import GL
            out = real(*a, **k)
            GL.glEnable(0x7FFF)
            return out

        r._renderer.render = broken
        with pytest.raises(RenderError, match=r"render \(frame 5\): OpenGL error"):
            r.render(verts, frame=5)
        r._renderer.render = real
        r.render(verts, frame=6)  # the error does not stick: the next frame renders


def test_bad_vertices_raise(gl):
    parts, verts = make_scene()
    with FaceRenderer(parts, settings("front")) as r:
        bad = verts[0].copy()
        bad[3, 1] = np.nan
        with pytest.raises(RenderError, match=r"part_verts\[0\] \(frame 4\).*NaN"):
            r.render([bad, verts[1]], frame=4)
        with pytest.raises(RenderError, match=r"shape \(162, 3\)"):
            r.render([verts[0][:10], verts[1]])
        with pytest.raises(RenderError, match="2"):
            r.render([verts[0]])
    with pytest.raises(RenderError, match="closed"):
        r.render(verts)


def test_torch_input_and_auto_framing(gl):
    import torch

    parts, verts = make_scene()
    s = RenderSettings(width=W, height=H)
    with FaceRenderer(parts, s) as r:
        img = r.render([torch.from_numpy(v).float() for v in verts])
        center = r.target_center
    allv = np.vstack(verts)
    np.testing.assert_allclose(center, 0.5 * (allv.min(0) + allv.max(0)), atol=1e-4)
    fg = np.any(img != s.background_u8, axis=2)
    ys, xs = np.nonzero(fg)
    # the scene fills a good part of the frame and is centred
    assert xs.max() - xs.min() > 0.6 * W
    assert abs((xs.max() + xs.min()) / 2 - W / 2) < 8


def test_antialias_off_and_odd_size(gl):
    parts, verts = make_scene()
    with FaceRenderer(parts, settings("front", antialias=False)) as r:
        hard = r.render(verts)
    with FaceRenderer(parts, settings("front")) as r:
        soft = r.render(verts)
    diff = np.abs(hard.astype(int) - soft.astype(int))
    assert 0 < diff.mean() < 3
    with FaceRenderer(parts, settings("front", width=161, height=121)) as r:
        odd = r.render(verts)
    assert odd.shape == (121, 161, 3)


def test_vertex_normals_area_weighted():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 3, 1]])  # xy-plane (+z) and xz-plane (+y) triangles
    n = vertex_normals(v, faces)
    np.testing.assert_allclose(n[2], [0, 0, 1], atol=1e-6)
    np.testing.assert_allclose(n[0], np.array([0, 1, 1]) / np.sqrt(2), atol=1e-6)


def test_normal_sums_equal_the_geometry_routine():
    """The renderer's numpy normals (one sparse product) are the torch routine's, to float32
    rounding: on a random closed-ish mesh, with unused trailing vertices (zero normals)."""
    import torch

    from liptorch.geometry.surface import vertex_normal_sums
    from liptorch.render.lighting import NormalSums

    rng = np.random.default_rng(3)
    v = rng.normal(size=(300, 3)).astype(np.float32)
    faces = rng.integers(0, 280, size=(900, 3))
    want = vertex_normal_sums(torch.from_numpy(v)[None], torch.from_numpy(faces))[0].numpy()
    got = NormalSums(faces)(v)
    assert got.dtype == np.float32 and got.shape == (300, 3)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5 * np.abs(want).max())
    assert not got[280:].any()
    unit = vertex_normals(v, NormalSums(faces, 300))
    np.testing.assert_allclose(unit, vertex_normals(v, faces), atol=1e-7)
    with pytest.raises(ConfigError, match="at least 300 vertices"):
        NormalSums(faces, 300)(v[:200])


def test_settings_validation():
    with pytest.raises(ConfigError, match="camera"):
        RenderSettings(camera="top")
    with pytest.raises(ConfigError, match="camera"):
        RenderSettings(camera=np.eye(3))
    with pytest.raises(ConfigError, match="rigid"):
        RenderSettings(camera=np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ConfigError, match="background"):
        RenderSettings(background=(255, 0, 0))
    with pytest.raises(ConfigError, match="width"):
        RenderSettings(width=0)
    with pytest.raises(ConfigError, match="shading"):
        RenderSettings(shading="pbr")
    with pytest.raises(ConfigError, match="backend"):
        select_backend("glx")


def test_part_validation(gl):
    parts, _ = make_scene()
    with pytest.raises(ConfigError, match=r"parts\[0\].faces"):
        FaceRenderer([RenderPart(faces=np.zeros((4, 2), int))], settings())
    with pytest.raises(ConfigError, match=r"parts\[0\].colors"):
        FaceRenderer([RenderPart(faces=parts[0].faces, colors=(2.0, 0, 0))], settings())
    with pytest.raises(ConfigError, match="uvs and texture together"):
        FaceRenderer([RenderPart(faces=parts[1].faces, texture=_texture())], settings())


def _run_py(code: str, env_extra: dict) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.update(env_extra)
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.slow
def test_backend_already_imported_with_other_platform():
    """OpenGL imported by someone else under another platform: whether EGL still works is judged
    by making a context (PyOpenGL 4 serves GLX and EGL from one class and it works; PyOpenGL 3.1's
    GLX module cannot make an EGL context and says so in one line)."""
    res = _run_py("""
        import json
        import OpenGL, OpenGL.GL  # picks PYOPENGL_PLATFORM=glx
        from liptorch.errors import RenderError
        from liptorch.render.backend import backend_info
        from liptorch.render.renderer import select_backend
        try:
            select_backend("egl")
            print("OK", json.dumps(backend_info().as_dict()))
        except RenderError as e:
            print("ERR", e)
        print("PYOPENGL", OpenGL.__version__)
    """, {"PYOPENGL_PLATFORM": "glx"})
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 2 and lines[1].startswith("PYOPENGL "), res.stdout + res.stderr
    major = int(lines[1].split()[1].split(".")[0])
    if major >= 4:
        assert lines[0].startswith("OK "), res.stdout + res.stderr
        info = json.loads(lines[0][3:])
        assert info["backend"] == "egl" and info["renderer"] and info["version"]
        assert info["device"] in ("software", "gpu")
    else:
        assert lines[0].startswith("ERR backend: no working offscreen OpenGL backend (tried egl:")


def test_backend_reports_renderer(gl):
    from liptorch.render.backend import backend_info

    info = backend_info()
    assert info.backend == gl and info.renderer and info.version[0].isdigit()
    assert info.software == ("llvmpipe" in info.renderer.lower()
                             or "softpipe" in info.renderer.lower()
                             or "swrast" in info.renderer.lower())


@pytest.mark.slow
def test_backend_missing_gives_install_hint():
    res = _run_py("""
        import sys
        sys.modules["OpenGL"] = None  # as if PyOpenGL / the GL libraries were absent
        from liptorch.errors import RenderError
        from liptorch.render.renderer import select_backend
        try:
            select_backend()
        except RenderError as e:
            print("ERR", e)
    """, {"PYOPENGL_PLATFORM": ""})
    out = res.stdout.strip()
    assert out.startswith("ERR backend: no working offscreen OpenGL backend"), res.stderr
    assert "tried egl" in out
    assert "apt-get install libegl1 libgl1-mesa-dri" in out
    assert "\n" not in out


@pytest.mark.slow
def test_backend_fallback_failures_each_give_their_reason(tmp_path):
    """Every candidate fails in its child probe: one line, each backend with its own reason, no
    RecursionError (PyOpenGL 4 cannot be re-imported in one process; the probes are children)."""
    shim = tmp_path / "shim" / "pyrender"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text(
        "import os\nraise ImportError('simulated: no ' + os.environ['PYOPENGL_PLATFORM'])\n")
    res = _run_py("""
        from liptorch.errors import RenderError
        from liptorch.render.renderer import select_backend
        try:
            select_backend()
        except RenderError as e:
            print("ERR", e)
    """, {"PYOPENGL_PLATFORM": "", "PYTHONPATH": str(shim.parent)})
    out = res.stdout.strip()
    assert out.startswith("ERR backend: no working offscreen OpenGL backend (tried "), res.stderr
    assert "egl: ImportError: simulated: no egl" in out
    assert "osmesa: ImportError: simulated: no osmesa" in out
    assert "Recursion" not in out and "\n" not in out
    assert "libegl1" in out and "libosmesa6" in out


@pytest.mark.slow
def test_render_to_video(gl, tmp_path):
    from liptorch.video.probing import probe
    from liptorch.video.writer import VideoWriter

    parts, verts = make_scene()
    with FaceRenderer(parts, settings("three-quarter")) as r, \
            VideoWriter(tmp_path / "clip.mp4", fps=25) as w:
        for k in range(10):
            w.write(r.render([verts[0] + np.array([0.0, k, 0.0]), verts[1]], frame=k))
    info = probe(tmp_path / "clip.mp4")
    assert info["frames"] == 10 and (info["width"], info["height"]) == (W, H)
