"""Phone transcripts: Praat TextGrids (as the Montreal Forced Aligner writes them) and MBROLA .pho.

Both are read to one representation, a :class:`Transcript`: the utterance's ``xmin``/``xmax``
(seconds) and a tuple of :class:`Phone` ``(label, start_s, end_s, line)`` that covers
``[xmin, xmax]`` without gaps or overlaps (``line`` is the 1-based line of the file the phone was
read from).  Labels are kept as written (stripped); empty labels (silence) are kept.  What a
label *means* is :mod:`liptorch.speech.phonesets`' business.

**TextGrids** (:func:`read_textgrid`) are read with praatio (``parseTextgridStr`` with
``includeEmptyIntervals=True``, so MFA's empty silence intervals survive), in the long or short
text format.  The bytes are decoded here, not by praatio (whose "try UTF-16, else UTF-8" turns
some UTF-8 files into garbage) as Praat reads them: UTF-16 with a BOM (LE or BE; Praat's
default for text that is not Latin-1, e.g. IPA), BOM-less UTF-16 recognised by its NUL bytes,
UTF-8 with or without a BOM, and, for a file without a BOM that is not valid UTF-8, ISO Latin-1
(Praat's default for text that is, e.g. German or French words; logged).
Before praatio sees the text, a tokenizer of Praat's text-file grammar (quoted texts with
``""`` escapes, numbers, ``<exists>`` flags, ``!`` comments; keys such as ``xmin =`` and
``[1]`` indices are skipped, which is what makes the long and short formats one grammar) checks
the structure and records the line of every interval, so that malformed input is a one-line
:class:`TranscriptError` naming the problem and its line: an unclosed quote, a truncated file,
a tier count or interval count the file does not hold, a non-numeric, NaN or infinite time, a
negative time, ``xmax < xmin`` (or a zero-length interval), intervals that overlap or lie
outside their tier's range, and a missing tier.  praatio's result for the chosen tier is then
checked against the tokenizer's (same count, times within 1e-9 s, same labels), so a file
praatio misreads is an error too, never a wrong transcript; praatio's own exceptions are caught
by their types.  (praatio 6.2 drops the sign of negative times, which are refused before it;
drops a short file's last interval when the file does not end with a newline, which is added;
and cannot read short files without the blank third line or with indented lines, nor long
files with times in exponent notation: these are errors asking to re-save the file from Praat.)
Gaps between intervals (hand-edited files), before the first or after the last, are filled
with silence (``""``) and logged.  Boundaries within 1e-6 s of each other are snapped together.

Tier choice: ``tier=`` names one (exactly, else case-insensitively); otherwise the interval tier
named ``phones``, ``phone`` or ``segments`` (any case; MFA's multi-speaker form
``"<speaker> - phones"`` too, when only one speaker has one); otherwise the only interval tier.
Anything else is an error listing the tiers.

**MBROLA .pho** (:func:`read_pho`): one phone a line, ``phone duration_ms [position% pitch_hz]*``
(the pitch points, position 0-100 % of the phone and a frequency in Hz, are checked and not
kept); ``;`` starts a comment, blank lines and MBROLA's ``#`` flush lines are skipped; the phones
are SAMPA with ``_`` for silence.  The utterance runs from 0 to the sum of the durations.
"""
from __future__ import annotations

import codecs
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

from .errors import TranscriptError
from .praat import TextGridInterval, TextGridTier, parse_textgrid_structure

log = logging.getLogger(__name__)


#: boundaries closer than this (seconds) are the same boundary; larger gaps are filled
SNAP_S = 1e-6


#: tolerance of the cross-check of praatio's times against the tokenizer's
_CHECK_S = 1e-9


PHONE_TIER_NAMES = ("phones", "phone", "segments")


@dataclass(frozen=True)
class Phone:
    """One phone: its label as written, its interval in seconds and its 1-based source line."""

    label: str
    start_s: float
    end_s: float
    line: int

    @property
    def centre_s(self) -> float:
        return 0.5 * (self.start_s + self.end_s)

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True)
class Transcript:
    """An utterance: ``phones`` cover ``[xmin, xmax]`` (seconds) contiguously, in order.

    ``source`` names the file (for messages), ``tier`` the TextGrid tier read (None for .pho),
    ``format`` is ``"textgrid"`` or ``"pho"``.
    """

    phones: tuple[Phone, ...]
    xmin: float
    xmax: float
    source: str = "<transcript>"
    tier: str | None = None
    format: str = "textgrid"

    def __len__(self) -> int:
        return len(self.phones)

    @property
    def labels(self) -> list[str]:
        return [p.label for p in self.phones]


# --------------------------------------------------------------------------- decoding

