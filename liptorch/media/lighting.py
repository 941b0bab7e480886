"""CPU side of the shading: vertex colours and per-frame vertex normals (numpy)."""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ..errors import ConfigError
from ..geometry.surface import vertex_normals as surface_vertex_normals

__all__ = ["vertex_normals"]


def _as_numpy(x: Any) -> np.ndarray:
    if isinstance(x, torch.Tensor):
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
