"""Tests of liptorch.speech.phonesets: ARPAbet / IPA / SAMPA to viseme classes, detection."""
from __future__ import annotations

from pathlib import Path

import pytest

from liptorch.speech import phonesets as ps
from liptorch.speech.errors import TranscriptError
from liptorch.speech.transcripts import Phone, Transcript, read_transcript

DATA = Path(__file__).parent / "data" / "speech"


def transcript(labels, source="t.TextGrid", fmt="textgrid") -> Transcript:
    phones = tuple(Phone(lab, 0.1 * k, 0.1 * (k + 1), 10 + 4 * k) for k, lab in enumerate(labels))
    return Transcript(phones, 0.0, 0.1 * len(labels), source, "phones", fmt)


# expected classes written out from the module's table (the viseme groupings it cites)
ARPABET_CASES = {
    "P": "bilabial", "b": "bilabial", "M": "bilabial", "F": "labiodental", "v": "labiodental",
    "TH": "dental", "DH": "dental", "T": "alveolar", "D": "alveolar", "N": "alveolar",
    "S": "alveolar", "Z": "alveolar", "L": "alveolar", "R": "alveolar", "SH": "postalveolar",
    "ZH": "postalveolar", "CH": "postalveolar", "JH": "postalveolar", "K": "velar", "G": "velar",
    "NG": "velar", "HH": "velar", "Y": "velar", "W": "rounded",
    "AA1": "open", "ae2": "open", "AH1": "open", "AH2": "open", "AH0": "mid", "AW1": "open",
    "AY0": "open", "UW1": "rounded", "uh0": "rounded", "OW2": "rounded", "OY1": "rounded",
    "AO1": "rounded", "IY0": "spread", "IH1": "spread", "EY2": "spread", "EH1": "mid",
    "ER0": "mid", "Er1": "mid",
}


@pytest.mark.parametrize("label, cls", sorted(ARPABET_CASES.items()))
def test_arpabet(label, cls):
    assert ps.viseme_of(label, "arpabet") == cls


IPA_CASES = {
    # as MFA's english_mfa writes them
    "tʲ": "alveolar", "ɫ": "alveolar", "aj": "open", "ɚ": "mid", "mʲ": "bilabial",
    "ɾ": "alveolar", "oʊ": "rounded", "pʰ": "bilabial", "bʲ": "bilabial", "ɐ": "open",
    "ə": "mid", "ɒ": "rounded", "ej": "spread", "aw": "open", "ow": "rounded", "ɔj": "rounded",
    "ʉː": "rounded", "ɑː": "open", "iː": "spread", "ɛː": "mid", "ç": "velar", "ɟ": "velar",
    "cʰ": "velar", "ŋ": "velar", "ɡ": "velar", "g": "velar", "ʔ": "rest", "ʃ": "postalveolar",
    "tʃ": "postalveolar", "dʒ": "postalveolar", "θ": "dental", "ð": "dental", "ɹ": "alveolar",
    "ʍ": "rounded", "j": "velar", "h": "velar", "y": "rounded", "ø": "rounded",
    # diacritics normalised away
    "ã": "open", "n̩": "alveolar", "ɫ̩": "alveolar", "t̪": "alveolar", "d̪ʲ": "alveolar",
    "ˈa": "open", "t͡ʃ": "postalveolar", "e̞": "spread", "ɪ̯": "spread", "ɔ̃ː": "rounded",
    "ə˞": "mid", "kʼ": "velar",
    # labialisation kept: rounding, except on labials
    "kʷ": "rounded", "tʷ": "rounded", "ɡʷ": "rounded", "cʷ": "rounded", "pʷ": "bilabial",
    "fʷ": "labiodental",
}


@pytest.mark.parametrize("label, cls", sorted(IPA_CASES.items()))
def test_ipa(label, cls):
    assert ps.viseme_of(label, "ipa") == cls