def decode_text(data: bytes, name: str) -> str:
    """Decode a transcript's bytes: UTF-16 (BOM optional), UTF-8 (BOM optional), else Latin-1.

    Raises a one-line :class:`TranscriptError` with the line of the first undecodable byte of
    a file whose BOM promised UTF-8 or UTF-16.
    """
    if data.startswith(codecs.BOM_UTF8):
        encoding, body = "utf-8", data[len(codecs.BOM_UTF8):]
    elif data.startswith(codecs.BOM_UTF16_LE):
        encoding, body = "utf-16-le", data[2:]
    elif data.startswith(codecs.BOM_UTF16_BE):
        encoding, body = "utf-16-be", data[2:]
    elif b"\x00" in data[:400]:
        head = data[:400]
        even_nuls = head[0::2].count(0)
        odd_nuls = head[1::2].count(0)
        encoding, body = ("utf-16-be" if even_nuls > odd_nuls else "utf-16-le"), data
    else:
        encoding, body = "utf-8", data
    bom = body is not data
    if encoding.startswith("utf-16") and len(body) % 2:
        raise TranscriptError(
            f"{name}: truncated UTF-16 file: expected an even number of bytes"
            f"{' after the BOM' if bom else ''}, found {len(body)}")
    try:
        text = body.decode(encoding)
    except UnicodeDecodeError as e:
        if encoding == "utf-8":
            line = body[:e.start].count(b"\n") + 1
        else:
            line = body[:e.start].decode(encoding, errors="replace").count("\n") + 1
        if encoding == "utf-8" and not bom:  # Praat's Latin-1 files
            log.warning("%s: line %d: not UTF-8 (byte 0x%02x); read as ISO Latin-1, as Praat "
                        "does", name, line, body[e.start])
            text = body.decode("latin-1")
        else:
            why = "although the file starts with its byte-order mark" if bom else \
                "(a BOM-less UTF-16 file, by its NUL bytes)"
            raise TranscriptError(
                f"{name}: line {line}: not valid {encoding.upper()} (byte "
                f"0x{body[e.start]:02x}) {why}") from None
    if "\x00" in text:
        line = text[:text.index("\x00")].count("\n") + 1
        raise TranscriptError(f"{name}: line {line}: expected text, found a NUL character "
                              f"(a binary or mis-encoded file)")
    return text.lstrip("\ufeff")


def _read_bytes(path: str | os.PathLike) -> bytes:
    p = Path(path)
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise TranscriptError(f"{p}: transcript file not found") from None
    except IsADirectoryError:
        raise TranscriptError(f"{p}: expected a transcript file, found a directory") from None
    except OSError as e:
        raise TranscriptError(f"{p}: cannot read the transcript: {e.strerror}") from None


# --------------------------------------------------------------------------- tier choice

def _tier_list(tiers: list[TextGridTier]) -> str:
    return ", ".join(f"{t.name!r} ({t.cls})" for t in tiers) or "none"


def _choose_tier(tiers: list[TextGridTier], tier: str | None, name: str) -> TextGridTier:
    intervals = [t for t in tiers if t.cls == "IntervalTier"]
    if tier is not None:
        found = [t for t in tiers if t.name == tier] or \
                [t for t in tiers if t.name.casefold() == tier.casefold()]
        if len(found) != 1:
            what = "no tier" if not found else f"{len(found)} tiers"
            raise TranscriptError(f"{name}: tier={tier!r}: expected one tier of that name, found "
                                  f"{what}; its tiers are {_tier_list(tiers)}")
        if found[0].cls != "IntervalTier":
            raise TranscriptError(f"{name}: tier={tier!r}: expected an IntervalTier, found a "
                                  f"TextTier (points have no duration)")
        return found[0]
    named = [t for t in intervals if t.name.strip().casefold() in PHONE_TIER_NAMES]
    if not named:  # MFA, several speakers: "<speaker> - phones"
        named = [t for t in intervals
                 if t.name.rpartition(" - ")[2].strip().casefold() in PHONE_TIER_NAMES
                 and " - " in t.name]
    if len(named) == 1:
        return named[0]
    if len(named) > 1:
        raise TranscriptError(f"{name}: expected one phone tier, found {len(named)}: "
                              f"{_tier_list(named)}; pass tier=NAME")
    if len(intervals) == 1:
        return intervals[0]
    raise TranscriptError(f"{name}: expected an interval tier named phones, phone or segments, "
                          f"or a single interval tier; its tiers are {_tier_list(tiers)}; pass "
                          f"tier=NAME")


# --------------------------------------------------------------------------- praatio

_RESAVE = ("expected a long or short text TextGrid laid out as Praat writes it (re-save it "
           "from Praat)")


