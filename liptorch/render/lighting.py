"""The CPU lighting: vertex colours, per-frame vertex normals and the shading of a part (numpy)."""
from __future__ import annotations

import numpy as np
import torch

from ..geometry.surface import vertex_normal_sums
from ..geometry.surface import vertex_normals as surface_vertex_normals

__all__ = ["shade", "vertex_normals", "part_normals"]


def vertex_normals(verts: np.ndarray, faces: np.ndarray | torch.Tensor) -> np.ndarray:
    """Area-weighted unit vertex normals of a numpy mesh: verts (V, 3) float, faces (F, 3) int (or
    an int64 tensor, kept by the renderer) → (V, 3) float32.

    The numpy side of :func:`liptorch.geometry.surface.vertex_normals`, the one vertex-normal
    routine.  Vertices used by no triangle (or only degenerate ones) get a zero normal.
    """
    v = torch.from_numpy(np.ascontiguousarray(verts, dtype=np.float32))
    f = faces if isinstance(faces, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(faces, dtype=np.int64))
    with torch.no_grad():
        return surface_vertex_normals(v[None], f)[0].numpy()


def _faces_tensor(faces) -> torch.Tensor:
    if isinstance(faces, torch.Tensor):
        return faces
    return torch.from_numpy(np.ascontiguousarray(faces, dtype=np.int64))


def part_normals(verts: list, faces: list, keys: list, sources: list | None = None,
                 blends: list | None = None) -> list[np.ndarray]:
    """The shading normals of several mesh parts drawn together: per part ``(V_i, 3) float32``
    unit normals.

    verts: per part ``(V_i, 3)`` vertices; faces: per part ``(F_i, 3)`` int triangles the
    normals are made from (numpy or int64 tensors); keys: per part None or ``(V_i,) int64``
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
        vt = torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32))
        with torch.no_grad():
            n = vertex_normal_sums(vt[None], _faces_tensor(f))[0]
            # exactly what vertex_normals gives (the same operations) for the other vertices
            unit = (n / torch.sqrt((n * n).sum(-1, keepdim=True) + 1e-30)).numpy()
        n = n.numpy().astype(np.float64)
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


def shade(base: np.ndarray, v: np.ndarray, faces: torch.Tensor, eye: np.ndarray, light: np.ndarray, settings,
          double_sided: bool, normals: np.ndarray | None = None) -> np.ndarray:
    """The CPU lighting of one part: (V, 3) float32 lit colour.

    base: (V, 3) float32 colours; v: (V, 3) float32 vertices (mm); faces: (F, 3) int64;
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
