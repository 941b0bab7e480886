"""Forced alignment built in: a recording and its words → a words and a phones tier, with
PocketSphinx's US English acoustic model and CMU dictionary (shipped in its wheel: no download).

:func:`align` (under ``liptorch align``):

1. the text is normalised and every word's pronunciation found
   (:mod:`liptorch.speech.align_text`; words missing from the dictionaries: one error naming
   them all);
2. the recording is read, mixed to mono, resampled to 16 kHz and checked
   (:mod:`liptorch.speech.align_audio`: too short, silent, clipped, steady sound);
3. PocketSphinx aligns the words in two passes: a finite-state grammar of the words in order
   with optional silence before, between and after them (any pronunciation of each word) finds
   the words, then its state alignment (``set_alignment``) finds their phones on 10 ms frames;
   when the first pass finds no path within the default beams it is tried once with beams 10³²
   times wider;
4. the alignment is judged (:mod:`liptorch.speech.align_checks`): implausible alignments are an
   :class:`~liptorch.speech.errors.AlignmentError` naming the stretch, or with
   ``AlignSettings(force=True)`` are kept, with the problems in :attr:`Alignment.problems`
   and the report (and logged);
5. an :class:`Alignment`: ``words`` and ``phones`` :class:`~.textgrid_writer.Interval` s
   (phones in ARPAbet with the stress digits of the extra dictionary's pronunciation where it
   gives them — the shipped dictionary has none), silences left as gaps, ``xmax`` the
   recording's length; :meth:`Alignment.write` writes it as MFA writes a TextGrid.
"""
from __future__ import annotations

import functools
import logging
import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from .align_audio import FRAME_S, Recording, read_recording
from .align_checks import PlausibilitySettings, Problem, Segment, assess, measures
from .align_text import SILENCE_PHONE, Entry, Lexicon, normalise_words, read_dictionary, \
    stressed_labels
from .errors import AlignmentError
from .textgrid_writer import Interval, textgrid_text, write_textgrid

log = logging.getLogger(__name__)

FRAMES_PER_S = round(1.0 / FRAME_S)  # 100
#: where a boundary between frames k − 1 and k lies after k / 100 s: halfway between the two
#: frames' centres (PocketSphinx's 25.625 ms analysis window, 10 ms step): (25.625 − 10) / 2 ms
BOUNDARY_OFFSET_S = (0.025625 - FRAME_S) / 2

#: PocketSphinx's default beams, and the wider ones of the second try
BEAM, WIDE_BEAM = 1e-48, 1e-80
#: the grammar's silence self-loop probability (per frame it stays in silence)
SILENCE_PROB = 0.1


@dataclass(frozen=True)
class AlignSettings:
    """``force``: keep an implausible alignment (logged and reported) instead of refusing it;
    ``checks``: the :class:`~liptorch.speech.align_checks.PlausibilitySettings`."""

    force: bool = False
    checks: PlausibilitySettings = field(default_factory=PlausibilitySettings)


@dataclass(frozen=True)
class Alignment:
    """An aligned recording: ``words`` and ``phones`` (:class:`Interval` s in time order,
    silences are gaps), ``xmax`` (s, the recording's length), ``problems`` (kept with
    ``force``) and ``report`` (the measures, timings and settings)."""

    words: tuple[Interval, ...]
    phones: tuple[Interval, ...]
    xmax: float
    problems: tuple[Problem, ...] = ()
    report: dict = field(default_factory=dict)

    def tiers(self) -> dict[str, list[Interval]]:
        return {"words": list(self.words), "phones": list(self.phones)}

    def textgrid(self) -> str:
        """The long-format TextGrid text (as :func:`write` writes it)."""
        return textgrid_text(self.tiers(), self.xmax)

    def write(self, path: str | os.PathLike) -> None:
        """Write the TextGrid to ``path`` (under a temporary name, renamed when complete)."""
        write_textgrid(path, self.tiers(), self.xmax)

    def transcript(self, name: str = "<alignment>"):
        """The phones tier as a :class:`~liptorch.speech.transcripts.Transcript` (what ``speak``
        reads from a TextGrid)."""
        from .transcripts import parse_textgrid

        return parse_textgrid(self.textgrid(), "phones", name)