def _praatio_tier(text: str, chosen: TextGridTier, index: int, name: str) -> list[tuple]:
    try:
        from praatio.utilities import errors as praatio_errors
        from praatio.utilities import textgrid_io
    except ModuleNotFoundError:
        raise TranscriptError(f"{name}: reading TextGrids needs praatio (pip install "
                              f"praatio>=6.2), which is not installed") from None

    if not text.endswith("\n"):  # praatio drops the last short-format interval otherwise
        text += "\n"
    try:
        parsed = textgrid_io.parseTextgridStr(text, includeEmptyIntervals=True)
        tier = parsed["tiers"][index]
        entries = [(float(s), float(e), str(lab)) for s, e, lab in tier["entries"]]
    except praatio_errors.PraatioException as e:
        raise TranscriptError(f"{name}: praatio cannot parse it: {e}; {_RESAVE}") from None
    except (ValueError, IndexError, KeyError, TypeError) as e:
        raise TranscriptError(f"{name}: praatio cannot parse it ({type(e).__name__}: {e}); "
                              f"{_RESAVE}") from None
    if tier.get("name") != chosen.name:
        raise TranscriptError(f"{name}: line {chosen.line}: praatio reads tier "
                              f"{tier.get('name')!r} where the file has {chosen.name!r}; "
                              f"{_RESAVE}")
    if len(entries) != len(chosen.intervals):
        raise TranscriptError(f"{name}: line {chosen.line}: tier {chosen.name!r}: praatio reads "
                              f"{len(entries)} intervals where the file declares "
                              f"{len(chosen.intervals)}; {_RESAVE}")
    for (s, e, lab), iv in zip(entries, chosen.intervals):
        if abs(s - iv.start) > _CHECK_S or abs(e - iv.end) > _CHECK_S or lab != iv.label:
            raise TranscriptError(f"{name}: line {iv.line}: praatio reads this interval as "
                                  f"[{s:g}, {e:g}] {lab!r}, the file says [{iv.start:g}, "
                                  f"{iv.end:g}] {iv.label!r}; {_RESAVE}")
    return entries


# --------------------------------------------------------------------------- coverage checks

def _cover(intervals: list[TextGridInterval], xmin: float, xmax: float, tier: TextGridTier,
           name: str) -> list[Phone]:
    """Check order and range, fill gaps with silence; return phones covering [xmin, xmax]."""
    if not intervals:
        raise TranscriptError(f"{name}: line {tier.line}: tier {tier.name!r}: expected at least "
                              f"one interval, found none")
    if tier.xmin < xmin - SNAP_S or tier.xmax > xmax + SNAP_S:
        raise TranscriptError(f"{name}: line {tier.line}: tier {tier.name!r} spans "
                              f"[{tier.xmin:g}, {tier.xmax:g}] s, outside the TextGrid's "
                              f"[{xmin:g}, {xmax:g}] s")
    phones: list[Phone] = []
    prev_end, prev_line = xmin, tier.line
    for iv in intervals:
        if iv.end - iv.start <= SNAP_S:
            raise TranscriptError(f"{name}: line {iv.line}: interval {iv.label!r}: expected "
                                  f"xmax > xmin, found a zero-length interval at {iv.start:g} s")
        if iv.start < tier.xmin - SNAP_S or iv.end > tier.xmax + SNAP_S:
            raise TranscriptError(f"{name}: line {iv.line}: interval [{iv.start:g}, {iv.end:g}] "
                                  f"{iv.label!r} lies outside its tier's range [{tier.xmin:g}, "
                                  f"{tier.xmax:g}] s")
        start = iv.start
        if phones and start < prev_end - SNAP_S:
            raise TranscriptError(f"{name}: line {iv.line}: interval [{iv.start:g}, {iv.end:g}] "
                                  f"{iv.label!r} overlaps the previous one, which ends at "
                                  f"{prev_end:g} s (line {prev_line}); expected intervals in "
                                  f"time order without overlap")
        if start > prev_end + SNAP_S:
            log.warning("%s: line %d: gap [%g, %g] s before %r filled as silence", name, iv.line,
                        prev_end, start, iv.label)
            phones.append(Phone("", prev_end, start, iv.line))
        else:
            start = prev_end  # snap
        phones.append(Phone(iv.label, start, iv.end, iv.line))
        prev_end, prev_line = iv.end, iv.line
    if prev_end < xmax - SNAP_S:
        log.warning("%s: line %d: gap [%g, %g] s at the end filled as silence", name, prev_line,
                    prev_end, xmax)
        phones.append(Phone("", prev_end, xmax, prev_line))
    else:
        last = phones[-1]
        phones[-1] = Phone(last.label, last.start_s, xmax, last.line)
    return phones


# --------------------------------------------------------------------------- public readers

