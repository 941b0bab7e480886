"""The frame grid of an animation driven by a transcript.

Frame ``k`` is sampled at ``t_k = k / fps`` (k = 0 … T−1) and shown for ``[t_k, t_{k+1})``,
the convention of video files: a 2.00 s clip at 25 fps has 50 frames.  So that the animation
lasts the transcript's ``xmax``, **T = ⌈xmax · fps⌉** (and at least 1): the video's duration
T / fps is the shortest whole number of frames ≥ xmax, and every frame's sampling time lies in
``[0, xmax)``.  (``round(xmax·fps) + 1`` would put a last sample at xmax itself, which is past
the final phone's end, and make the video one frame longer than the audio.)

``fps`` may be a :class:`fractions.Fraction` (``Fraction(30000, 1001)``) or a number; the
product is computed exactly in rationals, and a product within 1e-6 frames of a whole number
is that number, so float noise and times rounded by a writer do not add a frame (``xmax = 1.2``
at 25 fps is 30 frames, although 1.2·25 is 30.000000000000004 in floats).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from .errors import TranscriptError

#: fps above this is refused (a units mistake, e.g. a sample rate)
MAX_FPS = 1000


def _exact(value, name: str) -> Fraction:
    if isinstance(value, bool) or not isinstance(value, (numbers.Rational, numbers.Real)):
        raise TranscriptError(f"{name}: expected a number or a Fraction, found "
                              f"{type(value).__name__} {value!r}")
    if isinstance(value, numbers.Rational):
        return Fraction(value.numerator, value.denominator)
    f = float(value)
    if not math.isfinite(f):
        raise TranscriptError(f"{name}: expected a finite number, found {value!r}")
    return Fraction(f)


def as_fps(fps) -> Fraction:
    """``fps`` as an exact positive :class:`Fraction` (a one-line error otherwise)."""
    f = _exact(fps, "fps")
    if not 0 < f <= MAX_FPS:
        raise TranscriptError(f"fps: expected 0 < fps ≤ {MAX_FPS}, found {float(f):g}")
    return f


def frame_count(xmax: float, fps) -> int:
    """T = ⌈xmax · fps⌉ frames (at least 1) for an animation that lasts ``xmax`` seconds."""
    x = _exact(xmax, "xmax")
    if x <= 0:
        raise TranscriptError(f"xmax: expected > 0 s, found {float(x):g}")
    product = x * as_fps(fps)
    nearest = round(product)
    if abs(product - nearest) <= Fraction(1, 10**6):
        return max(1, int(nearest))
    return max(1, math.ceil(product))


@dataclass(frozen=True)
class FrameGrid:
    """``count`` frames at ``fps`` (exact); frame k at ``k / fps`` seconds."""

    fps: Fraction
    count: int

    @classmethod
    def for_duration(cls, xmax: float, fps) -> "FrameGrid":
        return cls(as_fps(fps), frame_count(xmax, fps))

    @property
    def duration_s(self) -> float:
        return float(self.count / self.fps)

    def time(self, k: int) -> float:
        return float(k / self.fps)

    def times(self) -> np.ndarray:
        """(T,) float64 seconds: k / fps."""
        return np.arange(self.count, dtype=np.float64) * float(self.fps.denominator) \
            / float(self.fps.numerator)

    def first_frame_at_or_after(self, t: float) -> int:
        """The smallest k with k / fps ≥ t − 1e-9 s (may be ``count`` when t is past the end)."""
        return max(0, math.ceil((t - 1e-9) * self.fps.numerator / self.fps.denominator))

    def nearest_frame(self, t: float) -> int:
        """The frame whose sampling time is nearest t, clipped to the grid."""
        k = math.floor(t * self.fps.numerator / self.fps.denominator + 0.5)
        return min(max(k, 0), self.count - 1)