def _decoder(beam: float):
    import pocketsphinx

    return pocketsphinx.Decoder(
        hmm=pocketsphinx.get_model_path("en-us/en-us"),
        dict=pocketsphinx.get_model_path("en-us/cmudict-en-us.dict"), lm=None,
        loglevel="FATAL", fsgusefiller=False, bestpath=False, beam=beam, wbeam=beam, pbeam=beam)


def _register(decoder, prons: dict[str, list[Entry]], lookup) -> dict[str, str]:
    """Add the pronunciations the shipped dictionary lacks (the extra dictionary's, a hyphenated
    word's joined parts) under names of their own → word → the name the grammar uses."""
    names = {}
    for word, entries in prons.items():
        builtin = lookup(word)
        if len(entries) == 1 and builtin is not None and tuple(builtin.split()) == entries[0].bare:
            names[word] = word
            continue
        name = word if builtin is None else f"{word}__extra"
        for k, e in enumerate(entries):
            decoder.add_word(name if k == 0 else f"{name}({k + 1})", " ".join(e.bare), True)
        names[word] = name
    return names


def _grammar(decoder, names: list[str]) -> None:
    n = len(names)
    trans = []
    for i, name in enumerate(names):
        trans += [(i, i, SILENCE_PROB, "<sil>"), (i, i + 1, 1.0 - SILENCE_PROB, name)]
    trans.append((n, n, SILENCE_PROB, "<sil>"))
    decoder.add_fsg("liptorch_align", decoder.create_fsg("liptorch_align", 0, n, trans))
    decoder.activate_search("liptorch_align")


def _decode(pcm: bytes, words: list[str], prons: dict, beam: float):
    """Both passes at one beam → [(name, start, frames, score, [(phone, start, frames, score)])],
    or None when the first pass finds no path through all the words."""
    d = _decoder(beam)
    names = _register(d, prons, d.lookup_word)
    _grammar(d, [names[w] for w in words])
    d.start_utt()
    d.process_raw(pcm, full_utt=True)
    try:
        d.end_utt()
    except RuntimeError:
        return None
    if d.hyp() is None:
        return None
    try:
        d.set_alignment()
        d.start_utt()
        d.process_raw(pcm, full_utt=True)
        d.end_utt()
    except RuntimeError:
        return None
    return [(w.name, w.start, w.duration, w.score,
             [(p.name, p.start, p.duration, p.score) for p in w]) for w in d.get_alignment()]


def _segments(raw, words: list[str], prons: dict) -> tuple[list[Segment], list[Segment], list]:
    """Decoder output → word segments, phone segments (silences labelled "") and each phone's
    label (stress digits from the pronunciation where it has them)."""
    wsegs, psegs, labels = [], [], []
    k = 0
    for name, start, frames, score, phones in raw:
        if name in ("<sil>", "<s>", "</s>") or not phones:
            if frames > 0:
                wsegs.append(Segment("", start, frames, score))
                psegs += [Segment("", p[1], p[2], p[3]) for p in phones if p[2] > 0] or \
                    [Segment("", start, frames, score)]
                labels += [""] * (len(psegs) - len(labels))
            continue
        if k >= len(words):
            raise AlignmentError(f"text: the aligner returned more words than the {len(words)} "
                                 f"given (got {name!r})")
        word = words[k]
        wsegs.append(Segment(word, start, frames, score, k))
        bare = [p[0] for p in phones]
        named = stressed_labels(prons[word], bare)
        for (ph, ps_, pf, sc), lab in zip(phones, named):
            silent = ph == SILENCE_PHONE
            psegs.append(Segment("" if silent else ph, ps_, pf, sc, -1 if silent else k))
            labels.append("" if silent else lab)
        k += 1
    if k != len(words):
        raise AlignmentError(f"text: the aligner placed {k} of the {len(words)} words")
    return wsegs, psegs, labels


