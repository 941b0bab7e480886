"""Phone sets (ARPAbet, IPA as MFA writes it, SAMPA) and their viseme classes.

Every phone maps to one of the lip-posture classes :data:`VISEMES`, or to :data:`SILENCE`:

============  =============================================  ============================
class         ARPAbet (CMU; stress digits stripped)          IPA / SAMPA (examples)
============  =============================================  ============================
bilabial      P B M EM                                       p b m ʙ  / p b m
labiodental   F V                                            f v ʋ ɱ ɸ β  / f v F P B
rounded       UW UH OW OY AO UX W WH                         u ʊ o ɔ ɒ y ø œ ɵ ʉ w ʍ ɥ, Cʷ
                                                             / u U o O Q y 2 9 Y } w H
open          AA AE AW AY, AH with stress 1/2 or none         a ɑ æ ɐ ʌ ɶ  / a A { V 6
mid           EH ER AX AXR AXH, AH0                          ə ɚ ɛ ɜ ɝ ɘ ɤ  / E @ 3
spread        IY IH EY IX                                    i ɪ e ɨ ɯ  / i I e 1 M
dental        TH DH                                          θ ð  / T D
alveolar      T D N S Z L R DX NX EL EN                      t d n s z l ɫ ɾ ɹ r ɬ ɮ ʈ ɖ ɳ ɭ ɽ
                                                             ts dz / t d n s z l r 4 5 r\\
postalveolar  SH ZH CH JH                                    ʃ ʒ tʃ dʒ ʂ ʐ ɕ ʑ tɕ dʑ  / S Z tS dZ
velar         K G NG HH Y                                    k ɡ ŋ x ɣ q ɢ ɴ χ ʁ ʀ c ɟ ç ʝ j ɲ ʎ
                                                             ɰ h ɦ ħ ʕ  / k g N x G h j C J R
rest          Q (glottal stop)                               ʔ  / ?
silence       sil sp spn "" <sil> <eps> (any case)           the same; SAMPA ``_``
============  =============================================  ============================

Sources.  The consonant groups are the standard English viseme groupings of audio-visual
speech research, which agree on the lip-visible places {p b m}, {f v}, {θ ð} and
{ʃ ʒ tʃ dʒ} and on grouping the tongue-tip sounds {t d n s z l r} and the back sounds
{k g ŋ h j} (Jeffers & Barley 1971, *Speechreading (Lipreading)*; Lucey, Martin & Sridharan
2004, "Confusability of phonemes grouped according to their viseme classes in noisy
environments", SST 2004; Cappelletta & Harte 2012, "Phoneme-to-viseme mapping for visual
speech recognition", ICPRAM 2012, which compares the published maps).  Those maps group the
vowels in several ways; the four vowel classes here are by visible lip posture only, our
reading of them: rounded (and protruded), open (wide jaw and lip opening), spread, and mid
(neutral, schwa-like).  Choices made here where the sources differ or are silent:

- **AH** is ʌ when stressed (open) and ə when unstressed (``AH0``, mid); an AH with no digit
  is taken as the stressed quality ʌ (ARPAbet's schwa is ``AX``).  IPA ``ʌ`` and SAMPA ``V``
  are open for the same reason.
- **R / ɹ** is alveolar (as in the groupings above) although English /r/ is often rounded.
- Palatal, uvular and glottal fricatives/approximants (ç j ʝ ɲ ʎ χ ʁ h ɦ ...) join the velar
  class (no lip target of their own); the glottal stop ʔ is **rest** (relaxed lips).
- **ɸ β** (bilabial fricatives: lips narrowed, never sealed) and **ɱ** are labiodental, the
  nearest class without a seal; a diphthong takes the class of its first vowel (``aj`` open,
  ``oʊ`` rounded, ``eɪ`` and MFA's ``ej`` spread: a vowel followed by vowels or the
  glides j w ɥ).

IPA normalisation (:func:`normalise_ipa`) removes marks that do not change the lip posture:
length ``ː ˑ``, stress ``ˈ ˌ``, tie bars, secondary articulations ``ʲ ˠ ˤ``, aspiration
``ʰ ʱ``, nasalisation, syllabicity, dental/apical/laminal, voicing, release, rhoticity,
advanced/retracted/raised/lowered/centralised marks; labialisation ``ʷ`` (and ``ᶣ``) is kept as
rounding: a labialised consonant (``kʷ``, ``tʷ``) is **rounded**, except labials (``pʷ`` stays
bilabial, ``fʷ`` labiodental).

**Phone-set detection** (:func:`detect_phoneset`), per transcript, over its non-silence labels:
a label is ARPAbet evidence when it has a stress digit, an upper-case ASCII letter, or is an
ARPAbet symbol that is not also an IPA one (``aa``, ``hh``, ``ng``, ``sh``, ...); it is IPA
evidence when it has a non-ASCII character or is an ASCII IPA symbol that is not ARPAbet
(``a``, ``e``, ``i``, ``o``, ``u``, ``j``, ``aj``, ``ej``).  A transcript with evidence of both
is an error naming one label of each; one with neither (only shared symbols such as ``b``,
``m``, ``aw``, ``ow``) is ARPAbet.  .pho files are SAMPA.  ``phoneset=`` overrides the detection.

An unknown symbol is a one-line :class:`TranscriptError` naming it, its time and its line,
unless ``mapping={label: class}`` maps it (a user mapping is looked up first, with the label as
written, then after normalisation, so it can also override the tables).
"""
from __future__ import annotations

