"""Frame rates and sequence limits: the one fps parser of liptorch (inputs and media alike).

:func:`parse_fps` is used for every rate liptorch reads or is given (``--fps``, ``--arkit-fps``,
a coefficient file's ``fps``, a frames file's ``fps``, :class:`~liptorch.video.writer.VideoWriter`):

* accepted: an int, a float, a :class:`~fractions.Fraction`, a numpy scalar, an integer pair
  ``[numerator, denominator]`` (npz files) or a string ``"30"``, ``"29.97"``, ``"30000/1001"``;
* **the one snapping rule** (:func:`snap_fps`, also for rates inferred from time stamps,
  :func:`liptorch.motion.sequences.fps_from_rate`): a rate within 0.05 % (:data:`SNAP_REL`) of a
  standard rate (:data:`STANDARD_FPS`: 24, 25, 30, 50, 60 and the NTSC rates ``N·1000/1001``,
  N = 24, 30, 60, 120, i.e. 23.976, 29.97, 59.94, 119.88) is exactly that rate; any other float is
  taken to the millisecond of a frame rate: ``Fraction(round(fps·1000), 1000)``.  A relative
  tolerance because the standard rates are relatively close (30 and 30000/1001 are 0.1 % apart)
  and because a rate inferred from millisecond time stamps is off by a relative amount;
* the valid range is :data:`MIN_FPS` .. :data:`MAX_FPS` (1 to 1000 frames/s) inclusive, checked
  on the value as given, before any rounding: NaN, inf, zero, negative, ``1e-9`` and non-numbers
  are refused with a one-line error that shows the value as given.

:data:`MAX_FRAMES` caps the frames of a sequence read from a file and of a rendered video.
This module imports nothing from liptorch but the errors, so both sides can use it.
"""
from __future__ import annotations

import math
import numbers
import re
from fractions import Fraction
from typing import Any

from ..errors import ConfigError, LiptorchError

__all__ = ["MIN_FPS", "MAX_FPS", "MAX_FRAMES", "NTSC_RATES", "SNAP_REL", "STANDARD_FPS", "parse_fps",
           "fps_text", "snap_fps"]

MIN_FPS = 1
MAX_FPS = 1000
#: Largest number of frames of a sequence file (coefficients, ARKit, frames) or of a video:
#: 100 000 frames are 66 minutes at 25 fps (the lips alone 1.2 GB in a frames file).
MAX_FRAMES = 100_000
NTSC_RATES = tuple(Fraction(n * 1000, 1001) for n in (24, 30, 60, 120))
#: The rates a rate within :data:`SNAP_REL` of one of them is taken as (module docstring).
STANDARD_FPS: tuple[Fraction, ...] = tuple(sorted(
    (*NTSC_RATES, Fraction(24), Fraction(25), Fraction(30), Fraction(50), Fraction(60))))
#: Largest relative difference |rate / standard − 1| that snaps (half of 30 vs 30000/1001).
SNAP_REL = 5e-4
_FRACTION = re.compile(r"^\s*([+-]?\d+)\s*/\s*([+-]?\d+)\s*$")


def fps_text(f: Fraction) -> str:
    """``25`` or ``30000/1001``."""
    return str(f.numerator) if f.denominator == 1 else f"{f.numerator}/{f.denominator}"


def snap_fps(rate: float | Fraction) -> Fraction | None:
    """The standard rate (:data:`STANDARD_FPS`) within :data:`SNAP_REL` of ``rate``, else None."""
    x = float(rate)
    best = min(STANDARD_FPS, key=lambda f: abs(x / float(f) - 1.0))
    return best if abs(x / float(best) - 1.0) < SNAP_REL else None


def _shown(value: Any) -> str:
    if isinstance(value, str):
        return repr(value[:40])
    if isinstance(value, float):
        return repr(value)
    return str(value)[:60]


def parse_fps(value: Any, name: str = "fps", error: type[LiptorchError] = ConfigError) -> Fraction:
    """A frame rate as an exact Fraction (module docstring); ``name`` starts the message,
    ``error`` is the error class raised (ConfigError for arguments, FrameInputError for files).
    """
    import numpy as np

    expected = (f"expected a frame rate of {MIN_FPS} to {MAX_FPS} frames/s (a number, "
                f"'num/den' or [num, den])")
    v = value
    if isinstance(v, np.ndarray):
        if v.ndim == 0:
            v = v.item()
        elif v.shape == (2,) and np.issubdtype(v.dtype, np.integer):
            num, den = int(v[0]), int(v[1])
            if den == 0:
                raise error(f"{name}: {expected}, got [{num}, {den}] (a zero denominator)")
            v = Fraction(num, den)
        else:
            raise error(f"{name}: {expected}, got an array of shape {v.shape} dtype {v.dtype}")
    elif isinstance(v, np.generic):
        v = v.item()
    exact: Fraction | None = None
    real: float | None = None
    if isinstance(v, bool) or v is None:
        raise error(f"{name}: {expected}, got {v!r}")
    if isinstance(v, Fraction):
        exact = v
    elif isinstance(v, numbers.Integral):
        exact = Fraction(int(v))
    elif isinstance(v, numbers.Real):
        real = float(v)
    elif isinstance(v, str):
        m = _FRACTION.match(v)
        if m:
            num, den = int(m.group(1)), int(m.group(2))
            if den == 0:
                raise error(f"{name}: {expected}, got {_shown(v)} (a zero denominator)")
            exact = Fraction(num, den)
        else:
            try:
                real = float(v.strip())
            except ValueError:
                raise error(f"{name}: {expected}, got {_shown(v)}") from None
            if re.fullmatch(r"\s*[+-]?\d+\s*", v):
                exact = Fraction(int(v.strip()))
    else:
        raise error(f"{name}: {expected}, got a {type(v).__name__}")
    if exact is None:
        if not math.isfinite(real):
            raise error(f"{name}: {expected}, got {_shown(v)}")
        if not MIN_FPS <= real <= MAX_FPS:
            raise error(f"{name}: {expected}, got {_shown(v)}")
    elif not MIN_FPS <= exact <= MAX_FPS:
        raise error(f"{name}: {expected}, got {_shown(v)}")
    snapped = snap_fps(exact if exact is not None else real)
    if snapped is not None:
        return snapped
    if exact is not None:
        if exact.denominator > 1_000_000:
            exact = Fraction(round(float(exact) * 1000), 1000)
        return exact
    return Fraction(round(real * 1000), 1000)
