"""ARKit / Live Link Face input: the CSV reader and the mapping of ARKit weights to ICT and PCA."""
from __future__ import annotations

import logging
import os
import re
from fractions import Fraction
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..errors import FrameInputError
from .sequences import (
    ARKIT_EXTRA_COLUMNS, ARKIT_NAMES, ARKIT_TOL, FrameSequence, check_finite_values,
    check_time_increases, csv_numbers, parse_sequence_fps, read_csv_rows,
)

log = logging.getLogger(__name__)

__all__ = ["load_arkit_csv", "arkit_ict_names", "arkit_to_ict", "arkit_to_coeffs", "arkit_sequence",
           "arkit_seal_frames", "arkit_seal_strength", "arkit_neutral"]

#: ARKit's definition (Apple, ``mouthClose``): the lips are sealed when mouthClose ≈ jawOpen,
#: mouthClose being the lip closure independent of the jaw.  A frame is taken as sealed when
#: MouthClose ≥ SEAL_RATIO × JawOpen and the jaw is open by more than SEAL_MIN_JAW (below that
#: the lips are at rest, open or shut as the speaker's rest posture has them).
SEAL_RATIO = 0.9
SEAL_MIN_JAW = 0.03
#: below SEAL_RATIO the closure's strength rises from 0 at this MouthClose / JawOpen ratio
#: (the motion model's own lips) to 1 at SEAL_RATIO, a raised cosine (:func:`arkit_seal_strength`)
SEAL_ONSET_RATIO = 0.45

#: Frame rates a Live Link timecode (HH:MM:SS:FF.sub) may count frames at.
_TIMECODE_RATES = (24, 25, 30, 48, 50, 60, 100, 120)

_TIMECODE = re.compile(r"^(\d{1,2}):(\d{2}):(\d{2})[:;](\d{1,3})(\.\d+)?$")


# --------------------------------------------------------------------------------------------
# ARKit / Live Link Face
# --------------------------------------------------------------------------------------------

def _timecodes(source: str, rows: list[list[str]], lines: list[int]) -> list[tuple]:
    """Each row's Timecode as (whole seconds of the day, frame field, sub-frame, file line)."""
    stamps = []
    for row, line in zip(rows, lines):
        m = _TIMECODE.match(row[0].strip())
        if not m:
            raise FrameInputError(f"{source}: line {line} Timecode must be HH:MM:SS:FF or "
                                  f"HH:MM:SS:FF.fff, got {row[0]!r}")
        h, mi, s, ff = (int(m.group(i)) for i in range(1, 5))
        sub = float(m.group(5)) if m.group(5) else 0.0
        if mi > 59 or s > 59 or h > 23:
            raise FrameInputError(f"{source}: line {line} Timecode must have HH < 24, MM and "
                                  f"SS < 60, got {row[0]!r}")
        stamps.append((h * 3600 + mi * 60 + s, ff, sub, line))
    return stamps


