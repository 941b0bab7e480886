"""Frame inputs of an animation: PCA coefficient sequences and ARKit (Live Link Face) captures.

Shapes: T frames, P PCA components of the motion model, E ICT expression blendshapes.

Coefficient files (:func:`load_coeffs`)
---------------------------------------
* ``.npz`` with ``coeffs`` (T, P) float, ``fps`` (a number, a string such as ``"30000/1001"``
  or an integer pair ``[numerator, denominator]``) and optionally ``time`` (T,) float seconds
  (default ``frame / fps``).  No other keys.
* ``.csv`` with a header ``time,c0,c1,...,c{P-1}`` (any column order), ``time`` in seconds.
  The frame rate is inferred from the time steps: the median step, refined as the mean of the
  steps within 25 % of it (so dropped frames and millisecond rounding do not bias it); a rate
  within 0.05 % of 24, 25, 30, 30000/1001, 50, 60 or 60000/1001 fps is taken as that rate,
  any other as ``Fraction(round(1000 / dt), 1000)``.

ARKit captures (:func:`load_arkit_csv`)
---------------------------------------
Live Link Face CSV: ``Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut`` (the 52 ARKit
blendshapes, :data:`ARKIT_NAMES`), optionally followed by the head and eye rotations
(``HeadYaw``, ..., ``RightEyeRoll``, ignored).  Timecodes are ``HH:MM:SS:FF`` or
``HH:MM:SS:FF.fff`` (frame number FF plus a fraction of a frame), non-drop-frame, counted at the
timecode rate: the ``fps`` argument (default 60), or with ``fps=None`` the smallest of
24, 25, 30, 48, 50, 60, 100, 120 above the largest frame number seen, which needs the frame
field to wrap (the seconds field to change) at least once.  A frame at timecode rate ``fps``
with nominal rate ``n = round(fps)`` lies at ``(((HH·60 + MM)·60 + SS)·n + FF + .fff) / fps``
seconds; times are relative to the first row (a wrap past midnight is undone).

Left and right: Live Link's ``...Left`` is the subject's own left, which is ICT's ``_L`` (in
the ICT model x is the speaker's left and ``mouthSmile_L`` moves the +x mouth corner), so
``MouthSmileLeft -> mouthSmile_L``.  ``MouthLeft``/``MouthRight`` and ``JawLeft``/``JawRight``
are movements, not sides: they map to ``mouthLeft``, ``mouthRight``, ``jawLeft``, ``jawRight``.
``BrowInnerUp`` and ``CheekPuff`` drive both ICT halves; ``TongueOut`` has no ICT shape.
"""
from __future__ import annotations

import csv
import io
import logging
import math
import numbers
import os
import re
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch

from ..errors import ConfigError, FrameInputError
from ..io.rates import MAX_FPS, MAX_FRAMES, MIN_FPS, STANDARD_FPS, parse_fps, snap_fps

log = logging.getLogger(__name__)

__all__ = ["ARKIT_NAMES", "ARKIT_EXTRA_COLUMNS", "STANDARD_FPS", "FrameSequence", "fps_from_rate",
           "check_coeffs", "check_time_fps", "load_coeffs",
           # the CSV reading both sequence readers share (this module's, motion.arkit's)
           "check_finite_values", "check_time_increases", "csv_numbers", "parse_sequence_fps",
           "read_csv_rows"]


#: The 52 ARKit blendshapes in Live Link Face's CSV order.
ARKIT_NAMES: tuple[str, ...] = (
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft",
    "EyeSquintLeft", "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight",
    "EyeLookOutRight", "EyeLookUpRight", "EyeSquintRight", "EyeWideRight", "JawForward",
    "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel", "MouthPucker", "MouthRight",
    "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft", "MouthFrownRight",
    "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft",
    "MouthPressRight", "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft",
    "MouthUpperUpRight", "BrowDownLeft", "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft",
    "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft", "CheekSquintRight", "NoseSneerLeft",
    "NoseSneerRight", "TongueOut",
)


