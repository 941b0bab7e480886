"""The self-contained animation file ``frames.npz`` (format ``liptorch-frames/1``).

One file holds everything the renderer needs, so a stimulus video can be re-made from it alone:
the lips of every frame (already regenerated with lip contact, :class:`liptorch.animation.animator.LipAnimator`),
the motion model that rebuilds the face of every frame from its PCA coefficients, and optionally
the speaker's texture.  Shapes: T frames, V lip vertices, F lip triangles, P PCA components,
Vf face vertices, Ff face triangles, R named face regions, N_k vertices of contour path k.

File layout (``numpy.savez``, uncompressed, no pickles)
-------------------------------------------------------
=========================  ===================  ================================================
key                        shape, dtype         meaning
=========================  ===================  ================================================
``format``                 () str               ``"liptorch-frames/1"``
``lips``                   (T, V, 3) float32    lip vertices of every frame, mm
``lip_faces``              (F, 3) int32         lip triangles over 0..V-1
``region``                 (V,) int32           0 visible lip, 1 inside the mouth
``lip``                    (V,) int32           0 upper (corners included), 1 lower
``section``                (V,) int32           section of each vertex (vertex ``s·M + m``)
``lip_uv``                 (V, 2) float32       fixed texture coordinates: the UVs of the
                                                speaker's own (scanned) lips, so the texture
                                                moves with the lips
``fps``                    (2,) int64           [numerator, denominator] frames per second
``time``                   (T,) float64         time of every frame, s (strictly increasing)
``coeffs``                 (T, P) float32       motion-PCA coefficients of every frame
``face_mean``              (Vf, 3) float32      the motion model's mean face, mm
``face_components``        (P, Vf, 3) float32   its components: face_k = mean + coeffs[k] @ comps
``face_faces``             (Ff, 3) int32        face triangles over 0..Vf-1
``outer_upper`` ...        (N_k,) int32         the four contour paths (face vertex indices;
                                                ``outer_upper``, ``outer_lower``,
                                                ``inner_upper``, ``inner_lower``; the outer ones
                                                run right corner -> left corner and share their
                                                end vertices)
``face_region``            (2,) int64           [start, stop) vertices of the scanned face
``regions``                (R, 2) int64         [start, stop) vertex ranges of ``region_names``
``region_names``           (R,) str             e.g. face, head_neck, mouth_socket, gums_tongue,
                                                teeth (ICT); may be empty (R = 0)
``axis``                   (3, 3) float64       rows: origin, direction (unit), front (unit, ⟂
                                                direction) of the speaker's scanner axis, mm
``corrected``              (T,) bool            frames whose lip contact was corrected
``texture``                (H, W, 3) uint8      optional: the speaker's cylindrical texture
``texture_theta_range``    (2,) float64         with ``texture``: [lo, hi] rad
``texture_z_range``        (2,) float64         with ``texture``: [lo, hi] mm
=========================  ===================  ================================================

Texture mapping (``texture`` present): ``u = (θ − lo)/(hi − lo)``, ``v = (z − lo)/(hi − lo)``
(OBJ convention: v up, image row 0 is the top), with ``θ = atan2(p·side, p·front)`` about the
axis, ``side = direction × front``, ``p`` relative to the axis origin, and ``z = p·direction``.

Faces are never stored per frame: :class:`liptorch.render.compose.Composer` rebuilds them from
``coeffs`` on the fly (``T × Vf × 3`` floats would be 257 kB per frame for ICT; ``coeffs`` are a
few dozen bytes).  ``np.load`` cannot memory-map arrays inside an npz, so :func:`load_frames`
reads every array fully (the lips are ``12·V`` bytes per frame: 12 kB for the default 992-vertex
lips, so 10 minutes at 30 fps are 214 MB).
"""
from __future__ import annotations

import logging
import numbers
import os
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FrameInputError
from ..io.outputs import atomic_path
from ..motion.sequences import check_coeffs, check_time_fps
from ..io.rates import MAX_FRAMES, parse_fps
from ..io.npzsafe import check_array, check_format, check_index_range, check_keys, open_npz
from ..io.postureset import (
    PATH_KEYS, check_mouth_width, check_paths, check_regions, regions_arrays, regions_from_arrays,
)

log = logging.getLogger(__name__)