def test_ipa_precomposed_and_decomposed_forms_agree():
    import unicodedata

    for label in ("ã", "ɔ̃", "ẽ"):
        nfc, nfd = unicodedata.normalize("NFC", label), unicodedata.normalize("NFD", label)
        assert ps.viseme_of(nfc, "ipa") == ps.viseme_of(nfd, "ipa") is not None


SAMPA_CASES = {
    "p": "bilabial", "m": "bilabial", "f": "labiodental", "T": "dental", "D": "dental",
    "t": "alveolar", "r": "alveolar", "S": "postalveolar", "tS": "postalveolar",
    "dZ": "postalveolar", "k": "velar", "N": "velar", "h": "velar", "j": "velar", "w": "rounded",
    "i:": "spread", "I": "spread", "e": "spread", "E": "mid", "@": "mid", "3:": "mid",
    "{": "open", "A:": "open", "V": "open", "Q": "rounded", "O:": "rounded", "U": "rounded",
    "u:": "rounded", "eI": "spread", "aI": "open", "OI": "rounded", "@U": "mid", "aU": "open",
    "I@": "spread", "e@": "spread", "U@": "rounded", "?": "rest", "k_w": "rounded",
    "a~": "open", "_": "silence",
}


@pytest.mark.parametrize("label, cls", sorted(SAMPA_CASES.items()))
def test_sampa(label, cls):
    assert ps.viseme_of(label, "sampa") == cls


@pytest.mark.parametrize("label", ["", "sil", "SIL", "sp", "spn", "<sil>", "<eps>", " sp "])
def test_silence_labels(label):
    for phoneset in ps.PHONESETS:
        assert ps.viseme_of(label, phoneset) == ps.SILENCE
    assert ps.viseme_of("_", "arpabet") is None  # "_" is silence in SAMPA only


def test_files_detect_their_phone_set():
    expect = {
        "mfa_arpa_long.TextGrid": ("arpabet", ["silence", "bilabial", "open", "bilabial",
                                               "bilabial", "spread", "silence"]),
        "mfa_ipa_short.TextGrid": ("ipa", ["silence", "bilabial", "open", "dental", "mid",
                                           "alveolar", "rounded", "silence"]),
        "praat_utf16be.TextGrid": ("ipa", ["silence", "bilabial", "open", "labiodental", "mid",
                                           "silence"]),
        "hello.pho": ("sampa", ["silence", "velar", "mid", "alveolar", "mid", "silence",
                                "bilabial", "rounded", "bilabial", "silence"]),
    }
    for name, (phoneset, classes) in expect.items():
        t = read_transcript(DATA / name)
        assert ps.detect_phoneset(t) == phoneset, name
        assert ps.visemes(t) == classes, name


def test_detection_rule():
    assert ps.detect_phoneset(transcript(["b", "m", "aw", "s"])) == "arpabet"  # only shared
    assert ps.detect_phoneset(transcript(["b", "aa", "m"])) == "arpabet"  # ARPAbet-only, lower case
    assert ps.detect_phoneset(transcript(["b", "a", "m"])) == "ipa"  # ASCII but IPA-only
    assert ps.detect_phoneset(transcript(["B", "m"])) == "arpabet"  # upper case
    assert ps.detect_phoneset(transcript(["b", "ej"])) == "ipa"
    assert ps.detect_phoneset(transcript(["sil", ""])) == "arpabet"
    with pytest.raises(TranscriptError) as info:
        ps.detect_phoneset(transcript(["sil", "b", "AA1", "m", "ɑ", "sp"]))
    msg = str(info.value)
    assert "ARPAbet-only 'AA1' (line 18, 0.200 s) and IPA-only 'ɑ' (line 26, 0.400 s)" in msg
    assert "\n" not in msg
    # an explicit phone set skips the detection
    assert ps.visemes(transcript(["b", "a"]), phoneset="ipa") == ["bilabial", "open"]
    with pytest.raises(TranscriptError, match="phoneset: expected one of arpabet, ipa, sampa"):
        ps.visemes(transcript(["b"]), phoneset="timit")