def load_arkit_csv(path: str | os.PathLike, fps=60
                   ) -> tuple[np.ndarray, list[str], Fraction, np.ndarray]:
    """Read a Live Link Face CSV capture.

    Returns ``(weights (T, 52) float32, names, fps, time (T,) float64 s)``: ``names`` the 52
    ARKit blendshape names in the file's column order (``weights`` columns), ``fps`` the
    timecode rate (the argument, or inferred with ``fps=None``; see the module docstring) and
    ``time`` relative to the first row.  Head and eye rotation columns are ignored.
    """
    path = Path(path)
    source = f"ARKit file {path}"
    if not path.is_file():
        raise FrameInputError(f"{source}: not found")
    header, rows, lines = read_csv_rows(path, source)
    if not header or header[0] != "Timecode":
        raise FrameInputError(f"{source}: first column must be Timecode, got "
                              f"{header[0] if header else None!r}")
    known = set(ARKIT_NAMES)
    rest = [c for c in header[1:] if c != "BlendShapeCount"]
    unknown = [c for c in rest if c not in known and c not in ARKIT_EXTRA_COLUMNS]
    if unknown:
        raise FrameInputError(f"{source}: unknown columns {unknown}; expected Timecode, "
                              f"BlendShapeCount, the 52 ARKit blendshapes and head/eye rotations")
    missing = [n for n in ARKIT_NAMES if n not in header]
    if missing:
        raise FrameInputError(f"{source}: missing ARKit blendshape columns {missing}")
    if not rows:
        raise FrameInputError(f"{source}: expected at least 1 frame, got an empty sequence")
    names = [c for c in header if c in known]
    cols = [header.index(n) for n in names]
    weights = csv_numbers(source, rows, lines, cols, header)
    check_finite_values(source, weights, names, first_line=lines[0])
    bad = ~((weights >= -ARKIT_TOL) & (weights <= 1.0 + ARKIT_TOL))
    if bad.any():
        i, j = (int(x) for x in np.argwhere(bad)[0])
        raise FrameInputError(f"{source}: frame {i} (line {lines[i]}) column {names[j]} is "
                              f"{weights[i, j]:.6g}, expected an ARKit weight in [0, 1] "
                              f"(± {ARKIT_TOL:g})")

    stamps = _timecodes(source, rows, lines)
    secs = np.array([st[0] for st in stamps], dtype=np.int64)
    ffs = np.array([st[1] for st in stamps], dtype=np.int64)
    subs = np.array([st[2] for st in stamps], dtype=np.float64)
    if fps is None:
        if not np.any(np.diff(secs) != 0):
            raise FrameInputError(f"{source}: fps cannot be inferred: the Timecode frame field "
                                  f"never wraps in {len(rows)} rows; expected an fps argument")
        top = int(ffs.max())
        rates = [r for r in _TIMECODE_RATES if r > top]
        if not rates:
            raise FrameInputError(f"{source}: fps cannot be inferred: Timecode frame numbers up "
                                  f"to {top} exceed {_TIMECODE_RATES[-1]} fps")
        rate = Fraction(rates[0])
    else:
        rate = parse_sequence_fps(fps, "fps")
    nominal = max(1, round(float(rate)))
    if ffs.max() >= nominal:
        i = int(np.argmax(ffs >= nominal))
        raise FrameInputError(f"{source}: line {stamps[i][3]} Timecode frame field must be < "
                              f"{nominal} at {rate} fps, got {int(ffs[i])}")
    frames = (secs * nominal + ffs).astype(np.float64) + subs
    frames -= frames[0]
    day = 86400 * nominal
    back = np.diff(frames) < -day / 2           # wrapped past midnight
    if back.any():
        frames[1:] += np.cumsum(back) * day
    time = frames * (rate.denominator / rate.numerator)
    check_time_increases(source, time, first_line=lines[0])
    log.info("read %s: %d frames of %d blendshapes, timecode at %s fps, %.2f s", path, len(rows),
             len(names), rate, float(time[-1]))
    return weights.astype(np.float32), names, rate, time


def _float_array(x, name: str) -> np.ndarray:
    try:
        return np.asarray(x, dtype=np.float32)
    except (TypeError, ValueError):
        raise FrameInputError(f"{name}: expected an array of numbers, got "
                              f"{type(x).__name__}") from None


def arkit_ict_names(name: str, ict_names: Sequence[str]) -> list[str]:
    """The ICT expression names that one ARKit / Live Link name drives (maybe none).

    ``JawOpen -> [jawOpen]``, ``MouthSmileLeft -> [mouthSmile_L]``, ``MouthLeft -> [mouthLeft]``,
    ``BrowInnerUp -> [browInnerUp_L, browInnerUp_R]``, ``TongueOut -> []``.  An ICT name passes
    through unchanged.  Live Link "Left" is the subject's left = ICT ``_L``.
    """
    ict = set(ict_names)
    if name in ict:
        return [name]
    base = name[:1].lower() + name[1:]
    if base in ict:                     # jawOpen, mouthLeft (a movement, not a side), ...
        return [base]
    for side, suffix in (("Left", "_L"), ("Right", "_R")):
        if base.endswith(side) and base[: -len(side)] + suffix in ict:
            return [base[: -len(side)] + suffix]
    if base + "_L" in ict and base + "_R" in ict:
        return [base + "_L", base + "_R"]
    return []