__all__ = ["FRAMES_FORMAT", "FRAMES_KEYS", "FramesFile", "build_frames", "load_frames",
           "pack_frames", "save_frames", "subset_frames", "validate_frames"]

FRAMES_FORMAT = "liptorch-frames/1"
#: Keys every frames file has (``texture``, ``texture_theta_range``, ``texture_z_range``
#: are optional and come together).
FRAMES_KEYS = ("format", "lips", "lip_faces", "region", "lip", "section", "lip_uv", "fps",
               "time", "coeffs", "face_mean", "face_components", "face_faces", *PATH_KEYS,
               "face_region", "regions", "region_names", "axis", "corrected")
TEXTURE_KEYS = ("texture", "texture_theta_range", "texture_z_range")


@dataclass
class FramesFile:
    """The contents of a ``liptorch-frames/1`` file (numpy arrays, dtypes as in the file).

    * ``lips: (T, V, 3) float32`` mm; ``lip_faces: (F, 3) int32``;
    * ``region``, ``lip``, ``section``: ``(V,) int32``; ``lip_uv: (V, 2) float32``;
    * ``fps: Fraction``; ``time: (T,) float64`` s; ``coeffs: (T, P) float32``;
    * ``face_mean: (Vf, 3) float32``; ``face_components: (P, Vf, 3) float32``;
      ``face_faces: (Ff, 3) int32``;
    * ``paths: {outer_upper, outer_lower, inner_upper, inner_lower: (N_k,) int32}``;
    * ``face_region: (start, stop)``; ``regions: {name: (start, stop)}``;
    * ``axis: (3, 3) float64`` rows origin, direction, front;
    * ``corrected: (T,) bool``;
    * ``texture: (H, W, 3) uint8`` or None, ``texture_theta_range`` (rad) and
      ``texture_z_range`` (mm): ``(lo, hi)`` or None.
    """

    lips: np.ndarray
    lip_faces: np.ndarray
    region: np.ndarray
    lip: np.ndarray
    section: np.ndarray
    lip_uv: np.ndarray
    fps: Fraction
    time: np.ndarray
    coeffs: np.ndarray
    face_mean: np.ndarray
    face_components: np.ndarray
    face_faces: np.ndarray
    paths: dict[str, np.ndarray]
    face_region: tuple[int, int]
    regions: dict[str, tuple[int, int]]
    axis: np.ndarray
    corrected: np.ndarray
    texture: np.ndarray | None = None
    texture_theta_range: tuple[float, float] | None = None
    texture_z_range: tuple[float, float] | None = None
    source: str = field(default="<frames>", compare=False)

    @property
    def n_frames(self) -> int:
        return int(self.lips.shape[0])

    @property
    def n_lip_vertices(self) -> int:
        return int(self.lips.shape[1])

    @property
    def n_components(self) -> int:
        return int(self.coeffs.shape[1])

    @property
    def n_face_vertices(self) -> int:
        return int(self.face_mean.shape[0])

    @property
    def has_texture(self) -> bool:
        return self.texture is not None

    @property
    def duration_s(self) -> float:
        """Seconds from the first frame to the end of the last one."""
        return float(self.time[-1] - self.time[0]) + float(1 / self.fps)

    def face_verts(self, start: int, stop: int) -> np.ndarray:
        """Faces of frames ``start..stop-1``: ``(stop - start, Vf, 3) float32`` mm
        (``face_mean + coeffs @ face_components``, one matrix product)."""
        c = self.coeffs[start:stop]
        flat = self.face_components.reshape(self.n_components, -1)
        out = c @ flat
        out += self.face_mean.reshape(1, -1)
        return out.reshape(len(c), self.n_face_vertices, 3)


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------

#: Largest |coordinate| (mm) of the lips, the mean face and a frame's face motion.
MAX_COORD_MM = 1e5


def _fps_pair(source: str, value: Any) -> Fraction:
    return parse_fps(value, f"{source}: fps", FrameInputError)


def _range_pair(source: str, name: str, value: Any) -> tuple[float, float]:
    a = check_array(source, name, np.asarray(value, dtype=np.float64), (2,))
    if not a[1] > a[0]:
        raise FrameInputError(f"{source}: {name} must be an increasing [lo, hi], got {a.tolist()}")
    return float(a[0]), float(a[1])