def parse_textgrid(text: str, tier: str | None = None, name: str = "<textgrid>") -> Transcript:
    """A :class:`Transcript` from a TextGrid's text (see the module docstring for the rules)."""
    xmin, xmax, tiers = parse_textgrid_structure(text, name)
    if not tiers:
        raise TranscriptError(f"{name}: expected at least one interval tier, found no tiers")
    chosen = _choose_tier(tiers, tier, name)
    _praatio_tier(text, chosen, tiers.index(chosen), name)
    phones = _cover(chosen.intervals, xmin, xmax, chosen, name)
    log.info("%s: tier %r, %d phones, %g-%g s", name, chosen.name, len(phones), xmin, xmax)
    return Transcript(tuple(phones), xmin, xmax, name, chosen.name, "textgrid")


def read_textgrid(path: str | os.PathLike, tier: str | None = None) -> Transcript:
    """Read a Praat TextGrid file (long or short text format, UTF-8 or UTF-16)."""
    data = _read_bytes(path)
    name = str(path)
    if data.startswith(b"ooBinaryFile"):
        raise TranscriptError(f"{name}: expected a text TextGrid, found a Praat binary file; "
                              f"save it from Praat as a text file")
    return parse_textgrid(decode_text(data, name), tier=tier, name=name)


def parse_pho(text: str, name: str = "<pho>") -> Transcript:
    """A :class:`Transcript` from MBROLA .pho text (see the module docstring)."""
    phones: list[Phone] = []
    total_ms = 0.0
    for lineno, raw in enumerate(text.splitlines(), 1):
        body = raw.split(";", 1)[0].strip()
        if not body or body == "#":
            continue
        fields = body.split()
        if len(fields) < 2:
            raise TranscriptError(f"{name}: line {lineno}: expected 'phone duration_ms "
                                  f"[position% pitch_hz]...', found {body!r}")
        label, dur_text, pitch = fields[0], fields[1], fields[2:]
        dur = _pho_number(dur_text, name, lineno, "the duration (ms)")
        if not dur > 0:
            raise TranscriptError(f"{name}: line {lineno}: expected the duration of {label!r} > "
                                  f"0 ms, found {dur_text}")
        if len(pitch) % 2:
            raise TranscriptError(f"{name}: line {lineno}: expected pitch points in pairs "
                                  f"(position% pitch_hz), found {len(pitch)} numbers")
        for pos_text, hz_text in zip(pitch[0::2], pitch[1::2]):
            pos = _pho_number(pos_text, name, lineno, "a pitch position (%)")
            hz = _pho_number(hz_text, name, lineno, "a pitch (Hz)")
            if not 0 <= pos <= 100:
                raise TranscriptError(f"{name}: line {lineno}: expected a pitch position in "
                                      f"[0, 100] %, found {pos_text}")
            if not hz > 0:
                raise TranscriptError(f"{name}: line {lineno}: expected a pitch > 0 Hz, found "
                                      f"{hz_text}")
        start = total_ms / 1000.0
        total_ms += dur
        phones.append(Phone(label, start, total_ms / 1000.0, lineno))
    if not phones:
        raise TranscriptError(f"{name}: expected at least one phone line 'phone duration_ms', "
                              f"found none")
    log.info("%s: %d phones, %g s", name, len(phones), total_ms / 1000.0)
    return Transcript(tuple(phones), 0.0, total_ms / 1000.0, name, None, "pho")


def _pho_number(text: str, name: str, line: int, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise TranscriptError(f"{name}: line {line}: expected {what} as a number, found "
                              f"{text!r}") from None
    if not math.isfinite(v):
        raise TranscriptError(f"{name}: line {line}: expected {what} as a finite number, found "
                              f"{text!r}")
    return v


def read_pho(path: str | os.PathLike) -> Transcript:
    """Read an MBROLA .pho file (UTF-8 with or without BOM, or UTF-16)."""
    return parse_pho(decode_text(_read_bytes(path), str(path)), name=str(path))


def read_transcript(path: str | os.PathLike, tier: str | None = None) -> Transcript:
    """Read a TextGrid (``.TextGrid``, any case) or an MBROLA ``.pho`` by its suffix; a file
    with another suffix is read as a TextGrid when it starts like one."""
    p = Path(path)
    suffix = p.suffix.casefold()
    if suffix == ".pho":
        if tier is not None:
            raise TranscriptError(f"{p}: tier={tier!r}: a .pho file has no tiers")
        return read_pho(p)
    if suffix == ".textgrid":
        return read_textgrid(p, tier)
    data = _read_bytes(p)
    if b"ooTextFile" in data[:200] or b"o\x00o\x00T\x00" in data[:400] \
            or b"\x00o\x00o\x00T" in data[:400]:
        return read_textgrid(p, tier)
    raise TranscriptError(f"{p}: expected a .TextGrid or .pho transcript, found suffix "
                          f"{p.suffix or '(none)'!r}")