def arkit_to_ict(weights, names: Sequence[str], ict_names: Sequence[str] | None = None):
    """ARKit weights ``(T, len(names))`` -> ICT expression weights ``(T, E)``.

    ``names``: the column names of ``weights`` (Live Link CamelCase, as from
    :func:`load_arkit_csv`); ``ict_names``: the E ICT expression names of the output columns
    (default :data:`liptorch.sources.ict.ICT_EXPRESSION_NAMES`; pass ``motion.expression_names``).
    Mapping by :func:`arkit_ict_names`; names without an ICT counterpart are dropped (one log
    line).  An ICT name driven by several columns gets their sum.  A numpy input gives a float32
    array, a tensor input a tensor of its dtype and device.
    """
    from ..sources.ict import ICT_EXPRESSION_NAMES

    ict_names = list(ICT_EXPRESSION_NAMES if ict_names is None else ict_names)
    names = [str(n) for n in names]
    is_torch = isinstance(weights, torch.Tensor)
    w = weights if is_torch else _float_array(weights, "weights")
    if w.ndim != 2 or w.shape[1] != len(names):
        raise FrameInputError(f"weights: expected shape (T, {len(names)}) (one column per name), "
                              f"got {tuple(w.shape)}")
    col = {n: j for j, n in enumerate(ict_names)}
    mapping = np.zeros((len(names), len(ict_names)), dtype=np.float32)
    dropped = []
    for i, n in enumerate(names):
        targets = arkit_ict_names(n, ict_names)
        if not targets:
            dropped.append(n)
        for t in targets:
            mapping[i, col[t]] = 1.0
    if dropped:
        log.info("ARKit names without an ICT expression, dropped: %s", ", ".join(dropped))
    if is_torch:
        dtype = w.dtype if w.is_floating_point() else torch.float32
        return w.to(dtype) @ torch.as_tensor(mapping, dtype=dtype, device=w.device)
    return w @ mapping


def arkit_to_coeffs(motion, weights_ict):
    """ICT expression weights ``(T, E)`` (in ``motion.expression_names`` order) -> motion
    coefficients ``(T, P)``: the projection onto the PCA of the speaker's faces
    ``neutral + Σ_j e_j expression_modes[j]``.

    The projection is linear, so it is applied as ``offset + e @ matrix`` with the operator
    of :meth:`MotionModel.expression_operator` (computed once in float64): no per-frame face
    is built, and cost and memory are ``T × (E + P)`` (100,000 frames in a few ms).  The result
    equals ``motion.project(faces)`` of those faces.  A tensor input keeps its dtype and
    device; a numpy input gives a CPU float32 tensor.
    """
    if not motion.has_expression_modes:
        raise FrameInputError("motion model: has no ICT expression modes (neutral, "
                              "expression_modes); expected a model fitted to ICT postures")
    n_e = len(motion.expression_names)
    w = weights_ict if isinstance(weights_ict, torch.Tensor) else torch.as_tensor(
        _float_array(weights_ict, "weights_ict"))
    if not w.is_floating_point():
        w = w.to(torch.float32)
    if w.ndim != 2 or w.shape[1] != n_e:
        raise FrameInputError(f"weights_ict: expected shape (T, {n_e}) (one column per ICT "
                              f"expression of the motion model), got {tuple(w.shape)}")
    finite = torch.isfinite(w)
    if not bool(finite.all()):
        i, j = (int(x) for x in (~finite).nonzero()[0])
        raise FrameInputError(f"weights_ict: frame {i} column {motion.expression_names[j]} must "
                              f"be finite, got {float(w[i, j])}")
    offset, matrix = motion.expression_operator(dtype=w.dtype, device=w.device)
    return torch.addmm(offset, w, matrix)