def validate_frames(ff: FramesFile, source: str | None = None) -> FramesFile:
    """Check every array of ``ff``; returns a copy with the canonical dtypes of the file.

    Raises a one-line :class:`FrameInputError` naming the source, the key, what was expected
    and what was found (format, shapes, index ranges, NaN / inf, increasing time).
    """
    src = source or ff.source
    lips, lip_faces, labels, lip_uv = _check_lips(src, ff)
    t = lips.shape[0]
    fps = _fps_pair(src, ff.fps)
    time = check_array(src, "time", ff.time, (t,))
    if t > 1 and not np.all(np.diff(time) > 0):
        i = int(np.flatnonzero(~(np.diff(time) > 0))[0])
        raise FrameInputError(f"{src}: time must be strictly increasing, got {time[i]!r} then "
                              f"{time[i + 1]!r} at frame {i + 1}")
    check_time_fps(src, time, fps)
    coeffs = check_array(src, "coeffs", ff.coeffs, (t, None))
    p = coeffs.shape[1]
    if p < 1:
        raise FrameInputError(f"{src}: coeffs must have at least 1 column, got shape "
                              f"{coeffs.shape}")
    mean, comps, face_faces, paths, regions, axis = _check_face(src, ff, lips, coeffs)
    corrected = np.asarray(ff.corrected)
    if corrected.shape != (t,) or corrected.dtype != np.bool_:
        raise FrameInputError(f"{src}: corrected must be a ({t},) bool array, got shape "
                              f"{corrected.shape} dtype {corrected.dtype}")
    texture, trange, zrange = _check_texture(src, ff)
    return FramesFile(
        lips=np.ascontiguousarray(lips, dtype=np.float32),
        lip_faces=lip_faces.astype(np.int32), region=labels["region"].astype(np.int32),
        lip=labels["lip"].astype(np.int32), section=labels["section"].astype(np.int32),
        lip_uv=lip_uv.astype(np.float32), fps=fps, time=time.astype(np.float64),
        coeffs=np.ascontiguousarray(coeffs, dtype=np.float32),
        face_mean=mean.astype(np.float32), face_components=comps.astype(np.float32),
        face_faces=face_faces.astype(np.int32),
        paths={k: paths[k].astype(np.int32) for k in PATH_KEYS},
        face_region=(int(ff.face_region[0]), int(ff.face_region[1])), regions=regions,
        axis=axis.astype(np.float64), corrected=corrected.copy(), texture=texture,
        texture_theta_range=trange, texture_z_range=zrange, source=src)


def _check_lips(src: str, ff: FramesFile) -> tuple:
    """The lip arrays of ``ff``, checked: (lips (T, V, 3), lip_faces, labels {region, lip,
    section}, lip_uv (V, 2))."""
    lips = check_array(src, "lips", ff.lips, (None, None, 3))
    t, v = lips.shape[:2]
    if t < 1 or v < 3:
        raise FrameInputError(f"{src}: lips must hold at least 1 frame of at least 3 vertices, "
                              f"got shape {lips.shape}")
    lip_faces = check_array(src, "lip_faces", ff.lip_faces, (None, 3), "int")
    if len(lip_faces) < 1:
        raise FrameInputError(f"{src}: lip_faces must hold at least 1 triangle, got 0")
    check_index_range(src, "lip_faces", lip_faces, v)
    labels = {}
    for name in ("region", "lip", "section"):
        labels[name] = check_array(src, name, getattr(ff, name), (v,), "int")
    for name in ("region", "lip"):
        bad = ~np.isin(labels[name], (0, 1))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise FrameInputError(f"{src}: {name} must be 0 or 1 per vertex, got "
                                  f"{int(labels[name][i])} at vertex {i}")
    if labels["section"].min() < 0:
        raise FrameInputError(f"{src}: section must be >= 0, got {int(labels['section'].min())}")
    lip_uv = check_array(src, "lip_uv", ff.lip_uv, (v, 2))
    return lips, lip_faces, labels, lip_uv


