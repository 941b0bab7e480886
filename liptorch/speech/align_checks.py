"""Is an alignment plausible? The checks that refuse words that are not what a recording says.

A forced aligner always finds *some* path through the words; when they are not what was said
(another sentence, half of them missing) the path is nonsense, and a TextGrid of it would look
as confident as a good one. :func:`assess` measures an alignment (PocketSphinx's phone
segmentation, 10 ms frames, each phone's acoustic score relative to the best-scoring model
state of each frame, in PocketSphinx's scaled log units of about 0.1 nat) and returns the
stretches that make it implausible:

* **score**: the mean score per speech frame below :attr:`PlausibilitySettings.min_score_per_frame`
  (the words' phones do not sound like the recording);
* **stretch**: a run of words whose mean score per frame is below
  :attr:`~PlausibilitySettings.min_word_score_per_frame` lasting at least
  :attr:`~PlausibilitySettings.min_stretch_s`, or a run of phones squeezed to the model's minimum
  of three frames over as long (words forced through speech that says something else);
* **long**: a consonant lasting more than :attr:`~PlausibilitySettings.max_consonant_s` (a
  consonant stretched over speech that is not it; vowels are not judged, a token may hold one);
* **minimum**: more than :attr:`~PlausibilitySettings.max_minimum_share` of the phones at the
  minimum duration;
* **unaligned**: a stretch the alignment calls silence that is as loud as the speech (within
  :attr:`~PlausibilitySettings.speech_db_below` dB of the speech's median level) for at least
  :attr:`~PlausibilitySettings.max_unaligned_s` — speech that no word was given for.

The thresholds were calibrated on real mismatches (see docs/align.md): correct words on a
studio recording, synthetic speech, telephone-band and noisy (15 dB SNR) versions, against
another sentence, half the words, every other word and a word substituted.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .align_audio import FRAME_S

#: PocketSphinx's shortest phone (frames): three HMM states, no skips
MIN_PHONE_FRAMES = 3
#: the ARPAbet vowels (bare), which the consonant-length check leaves alone
VOWELS = frozenset("AA AE AH AO AW AY EH ER EY IH IY OW OY UH UW".split())


@dataclass(frozen=True)
class PlausibilitySettings:
    """Thresholds of :func:`assess` (see the module doc); scores in PocketSphinx units/frame."""

    min_score_per_frame: float = -50.0
    min_word_score_per_frame: float = -90.0
    min_stretch_s: float = 0.4
    max_minimum_share: float = 0.3
    max_consonant_s: float = 0.5
    speech_db_below: float = 12.0
    max_unaligned_s: float = 0.3

    def __post_init__(self):
        from ..settings import check_float

        check_float("min_score_per_frame", self.min_score_per_frame, -1e6, 0.0)
        check_float("min_word_score_per_frame", self.min_word_score_per_frame, -1e6, 0.0)
        check_float("min_stretch_s", self.min_stretch_s, 0.0, 1e6)
        check_float("max_minimum_share", self.max_minimum_share, 0.0, 1.0)
        check_float("max_consonant_s", self.max_consonant_s, 0.0, 1e6)
        check_float("speech_db_below", self.speech_db_below, 0.0, 200.0)
        check_float("max_unaligned_s", self.max_unaligned_s, 0.0, 1e6)


@dataclass(frozen=True)
class Segment:
    """One aligned unit: ``label`` (a word, a bare phone, or "" for silence), ``start`` and
    ``frames`` (10 ms frames), ``score`` (PocketSphinx units, summed over its frames),
    ``word`` (index of its word in the words, −1 for silence)."""

    label: str
    start: int
    frames: int
    score: float
    word: int = -1

    @property
    def per_frame(self) -> float:
        return self.score / max(self.frames, 1)


@dataclass(frozen=True)
class Problem:
    """Why an alignment is implausible: ``kind`` (score, stretch, minimum, unaligned), the
    stretch ``start_s``–``end_s`` it concerns and a sentence saying so."""

    kind: str
    start_s: float
    end_s: float
    message: str


def _span(items: list[Segment]) -> tuple[float, float]:
    return items[0].start * FRAME_S, (items[-1].start + items[-1].frames) * FRAME_S


def _runs(flags: list[bool]) -> list[tuple[int, int]]:
    """(first, last) index of each run of True."""
    out, start = [], None
    for i, f in enumerate(flags + [False]):
        if f and start is None:
            start = i
        elif not f and start is not None:
            out.append((start, i - 1))
            start = None
    return out


def _worst_stretch(items: list[Segment], flags: list[bool], min_s: float):
    """The longest run of flagged items lasting ≥ min_s, as (start_s, end_s), or None."""
    best = None
    for a, b in _runs(flags):
        s, e = _span(items[a:b + 1])
        if e - s >= min_s - 1e-9 and (best is None or e - s > best[1] - best[0]):
            best = (s, e)
    return best


def measures(words: list[Segment], phones: list[Segment], levels: np.ndarray) -> dict:
    """The numbers :func:`assess` judges, for the report: score per speech frame, share of
    phones at the minimum duration, the longest stretch aligned as silence that is as loud as
    speech (s), the speech's median level (dBFS)."""
    speech = [p for p in phones if p.label]
    frames = sum(p.frames for p in speech)
    return {"score_per_frame": sum(p.score for p in speech) / max(frames, 1),
            "minimum_duration_share": float(np.mean([p.frames <= MIN_PHONE_FRAMES
                                                     for p in speech])) if speech else 0.0,
            "speech_frames": frames, "speech_level_dbfs": _speech_level(speech, levels),
            "worst_word_score_per_frame": min((w.per_frame for w in words if w.label),
                                              default=0.0)}