#: Live Link Face columns after the blendshapes: head and eye rotations (ignored).
ARKIT_EXTRA_COLUMNS: tuple[str, ...] = (
    "HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
    "RightEyeYaw", "RightEyePitch", "RightEyeRoll",
)


_COEFF_COL = re.compile(r"^c(\d+)$")


# --------------------------------------------------------------------------------------------
# frame rates
# --------------------------------------------------------------------------------------------

def fps_from_rate(rate: float) -> Fraction:
    """A frame rate in frames/s (e.g. inferred from time stamps) as a Fraction, by the one
    snapping rule of :mod:`liptorch.io.rates`: the standard rate within 0.05 % if any
    (:data:`~liptorch.io.rates.STANDARD_FPS`), else ``Fraction(round(rate * 1000), 1000)``."""
    rate = float(rate)
    snapped = snap_fps(rate)
    return snapped if snapped is not None else Fraction(round(rate * 1000), 1000)


def parse_sequence_fps(value, source: str) -> Fraction:
    """fps from a number, a ``"num/den"`` string, a Fraction or an integer pair
    (:func:`liptorch.io.rates.parse_fps`); a bad value is a FrameInputError naming ``source``."""
    name = "fps" if source == "fps" else f"{source}: fps"
    return parse_fps(value, name, FrameInputError)


def _step_s(time: np.ndarray) -> float:
    """The frame step of ``time`` (T >= 2): the median step, refined as the mean of the steps
    within 25 % of it (dropped frames and millisecond rounding do not bias it)."""
    steps = np.diff(time)
    med = float(np.median(steps))
    regular = steps[np.abs(steps - med) <= 0.25 * med]
    return float(regular.mean()) if regular.size else med


def _time_unit_hint(time: np.ndarray, dt: float) -> str:
    if len(time) >= 2 and np.all(time == np.round(time)) and float(np.median(np.diff(time))) == 1:
        return " (frame numbers? time must be in seconds)"
    if 1.0 / dt < MIN_FPS and 1000.0 / dt >= MIN_FPS:
        return " (milliseconds? time must be in seconds)"
    return ""


def _fps_from_times(time: np.ndarray, source: str) -> Fraction:
    if len(time) < 2:
        raise FrameInputError(f"{source}: fps cannot be inferred from {len(time)} frame(s); "
                              f"expected at least 2 rows or an fps argument")
    dt = _step_s(time)
    rate = 1.0 / dt
    hint = _time_unit_hint(time, dt)
    if hint or not MIN_FPS <= rate <= MAX_FPS:
        raise FrameInputError(f"{source}: time steps of {dt:.6g} s give {rate:.6g} fps, expected "
                              f"{MIN_FPS} to {MAX_FPS} fps{hint}")
    return parse_fps(fps_from_rate(rate), f"{source}: fps inferred from time", FrameInputError)


#: Largest relative difference between the rate of a sequence's time steps and its fps.
TIME_FPS_TOL = 0.01


def check_time_fps(source: str, time: np.ndarray, fps: Fraction) -> None:
    """Refuse a ``time: (T,)`` s whose steps disagree with ``fps`` by more than
    :data:`TIME_FPS_TOL` (e.g. time in milliseconds or frame numbers), naming both."""
    if len(time) < 2:
        return
    dt = _step_s(np.asarray(time, dtype=np.float64))
    implied = 1.0 / dt if dt > 0 else math.inf
    if not abs(implied / float(fps) - 1.0) <= TIME_FPS_TOL:
        raise FrameInputError(f"{source}: time steps of {dt:.6g} s ({implied:.6g} fps) disagree "
                              f"with fps {fps} (steps of {float(1 / fps):.6g} s)"
                              f"{_time_unit_hint(np.asarray(time), dt)}")


#: Largest |coefficient| accepted, in standard deviations of its motion-PCA component.
COEFF_MAX_SIGMA = 100.0


#: ARKit / Live Link weights lie in [0, 1]; values this far outside are refused.
ARKIT_TOL = 0.1


