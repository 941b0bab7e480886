"""Offscreen rendering of lip / face meshes with pyrender (the only module that imports OpenGL).

Design, in short:

* **Backend** — :func:`~liptorch.render.backend.select_backend` picks the OpenGL platform (``egl`` or
  ``osmesa``) by making a context and reading ``GL_RENDERER`` back (see
  :mod:`liptorch.render.backend`); pyrender is imported lazily, after it.
* **One renderer, one scene per video** — :class:`FaceRenderer` builds one
  ``pyrender.OffscreenRenderer``, one ``Scene`` with one ``Mesh`` (one primitive per
  :class:`RenderPart`, so the draw order is the list order and deterministic) and one camera.
* **Per frame only vertex data changes** — positions and per-vertex colours are written into the
  primitive's existing OpenGL vertex buffer with a single ``glBufferSubData`` (see
  :meth:`FaceRenderer._upload`); no pyrender object is created per frame.
* **Lighting on the CPU, cheap shader on the GPU** — pyrender's physically based shader costs
  ~90 ms a frame for a 40k-triangle face on llvmpipe.  We compute Lambert + ambient + a little
  Blinn-Phong specular and rim light per vertex (numpy, area-weighted vertex normals through a
  sparse vertex-face matrix built once) and render with ``RenderFlags.FLAT``, whose fragment
  shader is ``clamp(base_color_factor * texture(uv) * color_0)``: exactly "lit vertex colour,
  times the texture when there is one", interpolated across each triangle (Gouraud shading).

Coordinates are millimetres, y up; the face looks along +z.  Camera poses follow the OpenGL
convention used by pyrender: a 4x4 camera-to-world matrix, the camera looking along its -z.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..errors import ConfigError, RenderError
from .backend import gl_errors, select_backend
from .lighting import NormalSums, as_numpy, part_normals, shade, vertex_colors
from .scene import RenderSettings, camera_pose

log = logging.getLogger(__name__)

__all__ = ["FaceRenderer", "RenderPart"]


#: Vertex colour of a part that gives none (and has no texture).
_SKIN = (0.80, 0.55, 0.50)


@dataclass
class RenderPart:
    """The static topology and appearance of one mesh part (face, lips, teeth, tongue ...).

    faces: (F, 3) int, vertex indices of triangles (counter-clockwise seen from outside).
    colors: (3,) per-part or (V, 3) per-vertex base colour, float in [0, 1] or uint8; None = a
        skin tone, or white when the part has a texture (the texture then gives the colour).
    uvs: (V, 2) float texture coordinates, OBJ convention (u right, v up, (0, 0) the image's
        bottom-left corner); required with ``texture``.
    texture: (H, W, 3) uint8 RGB image, multiplied with the lit vertex colour.
    n_verts: number of vertices V; None = from per-vertex colours / uvs, else ``faces.max() + 1``.
    double_sided: draw back faces too (open surfaces seen from behind, e.g. the inside of the lips);
        their normals are flipped towards the viewer for lighting.
    normal_keys: None or (V,) int shading keys: vertices of the renderer's parts with the same
        key >= 0 (one point of the surface drawn in two parts, e.g. where the lips meet the
        face) are lit with one normal, area-weighted over their triangles in all those parts
        (:func:`liptorch.render.lighting.part_normals`); -1: the part's own normal.
    normal_source: whether this part's triangles make the shared normals of its keys (False:
        its keyed vertices take the normal the other parts give them).
    normal_faces: None or (G, 3) int triangles the part's normals are made from instead of
        ``faces`` (e.g. the uncut mesh around a cut: may use vertices no drawn triangle uses).
    normal_blend: None or (K, 4) float rows (i, a, b, w): vertex i is shaded with the normal
        interpolated between the part's vertices a and b, normalise((1 − w)·n_a + w·n_b) (a
        point on a mesh edge, shaded as the edge).
    """

    faces: Any
    colors: Any = None
    uvs: Any = None
    texture: Any = None
    n_verts: int | None = None
    double_sided: bool = False
    name: str = "part"
    normal_keys: Any = None
    normal_source: bool = True
    normal_faces: Any = None
    normal_blend: Any = None


@dataclass
class _PartState:
    part: RenderPart
    faces: np.ndarray          # (F, 3) int64
    base: np.ndarray           # (V, 3) float32 base colour
    normal_sums: NormalSums    # the vertex-normal sums of ``faces`` (built once)
    buf: np.ndarray            # (V, stride) float32 interleaved vertex data, as on the GPU
    color_col: int             # first column of color_0 in buf
    keys: np.ndarray | None = None  # (V,) int64 shading keys (RenderPart.normal_keys)
    normal_faces_sums: NormalSums | None = None  # those of RenderPart.normal_faces
    blend: tuple | None = None  # (rows, a, b, w) of RenderPart.normal_blend
    primitive: Any = None
    uploads: int = field(default=0)


# --------------------------------------------------------------------------------------------
# Renderer
# --------------------------------------------------------------------------------------------

class FaceRenderer:
    """Renders frames of a fixed-topology, multi-part mesh; one instance per video.

    ``with FaceRenderer(parts, settings) as r: img = r.render([verts_part0, ...], frame=k)``

    parts: list of :class:`RenderPart` (static topology, colours, textures).
    settings: :class:`RenderSettings`.
    backend: passed to :func:`select_backend` (None = default with fallback).
    """

    def __init__(self, parts: Sequence[RenderPart], settings: RenderSettings | None = None,
                 backend: str | None = None):
        self.settings = settings if settings is not None else RenderSettings()
        if isinstance(parts, RenderPart):
            parts = [parts]
        if len(parts) == 0:
            raise ConfigError("parts: expected at least one RenderPart, got an empty list")
        self._states = [self._prepare_part(i, p) for i, p in enumerate(parts)]
        self._renderer = None
        self._closed = False
        self._frames = 0
        self.backend = select_backend(backend)

        import pyrender  # lazily: OpenGL only after select_backend

        self._pyrender = pyrender
        s = self.settings
        self._bg_u8 = s.background_u8
        self._bg_bytes = np.broadcast_to(self._bg_u8, (s.height, s.width, 3)).tobytes()
        self._scene = pyrender.Scene(bg_color=(*map(float, s.background), 1.0),
                                     ambient_light=(0.0, 0.0, 0.0))
        prims = [self._make_primitive(st) for st in self._states]
        self.mesh = pyrender.Mesh(primitives=prims, name="liptorch-face")
        self._mesh_node = self._scene.add(self.mesh, name="liptorch-face")
        self._camera = pyrender.PerspectiveCamera(yfov=math.radians(s.yfov_deg),
                                                  aspectRatio=s.width / s.height)
        self._camera_node = self._scene.add(self._camera, pose=np.eye(4), name="camera")
        self._framed = False
        self._eye = np.zeros(3)
        self._light_world = np.zeros(3)
        try:
            self._renderer = pyrender.OffscreenRenderer(s.width, s.height)
        except gl_errors() as exc:
            raise RenderError(f"renderer: could not create a {s.width}x{s.height} offscreen "
                              f"{self.backend} context: {type(exc).__name__}: {exc}") from exc
        from OpenGL.error import Error as GLError

        try:
            self._install_fast_paths()
        except GLError as exc:
            self.close()
            raise RenderError(f"renderer: configuring the offscreen framebuffer failed: "
                              f"{exc}") from exc

    def _install_fast_paths(self) -> None:
        """Instance-local tweaks of pyrender's offscreen framebuffer path (EGL; guarded).

        1. Skip the per-frame depth readback: pyrender's ``Renderer._read_main_framebuffer``
           resolves the 4x MSAA colour *and* depth buffers, reads both back and converts depth to
           metric units in numpy.  We never use depth, so on this renderer instance it is
           replaced by the same colour resolve + ``glReadPixels`` alone.
        2. ``antialias=False``: the multisample renderbuffers are re-allocated with 0 samples
           (same framebuffer object, still complete), which halves llvmpipe's raster cost.
        If this pyrender lacks the internals relied on, the stock path stays (slower, same image).
        """
        inner = getattr(self._renderer, "_renderer", None)
        needed = ("_read_main_framebuffer", "_configure_main_framebuffer", "_main_fb",
                  "_main_fb_ms", "_main_cb_ms", "_main_db_ms", "_main_fb_dims")
        if (inner is None or not all(hasattr(inner, a) for a in needed)
                or not self._renderer._platform.supports_framebuffers()):
            if not self.settings.antialias:
                log.warning("antialias=False is not supported by this pyrender / backend; "
                            "rendering with its default multisampling")
            log.info("keeping pyrender's stock colour+depth readback")
            return
        from OpenGL import GL

        s = self.settings
        self._renderer._platform.make_current()
        inner.viewport_width, inner.viewport_height = s.width, s.height
        inner._configure_main_framebuffer()
        if not s.antialias:
            for rb, fmt in ((inner._main_cb_ms, GL.GL_RGBA), (inner._main_db_ms,
                                                               GL.GL_DEPTH_COMPONENT24)):
                GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
                GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, 0, fmt, s.width, s.height)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, 0)

        def read_color_only(scene, flags):
            width, height = inner._main_fb_dims
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, inner._main_fb_ms)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, inner._main_fb)
            GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height,
                                 GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR)
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, inner._main_fb)
            data = GL.glReadPixels(0, 0, width, height, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
            color = np.frombuffer(data, dtype=np.uint8).reshape(height, width, 3)[::-1]
            return color, None

        inner._read_main_framebuffer = read_color_only

    # ---- construction helpers ---------------------------------------------------------------

    @staticmethod
    def _prepare_part(i: int, part: RenderPart) -> _PartState:
        if not isinstance(part, RenderPart):
            raise ConfigError(f"parts[{i}]: expected a RenderPart, got {type(part).__name__}")
        faces = as_numpy(part.faces)
        if (faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] == 0
                or faces.dtype.kind not in "iu"):
            raise ConfigError(f"parts[{i}].faces: expected a non-empty (F, 3) integer array, got "
                              f"shape {faces.shape} dtype {faces.dtype}")
        faces = faces.astype(np.int64)
        if part.colors is None:
            part_colors = (1.0, 1.0, 1.0) if part.texture is not None else _SKIN
        else:
            part_colors = part.colors
        colors = np.asarray(part_colors)
        uvs = None if part.uvs is None else as_numpy(part.uvs)
        n = part.n_verts
        if n is not None and (isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1):
            raise ConfigError(f"parts[{i}].n_verts: expected a positive integer or None, got {n!r}")
        if n is None:
            if colors.ndim == 2:
                n = colors.shape[0]
            elif uvs is not None and uvs.ndim == 2:
                n = uvs.shape[0]
            else:
                n = int(faces.max()) + 1
        if faces.min() < 0 or faces.max() >= n:
            raise ConfigError(f"parts[{i}].faces: expected indices in 0..{n - 1}, got "
                              f"{faces.min()}..{faces.max()}")
        base = vertex_colors(f"parts[{i}].colors", part_colors, n)
        cols = 3
        if (part.texture is None) != (uvs is None):
            raise ConfigError(f"parts[{i}]: expected uvs and texture together, got "
                              f"uvs={'set' if uvs is not None else None} "
                              f"texture={'set' if part.texture is not None else None}")
        if part.texture is not None:
            tex = np.asarray(part.texture)
            if (tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8
                    or min(tex.shape[:2]) < 1):
                raise ConfigError(f"parts[{i}].texture: expected an (H, W, 3) uint8 image, got "
                                  f"shape {tex.shape} dtype {tex.dtype}")
            if uvs.shape != (n, 2) or not np.all(np.isfinite(uvs)):
                raise ConfigError(f"parts[{i}].uvs: expected a finite ({n}, 2) array, got shape "
                                  f"{uvs.shape}")
            cols += 2
        # Interleaved layout of pyrender's vertex buffer for a primitive that has positions,
        # (texcoord_0,) color_0 and nothing else: [x y z (u v) r g b a] per vertex, float32.
        buf = np.zeros((n, cols + 4), dtype=np.float32)
        if uvs is not None:
            buf[:, 3:5] = uvs
        buf[:, cols:cols + 3] = base
        buf[:, cols + 3] = 1.0
        keys, nft, blend = _normal_options(i, part, n)
        return _PartState(part=part, faces=faces, base=base,
                          normal_sums=NormalSums(faces, n), buf=buf,
                          color_col=cols, keys=keys, normal_faces_sums=nft, blend=blend)

    def _make_primitive(self, st: _PartState):
        pr = self._pyrender
        part = st.part
        if part.texture is not None:
            sampler = pr.Sampler(magFilter=pr.GLTF.LINEAR, minFilter=pr.GLTF.LINEAR_MIPMAP_LINEAR,
                                 wrapS=pr.GLTF.CLAMP_TO_EDGE, wrapT=pr.GLTF.CLAMP_TO_EDGE)
            texture = pr.Texture(source=np.ascontiguousarray(part.texture), source_channels="RGB",
                                 sampler=sampler)
        else:
            texture = None
        material = pr.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0),
                                                baseColorTexture=texture, alphaMode="OPAQUE",
                                                doubleSided=bool(part.double_sided))
        prim = pr.Primitive(positions=st.buf[:, 0:3],
                            texcoord_0=None if texture is None else st.buf[:, 3:5],
                            color_0=st.buf[:, st.color_col:],
                            indices=st.faces.astype(np.uint32), material=material)
        st.primitive = prim
        return prim

    # ---- framing and lighting ------------------------------------------------------------------

    def _frame_camera(self, verts: list[np.ndarray]) -> None:
        s = self.settings
        allv = np.concatenate(verts, axis=0).astype(np.float64)
        if s.target_center is not None:
            center = np.asarray(s.target_center, dtype=np.float64)
        else:
            center = 0.5 * (allv.min(axis=0) + allv.max(axis=0))
        if s.target_radius is not None:
            radius = float(s.target_radius)
        else:
            radius = float(np.sqrt(((allv - center) ** 2).sum(axis=1).max()))
            if radius <= 0:
                raise RenderError("verts: the first frame has zero extent; cannot frame the "
                                  "camera (set target_center and target_radius)")
        pose = camera_pose(s, center, radius)
        dist = float(np.linalg.norm(pose[:3, 3] - center))
        # Depth range around the target sphere: near/far ratio stays modest -> good depth precision.
        far_r = max(radius, float(np.sqrt(((allv - pose[:3, 3]) ** 2).sum(axis=1).max())) - dist)
        self._camera.znear = max(dist - 4.0 * far_r, dist * 0.02, 1e-3)
        self._camera.zfar = dist + 4.0 * far_r
        self._scene.set_pose(self._camera_node, pose)
        self.camera_pose = pose
        self.target_center, self.target_radius = center, radius
        self._eye = pose[:3, 3].astype(np.float32)
        kl = np.asarray(s.key_light, dtype=np.float64)
        kl = kl / np.linalg.norm(kl)
        if s.light_space == "camera":
            kl = pose[:3, :3] @ kl
        self._light_world = kl.astype(np.float32)
        self._framed = True
        log.debug("camera at %s looking at %s (radius %.1f mm)", pose[:3, 3], center, radius)

    def _shade(self, st: _PartState, v: np.ndarray, normals: np.ndarray | None = None) -> np.ndarray:
        """(V, 3) float32 lit colour of one part (written into the colour columns of st.buf)."""
        if self.settings.shading == "unlit":
            return st.base
        return shade(st.base, v, st.normal_sums, self._eye, self._light_world, self.settings,
                     st.part.double_sided, normals)

    # ---- per-frame ---------------------------------------------------------------------------

    def _check_verts(self, part_verts: Sequence[Any], where: str) -> list[np.ndarray]:
        if isinstance(part_verts, np.ndarray) or hasattr(part_verts, "detach"):
            if len(self._states) == 1 and np.ndim(part_verts) == 2:
                part_verts = [part_verts]
        if len(part_verts) != len(self._states):
            raise RenderError(f"part_verts{where}: expected a list of {len(self._states)} "
                              f"(V_i, 3) arrays, got {len(part_verts)} items")
        out = []
        for i, (raw, st) in enumerate(zip(part_verts, self._states)):
            v = as_numpy(raw)
            n = st.buf.shape[0]
            if v.shape != (n, 3):
                raise RenderError(f"part_verts[{i}]{where}: expected shape ({n}, 3), got {v.shape}")
            v = np.asarray(v, dtype=np.float32)
            if not np.all(np.isfinite(v)):
                bad = int((~np.isfinite(v)).any(axis=1).sum())
                raise RenderError(f"part_verts[{i}]{where}: expected finite coordinates, got "
                                  f"{bad} vertices with NaN/inf")
            out.append(v)
        return out

    def _upload(self, st: _PartState) -> None:
        """Put st.buf into the primitive's vertex buffer.

        How pyrender lays out vertex data (``Primitive._add_to_context``): ONE interleaved
        GL_ARRAY_BUFFER (``_buffers[0]``) holding ``hstack(positions, normals, tangents,
        texcoord_0, texcoord_1, color_0)`` of the attributes that are present, float32, with
        attribute pointers into it; a second buffer holds instance poses and a third the indices.
        Our primitives have only positions, (texcoord_0,) and color_0, so ``st.buf`` *is* that
        buffer, byte for byte.  Before the first draw the VBO does not exist yet: we set the
        primitive's arrays and pyrender uploads them inside ``render`` (``_add_to_context``).
        After that the cheapest correct update is one ``glBufferSubData`` of the whole interleaved
        array into the existing buffer: no new VAO/VBO, no re-created index buffer, no shader or
        texture rebinding, and no pyrender object churn (deleting and re-adding the primitive
        would re-upload the indices and the texture every frame).  Size and layout never change,
        so the VAO's attribute pointers stay valid.  The primitive's CPU-side ``positions`` are
        kept in step (pyrender uses them for bounds); its ``color_0`` is left at the first
        frame's values (only read at upload).
        """
        prim = st.primitive
        if prim._vaid is None:  # not on the GPU yet: pyrender uploads these at the next render
            prim.positions = st.buf[:, 0:3]
            if st.part.texture is not None:
                prim.texcoord_0 = st.buf[:, 3:5]
            prim.color_0 = st.buf[:, st.color_col:]
            return
        from OpenGL import GL

        vbo = prim._buffers[0]
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vbo)
        GL.glBufferSubData(GL.GL_ARRAY_BUFFER, 0, st.buf.nbytes, st.buf)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
        prim._positions = np.ascontiguousarray(st.buf[:, 0:3])
        prim._bounds = None
        st.uploads += 1

    def render(self, part_verts: Sequence[Any], frame: int | None = None) -> np.ndarray:
        """Render one frame. part_verts: list of (V_i, 3) float arrays (mm), one per part, in the
        order of ``parts`` (numpy or torch). Returns the (H, W, 3) uint8 RGB image.

        Raises RenderError (naming ``frame`` when given) on bad vertex data, on any OpenGL error,
        and when the image is background only (mesh outside the view: never a silent bad frame).
        """
        where = "" if frame is None else f" (frame {frame})"
        if self._closed or self._renderer is None:
            raise RenderError(f"render{where}: the FaceRenderer is closed")
        verts = self._check_verts(part_verts, where)
        if not self._framed:
            self._frame_camera(verts)
        from OpenGL import GL
        from OpenGL.error import Error as GLError

        try:
            self._renderer._platform.make_current()
            normals = [None] * len(verts)
            if self.settings.shading != "unlit" and any(
                    st.keys is not None or st.normal_faces_sums is not None or st.blend is not None
                    for st in self._states):
                normals = part_normals(
                    verts, [st.normal_sums if st.normal_faces_sums is None else st.normal_faces_sums
                            for st in self._states],
                    [st.keys for st in self._states],
                    [bool(st.part.normal_source) for st in self._states],
                    [st.blend for st in self._states])
            for st, v, n in zip(self._states, verts, normals):
                st.buf[:, 0:3] = v
                st.buf[:, st.color_col:st.color_col + 3] = self._shade(st, v, n)
                self._upload(st)
            result = self._renderer.render(self._scene, flags=self._pyrender.RenderFlags.FLAT)
            color = result[0]
            self._renderer._platform.make_current()
            err = GL.glGetError()
            if err != GL.GL_NO_ERROR:
                raise RenderError(f"render{where}: OpenGL error 0x{int(err):04x} after drawing")
        except GLError as exc:
            raise RenderError(f"render{where}: OpenGL error: {exc}") from exc
        img = np.ascontiguousarray(color[:, :, :3])
        if img.shape != (self.settings.height, self.settings.width, 3):
            raise RenderError(f"render{where}: expected an image of shape "
                              f"{(self.settings.height, self.settings.width, 3)}, got {img.shape}")
        if img.tobytes() == self._bg_bytes:  # memcmp, exits at the first foreground pixel
            raise RenderError(f"render{where}: the image is background only (mesh outside the "
                              f"view or degenerate); check the vertices and the camera framing")
        self._frames += 1
        return img

    @property
    def frames_rendered(self) -> int:
        return self._frames

    def close(self) -> None:
        """Free the OpenGL context and buffers (idempotent)."""
        if self._renderer is not None:
            try:
                self._renderer.delete()
            finally:
                self._renderer = None
        self._closed = True

    def __enter__(self) -> "FaceRenderer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_renderer", None) is not None:
            log.warning("FaceRenderer was not closed; use it as a context manager")


def _normal_options(i: int, part: RenderPart, n: int) -> tuple:
    """``part``'s shading-normal options, checked for its ``n`` vertices: (normal_keys (n,) or
    None, NormalSums of normal_faces or None, normal_blend as (i, a, b, w) arrays or None)."""
    keys = None
    if part.normal_keys is not None:
        keys = as_numpy(part.normal_keys)
        if keys.shape != (n,) or keys.dtype.kind not in "iu":
            raise ConfigError(f"parts[{i}].normal_keys: expected a ({n},) integer array, got "
                              f"shape {keys.shape} dtype {keys.dtype}")
        keys = keys.astype(np.int64)
    nft = None
    if part.normal_faces is not None:
        nf = as_numpy(part.normal_faces)
        if (nf.ndim != 2 or nf.shape[1] != 3 or nf.shape[0] == 0 or nf.dtype.kind not in "iu"
                or nf.min() < 0 or nf.max() >= n):
            raise ConfigError(f"parts[{i}].normal_faces: expected a non-empty (G, 3) integer "
                              f"array of indices in 0..{n - 1}, got shape {nf.shape} dtype "
                              f"{nf.dtype}")
        nft = NormalSums(nf, n)
    blend = None
    if part.normal_blend is not None:
        bl = as_numpy(part.normal_blend)
        if bl.ndim != 2 or bl.shape[1] != 4 or bl.dtype.kind != "f":
            raise ConfigError(f"parts[{i}].normal_blend: expected a (K, 4) float array of "
                              f"rows (i, a, b, w), got shape {bl.shape} dtype {bl.dtype}")
        idx = bl[:, :3].astype(np.int64)
        w = bl[:, 3].astype(np.float64)
        if (len(bl) and (idx.min() < 0 or idx.max() >= n or not np.array_equal(idx, bl[:, :3])
                         or w.min() < 0 or w.max() > 1)):
            raise ConfigError(f"parts[{i}].normal_blend: expected vertex indices in "
                              f"0..{n - 1} and w in [0, 1], got indices "
                              f"{bl[:, :3].min():g}..{bl[:, :3].max():g}, w "
                              f"{w.min():g}..{w.max():g}")
        blend = (idx[:, 0], idx[:, 1], idx[:, 2], w)
    return keys, nft, blend