def _speech_level(speech: list[Segment], levels: np.ndarray) -> float:
    idx = [k for p in speech for k in range(p.start, min(p.start + p.frames, len(levels)))]
    return float(np.median(levels[idx])) if idx else float(np.max(levels))


def _unaligned(phones: list[Segment], levels: np.ndarray, floor_db: float,
               s: PlausibilitySettings) -> Problem | None:
    """The longest silence stretch with ≥ max_unaligned_s of frames as loud as speech."""
    worst = None
    for p in phones:
        if p.label:
            continue
        seg = levels[p.start:p.start + p.frames]
        loud = np.flatnonzero(seg >= floor_db)
        if len(loud) * FRAME_S >= s.max_unaligned_s - 1e-9:
            start, end = (p.start + loud[0]) * FRAME_S, (p.start + loud[-1] + 1) * FRAME_S
            if worst is None or end - start > worst[1] - worst[0]:
                worst = (start, end, len(loud) * FRAME_S)
    if worst is None:
        return None
    return Problem("unaligned", worst[0], worst[1],
                   f"{worst[2]:.2f} s of {worst[0]:.2f}-{worst[1]:.2f} s sound like speech but "
                   f"no word was aligned there (words missing from the text?)")


def assess(words: list[Segment], phones: list[Segment], levels: np.ndarray,
           settings: PlausibilitySettings | None = None) -> list[Problem]:
    """The problems of an alignment (see the module doc), the most telling first (speech with no
    word, a bad stretch, the overall score, the minimum durations); [] if plausible.

    words, phones: in time order, silences labelled ""; levels: (F,) dBFS of each 10 ms frame."""
    s = PlausibilitySettings() if settings is None else settings
    m = measures(words, phones, levels)
    out: list[Problem] = []
    spoken = [w for w in words if w.label]
    speech = [p for p in phones if p.label]
    gap = _unaligned(phones, levels, m["speech_level_dbfs"] - s.speech_db_below, s)
    if gap is not None:
        out.append(gap)
    if spoken and m["score_per_frame"] < s.min_score_per_frame:
        a, b = _span(spoken)
        out.append(Problem("score", a, b, f"the words' phones score {m['score_per_frame']:.1f} "
                           f"per frame, below {s.min_score_per_frame:g}: they do not sound like "
                           f"the recording"))
    bad = _worst_stretch(spoken, [w.per_frame < s.min_word_score_per_frame for w in spoken],
                         s.min_stretch_s)
    if bad is not None:
        out.append(Problem("stretch", *bad, f"the words at {bad[0]:.2f}-{bad[1]:.2f} s score "
                           f"below {s.min_word_score_per_frame:g} per frame: not what is said there"))
    squeezed = _worst_stretch(speech, [p.frames <= MIN_PHONE_FRAMES for p in speech],
                              s.min_stretch_s)
    if squeezed is not None:
        out.append(Problem("stretch", *squeezed, f"the phones at {squeezed[0]:.2f}-"
                           f"{squeezed[1]:.2f} s are all squeezed to the minimum duration"))
    long = [p for p in speech if p.label not in VOWELS and p.frames * FRAME_S > s.max_consonant_s]
    if long:
        p = max(long, key=lambda q: q.frames)
        a, b = _span([p])
        out.append(Problem("long", a, b, f"the consonant {p.label} at {a:.2f}-{b:.2f} s lasts "
                           f"{b - a:.2f} s, longer than {s.max_consonant_s:g} s: stretched over "
                           f"speech that is not it"))
    if speech and m["minimum_duration_share"] > s.max_minimum_share:
        a, b = _span(speech)
        out.append(Problem("minimum", a, b, f"{100 * m['minimum_duration_share']:.0f} % of the "
                           f"phones are at the minimum duration (30 ms), more than "
                           f"{100 * s.max_minimum_share:.0f} %"))
    return out


__all__ = ["MIN_PHONE_FRAMES", "PlausibilitySettings", "Problem", "Segment", "assess",
           "measures"]