def check_coeffs(source: str, coeffs, motion) -> None:
    """Refuse ``coeffs: (T, P)`` beyond :data:`COEFF_MAX_SIGMA` standard deviations of
    ``motion``'s components (``sqrt(explained_variance)``), naming the component and frame."""
    c = coeffs.detach().cpu().numpy() if hasattr(coeffs, "detach") else np.asarray(coeffs)
    sd = np.sqrt(np.maximum(np.asarray(motion.explained_variance, dtype=np.float64), 0.0))
    floor = 1e-6 * float(sd.max()) if sd.size and sd.max() > 0 else 1e-12
    limit = COEFF_MAX_SIGMA * np.maximum(sd, floor)
    if c.ndim != 2 or c.shape[1] != len(limit):
        raise FrameInputError(f"{source}: expected coefficients of shape (T, {len(limit)}), got "
                              f"{tuple(c.shape)}")
    bad = ~(np.abs(c.astype(np.float64)) <= limit)
    if bad.any():
        i, j = (int(x) for x in np.argwhere(bad)[0])
        raise FrameInputError(f"{source}: frame {i} component c{j} is {float(c[i, j]):.6g}, "
                              f"expected |c{j}| <= {COEFF_MAX_SIGMA:g} standard deviations of "
                              f"the motion model ({float(limit[j]):.6g})")


# --------------------------------------------------------------------------------------------
# coefficient sequences
# --------------------------------------------------------------------------------------------

