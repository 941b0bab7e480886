"""Words to align: the text normalised as a user types it, and their pronunciations.

:func:`normalise_words` turns ``Don't break the glass!`` into ``["don't", "break", "the",
"glass"]``: Unicode compatibility forms folded (curly quotes become ``'``), lower case,
punctuation and dashes between words dropped, apostrophes and hyphens inside words kept
(``don't``, ``x-ray``); digits are refused (a number is said in words the aligner cannot guess:
``1984`` is "nineteen eighty-four" or "one thousand nine hundred …").

:class:`Lexicon` finds each word's pronunciation: first in the user's extra dictionary
(:func:`read_dictionary`: CMUdict lines ``word PH PH …``, ARPAbet phones with or without stress
digits, ``word(2)`` for another pronunciation; MFA's probability columns after the word are
skipped), then in the CMU dictionary PocketSphinx ships (no stress digits); a hyphenated word in
neither is the concatenation of its parts when every part is found. Words found nowhere are one
:class:`~liptorch.speech.errors.AlignmentError` naming every one and how to add them.
"""
from __future__ import annotations

import os
import re
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path

from .errors import AlignmentError

#: the phones of PocketSphinx's US English model (ARPAbet without stress) and its silence
MODEL_PHONES = frozenset(
    "AA AE AH AO AW AY B CH D DH EH ER EY F G HH IH IY JH K L M N NG OW OY P R S SH T TH UH UW "
    "V W Y Z ZH".split())
SILENCE_PHONE = "SIL"

_APOSTROPHES = str.maketrans({"\u2019": "'", "\u2018": "'", "\u02bc": "'", "`": "'",
                              "\u2010": "-", "\u2011": "-"})
_TOKEN = re.compile(r"[\w'\-]+")
_VARIANT = re.compile(r"^(.*)\((\d+)\)$")


def normalise_words(text: str, arg: str = "text") -> list[str]:
    """The words of ``text`` as the aligner looks them up (see the module doc)."""
    if not isinstance(text, str):
        raise AlignmentError(f"{arg}: expected a string of words, got {type(text).__name__}")
    folded = unicodedata.normalize("NFKC", text).translate(_APOSTROPHES).lower()
    words, numbers = [], []
    for token in _TOKEN.findall(folded):
        token = token.replace("_", " ")
        for part in token.split():
            if any(ch.isdigit() for ch in part):
                numbers.append(part)
                continue
            word = part.strip("'-")
            if word:
                words.append(re.sub(r"-{2,}", "-", word))
    if numbers:
        shown = ", ".join(repr(n) for n in dict.fromkeys(numbers))
        raise AlignmentError(f"{arg}: expected words, got the number{'s' if len(numbers) > 1 else ''}"
                             f" {shown} (write numbers as they are said, e.g. 'forty-two')")
    if not words:
        raise AlignmentError(f"{arg}: expected at least one word, got {text!r}")
    return words


def strip_stress(phone: str) -> str:
    """``AH0`` → ``AH`` (ARPAbet stress digits removed)."""
    return phone.rstrip("012")


@dataclass(frozen=True)
class Entry:
    """One pronunciation: ``word`` (lower case, without a variant suffix), ``phones`` as written
    (ARPAbet, stress digits kept where given)."""

    word: str
    phones: tuple[str, ...]

    @property
    def bare(self) -> tuple[str, ...]:
        return tuple(strip_stress(p) for p in self.phones)


def _parse_line(line: str, name: str, number: int) -> Entry | None:
    text = line.split("#", 1)[0].strip() if not line.startswith(";;;") else ""
    if not text:
        return None
    fields_ = text.split()
    word = fields_[0].lower()
    m = _VARIANT.match(word)
    if m:
        word = m.group(1)
    phones = [f for f in fields_[1:] if not _is_number(f)]
    if not phones:
        raise AlignmentError(f"dictionary: {name} line {number}: expected 'word PH PH ...' "
                             f"(ARPAbet), got {line.strip()!r}")
    phones = [p.upper() for p in phones]
    bad = [p for p in phones if strip_stress(p) not in MODEL_PHONES]
    if bad:
        raise AlignmentError(f"dictionary: {name} line {number}: expected ARPAbet phones (e.g. "
                             f"'yknow Y AH1 N OW0'), got {', '.join(map(repr, bad))} in "
                             f"{line.strip()!r}")
    return Entry(word, tuple(phones))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_dictionary(path: str | os.PathLike) -> list[Entry]:
    """CMUdict-style lines of ``path`` → entries in file order (see the module doc)."""
    p = Path(path)
    if not p.is_file():
        raise AlignmentError(f"dictionary: expected an existing CMUdict-style file, got {str(path)!r}")
    try:
        text = p.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise AlignmentError(f"dictionary: expected UTF-8 text, got {str(path)!r} ({exc})") from None
    entries = [_parse_line(line, str(path), i) for i, line in enumerate(text.splitlines(), 1)]
    entries = [e for e in entries if e is not None]
    if not entries:
        raise AlignmentError(f"dictionary: expected at least one 'word PH PH ...' line, got none "
                             f"in {str(path)!r}")
    return entries


@dataclass
class Lexicon:
    """Pronunciations for a decoder: ``builtin(word)`` → bare phones or None (the shipped CMU
    dictionary, through the decoder's ``lookup_word``), ``extra`` entries (the user's)."""

    builtin: object
    extra: list[Entry] = field(default_factory=list)

    def pronunciations(self, word: str) -> list[Entry]:
        """Every pronunciation of ``word``: the extra dictionary's (in file order) if it has
        any, else the shipped one, else a hyphenated word's parts joined; [] when none."""
        mine = [e for e in self.extra if e.word == word]
        if mine:
            return mine
        found = self.builtin(word)
        if found:
            return [Entry(word, tuple(found.split()))]
        if "-" in word:
            parts = [self.pronunciations(p) for p in word.split("-") if p]
            if parts and all(parts):
                return [Entry(word, tuple(ph for part in parts for ph in part[0].phones))]
        return []

    def check(self, words: list[str]) -> dict[str, list[Entry]]:
        """word → its pronunciations, for every distinct word; one AlignmentError naming every
        word without one (and how to add it)."""
        out = {w: self.pronunciations(w) for w in dict.fromkeys(words)}
        missing = [w for w, p in out.items() if not p]
        if missing:
            raise AlignmentError(
                f"text: {len(missing)} word{'s are' if len(missing) > 1 else ' is'} not in the "
                f"dictionary: {', '.join(missing)}; add a CMUdict line for "
                f"{'each' if len(missing) > 1 else 'it'} (word and ARPAbet phones, e.g. "
                f"'yknow Y AH N OW') to a file and give it with --dictionary")
        return out


def stressed_labels(entries: list[Entry], recognised: list[str]) -> list[str]:
    """The labels of a word's recognised phones (bare ARPAbet, as PocketSphinx writes them):
    with the stress digits of the first pronunciation whose bare phones are the recognised
    ones, else the recognised phones as they are."""
    for e in entries:
        if list(e.bare) == list(recognised):
            return list(e.phones)
    return list(recognised)


__all__ = ["Entry", "Lexicon", "MODEL_PHONES", "SILENCE_PHONE", "normalise_words",
           "read_dictionary", "stressed_labels", "strip_stress"]
