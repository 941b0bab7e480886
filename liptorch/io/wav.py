"""The WAV writer: 16-bit PCM, written atomically (the demo's voice track, test signals)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .outputs import atomic_path

__all__ = ["write_wav"]


def write_wav(path: str | os.PathLike, samples, rate: int) -> Path:
    """Write ``samples`` (N,) or (N, C) float in [-1, 1] as a 16-bit PCM WAV at ``rate`` Hz,
    atomically (a temporary name, renamed when complete); returns the path."""
    import soundfile

    if not (isinstance(rate, (int, np.integer)) and not isinstance(rate, bool) and 0 < rate <= 384000):
        raise ConfigError(f"rate: expected a positive integer of at most 384000 Hz, got {rate!r}")
    x = np.asarray(samples)
    if x.dtype.kind != "f" or x.ndim not in (1, 2) or len(x) == 0 or not np.isfinite(x).all():
        raise ConfigError(f"samples: expected finite float samples (N,) or (N, C), got "
                          f"{x.dtype} {x.shape}")
    with atomic_path(path) as tmp:
        soundfile.write(str(tmp), np.clip(x, -1.0, 1.0), int(rate), subtype="PCM_16", format="WAV")
    return Path(path)
