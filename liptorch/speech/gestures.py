"""Lip-closure gestures tied to the acoustic landmarks.

The Cohen & Massaro blend (:mod:`.coarticulation`) decides *where* the lips go; it does not know
that a bilabial's lips meet at the acoustic closure and part at the burst, nor how fast real lips
move.  A **closure gesture** adds that: every bilabial phone ``[start, end]`` gets a weight
``g(t) ∈ [0, 1]`` that pulls the blended coefficients onto its own target,
``F'(t) = F(t) + g(t) · (T_bilabial − F(t))``, with

* ``g = 1`` from the phone's start (the acoustic closure) to its end (the release, the burst):
  the seal is reached by the closure and held through it (the closure requests seal those frames);
* a **closing movement** before it and an **opening movement** after it, each the visible half
  of a minimum-jerk movement ``s(u) = 10u³ − 15u⁴ + 6u⁵`` aimed *past* contact (a virtual target
  twice as far: ``g = min(1, 2 s(u))``), so the lips meet — and part — at the movement's peak
  speed, as magnetometer studies of bilabial stops find: the lips are close to their peak
  velocity at the instant of oral closure and keep moving (compressing) after it, the goal being
  a negative aperture (Löfqvist & Gracco, "Labial kinematics in stop consonant production",
  ASA 1996, and JSLHR 40, 1997); the release movement is fast from the release on (Löfqvist,
  "Control of the oral release in bilabial stop consonant production", ASA 1996).  Durations:
  :data:`CLOSING_S` = 120 ms from movement onset to contact and :data:`OPENING_S` = 120 ms from
  release to the open posture, within the 100–150 ms lip closing/opening movements of those
  studies; the peak speed then follows from the distance covered (``1.875 / 0.12 s`` of the
  distance per second: 8 mm in 120 ms peaks at 125 mm/s, 12 mm at 190 mm/s — the range of a
  talker's lips, whose fastest aperture change is ≈ 200–250 mm/s);
* a **bridge**: two closures (bilabials, or a bilabial and a sealed silence) separated by less
  than :data:`BRIDGE_S` = 120 ms of consonants or pause — never by a vowel — keep ``g ≥``
  :data:`BRIDGE_LEVEL` between them (lips nearly closed, as a talker's stay across "…p sp b…"
  instead of opening and closing again within a syllable's time).

Shapes: T frames, C closures.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .errors import TranscriptError
from .transcripts import Transcript

#: closing movement, onset to contact (s)
CLOSING_S = 0.12
#: opening movement, release to the open posture (s)
OPENING_S = 0.12
#: closures closer than this (s), with no vowel between, are bridged
BRIDGE_S = 0.12
#: the gesture weight held across a bridge
BRIDGE_LEVEL = 0.85
#: the viseme classes that are vowels (a bridge never crosses one)
VOWEL_CLASSES = frozenset({"open", "mid", "spread", "rounded"})
#: ARPAbet / IPA glides classed rounded are not vowels for the bridge
_GLIDES = frozenset({"w", "wh", "ʍ", "ɥ"})


@dataclass(frozen=True)
class ClosureKinematics:
    """``closing_s``, ``opening_s``: the movements into and out of a closure; ``bridge_s``,
    ``bridge_level``: the short-gap bridge; ``enabled`` False leaves the blend as it is."""

    closing_s: float = CLOSING_S
    opening_s: float = OPENING_S
    bridge_s: float = BRIDGE_S
    bridge_level: float = BRIDGE_LEVEL
    enabled: bool = True

    def __post_init__(self):
        for name, hi in (("closing_s", 1.0), ("opening_s", 1.0), ("bridge_s", 1.0),
                         ("bridge_level", 1.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not 0 < v <= hi:
                raise TranscriptError(f"ClosureKinematics.{name}: expected a number in (0, "
                                      f"{hi:g}], found {v!r}")
        if not isinstance(self.enabled, bool):
            raise TranscriptError(f"ClosureKinematics.enabled: expected True or False, found "
                                  f"{self.enabled!r}")


@dataclass(frozen=True)
class Gesture:
    """One closure: the phone indices ``first..last``, its span ``start_s..end_s`` and the
    target row of its phone (``key``)."""

    first: int
    last: int
    start_s: float
    end_s: float
    key: str


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    """s(u) = 10u³ − 15u⁴ + 6u⁵ on [0, 1] (clipped outside)."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def _is_vowel(label: str, cls: str) -> bool:
    return cls in VOWEL_CLASSES and label.strip().casefold() not in _GLIDES


