"""How ``bob_espeak.wav`` and ``bob_espeak.TextGrid`` were made (not run by the tests; needs
``apt-get install espeak-ng``, which CI does not have, so both files are committed).

    .venv/bin/python tests/data/align/make_espeak_token.py

eSpeak NG 1.51 (voice ``en-us``, default rate) says the sentence below through its C library
(``libespeak-ng.so.1``, synchronous mode, phoneme events on); the samples (22 050 Hz) are
resampled to 16 kHz mono 16-bit. The reference alignment is eSpeak NG's own phoneme events
(their audio position, ms), checked by hand against the waveform and corrected where eSpeak's
event is not where a forced aligner (MFA's convention) puts the boundary:

* a stop or affricate (``p t k b d g tS dZ``) starts at its closure, the run of digital silence
  eSpeak writes before the burst, not at the burst where its event is (``p`` of "map",
  ``t`` of "boat", ``tS`` of "fetch", ``d`` of "and"); voiced stops without a silent closure
  keep their event;
* the pause (``_:``) after "boat" and the end of the file are silences (empty intervals);
* eSpeak's 12 ms ``l`` at the end of "will" (its event comes right before "fetch": eSpeak
  colours the vowel instead) is kept as eSpeak wrote it.

The phones are mapped to ARPAbet as the CMU dictionary spells the words (``and`` as its second
pronunciation AE N D, the one eSpeak says).
"""
from __future__ import annotations

import ctypes
import sys
from math import gcd
from pathlib import Path

import numpy as np

TEXT = "Bob will fetch the map from the boat, and we may buy five fish."
WORDS = ["bob", "will", "fetch", "the", "map", "from", "the", "boat", "and", "we", "may", "buy",
         "five", "fish"]
ARPABET = {"b": "B", "0": "AA", "w": "W", "I": "IH", "l": "L", "f": "F", "E": "EH", "tS": "CH",
           "D": "DH", "@2": "AH", "m": "M", "a": "AE", "p": "P", "r": "R", "V": "AH", "oU": "OW",
           "t": "T", "n": "N", "d": "D", "i:": "IY", "eI": "EY", "aI": "AY", "v": "V",
           "S": "SH"}
#: phones per word in eSpeak's order (bob = B AA B, will = W IH L, ...)
PHONES_PER_WORD = [3, 3, 3, 2, 3, 4, 2, 3, 3, 2, 2, 2, 3, 3]
STOPS = {"p", "t", "k", "b", "d", "g", "tS", "dZ"}
HERE = Path(__file__).resolve().parent


class _Id(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]


class _Event(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint),
                ("text_position", ctypes.c_int), ("length", ctypes.c_int),
                ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", _Id)]


def synthesise(text: str):
    """→ (samples int16 at the returned rate, [(kind, ms, name)]) from libespeak-ng."""
    lib = ctypes.CDLL("libespeak-ng.so.1")
    proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int,
                             ctypes.POINTER(_Event))
    chunks, events = [], []

    def callback(wav, n, ev):
        if n > 0:
            chunks.append(np.ctypeslib.as_array(wav, (n,)).copy())
        i = 0
        while ev[i].type != 0:  # espeakEVENT_LIST_TERMINATED
            if ev[i].type == 7:  # espeakEVENT_PHONEME
                events.append((ev[i].audio_position, ev[i].id.string.decode()))
            i += 1
        return 0

    keep = proto(callback)
    rate = lib.espeak_Initialize(2, 0, None, 1)  # synchronous, phoneme events
    lib.espeak_SetSynthCallback(keep)
    lib.espeak_SetVoiceByName(b"en-us")
    data = text.encode()
    lib.espeak_Synth(data, len(data) + 1, 0, 1, 0, 0, None, None)
    lib.espeak_Synchronize()
    return np.concatenate(chunks), rate, events


def closure_start(x: np.ndarray, rate: int, t: float) -> float:
    """The start of the run of exact zeros (≥ 3 ms) ending within 30 ms before t, else t."""
    k = int(round(t * rate))
    lo = max(k - int(0.03 * rate), 0)
    zero = np.flatnonzero(x[lo:k] == 0)
    if len(zero) < int(0.003 * rate):
        return t
    end = lo + zero[-1]
    start = end
    while start > 0 and x[start - 1] == 0:
        start -= 1
    return start / rate if end - start >= int(0.003 * rate) else t


def reference(x, rate, events):
    """[(ARPAbet or "", start, end)] phones and [(word, start, end)] words."""
    phones = []
    for i, (ms, name) in enumerate(events):
        start = ms / 1000.0
        end = events[i + 1][0] / 1000.0 if i + 1 < len(events) else len(x) / rate
        label = "" if name.startswith("_") else ARPABET[name]
        if name in STOPS:
            start = closure_start(x, rate, start)
        phones.append([label, start, end])
    for a, b in zip(phones, phones[1:]):  # a moved stop start shortens the phone before it
        a[2] = b[1]
    phones = [p for p in phones if p[2] > p[1]]
    return phones


def main() -> int:
    from scipy.signal import resample_poly

    sys.path.insert(0, str(HERE.parents[2]))
    from liptorch.speech.textgrid_writer import write_textgrid

    x, rate, events = synthesise(TEXT)
    phones = reference(x, rate, events)
    g = gcd(16000, rate)
    y = resample_poly(x.astype(np.float64) / 32768.0, 16000 // g, rate // g)
    import soundfile

    soundfile.write(str(HERE / "bob_espeak.wav"), np.clip(y, -1, 1), 16000, subtype="PCM_16")
    duration = len(y) / 16000.0
    spoken = [p for p in phones if p[0]]
    words, k = [], 0
    for w, n in zip(WORDS, PHONES_PER_WORD):
        words.append((spoken[k][1], spoken[k + n - 1][2], w))
        k += n
    if k != len(spoken):
        raise SystemExit(f"expected {k} phones from eSpeak, got {len(spoken)}")
    write_textgrid(HERE / "bob_espeak.TextGrid",
                   {"words": words, "phones": [(a, b, lab) for lab, a, b in spoken]}, duration)
    print(f"{duration:.3f} s, {len(words)} words, {len(spoken)} phones")
    return 0


if __name__ == "__main__":
    sys.exit(main())
