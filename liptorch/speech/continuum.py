"""Visual continua: the coefficient tracks of two utterances blended with a weight.

A continuum step ``(A, B, w)`` (e.g. /ba/ → /da/ in 5 steps, w = 0, 0.25, … 1) is made on
token A's frame grid, so it lasts A (whose audio goes with it):

1. **One time base.**  B's track is put on A's time by a piecewise-linear warp
   (:func:`time_warp`).  When A and B have the same number of non-silence phones, the warp is
   **phone by phone**: the start and end of B's i-th non-silence phone go to those of A's i-th
   (the frame grid's 0 and the transcripts' ``xmax`` go to each other, silences in between are
   stretched; a boundary that would make the warp non-increasing, e.g. a pause inside B where A
   has none, is dropped, so that pause is skipped).  Otherwise the warp is **linear in time**:
   B's ``[0, xmax_B]`` onto A's ``[0, xmax_A]``.  B's coefficients are sampled at the warped
   times by linear interpolation between its frames (held at its first and last frame).
2. **The blend.**  ``coeffs = (1 − w) · A + w · B_warped`` (frame by frame, the motion model's
   dtype and device).
3. **Closure strength.**  A bilabial's seal must fade along the continuum, or every step up to
   w = 1 would show a sealed /b/ and the visual continuum would be a step, not a continuum.  Each
   closure request of A (a bilabial, a long silence at rest) has strength 1 − w, each of B (its
   request frames warped onto A's grid: the A frames between the warped times of its first and
   last frame, else the one nearest their middle) strength w, and a frame's strength is the sum,
   ``σ = (1 − w)·a + w·b ∈ [0, 1]`` (a, b: the frame is requested in A, in B).  The animation
   (:func:`liptorch.speaking.utterance.speak_continuum`) makes the lips of every frame with σ > 0
   twice, sealed (S) and unsealed (U: contact correction only), and shows
   ``σ · S + (1 − σ) · U``: fully sealed where both tokens close (σ = 1, e.g. /b/→/m/, or a
   silence both have), as in ``speak`` at w = 0 and w = 1, and a partial closure in between.
   At the consonant of a /ba/→/da/ continuum the aperture is then w · gap(U_w) + (1 − w) ·
   gap(S_w): sealed at w = 0 and rising to the /da/ aperture at w = 1 (measured in the README:
   ``tests/test_stimuli_transcripts.py`` checks it is monotone).

Shapes: T frames of A, T_B frames of B, P motion components.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .errors import TranscriptError
from .phonesets import SILENCE
from .track import Track
from .transcripts import Transcript

ALIGNMENTS = ("phones", "time")

#: frames within this many seconds of a warped request's end are inside it
_EPS_S = 1e-9


@dataclass(frozen=True)
class TimeWarp:
    """A piecewise-linear map from A's time to B's: knots ``a (K,)`` and ``b (K,)`` s, both
    strictly increasing; ``alignment`` ``"phones"`` or ``"time"``."""

    a: np.ndarray
    b: np.ndarray
    alignment: str

    def to_b(self, t) -> np.ndarray:
        """(T,) seconds of A → (T,) seconds of B (clamped to the knots' range)."""
        return np.interp(np.asarray(t, dtype=np.float64), self.a, self.b)

    def to_a(self, t) -> np.ndarray:
        """(T,) seconds of B → (T,) seconds of A (the inverse map)."""
        return np.interp(np.asarray(t, dtype=np.float64), self.b, self.a)


@dataclass(frozen=True)
class Continuum:
    """One continuum step on A's frame grid.

    ``coeffs (T, P)``: the blended coefficients (the tracks' dtype and device); ``time (T,)``
    float64 s (k / fps, A's grid); ``strength (T,)`` float64 in [0, 1]: σ, the closure strength
    of every frame (0: no request); ``sealed_a``, ``sealed_b (T,)`` bool: the frames requested by
    A and by B (warped); ``weight``: w; ``warp``: the :class:`TimeWarp`; ``report``: ``partner``
    (B's source), ``weight``, ``alignment``, ``knots`` (``[[a_s, b_s], ...]``), ``phones_a``,
    ``phones_b`` (non-silence phone counts).
    """

    coeffs: torch.Tensor
    time: np.ndarray
    strength: np.ndarray
    sealed_a: np.ndarray
    sealed_b: np.ndarray
    weight: float
    warp: TimeWarp
    report: dict


def check_weight(weight, name: str = "weight") -> float:
    """``weight`` as a float in [0, 1] (a one-line TranscriptError otherwise)."""
    if isinstance(weight, bool) or not isinstance(weight, (int, float, np.floating, np.integer)):
        raise TranscriptError(f"{name}: expected a number in [0, 1], found "
                              f"{type(weight).__name__} {weight!r}")
    w = float(weight)
    if not (math.isfinite(w) and 0.0 <= w <= 1.0):
        raise TranscriptError(f"{name}: expected a number in [0, 1], found {weight!r}")
    return w


def _speech_phones(transcript: Transcript, classes) -> list:
    return [p for p, c in zip(transcript.phones, classes) if c != SILENCE]


def time_warp(a: Transcript, classes_a, b: Transcript, classes_b) -> TimeWarp:
    """The warp of A's time onto B's (see the module docstring); ``classes_a``, ``classes_b``:
    the viseme class of every phone (:attr:`Track.classes`), silence is ``"silence"``."""
    pa, pb = _speech_phones(a, classes_a), _speech_phones(b, classes_b)
    knots = [(0.0, 0.0)]
    alignment = "time"
    if pa and len(pa) == len(pb):
        alignment = "phones"
        for x, y in zip(pa, pb):
            knots += [(x.start_s, y.start_s), (x.end_s, y.end_s)]
    knots.append((float(a.xmax), float(b.xmax)))
    ka, kb = [knots[0][0]], [knots[0][1]]
    for x, y in knots[1:]:
        if x > ka[-1] + _EPS_S and y > kb[-1] + _EPS_S:
            ka.append(float(x))
            kb.append(float(y))
    return TimeWarp(np.array(ka), np.array(kb), alignment)


def _sample(coeffs: torch.Tensor, fps: float, t: np.ndarray) -> torch.Tensor:
    """B's (T_B, P) frames at times t (T,) s, linear between frames, held at both ends."""
    pos = np.clip(np.asarray(t, dtype=np.float64) * fps, 0.0, coeffs.shape[0] - 1)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, coeffs.shape[0] - 1)
    f = torch.as_tensor(pos - lo, dtype=coeffs.dtype, device=coeffs.device)[:, None]
    lo_t = torch.as_tensor(lo, device=coeffs.device)
    hi_t = torch.as_tensor(hi, device=coeffs.device)
    return coeffs[lo_t] * (1 - f) + coeffs[hi_t] * f


