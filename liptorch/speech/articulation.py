"""An animation against its transcript: the speech stage's articulation criteria.

:func:`evaluate_articulation` measures a frames file's arrays (``lips``, ``lip``, ``lip_faces``,
``axis``, ``region``, ``time``, ``fps``) with :mod:`.measure` at the transcript's phones:
closures sealed at their middle, open vowels open, rounded vowels narrower than open ones,
silences at rest, no overlap (:class:`ArticulationCriteria`, :class:`ArticulationResult`).

Shapes: T frames, V lip vertices, F lip triangles.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..errors import FrameInputError
from ..settings import check_bool, check_float
from .errors import TranscriptError
from .measure import (OVERLAP_BIN_MM, aperture_mm, first_within, lip_arrays, middle_gap_mm,
                      mouth_width_mm, overlap_binned_mm, overlap_interpolated_mm)
from .phonesets import SILENCE, detect_phoneset, normalise_ipa, strip_stress, visemes
from .transcripts import Transcript

@dataclass(frozen=True)
class ArticulationCriteria:
    """The thresholds of :func:`evaluate_articulation` (issue 11's acceptance; s and mm).

    Closures: every /p b m/ of at least ``closure_min_s``, sealed when its middle frame's gap
    is ≤ ``closure_gap_mm``; the criterion passes when ≥ ``closure_share`` of them are.  Open
    vowels of at least ``open_min_s``: ≥ ``open_gap_mm`` apart at their middle, for
    ≥ ``open_share`` of them.  The median mouth width at the middle of the rounded vowels
    (vowels of at least ``width_min_s``) ≤ ``width_ratio_max`` × the open vowels'.  Every
    silence (consecutive silence intervals joined) of at least ``silence_min_s``: gap at its
    middle ≤ ``silence_gap_mm``.  No frame with a vertical overlap > ``overlap_max_mm`` by
    either overlap measure (bins of ``overlap_bin_mm``; visible lip vertices only when
    ``overlap_visible_only``: the folded inside of the corners overlaps itself as seen from the
    front).  The animation lasts the transcript: ``T/fps`` in ``[xmax, xmax + 1/fps)``.
    """

    closure_min_s: float = 0.040
    closure_gap_mm: float = 0.5
    closure_share: float = 0.95
    open_min_s: float = 0.080
    open_gap_mm: float = 3.0
    open_share: float = 0.90
    width_min_s: float = 0.0
    width_ratio_max: float = 0.92
    silence_min_s: float = 0.400
    silence_gap_mm: float = 0.5
    overlap_max_mm: float = 0.1
    overlap_bin_mm: float = OVERLAP_BIN_MM
    overlap_visible_only: bool = True

    def __post_init__(self):
        name = type(self).__name__
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "overlap_visible_only":
                object.__setattr__(self, f.name, check_bool(f"{name}.{f.name}", v))
            elif f.name.endswith("_share"):
                object.__setattr__(self, f.name, check_float(f"{name}.{f.name}", v, 0.0, 1.0))
            elif f.name in ("overlap_bin_mm", "width_ratio_max"):
                object.__setattr__(self, f.name, check_float(f"{name}.{f.name}", v, 0.0,
                                                             lo_open=True))
            else:
                object.__setattr__(self, f.name, check_float(f"{name}.{f.name}", v, 0.0))


@dataclass(frozen=True)
class PhoneMeasure:
    """One phone (or joined silence) measured at its middle frame: ``gap_mm`` (acceptance gap),
    ``aperture_mm`` (at the mouth's centre), ``width_mm``, and ``ok`` against its criterion
    (None for phones that only enter the width ratio)."""

    label: str
    start_s: float
    end_s: float
    line: int
    frame: int
    gap_mm: float
    aperture_mm: float
    width_mm: float
    ok: bool | None


@dataclass(frozen=True)
class ArticulationResult:
    """:func:`evaluate_articulation`'s result.  ``passes[criterion]`` is True / False, or None
    where the transcript has nothing the criterion applies to; criteria: ``closures``,
    ``open_vowels``, ``width_ratio``, ``silences``, ``overlap``, ``duration``."""

    closures: tuple[PhoneMeasure, ...]
    open_vowels: tuple[PhoneMeasure, ...]
    rounded_vowels: tuple[PhoneMeasure, ...]
    width_open_vowels: tuple[PhoneMeasure, ...]
    silences: tuple[PhoneMeasure, ...]
    width_ratio: float | None
    overlap_binned_mm: float
    overlap_interpolated_mm: float
    duration_s: float
    xmax_s: float
    passes: dict[str, bool | None]
    criteria: ArticulationCriteria

    @property
    def closure_seal_rate(self) -> float | None:
        return _share(self.closures)

    @property
    def open_vowel_rate(self) -> float | None:
        return _share(self.open_vowels)

    @property
    def all_pass(self) -> bool:
        return all(v is not False for v in self.passes.values())


def _share(items) -> float | None:
    return None if not items else sum(bool(m.ok) for m in items) / len(items)


#: ARPAbet / SAMPA glides of the rounded class (not vowels); IPA rounded vowels are told by
#: their first symbol (a labialised consonant or a glide is not a vowel)
_ROUNDED_GLIDES = {"arpabet": {"w", "wh"}, "sampa": {"w", "H"}}
_IPA_ROUNDED_VOWELS = set("uʊoɔɒyøœɵʉʏɞ")


def is_rounded_vowel(label: str, phoneset: str) -> bool:
    """Whether a phone of the rounded class is a vowel (not /w/ nor a labialised consonant)."""
    if phoneset == "arpabet":
        return strip_stress(label) not in _ROUNDED_GLIDES["arpabet"]
    if phoneset == "ipa":
        return normalise_ipa(label)[0][:1] in _IPA_ROUNDED_VOWELS
    return label.strip() not in _ROUNDED_GLIDES["sampa"] and not label.strip().endswith(
        ("_w", "^w"))


def _joined_silences(transcript: Transcript, classes) -> list[tuple[str, float, float, int]]:
    out, i, ph = [], 0, transcript.phones
    while i < len(ph):
        if classes[i] != SILENCE:
            i += 1
            continue
        j = i
        while j + 1 < len(ph) and classes[j + 1] == SILENCE:
            j += 1
        out.append((" ".join(repr(p.label) for p in ph[i:j + 1]), ph[i].start_s, ph[j].end_s,
                    ph[i].line))
        i = j + 1
    return out


def _checked(transcript, lips, lip, axis, region, time, fps, criteria, classes, phoneset):
    """evaluate_articulation's inputs checked → (criteria, lips (T, V, 3), region, time (T,),
    rate, classes, phoneset)."""
    crit = ArticulationCriteria() if criteria is None else criteria
    if not isinstance(crit, ArticulationCriteria):
        raise TranscriptError(f"criteria: expected an ArticulationCriteria, found "
                              f"{type(crit).__name__}")
    a, upper, reg, *_ = lip_arrays(lips, lip, axis, region)
    if reg is None:
        raise FrameInputError("region: expected the (V,) labels (0 = visible lip), found None")
    T = a.shape[0]
    tt = np.asarray(time, dtype=np.float64).reshape(-1)
    if tt.shape != (T,) or not np.isfinite(tt).all() or (T > 1 and not (np.diff(tt) > 0).all()):
        raise FrameInputError(f"time: expected ({T},) increasing finite seconds, found shape "
                              f"{tt.shape}")
    rate = float(fps)
    if not np.isfinite(rate) or rate <= 0:
        raise FrameInputError(f"fps: expected a frame rate > 0, found {fps!r}")
    if phoneset is None:
        phoneset = detect_phoneset(transcript)
    if classes is None:
        classes = visemes(transcript, phoneset)
    classes = list(classes)
    if len(classes) != len(transcript.phones):
        raise TranscriptError(f"classes: expected one class per phone "
                              f"({len(transcript.phones)}), found {len(classes)}")
    return crit, a, reg, tt, rate, classes, phoneset


def evaluate_articulation(transcript: Transcript, lips, lip, faces, axis, region, time, fps,
                          criteria: ArticulationCriteria | None = None, classes=None,
                          phoneset: str | None = None) -> ArticulationResult:
    """Measure an animation (a frames file's arrays) against its transcript.

    ``lips (T, V, 3)`` mm, ``lip (V,)``, ``faces (F, 3)`` (``lip_faces``), ``axis (3, 3)``,
    ``region (V,)`` (the measures' argument order, :mod:`.measure`), ``time (T,)`` s of every
    frame, ``fps`` frames/s (a number or Fraction); ``classes`` the viseme class of every phone
    (default :func:`~.phonesets.visemes`, the phone set detected unless ``phoneset``).  A
    phone's middle frame is the frame whose time is nearest the phone's centre.  See
    :class:`ArticulationCriteria` for the criteria.
    """
    crit, a, reg, tt, rate, classes, phoneset = _checked(
        transcript, lips, lip, axis, region, time, fps, criteria, classes, phoneset)
    T = a.shape[0]
    gap = middle_gap_mm(a, lip, axis)
    width = mouth_width_mm(a, lip, axis)
    ap = aperture_mm(a, lip, faces, axis)
    vis = crit.overlap_visible_only
    ob = overlap_binned_mm(a, lip, axis, crit.overlap_bin_mm, reg, vis)
    oi = overlap_interpolated_mm(a, lip, faces, axis, reg, vis)

    def at(label, start, end, line, ok):
        dist = np.abs(tt - 0.5 * (start + end))[None, :]  # the nearest frame; the earlier on a tie
        k = int(first_within(dist, dist.min(axis=1))[0])
        g = float(gap[k])
        return PhoneMeasure(label, start, end, line, k, g, float(ap[k]), float(width[k]),
                            ok(g) if ok else None)

    closures, opens, rounded, width_opens = [], [], [], []
    for p, c in zip(transcript.phones, classes):
        d = p.duration_s
        if c == "bilabial" and d >= crit.closure_min_s - 1e-9:
            closures.append(at(p.label, p.start_s, p.end_s, p.line,
                               lambda g: g <= crit.closure_gap_mm))
        if c == "open" and d >= crit.open_min_s - 1e-9:
            opens.append(at(p.label, p.start_s, p.end_s, p.line, lambda g: g >= crit.open_gap_mm))
        if c == "open" and d >= crit.width_min_s - 1e-9:
            width_opens.append(at(p.label, p.start_s, p.end_s, p.line, None))
        if c == "rounded" and d >= crit.width_min_s - 1e-9 and is_rounded_vowel(p.label,
                                                                                 phoneset):
            rounded.append(at(p.label, p.start_s, p.end_s, p.line, None))
    silences = [at(lab, s, e, line, lambda g: g <= crit.silence_gap_mm)
                for lab, s, e, line in _joined_silences(transcript, classes)
                if e - s >= crit.silence_min_s - 1e-9]
    ratio = None
    if rounded and width_opens:
        ratio = float(np.median([m.width_mm for m in rounded])
                      / np.median([m.width_mm for m in width_opens]))
    ob_max = float(np.nanmax(ob)) if np.isfinite(ob).any() else float("nan")
    oi_max = float(np.max(oi))
    duration = T / rate
    passes = {
        "closures": None if not closures else _share(closures) >= crit.closure_share,
        "open_vowels": None if not opens else _share(opens) >= crit.open_share,
        "width_ratio": None if ratio is None else ratio <= crit.width_ratio_max,
        "silences": None if not silences else all(m.ok for m in silences),
        "overlap": bool(np.nan_to_num(ob_max, nan=-np.inf) <= crit.overlap_max_mm
                        and oi_max <= crit.overlap_max_mm),
        "duration": bool(transcript.xmax - 1e-9 <= duration < transcript.xmax + 1.0 / rate
                         - 1e-9),
    }
    return ArticulationResult(tuple(closures), tuple(opens), tuple(rounded), tuple(width_opens),
                              tuple(silences), ratio, ob_max, oi_max, duration,
                              float(transcript.xmax), passes, crit)


__all__ = ["ArticulationCriteria", "ArticulationResult", "PhoneMeasure", "evaluate_articulation",
           "is_rounded_vowel"]