import unicodedata
from typing import Mapping, Sequence

from .errors import TranscriptError
from .transcripts import Transcript

VISEMES = ("bilabial", "labiodental", "rounded", "open", "mid", "spread", "dental", "alveolar",
           "postalveolar", "velar", "rest")
SILENCE = "silence"
#: every class a phone can have, in a fixed order (class indices refer to it)
CLASSES = VISEMES + (SILENCE,)
PHONESETS = ("arpabet", "ipa", "sampa")

SILENCE_LABELS = frozenset({"", "sil", "sp", "spn", "<sil>", "<eps>"})


def _table(groups: dict[str, str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for cls, symbols in groups.items():
        for s in symbols.split():
            out[s] = cls
    return out


ARPABET = _table({
    "bilabial": "p b m em",
    "labiodental": "f v",
    "rounded": "uw uh ow oy ao ux w wh",
    "open": "aa ae aw ay ah",          # ah: stressed / unmarked; ah0 is handled below
    "mid": "eh er ax axr axh",
    "spread": "iy ih ey ix",
    "dental": "th dh",
    "alveolar": "t d n s z l r dx nx el en",
    "postalveolar": "sh zh ch jh",
    "velar": "k g ng hh y",
    "rest": "q",
})

IPA = _table({
    "bilabial": "p b m ʙ",
    "labiodental": "f v ʋ ɱ ɸ β",
    "rounded": "u ʊ o ɔ ɒ y ø œ ɵ ʉ ʏ ɞ w ʍ ɥ",
    "open": "a ɑ æ ɐ ʌ ɶ ä",
    "mid": "ə ɚ ɛ ɜ ɝ ɘ ɤ",
    "spread": "i ɪ e ɨ ɯ",
    "dental": "θ ð",
    "alveolar": "t d n s z l ɫ ɾ ɹ r ɬ ɮ ɺ ʈ ɖ ɳ ɭ ɽ ɻ ts dz",
    "postalveolar": "ʃ ʒ tʃ dʒ ʂ ʐ ɕ ʑ tɕ dʑ tʂ dʐ",
    "velar": "k ɡ g ŋ x ɣ q ɢ ɴ χ ʁ ʀ c ɟ ç ʝ j ɲ ʎ ɰ h ɦ ħ ʕ",
    "rest": "ʔ",
})

SAMPA = _table({
    "bilabial": "p b m",
    "labiodental": "f v F P B",
    "rounded": "u U o O Q y 2 9 Y } 8 w H",
    "open": "a A { V 6 &",
    "mid": "E @ 3 @`",
    "spread": "i I e 1 M",
    "dental": "T D",
    "alveolar": "t d n s z l r 4 5 r\\ ts dz",
    "postalveolar": "S Z tS dZ s` z` s\\ z\\",
    "velar": "k g N x G h j C J R X q L jj h\\ ?\\",
    "rest": "?",
})

_VOWEL_CLASSES = {"rounded", "open", "mid", "spread"}
_IPA_VOWELS = {k for k, v in IPA.items() if v in _VOWEL_CLASSES} - {"w", "ʍ", "ɥ"}
_SAMPA_VOWELS = {k for k, v in SAMPA.items() if v in _VOWEL_CLASSES} - {"w", "H"}

# marks normalised away (they do not change the lip posture); ʷ/ᶣ are handled separately
_STRIP = set(
    "ːˑˈˌ"  # length, stress
    "ʲˠˤʰʱ˞ʼ"  # palatalised, velarised, pharyngealised, aspirated, rhotic, ejective
    "ⁿˡ"  # nasal/lateral release
)
_STRIP_COMBINING = {
    "\u0303",  # nasalised ̃
    "\u0329", "\u030d",  # syllabic ̩ ̍
    "\u032a", "\u033a", "\u033b",  # dental ̪, apical ̺, laminal ̻
    "\u0325", "\u030a", "\u032c",  # voiceless ̥ ̊, voiced ̬
    "\u031a",  # no audible release ̚
    "\u032f", "\u0311",  # non-syllabic ̯ ̑
    "\u031d", "\u031e", "\u031f", "\u0320",  # raised, lowered, advanced, retracted
    "\u0308", "\u033d",  # centralised ̈, mid-centralised ̽
    "\u0361", "\u035c",  # tie bars
    "\u0318", "\u0319",  # ATR / RTR
    "\u0334",  # velarised/pharyngealised ̴
    "\u0306",  # extra-short ̆
    "\u0324", "\u0330",  # breathy, creaky
}
_LABIALISED = {"ʷ", "ᶣ"}
_GLIDES = {"j", "w", "ɥ", "ɰ"}  # off-glides of diphthongs as MFA writes them (aj, ej, ow)


def normalise_ipa(label: str) -> tuple[str, bool]:
    """``(base, labialised)``: the label without marks that do not change the viseme (NFD,
    then NFC), and whether it carried labialisation (``ʷ``/``ᶣ``)."""
    decomposed = unicodedata.normalize("NFD", label.strip())
    labial = any(ch in _LABIALISED for ch in decomposed)
    kept = [ch for ch in decomposed
            if ch not in _STRIP and ch not in _STRIP_COMBINING and ch not in _LABIALISED]
    base = unicodedata.normalize("NFC", "".join(kept)).replace("g", "ɡ")
    return base, labial


def strip_stress(label: str) -> str:
    """An ARPAbet label lower-cased with its stress digit (0/1/2) removed."""
    s = label.strip().casefold()
    return s[:-1] if s[-1:] in ("0", "1", "2") else s


def is_silence(label: str, phoneset: str | None = None) -> bool:
    s = label.strip()
    if phoneset == "sampa" and s == "_":
        return True
    return s.casefold() in SILENCE_LABELS


def _arpabet_class(label: str) -> str | None:
    s = label.strip().casefold()
    if s == "ah0":
        return "mid"
    return ARPABET.get(strip_stress(s))


def _ipa_class(label: str) -> str | None:
    base, labial = normalise_ipa(label)
    cls = IPA.get(base) or IPA.get(base.replace("ɡ", "g"))
    if cls is None and len(base) > 1 and base[0] in _IPA_VOWELS and all(
            ch in _IPA_VOWELS or ch in _GLIDES for ch in base[1:]):
        cls = IPA[base[0]]  # a diphthong (aj, ow, ɔɪ, ɪə): its first vowel
    if cls is not None and labial and cls not in ("bilabial", "labiodental"):
        cls = "rounded"
    return cls


def _sampa_class(label: str) -> str | None:
    s = label.strip()
    labial = s.endswith("_w") or s.endswith("^w")
    if labial:
        s = s[:-2]
    s = s.replace(":", "").replace('"', "").replace("%", "").replace("~", "").replace("_h", "")
    s = s.replace("'", "").replace("=", "")
    cls = SAMPA.get(s)
    if cls is None:
        # a diphthong (eI, aU, @U, OI, I@): the class of its first vowel (SAMPA vowels are one
        # symbol, or two like 3` / @`)
        for n in (2, 1):
            first, rest = s[:n], s[n:]
            if rest and first in _SAMPA_VOWELS and (
                    rest in _SAMPA_VOWELS or all(ch in _SAMPA_VOWELS for ch in rest)):
                cls = SAMPA[first]
                break
    if cls is not None and labial and cls not in ("bilabial", "labiodental"):
        cls = "rounded"
    return cls


_CLASSIFIERS = {"arpabet": _arpabet_class, "ipa": _ipa_class, "sampa": _sampa_class}


def viseme_of(label: str, phoneset: str, mapping: Mapping[str, str] | None = None) -> str | None:
    """The class of one label in ``phoneset`` (``SILENCE`` for silence), or None if unknown."""
    if mapping:
        if label in mapping:
            return mapping[label]
        if label.strip() in mapping:
            return mapping[label.strip()]
    if is_silence(label, phoneset):
        return SILENCE
    if phoneset not in _CLASSIFIERS:
        raise TranscriptError(f"phoneset: expected one of {', '.join(PHONESETS)}, found "
                              f"{phoneset!r}")
    cls = _CLASSIFIERS[phoneset](label)
    if cls is None and mapping:
        norm = normalise_ipa(label)[0] if phoneset == "ipa" else (
            strip_stress(label) if phoneset == "arpabet" else label.strip())
        cls = mapping.get(norm)
    return cls


# ARPAbet symbols that MFA's IPA phone sets also use: no evidence either way
_SHARED = {s for s in ARPABET if s in IPA} | {"aw", "ow"}
_ARPABET_ONLY = set(ARPABET) - _SHARED
_IPA_ASCII_ONLY = {s for s in IPA if s.isascii() and s not in ARPABET}


def _evidence(label: str) -> str | None:
    s = label.strip()
    if not s.isascii():
        return "ipa"
    if s[-1:] in ("0", "1", "2") or any("A" <= ch <= "Z" for ch in s):
        return "arpabet"
    low = s.casefold()
    if low in _ARPABET_ONLY:
        return "arpabet"
    if low in _IPA_ASCII_ONLY or (low not in ARPABET and _ipa_class(low) is not None):
        return "ipa"
    return None


def detect_phoneset(transcript: Transcript) -> str:
    """``"arpabet"``, ``"ipa"`` or ``"sampa"`` (see the module docstring for the rule)."""
    if transcript.format == "pho":
        return "sampa"
    first: dict[str, object] = {}
    for p in transcript.phones:
        if is_silence(p.label):
            continue
        ev = _evidence(p.label)
        if ev is not None and ev not in first:
            first[ev] = p
    if len(first) == 2:
        a, i = first["arpabet"], first["ipa"]
        raise TranscriptError(
            f"{transcript.source}: expected one phone set, found ARPAbet-only {a.label!r} "
            f"(line {a.line}, {a.start_s:.3f} s) and IPA-only {i.label!r} (line {i.line}, "
            f"{i.start_s:.3f} s); pass phoneset=")
    return next(iter(first), "arpabet")


def check_mapping(mapping: Mapping[str, str] | None) -> None:
    if mapping is None:
        return
    for k, v in mapping.items():
        if not isinstance(k, str) or v not in CLASSES:
            raise TranscriptError(f"mapping: expected {{phone: class}} with a class among "
                                  f"{', '.join(CLASSES)}, found {k!r}: {v!r}")


def viseme_classes(transcript: Transcript, phoneset: str | None = None,
                   mapping: Mapping[str, str] | None = None) -> list[str]:
    """The class of every phone of ``transcript`` (one of :data:`CLASSES`).

    ``phoneset`` None detects it; ``mapping`` ``{label: class}`` adds or overrides symbols.
    An unknown symbol is a :class:`TranscriptError` naming it, its time and its line.
    """
    check_mapping(mapping)
    if phoneset is None:
        phoneset = detect_phoneset(transcript)
    elif phoneset not in PHONESETS:
        raise TranscriptError(f"phoneset: expected one of {', '.join(PHONESETS)} or None, found "
                              f"{phoneset!r}")
    out: list[str] = []
    for p in transcript.phones:
        cls = viseme_of(p.label, phoneset, mapping)
        if cls is None:
            raise TranscriptError(
                f"{transcript.source}: line {p.line}: unknown {phoneset} phone {p.label!r} at "
                f"{p.start_s:.3f}-{p.end_s:.3f} s; map it with mapping={{{p.label!r}: CLASS}}, "
                f"CLASS one of {', '.join(CLASSES)}")
        out.append(cls)
    return out


def class_indices(classes: Sequence[str]) -> list[int]:
    """Indices into :data:`CLASSES` of class names (a one-line error for an unknown name)."""
    out = []
    for k, c in enumerate(classes):
        try:
            out.append(CLASSES.index(c))
        except ValueError:
            raise TranscriptError(f"classes[{k}]: expected one of {', '.join(CLASSES)}, found "
                                  f"{c!r}") from None
    return out


# the name this function had first; the speech package exports it as ``viseme_classes`` only,
# since ``liptorch.speech.visemes`` is a module (an attribute of the package once imported)
visemes = viseme_classes