def _requested(track: Track, rest: str) -> np.ndarray:
    r = track.requests
    return np.asarray(r.sealed & ~r.rest if rest == "open" else r.sealed, dtype=bool)


def _warped_requests(track_b: Track, warp: TimeWarp, grid_a, rest: str) -> np.ndarray:
    """B's sealing requests as (T,) bool on A's grid."""
    T = grid_a.count
    out = np.zeros(T, dtype=bool)
    fps_b = float(track_b.grid.fps)
    times = grid_a.times()
    for r in track_b.requests.closures:
        if rest == "open" and r.kind == "silence":
            continue
        t0, t1 = warp.to_a([r.first_frame / fps_b, r.last_frame / fps_b])
        inside = (times >= t0 - _EPS_S) & (times <= t1 + _EPS_S)
        if inside.any():
            out |= inside
        else:
            out[grid_a.nearest_frame(0.5 * (t0 + t1))] = True
    return out


def blend_tracks(track_a: Track, transcript_a: Transcript, track_b: Track,
                 transcript_b: Transcript, weight: float, rest: str = "sealed") -> Continuum:
    """The continuum step ``(1 − w)·A + w·B`` on A's grid (see the module docstring).

    ``track_a``, ``track_b``: the utterances' :class:`Track` (one motion model, one fps);
    ``transcript_a``, ``transcript_b``: their transcripts; ``weight``: w in [0, 1]; ``rest``:
    ``"sealed"`` counts the long silences' rest closures as requests, ``"open"`` does not.
    """
    w = check_weight(weight)
    if rest not in ("sealed", "open"):
        raise TranscriptError(f"rest: expected sealed or open, found {rest!r}")
    if track_a.grid.fps != track_b.grid.fps:
        raise TranscriptError(f"tracks: expected one frame rate, found {track_a.grid.fps} and "
                              f"{track_b.grid.fps} fps")
    ca, cb = track_a.coeffs, track_b.coeffs
    if ca.shape[1:] != cb.shape[1:]:
        raise TranscriptError(f"tracks: expected one motion model, found {ca.shape[1]} and "
                              f"{cb.shape[1]} components")
    warp = time_warp(transcript_a, track_a.classes, transcript_b, track_b.classes)
    time = track_a.grid.times()
    b_on_a = _sample(cb.to(ca.dtype), float(track_b.grid.fps), warp.to_b(time))
    coeffs = ca * (1.0 - w) + b_on_a * w
    sa = _requested(track_a, rest)
    sb = _warped_requests(track_b, warp, track_a.grid, rest)
    strength = np.where(sa & sb, 1.0, np.clip((1.0 - w) * sa + w * sb, 0.0, 1.0))
    report = {
        "partner": transcript_b.source, "weight": w, "alignment": warp.alignment,
        "knots": [[float(x), float(y)] for x, y in zip(warp.a, warp.b)],
        "phones_a": len(_speech_phones(transcript_a, track_a.classes)),
        "phones_b": len(_speech_phones(transcript_b, track_b.classes)),
    }
    return Continuum(coeffs, time, strength, sa, sb, w, warp, report)


__all__ = ["ALIGNMENTS", "Continuum", "TimeWarp", "blend_tracks", "check_weight", "time_warp"]
