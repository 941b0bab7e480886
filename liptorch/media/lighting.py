"""CPU side of the shading: vertex colours and per-frame vertex normals (numpy)."""
from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse

from ..errors import ConfigError

__all__ = ["vertex_normals", "vertex_normals_matrix"]


def _as_numpy(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):  # torch tensor, without importing torch here
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def _colors(name: str, colors: Any, n_verts: int) -> np.ndarray:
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


def vertex_normals_matrix(faces: np.ndarray, n_verts: int) -> scipy.sparse.csr_matrix:
    """(V, F) sparse matrix M with M[v, f] = 1 when triangle f uses vertex v.

    ``M @ cross(e1, e2)`` sums the un-normalised face normals (length = 2 x area) around each
    vertex: area-weighted vertex normals in one sparse product.
    """
    f = faces.shape[0]
    rows = faces.reshape(-1)
    cols = np.repeat(np.arange(f), 3)
    data = np.ones(rows.shape[0], dtype=np.float32)
    return scipy.sparse.csr_matrix((data, (rows, cols)), shape=(n_verts, f), dtype=np.float32)


def _corners(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three corner index columns of (F, 3) faces as contiguous intp arrays.

    ``np.take(verts, contiguous_intp, axis=0)`` is ~6x faster than ``verts[faces[:, 0]]`` (a
    strided int64 index): this matters at 40k triangles x 30 frames/s.
    """
    return tuple(np.ascontiguousarray(faces[:, i], dtype=np.intp) for i in range(3))


def vertex_normals(verts: np.ndarray, faces: np.ndarray,
                   vf: scipy.sparse.csr_matrix | None = None,
                   corners: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Area-weighted unit vertex normals. verts: (V, 3) float, faces: (F, 3) int -> (V, 3) float32.

    ``vf`` (:func:`vertex_normals_matrix`) and ``corners`` (the face columns as contiguous intp
    arrays) can be passed in precomputed.  Vertices used by no triangle (or only degenerate ones)
    get a zero normal.
    """
    verts = np.asarray(verts, dtype=np.float32)
    if vf is None:
        vf = vertex_normals_matrix(faces, verts.shape[0])
    c0, c1, c2 = corners if corners is not None else _corners(faces)
    a = np.take(verts, c0, axis=0)
    e1 = np.take(verts, c1, axis=0)
    e1 -= a
    e2 = np.take(verts, c2, axis=0)
    e2 -= a
    fn = np.cross(e1, e2)  # (F, 3), length = 2 x triangle area: the area weighting
    vn = np.asarray(vf @ fn, dtype=np.float32)
    norm = np.sqrt(np.einsum("ij,ij->i", vn, vn))
    vn /= np.maximum(norm, 1e-20)[:, None]
    return vn