def _intervals(segs: list[Segment], labels: list[str], xmax: float) -> tuple[Interval, ...]:
    out = []
    for s, lab in zip(segs, labels):
        if not lab:
            continue
        a = min(s.start / FRAMES_PER_S + BOUNDARY_OFFSET_S, xmax)
        b = min((s.start + s.frames) / FRAMES_PER_S + BOUNDARY_OFFSET_S, xmax)
        if b > a:
            out.append(Interval(a, b, lab))
    return tuple(out)


def load_extra(dictionary) -> list[Entry]:
    """``dictionary``: None, a CMUdict-style file path, or entries → entries."""
    if dictionary is None:
        return []
    if isinstance(dictionary, (str, os.PathLike)):
        return read_dictionary(dictionary)
    entries = list(dictionary)
    if not all(isinstance(e, Entry) for e in entries):
        raise AlignmentError("dictionary: expected a file path or align_text.Entry items, got "
                             f"{type(dictionary).__name__}")
    return entries


#: the steps :func:`align` reports to ``progress``: recording read, words aligned, judged
ALIGN_STEPS = 3


def align(audio: Any, text: str, dictionary=None, settings: AlignSettings | None = None,
          progress: Callable[[int], None] | None = None) -> Alignment:
    """Align ``text`` (the words a recording says) with ``audio`` (a sound file path or a
    :class:`~liptorch.speech.align_audio.Recording`) → an :class:`Alignment`.

    ``dictionary``: extra pronunciations (a CMUdict-style file, or
    :class:`~liptorch.speech.align_text.Entry` s), looked up before the shipped dictionary.
    Raises :class:`~liptorch.speech.errors.AlignmentError` for words without a pronunciation
    and for an implausible alignment (unless ``settings.force``), and
    :class:`~liptorch.speech.errors.AudioError` for a recording that cannot be aligned.
    ``progress(1)`` is called after each of the :data:`ALIGN_STEPS` steps."""
    settings = AlignSettings() if settings is None else settings
    if not isinstance(settings, AlignSettings):
        raise AlignmentError(f"settings: expected AlignSettings, got {type(settings).__name__}")
    t0 = time.perf_counter()
    words = normalise_words(text)
    extra = load_extra(dictionary)
    step = progress if progress is not None else (lambda n: None)
    prons = Lexicon(_lookup(), extra).check(words)
    rec = audio if isinstance(audio, Recording) else read_recording(audio)
    pcm = rec.pcm16()
    step(1)
    beam, raw = BEAM, _decode(pcm, words, prons, BEAM)
    if raw is None:
        beam, raw = WIDE_BEAM, _decode(pcm, words, prons, WIDE_BEAM)
    if raw is None:
        raise AlignmentError(f"text: the {len(words)} words do not fit {rec.path or 'the recording'}"
                             f" (no alignment of them all was found): are they what it says?")
    step(1)
    wsegs, psegs, labels = _segments(raw, words, prons)
    levels = rec.frame_db()
    problems = assess(wsegs, psegs, levels, settings.checks)
    report = {"words": len(words), "phones": sum(1 for lab in labels if lab),
              "duration_s": rec.duration_s, "beam": beam, **measures(wsegs, psegs, levels),
              "problems": [p.message for p in problems], "seconds": time.perf_counter() - t0}
    step(1)
    if problems and not settings.force:
        raise AlignmentError(f"text: the alignment with {rec.path or 'the recording'} is "
                             f"implausible: {problems[0].message}; check the words (--force, "
                             f"force=True, writes it anyway)")
    for p in problems:
        log.info("implausible alignment kept (force): %s", p.message)
    xmax = rec.duration_s
    wlabels = [s.label for s in wsegs]
    return Alignment(_intervals(wsegs, wlabels, xmax), _intervals(psegs, labels, xmax), xmax,
                     tuple(problems), report)


@functools.lru_cache(maxsize=1)
def _lookup():
    """The shipped dictionary's word → bare phones (or None), from a decoder made once."""
    return _decoder(BEAM).lookup_word


# the speech package exports it under this name: ``liptorch.speech.align`` is this module
align_recording = align

__all__ = ["ALIGN_STEPS", "AlignSettings", "Alignment", "BEAM", "WIDE_BEAM", "align",
           "align_recording", "load_extra"]