@dataclass
class FrameSequence:
    """PCA coefficients of an animation.

    ``coeffs: (T, P) float32``, ``fps: Fraction`` frames per second, ``time: (T,) float64``
    seconds (strictly increasing); ``seal: (T,) bool`` or None, frames whose lips must meet (a
    requested closure, e.g. an ARKit frame with mouthClose ≈ jawOpen); ``strength: (T,)
    float64`` in [0, 1] or None, a closure strength per frame (1 on the ``seal`` frames, rising
    toward them; :func:`liptorch.animation.strength.run_with_strength`).
    """

    coeffs: np.ndarray
    fps: Fraction
    time: np.ndarray
    seal: np.ndarray | None = None
    strength: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.coeffs.shape[0])

    @property
    def n_components(self) -> int:
        return int(self.coeffs.shape[1])

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the end of the last one."""
        return float(self.time[-1] - self.time[0]) + float(1 / self.fps)

    def chunks(self, size: int = 10_000) -> Iterator[tuple[int, torch.Tensor]]:
        """``(start, coeffs[start:start + size] as a (t, P) float32 tensor)`` for chunked
        evaluation of long sequences (:meth:`liptorch.motion.pca.MotionModel.contours_from_coeffs`)."""
        if isinstance(size, bool) or not isinstance(size, numbers.Integral) or size < 1:
            raise ConfigError(f"size: expected an integer >= 1, got {size!r}")
        for start in range(0, self.n_frames, int(size)):
            yield start, torch.from_numpy(self.coeffs[start:start + int(size)])


def check_finite_values(source: str, values: np.ndarray, columns: Sequence[str], first_line=None):
    """values: (T, C); raises a FrameInputError naming the first non-finite frame and column
    (``first_line``: the file line of frame 0, for the message)."""
    bad = ~np.isfinite(values)
    if bad.any():
        i, j = (int(x) for x in np.argwhere(bad)[0])
        where = f"frame {i}" + (f" (line {first_line + i})" if first_line is not None else "")
        raise FrameInputError(f"{source}: {where} column {columns[j]} must be finite, "
                              f"got {values[i, j]}")


def check_time_increases(source: str, time: np.ndarray, first_line=None) -> None:
    """time: (T,) s; raises naming the first frame whose time does not exceed the one before."""
    steps = np.diff(time)
    if steps.size and not np.all(steps > 0):
        i = int(np.argmax(~(steps > 0))) + 1
        where = f"frame {i}" + (f" (line {first_line + i})" if first_line is not None else "")
        raise FrameInputError(f"{source}: time must increase strictly, got {time[i]!r} at {where} "
                              f"after {time[i - 1]!r}")


def _check_count(source: str, got: int, expected: int) -> None:
    if got != expected:
        raise FrameInputError(f"{source}: expected {expected} coefficients per frame (the motion "
                              f"model's components), got {got}")


def read_csv_rows(path: Path, source: str) -> tuple[list[str], list[list[str]], list[int]]:
    """A sequence CSV's header and data rows (blank lines skipped) with their 1-based line numbers;
    size-capped, at most MAX_FRAMES rows, unique columns, every row as wide as the header."""
    from ..io.text import read_text

    text = read_text(path, source)
    reader = csv.reader(io.StringIO(text, newline=""))
    rows, lines = [], []
    header = None
    try:
        for row in reader:
            if not row or all(not c.strip() for c in row):
                continue
            if header is None:
                header = [c.strip() for c in row]
                continue
            if len(rows) >= MAX_FRAMES:
                raise FrameInputError(f"{source}: more than {MAX_FRAMES} frames (rows), the limit "
                                      f"of a sequence file")
            rows.append(row)
            lines.append(reader.line_num)
    except csv.Error as exc:
        raise FrameInputError(f"{source}: cannot be read as CSV (line {reader.line_num}: "
                              f"{exc})") from None
    if header is None:
        raise FrameInputError(f"{source}: expected a header line, got an empty file")
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise FrameInputError(f"{source}: columns must be unique, got {dup} more than once")
    for row, line in zip(rows, lines):
        if len(row) != len(header):
            raise FrameInputError(f"{source}: line {line} must have {len(header)} fields like the "
                                  f"header, got {len(row)}")
    return header, rows, lines


def csv_numbers(source: str, rows: list[list[str]], lines: list[int], cols: list[int],
             header: list[str], dtype=np.float64) -> np.ndarray:
    """The ``cols`` of ``rows`` as a (T, len(cols)) array; a bad cell is a FrameInputError."""
    try:
        return np.array([[row[j] for j in cols] for row in rows], dtype=dtype).reshape(len(rows), len(cols))
    except ValueError:
        for row, line in zip(rows, lines):
            for j in cols:
                try:
                    float(row[j])
                except ValueError:
                    raise FrameInputError(f"{source}: line {line} column {header[j]} must be a "
                                          f"number, got {row[j]!r}") from None
        raise  # pragma: no cover - numpy refused what float() accepts


def _load_coeffs_csv(path: Path, n_components: int, source: str):
    header, rows, lines = read_csv_rows(path, source)
    coeff_cols = {int(m.group(1)): j for j, c in enumerate(header) if (m := _COEFF_COL.match(c))}
    unknown = [c for c in header if c != "time" and not _COEFF_COL.match(c)]
    if unknown:
        raise FrameInputError(f"{source}: unknown columns {unknown}; expected time and "
                              f"c0..c{n_components - 1}")
    if "time" not in header:
        raise FrameInputError(f"{source}: expected a time column (seconds), got columns {header}")
    _check_count(source, len(coeff_cols), n_components)
    if sorted(coeff_cols) != list(range(n_components)):
        raise FrameInputError(f"{source}: coefficient columns must be c0..c{n_components - 1}, "
                              f"got {[header[j] for j in sorted(coeff_cols.values())]}")
    if not rows:
        raise FrameInputError(f"{source}: expected at least 1 frame, got an empty sequence")
    names = ["time"] + [f"c{i}" for i in range(n_components)]
    cols = [header.index("time")] + [coeff_cols[i] for i in range(n_components)]
    values = csv_numbers(source, rows, lines, cols, header)
    check_finite_values(source, values, names, first_line=lines[0])
    time = values[:, 0].copy()
    check_time_increases(source, time, first_line=lines[0])
    return values[:, 1:], None, time


def _load_coeffs_npz(path: Path, n_components: int, source: str):
    from ..io.npzsafe import open_npz

    with open_npz(path, "coefficient") as data:
        unknown = [k for k in data.files if k not in ("coeffs", "fps", "time")]
        if unknown:
            raise FrameInputError(f"{source}: unknown keys {unknown}; expected coeffs, fps and "
                                  f"optionally time")
        if "coeffs" not in data.files:
            raise FrameInputError(f"{source}: missing key coeffs (T, {n_components})")
        shape = data.shape("coeffs")
        if len(shape) >= 1 and shape[0] > MAX_FRAMES:
            raise FrameInputError(f"{source}: coeffs holds {shape[0]} frames, more than the "
                                  f"limit of {MAX_FRAMES} frames of a sequence file")
        coeffs = data["coeffs"]
        fps = data["fps"] if "fps" in data.files else None
        time = data["time"] if "time" in data.files else None
    if coeffs.ndim != 2:
        raise FrameInputError(f"{source}: coeffs must have shape (T, {n_components}), "
                              f"got {coeffs.shape}")
    if not (np.issubdtype(coeffs.dtype, np.floating) or np.issubdtype(coeffs.dtype, np.integer)):
        raise FrameInputError(f"{source}: coeffs must be numbers, got dtype {coeffs.dtype}")
    _check_count(source, coeffs.shape[1], n_components)
    if coeffs.shape[0] == 0:
        raise FrameInputError(f"{source}: expected at least 1 frame, got an empty sequence")
    check_finite_values(source, coeffs.astype(np.float64), [f"c{i}" for i in range(n_components)])
    if time is not None:
        if time.shape != (coeffs.shape[0],) or not (np.issubdtype(time.dtype, np.floating)
                                                    or np.issubdtype(time.dtype, np.integer)):
            raise FrameInputError(f"{source}: time must be {coeffs.shape[0]} numbers (one per "
                                  f"frame), got shape {time.shape} dtype {time.dtype}")
        time = time.astype(np.float64)
        check_finite_values(source, time[:, None], ["time"])
        check_time_increases(source, time)
    return coeffs, fps, time


def load_coeffs(path: str | os.PathLike, n_components: int, fps=None) -> FrameSequence:
    """Read a coefficient sequence (``.npz`` or ``.csv``, see the module docstring).

    ``n_components``: P of the motion model the coefficients are for.  ``fps`` (optional)
    overrides the file's rate (npz) or the inferred one (CSV); without it an npz must have
    ``fps``.  Every malformed input is a one-line :class:`FrameInputError`.
    """
    path = Path(path)
    source = f"coefficient file {path}"
    if isinstance(n_components, bool) or not isinstance(n_components, numbers.Integral) \
            or n_components < 1:
        raise ConfigError(f"n_components: expected an integer >= 1, got {n_components!r}")
    n_components = int(n_components)
    if not path.is_file():
        raise FrameInputError(f"{source}: not found")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        coeffs, file_fps, time = _load_coeffs_csv(path, n_components, source)
    elif suffix == ".npz":
        coeffs, file_fps, time = _load_coeffs_npz(path, n_components, source)
    else:
        raise FrameInputError(f"{source}: expected a .npz or .csv file, got suffix {path.suffix!r}")
    if fps is not None:
        rate = parse_sequence_fps(fps, "fps")
    elif file_fps is not None:
        rate = parse_sequence_fps(file_fps, source)
    elif suffix == ".csv":
        rate = _fps_from_times(time, source)
    else:
        raise FrameInputError(f"{source}: missing key fps (frames per second) and no fps argument")
    if time is not None:
        check_time_fps(source, time, rate)
    big = ~(np.abs(coeffs) <= np.finfo(np.float32).max)
    if big.any():
        i, j = (int(x) for x in np.argwhere(big)[0])
        raise FrameInputError(f"{source}: frame {i} component c{j} is {float(coeffs[i, j]):.6g}, "
                              f"beyond the float32 range of coefficients")
    if time is None:
        time = np.arange(coeffs.shape[0], dtype=np.float64) * (rate.denominator / rate.numerator)
    seq = FrameSequence(coeffs=np.ascontiguousarray(coeffs, dtype=np.float32), fps=rate, time=time)
    log.info("read %s: %d frames of %d coefficients at %s fps", path, seq.n_frames,
             n_components, rate)
    return seq