def _check_face(src: str, ff: FramesFile, lips: np.ndarray, coeffs: np.ndarray) -> tuple:
    """The face arrays of ``ff``, checked against the (T, P) ``coeffs``: (face_mean, components,
    face_faces, paths, regions, axis)."""
    p = coeffs.shape[1]
    mean = check_array(src, "face_mean", ff.face_mean, (None, 3))
    nv = mean.shape[0]
    comps = check_array(src, "face_components", ff.face_components, (p, nv, 3))
    # units / magnitude sanity: a face in mm, lips and per-frame faces within MAX_COORD_MM
    for name, arr in (("lips", lips), ("face_mean", mean)):
        worst = float(np.abs(arr).max()) if arr.size else 0.0
        if worst > MAX_COORD_MM:
            raise FrameInputError(f"{src}: {name} has a coordinate of {worst:.6g} mm, expected "
                                  f"at most {MAX_COORD_MM:g} mm from the origin")
    reach = np.abs(coeffs.astype(np.float64)) @ np.abs(
        comps.reshape(p, -1).astype(np.float64)).max(axis=1)
    if reach.size and not float(reach.max()) <= MAX_COORD_MM:
        k = int(np.argmax(np.nan_to_num(reach, nan=np.inf)))
        raise FrameInputError(f"{src}: coeffs of frame {k} move the face by up to "
                              f"{float(reach[k]):.6g} mm, expected at most {MAX_COORD_MM:g} mm")
    face_faces = check_array(src, "face_faces", ff.face_faces, (None, 3), "int")
    if len(face_faces) < 1:
        raise FrameInputError(f"{src}: face_faces must hold at least 1 triangle, got 0")
    check_index_range(src, "face_faces", face_faces, nv)
    paths = check_paths(src, {k: ff.paths.get(k) if k in ff.paths else np.zeros(0, np.int32)
                              for k in PATH_KEYS}, nv)
    check_mouth_width(src, "face_mean", mean, paths["outer_upper"])
    regions = {str(k): (int(a), int(b)) for k, (a, b) in dict(ff.regions).items()}
    check_regions(src, np.asarray(ff.face_region, dtype=np.int64), regions, nv)
    axis = check_array(src, "axis", ff.axis, (3, 3))
    up, front = axis[1].astype(np.float64), axis[2].astype(np.float64)
    if abs(np.linalg.norm(up) - 1) > 1e-4 or abs(np.linalg.norm(front) - 1) > 1e-4 \
            or abs(float(up @ front)) > 1e-4:
        raise FrameInputError(f"{src}: axis rows 1 and 2 (direction, front) must be orthonormal, "
                              f"got |direction| {np.linalg.norm(up):.4g}, |front| "
                              f"{np.linalg.norm(front):.4g}, direction·front "
                              f"{float(up @ front):.3g}")
    return mean, comps, face_faces, paths, regions, axis


def _check_texture(src: str, ff: FramesFile) -> tuple:
    """The optional texture of ``ff``, checked: (image or None, θ range, z range)."""
    texture, trange, zrange = ff.texture, ff.texture_theta_range, ff.texture_z_range
    given = [k for k, x in zip(TEXTURE_KEYS, (texture, trange, zrange)) if x is not None]
    if given and len(given) != 3:
        raise FrameInputError(f"{src}: {list(TEXTURE_KEYS)} must come together, got only {given}")
    if texture is not None:
        tex = np.asarray(texture)
        if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8 or min(tex.shape[:2]) < 1:
            raise FrameInputError(f"{src}: texture must be an (H, W, 3) uint8 image, got shape "
                                  f"{tex.shape} dtype {tex.dtype}")
        texture = tex
        trange = _range_pair(src, "texture_theta_range", trange)
        zrange = _range_pair(src, "texture_z_range", zrange)
    return texture, trange, zrange


# --------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------

def save_frames(ff: FramesFile, path: str | os.PathLike) -> Path:
    """Validate ``ff`` and write it as a ``liptorch-frames/1`` npz file (atomically)."""
    path = Path(path)
    ff = validate_frames(ff, f"frames for {path}")
    ranges, names = regions_arrays(ff.regions)
    arrays = dict(
        format=np.array(FRAMES_FORMAT), lips=ff.lips, lip_faces=ff.lip_faces, region=ff.region,
        lip=ff.lip, section=ff.section, lip_uv=ff.lip_uv,
        fps=np.array([ff.fps.numerator, ff.fps.denominator], dtype=np.int64), time=ff.time,
        coeffs=ff.coeffs, face_mean=ff.face_mean, face_components=ff.face_components,
        face_faces=ff.face_faces, **ff.paths,
        face_region=np.asarray(ff.face_region, dtype=np.int64), regions=ranges,
        region_names=names, axis=ff.axis, corrected=ff.corrected)
    if ff.texture is not None:
        arrays.update(texture=ff.texture,
                      texture_theta_range=np.asarray(ff.texture_theta_range, dtype=np.float64),
                      texture_z_range=np.asarray(ff.texture_z_range, dtype=np.float64))
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)
    log.info("wrote %s: %d frames of %d lip vertices at %s fps", path, ff.n_frames,
             ff.n_lip_vertices, ff.fps)
    return path