def closures(transcript: Transcript, classes: Sequence[str], keys: Sequence[str],
             sealed_silences: Sequence[tuple[int, int]] = ()) -> list[Gesture]:
    """The gestures of ``transcript``: every bilabial phone, and the sealed silences given as
    ``(first, last)`` phone indices (their target is ``rest``), in time order."""
    phones = transcript.phones
    out = [Gesture(i, i, p.start_s, p.end_s, keys[i])
           for i, (p, c) in enumerate(zip(phones, classes)) if c == "bilabial"]
    out += [Gesture(a, b, phones[a].start_s, phones[b].end_s, "rest")
            for a, b in sealed_silences]
    return sorted(out, key=lambda g: g.start_s)


def bridges(transcript: Transcript, classes: Sequence[str], gestures: Sequence[Gesture],
            settings: ClosureKinematics) -> list[tuple[int, int]]:
    """Pairs ``(i, i + 1)`` of consecutive gestures to bridge: less than ``bridge_s`` apart
    and no vowel phone between them."""
    out = []
    for i in range(len(gestures) - 1):
        a, b = gestures[i], gestures[i + 1]
        if b.start_s - a.end_s >= settings.bridge_s:
            continue
        between = range(a.last + 1, b.first)
        if any(_is_vowel(transcript.phones[k].label, classes[k]) for k in between):
            continue
        out.append((i, i + 1))
    return out


def weights(times, gestures: Sequence[Gesture], settings: ClosureKinematics,
            bridged: Sequence[tuple[int, int]] = ()) -> np.ndarray:
    """``(C, T)`` the weight of every gesture at ``times (T,)`` s (see the module docstring;
    a bridged pair holds ``bridge_level`` between them, each gesture over its half)."""
    t = np.asarray(times, dtype=np.float64)
    out = np.zeros((len(gestures), len(t)))
    for k, g in enumerate(gestures):
        close = 2.0 * minimum_jerk((t - (g.start_s - settings.closing_s))
                                   / (2.0 * settings.closing_s))
        open_ = 2.0 * minimum_jerk(((g.end_s + settings.opening_s) - t)
                                   / (2.0 * settings.opening_s))
        out[k] = np.minimum(1.0, np.where(t < g.start_s, close, np.where(t > g.end_s, open_,
                                                                        1.0)))
    for i, j in bridged:
        a, b = gestures[i], gestures[j]
        mid = 0.5 * (a.end_s + b.start_s)
        left = (t > a.end_s) & (t <= mid)
        right = (t > mid) & (t < b.start_s)
        out[i, left] = np.maximum(out[i, left], settings.bridge_level)
        out[j, right] = np.maximum(out[j, right], settings.bridge_level)
    return out


def apply(coeffs, times, gestures: Sequence[Gesture], targets, settings: ClosureKinematics,
          bridged: Sequence[tuple[int, int]] = ()):
    """``F + g · (T − F)`` frame by frame: ``coeffs (T, P)`` tensor, ``targets (C, P)`` (each
    gesture's target), the strongest gesture of each frame deciding it.  Returns a new tensor
    and the ``(T,)`` weight used."""
    import torch

    if not gestures or not settings.enabled:
        return coeffs, np.zeros(len(np.asarray(times)))
    w = weights(times, gestures, settings, bridged)                 # (C, T)
    k = w.argmax(axis=0)
    g = w[k, np.arange(w.shape[1])]
    gt = torch.as_tensor(g, dtype=coeffs.dtype, device=coeffs.device)[:, None]
    tg = targets.to(dtype=coeffs.dtype, device=coeffs.device)[torch.as_tensor(k)]
    return coeffs + gt * (tg - coeffs), g


__all__ = ["BRIDGE_LEVEL", "BRIDGE_S", "CLOSING_S", "ClosureKinematics", "Gesture", "OPENING_S",
           "apply", "bridges", "closures", "minimum_jerk", "weights"]