def arkit_seal_frames(weights: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """weights: (T, N) ARKit weights with column ``names`` → (T,) bool, the frames whose lips are
    sealed by ARKit's definition (:data:`SEAL_RATIO`, :data:`SEAL_MIN_JAW`), read from the raw
    capture (before any neutral calibration)."""
    names = [str(n) for n in names]
    missing = [n for n in ("JawOpen", "MouthClose") if n not in names]
    if missing:
        raise FrameInputError(f"weights: expected the ARKit columns JawOpen and MouthClose, "
                              f"missing {missing}")
    jaw = np.asarray(weights)[:, names.index("JawOpen")]
    close = np.asarray(weights)[:, names.index("MouthClose")]
    return (jaw > SEAL_MIN_JAW) & (close >= SEAL_RATIO * jaw)


def arkit_seal_strength(weights: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """weights: (T, N) ARKit weights with column ``names`` → (T,) float64 in [0, 1], each frame's
    closure strength: 1 on the frames :func:`arkit_seal_frames` calls sealed; below that, with
    the jaw open by more than :data:`SEAL_MIN_JAW`, a raised cosine of r = MouthClose / JawOpen
    from 0 at :data:`SEAL_ONSET_RATIO` (the lips the motion model gives, which close with r on
    their own) to 1 at :data:`SEAL_RATIO`.  A sweep of MouthClose then closes the lips
    continuously (animated with :func:`liptorch.animation.strength.run_with_strength`) instead
    of snapping shut where r crosses SEAL_RATIO."""
    sealed = arkit_seal_frames(weights, names)
    names = [str(n) for n in names]
    jaw = np.asarray(weights, np.float64)[:, names.index("JawOpen")]
    close = np.asarray(weights, np.float64)[:, names.index("MouthClose")]
    r = np.divide(close, jaw, out=np.zeros_like(jaw), where=jaw > SEAL_MIN_JAW)
    t = np.clip((r - SEAL_ONSET_RATIO) / (SEAL_RATIO - SEAL_ONSET_RATIO), 0.0, 1.0)
    return np.where(sealed, 1.0, np.where(jaw > SEAL_MIN_JAW, 0.5 - 0.5 * np.cos(np.pi * t), 0.0))


def arkit_neutral(spec: str | os.PathLike, weights: np.ndarray, names: Sequence[str],
                  fps=60) -> np.ndarray:
    """The rest calibration to subtract from a capture (Live Link Face's own "calibrate" idea):
    ``"first"`` → the capture's first frame; a path → the mean frame of that Live Link CSV (a
    recording of the speaker's face at rest), its columns matched by name.  → (N,) float32."""
    if str(spec) == "first":
        return np.asarray(weights[0], dtype=np.float32)
    w, n2, _, _ = load_arkit_csv(spec, fps=fps)
    col = {n: j for j, n in enumerate(n2)}
    return np.array([w[:, col[n]].mean() for n in names], dtype=np.float32)


def arkit_sequence(motion, path: str | os.PathLike, fps=60, neutral=None) -> FrameSequence:
    """A Live Link Face CSV as a :class:`FrameSequence` of ``motion``'s coefficients, with the
    frames ARKit calls sealed in ``seal`` (:func:`arkit_seal_frames`) and each frame's closure
    strength in ``strength`` (:func:`arkit_seal_strength`).

    neutral: None, ``"first"`` or a rest-calibration CSV (:func:`arkit_neutral`): subtracted
    from every frame (clamped at 0), so a real capture's resting values (0.05–0.3 on many mouth
    channels) do not add up into an open mouth."""
    weights, names, rate, time = load_arkit_csv(path, fps=fps)
    seal = arkit_seal_frames(weights, names)
    strength = arkit_seal_strength(weights, names)
    if neutral is not None:
        rest = arkit_neutral(neutral, weights, names, fps=fps)
        weights = np.clip(weights - rest[None, :], 0.0, None).astype(np.float32)
        log.info("ARKit %s: rest calibration subtracted (%s)", path, neutral)
    ict = arkit_to_ict(weights, names, motion.expression_names)
    coeffs = arkit_to_coeffs(motion, torch.from_numpy(np.ascontiguousarray(ict)))
    return FrameSequence(coeffs=coeffs.numpy().astype(np.float32), fps=rate, time=time, seal=seal,
                         strength=strength)