def load_frames(path: str | os.PathLike) -> FramesFile:
    """Read and validate a ``liptorch-frames/1`` file (one-line FrameInputError on error)."""
    source = f"frames file {Path(path)}"
    with open_npz(path, "frames") as data:
        check_format(source, data, FRAMES_FORMAT)
        check_keys(source, data.files, FRAMES_KEYS)
        given = [k for k in TEXTURE_KEYS if k in data.files]
        if given and len(given) != len(TEXTURE_KEYS):
            raise FrameInputError(f"{source}: {list(TEXTURE_KEYS)} must come together, got only "
                                  f"{given}")
        shape = data.shape("lips")
        if len(shape) >= 1 and shape[0] > MAX_FRAMES:
            raise FrameInputError(f"{source}: lips holds {shape[0]} frames, more than the limit "
                                  f"of {MAX_FRAMES} frames")
        values = {k: data[k] for k in data.files}
    regions = regions_from_arrays(source, values["regions"], values["region_names"])
    fr = check_array(source, "face_region", values["face_region"], (2,), "int")
    ff = FramesFile(
        lips=values["lips"], lip_faces=values["lip_faces"], region=values["region"],
        lip=values["lip"], section=values["section"], lip_uv=values["lip_uv"],
        fps=_fps_pair(source, values["fps"]), time=values["time"], coeffs=values["coeffs"],
        face_mean=values["face_mean"], face_components=values["face_components"],
        face_faces=values["face_faces"], paths={k: values[k] for k in PATH_KEYS},
        face_region=(int(fr[0]), int(fr[1])), regions=regions, axis=values["axis"],
        corrected=values["corrected"], texture=values.get("texture"),
        texture_theta_range=values.get("texture_theta_range"),
        texture_z_range=values.get("texture_z_range"), source=source)
    return validate_frames(ff, source)


# --------------------------------------------------------------------------------------------
# building from a speaker and a motion model
# --------------------------------------------------------------------------------------------

def _as_fraction(fps: Any) -> Fraction:
    return parse_fps(fps)


def _np(x, dtype) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.ascontiguousarray(np.asarray(x), dtype=dtype)


def pack_frames(speaker, motion, lips, coeffs, fps, time=None, corrected=None,
                texture: np.ndarray | None = None) -> FramesFile:
    """A :class:`FramesFile` from animated lips and what they were made from (validated).

    ``speaker``: :class:`liptorch.fitting.speaker.Speaker` (labels, ``lip_uv`` = the UVs of its own
    adapted lips, the texture ranges, the ``axis`` = its scanner frame, the one its texture was
    taken in); ``motion``: :class:`liptorch.motion.pca.MotionModel` (the face of every frame);
    ``lips: (T, V, 3)`` mm and ``coeffs: (T, P)`` (numpy or torch); ``fps`` as for
    :func:`liptorch.io.rates.parse_fps`; ``time: (T,)`` s (default ``k / fps``); ``corrected:
    (T,)`` bool (default all False); ``texture``: ``(H, W, 3) uint8`` or None for
    ``speaker.texture`` (which may be None: no texture).
    """
    import torch

    rate = _as_fraction(fps)
    lips = _np(lips, np.float32)
    c = _np(coeffs, np.float32)
    n = len(lips)
    t = (np.arange(n, dtype=np.float64) * (rate.denominator / rate.numerator) if time is None
         else _np(time, np.float64))
    corr = np.zeros(n, dtype=bool) if corrected is None else _np(corrected, np.bool_)
    if texture is None:
        texture = getattr(speaker, "texture", None)
    if texture is not None:
        texture = np.ascontiguousarray(texture, dtype=np.uint8)
    with torch.no_grad():
        own = speaker.model()(speaker.contours, "adapted")
    frame = speaker.contours.frame
    axis = np.stack([np.asarray(frame.origin, dtype=np.float64).reshape(3),
                     np.asarray(frame.up, dtype=np.float64).reshape(3),
                     np.asarray(frame.front, dtype=np.float64).reshape(3)])
    tex_map = speaker.contours.texture
    ff = FramesFile(
        lips=lips, lip_faces=own.faces.numpy().astype(np.int32),
        region=own.region.numpy().astype(np.int32), lip=own.lip.numpy().astype(np.int32),
        section=own.section.numpy().astype(np.int32),
        lip_uv=own.uv.detach().numpy().reshape(-1, 2).astype(np.float32), fps=rate, time=t,
        coeffs=c, face_mean=_np(motion.mean, np.float32),
        face_components=_np(motion.components, np.float32),
        face_faces=_np(motion.faces, np.int32),
        paths={k: _np(motion.paths[k], np.int32) for k in PATH_KEYS},
        face_region=tuple(int(x) for x in motion.face_region),
        regions={k: (int(a), int(b)) for k, (a, b) in motion.regions.items()}, axis=axis,
        corrected=corr, texture=texture,
        texture_theta_range=None if texture is None else tuple(tex_map.theta_range),
        texture_z_range=None if texture is None else tuple(tex_map.z_range),
        source="frames")
    return validate_frames(ff, "frames")


