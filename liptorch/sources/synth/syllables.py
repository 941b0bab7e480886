"""Synthetic speaker: syllable strings (``ba ma pa``) and their articulation track over time."""
from __future__ import annotations

import math
import numbers
from fractions import Fraction

import numpy as np

from ...errors import ConfigError
from .params import ARTICULATION_NAMES, Articulation, SpeakerParams, ARTICULATION_RANGES, check_params

__all__ = ["syllable_track"]


# --------------------------------------------------------------------------- syllables
#: Bilabial closures: consonant → (closure opening mm (negative: pressed), closure hold s).
CONSONANTS: dict[str, tuple[float, float]] = {"p": (-1.5, 0.11), "b": (-1.2, 0.10), "m": (-0.6, 0.09)}


#: Vowel targets: vowel → Articulation.
VOWELS: dict[str, Articulation] = {
    "a": Articulation(opening_mm=11.0, spread=0.0, protrusion_mm=0.0, jaw_mm=5.5),
    "e": Articulation(opening_mm=7.0, spread=0.06, protrusion_mm=0.0, jaw_mm=3.5),
    "i": Articulation(opening_mm=4.0, spread=0.12, protrusion_mm=0.0, jaw_mm=1.5),
    "o": Articulation(opening_mm=8.0, spread=-0.08, protrusion_mm=2.5, jaw_mm=4.0),
    "u": Articulation(opening_mm=3.0, spread=-0.12, protrusion_mm=3.5, jaw_mm=1.0),
}


CLOSE_S = 0.05  #: rest → closure


RELEASE_S = 0.04  #: closure → vowel


VOWEL_S = 0.07  #: vowel hold


OFFSET_S = 0.07  #: vowel → rest


LEAD_S = 0.3  #: silence at the start and at the end


def _parse_syllables(text) -> list[tuple[str, str]]:
    if not isinstance(text, str):
        raise ConfigError(f"text: expected a string of syllables such as 'ba ma pa', got {type(text).__name__}")
    out = []
    for tok in text.lower().split():
        if len(tok) != 2 or tok[0] not in CONSONANTS or tok[1] not in VOWELS:
            raise ConfigError(f"text: expected space-separated syllables of a consonant in "
                              f"{''.join(CONSONANTS)} and a vowel in {''.join(VOWELS)}, got {tok!r} in {text!r}")
        out.append((tok[0], tok[1]))
    if not out:
        raise ConfigError(f"text: expected at least one syllable such as 'ba', got {text!r}")
    return out


def syllable_track(text: str = "ba ma pa", fps=Fraction(30), params: SpeakerParams | None = None,
                   syllable_s: float = 0.4) -> tuple[list[Articulation], np.ndarray, list[tuple[float, float]]]:
    """A built-in bilabial syllable sequence: ``(articulations, times, burst_times)``.

    ``text``: space-separated syllables, consonant b / m / p + vowel a / e / i / o / u.  The
    speaker (``params``, default seed 0) rests in its own articulation (:meth:`Articulation.from_params`)
    for :data:`LEAD_S` = 0.3 s at the start and at the end and between syllables.  Each syllable
    takes ``syllable_s`` s: the lips close in 0.05 s to the consonant's :data:`CONSONANTS` opening
    (pressed: p −1.5, b −1.2, m −0.6 mm, jaw 0, half the vowel's spread and protrusion anticipated),
    hold it (p 0.11, b 0.10, m 0.09 s), release in 0.04 s into the vowel (:data:`VOWELS`: a 11 mm
    open, i 4 mm spread, u 3 mm protruded, ...), hold it 0.07 s, return to rest in 0.07 s and
    pause for the rest of the slot.  All transitions are cosine ramps of every articulation value.

    ``times``: ``(T,) float64`` s, frame k at k / fps (T = ceil(duration · fps), duration =
    2 · 0.3 + n · syllable_s); ``articulations``: T :class:`Articulation`; ``burst_times``: per
    syllable ``(start, stop)`` s of the release burst + vowel: from the instant the lips part
    (the opening crosses 0 during the release) to halfway back to rest.
    """
    from ...io.rates import parse_fps

    sylls = _parse_syllables(text)
    fps = parse_fps(fps)
    if fps <= 0:
        raise ConfigError(f"fps: expected a positive rate, got {fps}")
    params = check_params(params)
    gesture = CLOSE_S + max(h for _, h in CONSONANTS.values()) + RELEASE_S + VOWEL_S + OFFSET_S
    if isinstance(syllable_s, bool) or not isinstance(syllable_s, numbers.Real) or not (
            math.isfinite(syllable_s) and gesture <= syllable_s <= 5.0):
        raise ConfigError(f"syllable_s: expected seconds in [{gesture:g}, 5], got {syllable_s!r}")
    rest = Articulation.from_params(params).as_array()
    key_t, key_v = [0.0], [rest]
    bursts = []
    for i, (c, v) in enumerate(sylls):
        c_open, hold = CONSONANTS[c]
        vow = VOWELS[v]
        closure = Articulation(opening_mm=c_open, spread=0.5 * vow.spread, protrusion_mm=0.5 * vow.protrusion_mm,
                               jaw_mm=0.0).as_array()
        t = LEAD_S + i * float(syllable_s)
        t_close, t_rel = t + CLOSE_S, t + CLOSE_S + hold
        t_vow = t_rel + RELEASE_S
        t_off = t_vow + VOWEL_S
        key_t += [t, t_close, t_rel, t_vow, t_off, t_off + OFFSET_S]
        key_v += [rest, closure, closure, vow.as_array(), vow.as_array(), rest]
        # the lips part where the cosine ramp of the opening crosses 0
        q = -c_open / (vow.opening_mm - c_open)
        t_part = t_rel + RELEASE_S * math.acos(1.0 - 2.0 * q) / math.pi
        bursts.append((t_part, t_off + 0.5 * OFFSET_S))
    duration = 2 * LEAD_S + len(sylls) * float(syllable_s)
    key_t.append(duration)
    key_v.append(rest)
    key_t, key_v = np.asarray(key_t), np.stack(key_v)
    n_frames = int(math.ceil(Fraction(duration).limit_denominator(10 ** 6) * fps))
    times = np.array([float(Fraction(k) / fps) for k in range(n_frames)])
    seg = np.clip(np.searchsorted(key_t, times, side="right") - 1, 0, len(key_t) - 2)
    t0, t1 = key_t[seg], key_t[seg + 1]
    s = np.where(t1 > t0, (times - t0) / np.where(t1 > t0, t1 - t0, 1.0), 1.0)
    w = (0.5 * (1.0 - np.cos(np.pi * np.clip(s, 0.0, 1.0))))[:, None]
    vals = key_v[seg] * (1.0 - w) + key_v[seg + 1] * w
    lo = np.array([ARTICULATION_RANGES[n][0] for n in ARTICULATION_NAMES])
    hi = np.array([ARTICULATION_RANGES[n][1] for n in ARTICULATION_NAMES])
    arts = [Articulation.from_array(np.clip(v, lo, hi)) for v in vals]
    return arts, times, bursts
