"""Test signals: synthetic audio with bursts at given times (checking audio/video sync).
The WAV writer is :func:`liptorch.io.wav.write_wav`."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import ConfigError

__all__ = ["synthetic_audio"]


# --------------------------------------------------------------------------------------------
# Test / demo signals
# --------------------------------------------------------------------------------------------

def synthetic_audio(bursts_s: Sequence[tuple[float, float]], duration_s: float,
                    rate: int = 16000, *, kind: str = "noise", freq_hz: float = 1000.0,
                    amplitude: float = 0.5, ramp_ms: float = 2.0, seed: int = 0) -> np.ndarray:
    """(N,) float32 signal, N = round(duration_s * rate): silence with bursts at given times.

    bursts_s: [(start, stop), ...] in seconds, 0 <= start < stop <= duration_s.
    kind: ``"noise"`` (white, deterministic for a seed), ``"tone"`` (sine at freq_hz) or
        ``"click"`` (a single full-amplitude sample at each start; stop is ignored).
    ramp_ms: raised-cosine fade in/out inside each burst (0 = hard edges, the onset sample is
        then exactly at ``round(start * rate)``).
    """
    if not (isinstance(rate, int) and not isinstance(rate, bool) and rate > 0):
        raise ConfigError(f"rate: expected a positive integer, got {rate!r}")
    if not (isinstance(duration_s, (int, float)) and 0 < duration_s < 24 * 3600):
        raise ConfigError(f"duration_s: expected a positive number of seconds, got {duration_s!r}")
    if kind not in ("noise", "tone", "click"):
        raise ConfigError(f"kind: expected 'noise', 'tone' or 'click', got {kind!r}")
    if not (isinstance(amplitude, (int, float)) and 0 < amplitude <= 1):
        raise ConfigError(f"amplitude: expected a number in (0, 1], got {amplitude!r}")
    if not (isinstance(ramp_ms, (int, float)) and ramp_ms >= 0):
        raise ConfigError(f"ramp_ms: expected a non-negative number, got {ramp_ms!r}")
    n = round(duration_s * rate)
    out = np.zeros(n, dtype=np.float32)
    rng = np.random.default_rng(seed)
    for i, burst in enumerate(bursts_s):
        try:
            start, stop = (float(burst[0]), float(burst[1]))
        except (TypeError, ValueError, IndexError) as exc:
            raise ConfigError(f"bursts_s[{i}]: expected (start, stop) seconds, "
                              f"got {burst!r}") from exc
        if not (0 <= start < stop <= duration_s):
            raise ConfigError(f"bursts_s[{i}]: expected 0 <= start < stop <= {duration_s}, got "
                              f"({start}, {stop})")
        a, b = round(start * rate), min(round(stop * rate), n)
        if kind == "click":
            out[min(a, n - 1)] = amplitude
            continue
        if b <= a:
            continue
        t = np.arange(a, b) / rate
        if kind == "noise":
            sig = rng.uniform(-1.0, 1.0, b - a)
        else:
            sig = np.sin(2 * np.pi * freq_hz * (t - start))
        ramp = min(round(ramp_ms * rate / 1000.0), (b - a) // 2)
        if ramp > 0:
            w = 0.5 - 0.5 * np.cos(np.pi * (np.arange(ramp) + 0.5) / ramp)
            sig[:ramp] *= w
            sig[-ramp:] *= w[::-1]
        out[a:b] = amplitude * sig
    return out