def build_frames(speaker, motion, coeffs, fps, time=None, texture: np.ndarray | None = None,
                 chunk: int = 2048, progress=None) -> FramesFile:
    """Animate ``speaker``'s lips with ``motion`` and pack everything (:func:`pack_frames`).

    ``coeffs: (T, P)`` float (numpy or torch); the lips of every frame come from
    :func:`liptorch.animation.animator.run_animation` (``chunk`` frames at a time, calling ``progress(n)``
    after each); ``fps``, ``time``, ``texture`` as for :func:`pack_frames`.
    """
    import torch

    from ..animation.animator import LipAnimator, run_animation

    if hasattr(coeffs, "detach"):
        c = coeffs.detach().cpu().to(torch.float32)
    else:
        c = torch.as_tensor(np.asarray(coeffs, dtype=np.float32))
    if c.ndim != 2 or c.shape[1] != motion.n_components or c.shape[0] < 1:
        raise FrameInputError(f"coeffs: expected shape (T >= 1, {motion.n_components}), got "
                              f"{tuple(c.shape)}")
    if not bool(torch.isfinite(c).all()):
        raise FrameInputError("coeffs: expected finite numbers, got NaN/inf")
    if isinstance(chunk, bool) or not isinstance(chunk, numbers.Integral) or chunk < 1:
        raise FrameInputError(f"chunk: expected an integer >= 1, got {chunk!r}")
    check_coeffs("coeffs", c, motion)
    animator = LipAnimator.from_speaker(speaker, motion, chunk=int(chunk))
    lips, corrected, _ = run_animation(animator, c, progress=progress)
    return pack_frames(speaker, motion, lips, c.numpy(), fps, time, corrected, texture=texture)


def subset_frames(ff: FramesFile, frames) -> FramesFile:
    """A :class:`FramesFile` of the chosen frames of ``ff``, in the given order (repeats
    allowed), as consecutive frames at ``ff``'s rate (``time = k / fps``): e.g. a contact sheet
    or a still.  ``frames``: a sequence of frame indices in ``0..T-1``."""
    idx = np.asarray(list(frames) if not isinstance(frames, np.ndarray) else frames)
    if idx.ndim != 1 or len(idx) < 1 or not np.issubdtype(idx.dtype, np.integer):
        raise FrameInputError(f"frames: expected a non-empty sequence of frame indices, got "
                              f"{idx.tolist()!r}")
    if idx.min() < 0 or idx.max() >= ff.n_frames:
        raise FrameInputError(f"frames: expected indices in 0..{ff.n_frames - 1}, got "
                              f"{int(idx.min())}..{int(idx.max())}")
    t = np.arange(len(idx), dtype=np.float64) * (ff.fps.denominator / ff.fps.numerator)
    return validate_frames(replace(ff, lips=ff.lips[idx], coeffs=ff.coeffs[idx], time=t,
                                   corrected=ff.corrected[idx]), f"{ff.source} (subset)")
