"""The realistic speech inputs of tests/data/speech (written by make_realistic_inputs.py: MFA-style
TextGrids in ARPAbet and IPA, long and short formats, UTF-8 with and without a BOM, UTF-16 with a
BOM, CRLF lines; a Live Link Face capture) are read as a real aligner's and a real phone's files
are: the expected phones, phone sets, lengths and sealed frames, stated here as literals read off
the files by hand (not by the readers under test)."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from liptorch.motion.arkit import arkit_seal_frames, load_arkit_csv
from liptorch.speech import detect_phoneset, read_transcript, viseme_classes as visemes

DATA = Path(__file__).parent / "data" / "speech"

# file, phone set, phones read, xmax, the first four labels, the second phone's [start, end]
FILES = [
    ("mfa_bob_mom_arpa_long.TextGrid", "arpabet", 32, 4.3373, ["", "B", "AA1", "B"], (0.43, 0.5)),
    ("mfa_move_map_ipa_short_utf16.TextGrid", "ipa", 33, 4.1918, ["", "m", "ʉː", "v"],
     (0.51, 0.57)),
    ("mfa_warm_coat_ipa_long_utf8bom.TextGrid", "ipa", 39, 4.8451, ["", "b", "ɪ", "ɫ"],
     (0.4, 0.48)),
    ("mfa_pam_moon_arpa_short_crlf.TextGrid", "arpabet", 32, 3.6366, ["sil", "P", "AE1", "M"],
     (0.44, 0.51)),
    ("mfa_harvard_list1_27s.TextGrid", "arpabet", 267, 26.9972, ["", "DH", "AH0", "B"],
     (0.36, 0.4)),
]


@pytest.mark.parametrize("name,phoneset,count,xmax,first,second", FILES)
def test_realistic_textgrids(name, phoneset, count, xmax, first, second):
    t = read_transcript(DATA / name)
    assert t.tier == "phones"
    assert detect_phoneset(t) == phoneset
    assert len(t) == count and t.xmax == pytest.approx(xmax, abs=1e-9)
    assert t.labels[:4] == first
    assert (t.phones[1].start_s, t.phones[1].end_s) == pytest.approx(second, abs=1e-9)
    classes = visemes(t)                                   # no unknown phone
    speech = [p for p, c in zip(t.phones, classes) if c != "silence"]
    rate = len(speech) / sum(p.duration_s for p in speech)
    assert 9.5 <= rate <= 13.0                             # like real speech: ~12 phones/s
    assert "bilabial" in classes and "open" in classes and "rounded" in classes
    # a pause of 400 ms or more, as the acceptance's silence criterion needs
    assert max(p.duration_s for p, c in zip(t.phones, classes) if c == "silence") >= 0.4


def test_realistic_textgrid_quirks_are_kept():
    # MFA's spn (an out-of-vocabulary word) and sp / sil pauses are silence; the empty
    # intervals survive
    warm = read_transcript(DATA / "mfa_warm_coat_ipa_long_utf8bom.TextGrid")
    assert "spn" in warm.labels and "ʔ" in warm.labels
    assert visemes(warm)[warm.labels.index("spn")] == "silence"
    pam = read_transcript(DATA / "mfa_pam_moon_arpa_short_crlf.TextGrid")
    assert pam.labels.count("sp") == 1 and pam.labels[-1] == ""
    harvard = read_transcript(DATA / "mfa_harvard_list1_27s.TextGrid")
    assert harvard.labels.count("") == 10 and harvard.labels.count("sil") == 1
    assert harvard.labels.count("sp") == 1


def test_realistic_live_link_capture():
    path = DATA / "livelink_capture_328.csv"
    with path.open(newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert header[:2] == ["Timecode", "BlendShapeCount"] and len(header) == 2 + 52 + 9
    assert len(body) == 328 and {r[1] for r in body} == {"61"}
    jaw = np.array([float(r[header.index("JawOpen")]) for r in body])
    close = np.array([float(r[header.index("MouthClose")]) for r in body])
    sealed = (close >= 0.9 * jaw) & (jaw > 0.03)           # ARKit: lips sealed
    assert sealed.sum() == 190
    # the resting values of a real capture: many mouth channels at 0.05-0.3 in the first frame
    first = {n: float(v) for n, v in zip(header[2:54], body[0][2:54])}
    resting = [n for n, v in first.items() if n.startswith("Mouth") and 0.05 <= v <= 0.3]
    assert len(resting) >= 10
    weights, names, fps, time = load_arkit_csv(path)
    assert weights.shape == (328, 52) and fps == 60
    # one dropped frame: 328 rows over 329 frame times, sub-frames of a few thousandths
    assert time[-1] == pytest.approx(328 / 60, abs=0.01 / 60)
    assert (arkit_seal_frames(weights, names) == sealed).all()
