"""The CPU lighting: vertex colours, per-frame vertex normals and the shading of a part (numpy)."""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ..errors import ConfigError

__all__ = ["NormalSums", "as_numpy", "part_normals", "shade", "vertex_colors", "vertex_normals"]


def as_numpy(x: Any) -> np.ndarray:
    """A tensor (detached, on the CPU) or array-like as a numpy array."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def vertex_colors(name: str, colors: Any, n_verts: int) -> np.ndarray:
    """(n_verts, 3) float32 colours in [0, 1] from one RGB or one per vertex, float or 0..255;
    a ConfigError naming ``name`` otherwise."""
    arr = np.asarray(colors)
    if arr.dtype.kind in "iu":
        if arr.size and (arr.min() < 0 or arr.max() > 255):
            raise ConfigError(f"{name}: expected integer colours in 0..255, got values in "
                              f"{arr.min()}..{arr.max()}")
        arr = arr.astype(np.float32) / 255.0
    elif arr.dtype.kind == "f":
        if arr.size and not (np.all(np.isfinite(arr)) and arr.min() >= 0 and arr.max() <= 1):
            raise ConfigError(f"{name}: expected float colours in [0, 1], got values in "
                              f"{np.nanmin(arr)}..{np.nanmax(arr)}")
        arr = arr.astype(np.float32)
    else:
        raise ConfigError(f"{name}: expected float or uint8 RGB colours, got dtype {arr.dtype}")
    if arr.shape == (3,):
        return np.tile(arr, (n_verts, 1))
    if arr.shape != (n_verts, 3):
        raise ConfigError(f"{name}: expected shape (3,) or ({n_verts}, 3), got {arr.shape}")
    return np.ascontiguousarray(arr)



class NormalSums:
    """Per-vertex sums of a fixed triangle list's area-weighted normals, in numpy.

    faces: (F, 3) int triangles over ``n_verts`` vertices (numpy, or an int64 tensor).  Built
    once per mesh part (the vertex → triangle incidence as a sparse (V, F) matrix); calling it
    on (V, 3) vertices gives the (V, 3) float32 sums of the triangles' normals of length
    2 × area, the same quantity as :func:`liptorch.geometry.surface.vertex_normal_sums` (summed in
    another order: equal to float32 rounding).  The renderer's per-frame path: one sparse
    product, no torch (whose intra-op threads spin against the GL rasteriser's and cost more
    than the arithmetic here).
    """

    def __init__(self, faces: np.ndarray | torch.Tensor, n_verts: int | None = None):
        if isinstance(faces, torch.Tensor):
            faces = faces.detach().cpu().numpy()
        f = np.ascontiguousarray(faces, dtype=np.int64)
        if f.ndim != 2 or f.shape[1] != 3:
            raise ConfigError(f"faces: expected an (F, 3) integer array, got shape {f.shape}")
        n = int(f.max()) + 1 if n_verts is None else int(n_verts)
        import scipy.sparse

        self.n_verts = n
        self._corners = [np.ascontiguousarray(f[:, k]) for k in range(3)]
        cols = np.repeat(np.arange(len(f)), 3)
        self._incidence = scipy.sparse.csr_matrix(
            (np.ones(f.size, dtype=np.float32), (f.ravel(), cols)), shape=(n, len(f)))

    def __call__(self, verts: np.ndarray) -> np.ndarray:
        """verts (V, 3) float → (V, 3) float32 unnormalised area-weighted normals."""
        v = np.asarray(verts, dtype=np.float32)
        if v.shape[0] < self.n_verts:
            raise ConfigError(f"verts: expected at least {self.n_verts} vertices, got {v.shape[0]}")
        v0, v1, v2 = (np.take(v, i, axis=0) for i in self._corners)
        a, b = v1 - v0, v2 - v0
        fn = np.empty_like(a)
        fn[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
        fn[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
        fn[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        n = np.asarray(self._incidence @ fn, dtype=np.float32)
        if len(n) < len(v):  # vertices past the triangles' largest index belong to none
            n = np.concatenate([n, np.zeros((len(v) - len(n), 3), np.float32)])
        return n


def _unit(n: np.ndarray) -> np.ndarray:
    return n / np.sqrt((n * n).sum(-1, keepdims=True) + np.float32(1e-30))


def _normal_sums(faces) -> NormalSums:
    return faces if isinstance(faces, NormalSums) else NormalSums(faces)


def vertex_normals(verts: np.ndarray, faces: np.ndarray | torch.Tensor | NormalSums) -> np.ndarray:
    """Area-weighted unit vertex normals of a numpy mesh: verts (V, 3) float, faces (F, 3) int
    (or an int64 tensor, or a :class:`NormalSums` the renderer keeps per part) → (V, 3) float32.

    The numpy side of :func:`liptorch.geometry.surface.vertex_normals` (equal to float32
    rounding).  Vertices used by no triangle (or only degenerate ones) get a zero normal.
    """
    return _unit(_normal_sums(faces)(verts))


def part_normals(verts: list, faces: list, keys: list, sources: list | None = None,
                 blends: list | None = None) -> list[np.ndarray]:
    """The shading normals of several mesh parts drawn together: per part ``(V_i, 3) float32``
    unit normals.

    verts: per part ``(V_i, 3)`` vertices; faces: per part ``(F_i, 3)`` int triangles the
    normals are made from (numpy or int64 tensors, or their :class:`NormalSums`); keys: per part None or ``(V_i,) int64``
    shading keys; sources: per part whether its normals make the shared normals (default:
    every part); blends: per part None or ``(rows, a, b, w)`` (int (K,), int (K,), int (K,),
    float (K,)): vertex ``rows[k]`` takes the normal interpolated along the segment between the
    part's vertices ``a[k]`` and ``b[k]``, normalise((1 − w)·n_a + w·n_b) (a point on a mesh edge
    shaded as the edge is: Gouraud's normal there).

    Every vertex gets its own part's area-weighted normal (:func:`vertex_normals`; a part with
    neither keys nor blends gets exactly that), then the blends.  Vertices of any parts that
    carry the same key ≥ 0 are one point of the surface drawn twice (the face's boundary and the
    lips' rim, which meet there): they get ONE normal, the sum of the source parts' normals there
    (area-weighted sums; a blended vertex counts with its unit normal), or of all the parts
    holding the key where none is a source, each turned to agree with the first such part's
    (parts may be wound oppositely: a double-sided part is lit from the viewer's side anyway),
    and handed to every part holding the key in its own orientation.  So the shading is
    continuous across a seam between two parts.
    """
    sources = [True] * len(verts) if sources is None else list(sources)
    blends = [None] * len(verts) if blends is None else list(blends)
    shared = [(i, np.flatnonzero(np.asarray(k) >= 0)) for i, k in enumerate(keys) if k is not None]
    shared = [(i, j) for i, j in shared if len(j)]
    keyed = {i for i, _ in shared}
    out, part_sums = [], {}
    for i, (v, f) in enumerate(zip(verts, faces)):
        if i not in keyed and blends[i] is None:
            out.append(vertex_normals(v, f))
            continue
        n = _normal_sums(f)(v)
        unit = _unit(n)  # exactly what vertex_normals gives (the same operations) elsewhere
        n = n.astype(np.float64)
        if blends[i] is not None:
            rows, a, b, w = blends[i]
            m = unit[a].astype(np.float64) * (1.0 - w)[:, None] + unit[b].astype(np.float64) * w[:, None]
            m /= np.sqrt((m * m).sum(-1, keepdims=True) + 1e-30)
            unit[rows] = m
            n[rows] = m
        out.append(unit)
        part_sums[i] = n
    if not shared:
        return out
    all_keys = np.concatenate([np.asarray(keys[i])[j] for i, j in shared])
    uk, inv = np.unique(all_keys, return_inverse=True)
    total = np.zeros((len(uk), 3))
    fallback = np.zeros((len(uk), 3))
    ref = np.zeros((len(uk), 3))
    have = np.zeros(len(uk), dtype=bool)
    sourced = np.zeros(len(uk), dtype=bool)
    rows_ = []
    start = 0
    for i, j in shared:
        slot = inv[start:start + len(j)]
        start += len(j)
        n = part_sums[i][j]
        first = ~have[slot]  # the first part holding a key sets its orientation
        ref[slot[first]] = n[first]
        have[slot] = True
        sg = np.where((n * ref[slot]).sum(1) < 0, -1.0, 1.0)
        np.add.at(fallback, slot, n * sg[:, None])
        if sources[i]:
            np.add.at(total, slot, n * sg[:, None])
            sourced[slot] = True
        rows_.append((i, j, slot, sg))
    total[~sourced] = fallback[~sourced]
    unit = total / np.sqrt((total * total).sum(-1, keepdims=True) + 1e-30)
    for i, j, slot, sg in rows_:
        out[i][j] = (unit[slot] * sg[:, None]).astype(np.float32)
    return out


def shade(base: np.ndarray, v: np.ndarray, faces: np.ndarray | NormalSums, eye: np.ndarray, light: np.ndarray, settings,
          double_sided: bool, normals: np.ndarray | None = None) -> np.ndarray:
    """The CPU lighting of one part: (V, 3) float32 lit colour.

    base: (V, 3) float32 colours; v: (V, 3) float32 vertices (mm); faces: (F, 3) int64 (or
    their :class:`NormalSums`);
    eye: (3,) camera position; light: (3,) unit key-light direction; settings: the
    :class:`~liptorch.render.scene.RenderSettings` (key intensity, ambient, specular, shininess,
    rim); double_sided: light back faces as front faces; normals: (V, 3) unit shading normals
    (default: :func:`vertex_normals` of the part; :func:`part_normals` for parts that share
    them).  Lambert key + ambient, Blinn specular, a rim term.
    """
    s = settings
    n = vertex_normals(v, faces) if normals is None else np.array(normals, dtype=np.float32)
    view = eye[None, :] - v  # (V, 3) towards the camera
    view /= np.sqrt(np.einsum("ij,ij->i", view, view))[:, None]
    ndv = np.einsum("ij,ij->i", n, view)
    if double_sided:
        flip = ndv < 0
        n[flip] *= -1.0
        np.abs(ndv, out=ndv)
    ndl = n @ light
    lum = np.maximum(ndl, 0.0)
    lum *= s.key_intensity
    lum += s.ambient
    out = base * lum[:, None]
    extra = np.zeros_like(lum)
    if s.specular > 0:
        h = view
        h += light[None, :]  # Blinn half vector (view reused)
        h /= np.maximum(np.sqrt(np.einsum("ij,ij->i", h, h)), 1e-20)[:, None]
        ndh = np.maximum(np.einsum("ij,ij->i", n, h), 0.0)
        ndh **= s.shininess
        ndh[ndl <= 0] = 0.0
        extra += s.specular * ndh
    if s.rim > 0:
        rim = 1.0 - np.clip(ndv, 0.0, 1.0)
        extra += s.rim * rim * rim * rim
    out += extra[:, None]
    return out
