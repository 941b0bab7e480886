"""PNG image sequences: one atomically written ``frame_000000.png`` per frame."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..errors import ConfigError
from ..io.outputs import atomic_path

__all__ = ["write_png_sequence"]


def write_png_sequence(frames: Iterable[Any], out_dir: str | os.PathLike, *,
                       overwrite: bool = False) -> list[Path]:
    """Write frames as ``out_dir/frame_000000.png``, ``frame_000001.png``, ... each atomically.

    frames: iterable of (H, W, 3) uint8 RGB images.  With ``overwrite=False`` an out_dir that
    already holds ``frame_*.png`` files is an error; with ``overwrite=True`` old frames beyond the
    new sequence's length are removed after the new ones are written (no stale tail frames).
    Returns the written paths.
    """
    from PIL import Image

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    existing = sorted(out.glob("frame_*.png"))
    if existing and not overwrite:
        raise ConfigError(f"out_dir: expected no frame_*.png files in {str(out)!r} (or "
                          f"overwrite=True), found {len(existing)}")
    written: list[Path] = []
    for k, frame in enumerate(frames):
        img = np.asarray(frame)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ConfigError(f"frames[{k}]: expected an (H, W, 3) uint8 RGB image, got shape "
                              f"{img.shape} dtype {img.dtype}")
        target = out / f"frame_{k:06d}.png"
        with atomic_path(target) as tmp:
            Image.fromarray(img).save(tmp, format="PNG")
        written.append(target)
    keep = set(written)
    for old in existing:
        if old not in keep:
            old.unlink()
    return written