def test_unknown_symbols_and_user_mappings():
    t = transcript(["sil", "B", "AA1", "X", "sp"])
    with pytest.raises(TranscriptError) as info:
        ps.visemes(t)
    msg = str(info.value)
    assert "t.TextGrid: line 22: unknown arpabet phone 'X' at 0.300-0.400 s" in msg
    assert "mapping={'X': CLASS}" in msg and "\n" not in msg
    assert ps.visemes(t, mapping={"X": "velar"})[3] == "velar"
    # the mapping is consulted first, so it can override the table
    assert ps.visemes(t, mapping={"B": "rest", "X": "mid"})[1:4] == ["rest", "open", "mid"]
    # an IPA mapping also matches the normalised form (ʘː -> ʘ, a click no table has)
    ipa = transcript(["ʘ", "ʘː"])
    with pytest.raises(TranscriptError, match="unknown ipa phone 'ʘ'"):
        ps.visemes(ipa, phoneset="ipa")
    assert ps.visemes(ipa, phoneset="ipa", mapping={"ʘ": "bilabial"}) == ["bilabial"] * 2
    with pytest.raises(TranscriptError, match="mapping: expected {phone: class}.*'X': 'lips'"):
        ps.visemes(t, mapping={"X": "lips"})


def test_class_indices():
    assert ps.class_indices(["bilabial", "silence"]) == [0, len(ps.CLASSES) - 1]
    with pytest.raises(TranscriptError, match=r"classes\[1\]: expected one of .* found 'lips'"):
        ps.class_indices(["bilabial", "lips"])


# the phone inventories of MFA's english_mfa (IPA) and english_us_arpa (ARPAbet) models
MFA_IPA = ("a aj aw aː b bʲ c cʰ cʷ d dʒ dʲ d̪ e ej eː f fʲ fʷ h i iː j k kʰ kʷ l m mʲ m̩ n n̩ o ow "
           "oː p pʰ pʲ pʷ s t tʃ tʰ tʲ tʷ t̪ u uː v vʲ vʷ w z æ ç ð ŋ ɐ ɑ ɑː ɒ ɒː ɔ ɔj ə əw ɚ ɛ ɛː "
           "ɜ ɜː ɝ ɟ ɟʷ ɡ ɡʷ ɪ ɫ ɫ̩ ɲ ɹ ɾ ɾʲ ɾ̃ ʃ ʉ ʉː ʊ ʎ ʒ ʔ θ spn sil").split()
MFA_ARPA = ("AA0 AA1 AA2 AE0 AE1 AE2 AH0 AH1 AH2 AO0 AO1 AO2 AW0 AW1 AW2 AY0 AY1 AY2 B CH D DH "
            "EH0 EH1 EH2 ER0 ER1 ER2 EY0 EY1 EY2 F G HH IH0 IH1 IH2 IY0 IY1 IY2 JH K L M N NG OW0 "
            "OW1 OW2 OY0 OY1 OY2 P R S SH T TH UH0 UH1 UH2 UW0 UW1 UW2 V W Y Z ZH spn sil").split()


@pytest.mark.parametrize("inventory, phoneset", [(MFA_IPA, "ipa"), (MFA_ARPA, "arpabet")])
def test_mfa_inventories_are_detected_and_fully_classified(inventory, phoneset):
    t = transcript(inventory)
    assert ps.detect_phoneset(t) == phoneset
    classes = ps.visemes(t)
    assert all(c in ps.CLASSES for c in classes)
    by_label = dict(zip(inventory, classes))
    assert by_label["spn"] == by_label["sil"] == ps.SILENCE
    # every class but rest has a member in each inventory; rest is ʔ (ARPAbet Q, not in MFA's)
    assert set(classes) >= set(ps.CLASSES) - {"rest"}
