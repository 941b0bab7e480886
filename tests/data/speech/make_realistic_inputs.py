"""Writes the realistic speech inputs of this folder (deterministic: run it again and nothing
changes).  They imitate what the Montreal Forced Aligner and an iPhone's Live Link Face app
write, with the quirks of real files:

* ``mfa_*.TextGrid``: MFA-style alignments (a ``words`` and a ``phones`` tier, times on MFA's
  10 ms frame grid, an ``xmax`` that is the audio's length, not a multiple of 10 ms, empty
  silence intervals, ``sp`` and ``sil`` pauses, ``spn`` for an out-of-vocabulary word);
  sentences rich in /p b m/, /f v/, rounded and open vowels, with pauses of 400 ms and more:

  - ``mfa_bob_mom_arpa_long.TextGrid``: ARPAbet (stress digits), long text format, UTF-8;
  - ``mfa_move_map_ipa_short_utf16.TextGrid``: MFA's IPA phones (``pʰ ʉː ɫ ej aj``), short
    text format, UTF-16 LE with a BOM (as Praat saves non-Latin-1 text);
  - ``mfa_warm_coat_ipa_long_utf8bom.TextGrid``: IPA, long format, UTF-8 with a BOM, a glottal
    stop and an ``spn`` word;
  - ``mfa_pam_moon_arpa_short_crlf.TextGrid``: ARPAbet, short format, CRLF line ends, ``sp``;
  - ``mfa_harvard_list1_27s.TextGrid``: the ten sentences of Harvard list 1 (IEEE 1969) read
    as a 27 s paragraph, ARPAbet, long format, pauses between sentences.

  Pronunciations are written here (CMU-dictionary style for ARPAbet, MFA english_us_mfa style
  for IPA); durations come from a per-class duration model (stops 55-95 ms, vowels 80-190 ms
  stressed, 35-70 ms unstressed, phrase-final lengthening), about 12 phones per second.

* ``livelink_capture_328.csv``: a Live Link Face CSV of 328 frames at 60 fps (timecode
  ``HH:MM:SS:FF.mmm`` with sub-frame jitter and one dropped frame, ``BlendShapeCount`` 61, the
  52 ARKit channels, head and eye rotations): a speaker at rest (lips closed, jaw slightly
  dropped), then syllables with bilabial holds (MouthClose ≈ JawOpen: sealed lips by ARKit's
  definition) and open, rounded and spread vowels between them; resting values 0.05-0.3 on many
  mouth channels, as real captures have.  About 190 frames meet MouthClose ≥ 0.9·JawOpen with
  JawOpen > 0.03.

    python tests/data/speech/make_realistic_inputs.py
"""
from __future__ import annotations

import codecs
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

# --------------------------------------------------------------------------- durations

ARPA_STOPS = {"P", "B", "T", "D", "K", "G"}
ARPA_DIPH = {"AY", "AW", "OY", "EY", "OW"}
ARPA_CLASS = {**{p: "stop" for p in ARPA_STOPS}, "CH": "affricate", "JH": "affricate",
              "S": "sibilant", "Z": "sibilant", "SH": "sibilant", "ZH": "sibilant",
              "F": "labiodental", "V": "labiodental", "TH": "th", "DH": "dh", "HH": "h",
              "M": "nasal", "N": "nasal", "NG": "nasal", "L": "liquid", "R": "liquid",
              "W": "liquid", "Y": "liquid"}

IPA_CLASS = {"p": "stop", "pʰ": "stop", "b": "stop", "t": "stop", "tʰ": "stop", "d": "stop",
             "k": "stop", "kʰ": "stop", "ɡ": "stop", "ʔ": "stop", "tʃ": "affricate",
             "dʒ": "affricate", "s": "sibilant", "z": "sibilant", "ʃ": "sibilant",
             "f": "labiodental", "v": "labiodental", "θ": "th", "ð": "dh", "h": "h",
             "m": "nasal", "mʲ": "nasal", "n": "nasal", "ŋ": "nasal", "ɫ": "liquid",
             "l": "liquid", "ɹ": "liquid", "w": "liquid", "j": "liquid", "ɾ": "flap"}
IPA_DIPH = {"aj", "aw", "ej", "ow", "ɔj", "oʊ"}
IPA_REDUCED = {"ə", "ɚ", "ɪ"}

RANGES = {"stop": (0.055, 0.095), "affricate": (0.08, 0.12), "sibilant": (0.08, 0.13),
          "labiodental": (0.06, 0.10), "th": (0.06, 0.09), "dh": (0.03, 0.05),
          "h": (0.04, 0.07), "nasal": (0.05, 0.085), "liquid": (0.04, 0.075),
          "flap": (0.03, 0.04), "vowel": (0.08, 0.15), "diphthong": (0.12, 0.19),
          "reduced": (0.035, 0.07)}


def arpa_class(p: str) -> str:
    base = p.rstrip("012")
    if base in ARPA_CLASS:
        return ARPA_CLASS[base]
    if p.endswith("0"):
        return "reduced"
    return "diphthong" if base in ARPA_DIPH else "vowel"


def ipa_class(p: str) -> str:
    if p in IPA_CLASS:
        return IPA_CLASS[p]
    if p in IPA_DIPH:
        return "diphthong"
    return "reduced" if p in IPA_REDUCED else "vowel"


def durations(words, classify, rng, final_words=()):
    """[(word, [(phone, duration)])] from [(word, [phones])]: per-class ranges, phrase-final
    lengthening (×1.35) on the last word of a phrase (indices in ``final_words``)."""
    out = []
    for k, (word, phones) in enumerate(words):
        ph = []
        for p in phones:
            lo, hi = RANGES[classify(p)]
            d = rng.uniform(lo, hi) * (1.35 if k in final_words else 1.0)
            ph.append((p, d))
        out.append((word, ph))
    return out


# --------------------------------------------------------------------------- TextGrids

def layout(items, xmax_pad, scale=1.0):
    """Intervals on MFA's 10 ms grid from ``items``: ("pause", label, seconds) or
    (word, [(phone, seconds)]).  Returns (words, phones, xmax); xmax = last boundary +
    ``xmax_pad`` (the audio's length, off the grid)."""
    words, phones, t = [], [], 0.0

    def r(x):
        return round(x, 2)

    for it in items:
        if it[0] == "pause":
            _, label, d = it
            a, b = r(t), r(t + d)
            words.append((a, b, ""))
            phones.append((a, b, label))
            t = t + d
            continue
        word, ph = it
        a = r(t)
        for p, d in ph:
            d = max(0.03, d * scale)
            phones.append((r(t), r(t + d), p))
            t += d
        words.append((a, r(t), word))
    # snap: consecutive intervals share boundaries (rounding the running time)
    for tier in (words, phones):
        for i in range(1, len(tier)):
            tier[i] = (tier[i - 1][1], tier[i][1], tier[i][2])
    end = phones[-1][1]
    xmax = round(end + xmax_pad, 4)
    words[-1] = (words[-1][0], xmax, words[-1][2])
    phones[-1] = (phones[-1][0], xmax, phones[-1][2])
    return words, phones, xmax


def fmt(x: float) -> str:
    s = f"{x:.4f}".rstrip("0")
    return s + "0" if s.endswith(".") else s


def long_textgrid(tiers, xmax, nl="\n") -> str:
    lines = ['File type = "ooTextFile"', 'Object class = "TextGrid"', "",
             "xmin = 0.0 ", f"xmax = {fmt(xmax)} ", "tiers? <exists> ", f"size = {len(tiers)} ",
             "item []:"]
    for i, (name, iv) in enumerate(tiers, 1):
        lines += [f"    item [{i}]:", '        class = "IntervalTier" ',
                  f'        name = "{name}" ',
                  "        xmin = 0.0 ", f"        xmax = {fmt(xmax)} ",
                  f"        intervals: size = {len(iv)} "]
        for j, (a, b, lab) in enumerate(iv, 1):
            lines += [f"        intervals [{j}]:", f"            xmin = {fmt(a)} ",
                      f"            xmax = {fmt(b)} ", f'            text = "{lab}" ']
    return nl.join(lines) + nl


def short_textgrid(tiers, xmax, nl="\n") -> str:
    lines = ['File type = "ooTextFile"', 'Object class = "TextGrid"', "", "0", fmt(xmax),
             "<exists>", str(len(tiers))]
    for name, iv in tiers:
        lines += ['"IntervalTier"', f'"{name}"', "0", fmt(xmax), str(len(iv))]
        for a, b, lab in iv:
            lines += [fmt(a), fmt(b), f'"{lab}"']
    return nl.join(lines) + nl


def write(name: str, text: str, encoding: str, bom: bytes = b"") -> None:
    (HERE / name).write_bytes(bom + text.encode(encoding))


def sentences():
    rng = np.random.default_rng(20261215)

    # A: "Bob's mom paid five pounds. For the blue boat." ARPAbet, long, UTF-8
    a1 = [("bob's", "B AA1 B Z"), ("mom", "M AA1 M"), ("paid", "P EY1 D"), ("five", "F AY1 V"),
          ("pounds", "P AW1 N D Z")]
    a2 = [("for", "F AO1 R"), ("the", "DH AH0"), ("blue", "B L UW1"), ("boat", "B OW1 T")]
    A = [("pause", "", 0.43),
         *durations([(w, p.split()) for w, p in a1], arpa_class, rng, {4}),
         ("pause", "", 0.47),
         *durations([(w, p.split()) for w, p in a2], arpa_class, rng, {3}),
         ("pause", "", 0.52)]
    w, p, x = layout(A, 0.0473)
    write("mfa_bob_mom_arpa_long.TextGrid", long_textgrid([("words", w), ("phones", p)], x),
          "utf-8")

    # B: "Move the map up, Pam, and wave goodbye to Paula." MFA IPA, short, UTF-16 LE + BOM
    b1 = [("move", "m ʉː v"), ("the", "ð ə"), ("map", "mʲ æ p"), ("up", "ʌ p")]
    b2 = [("pam", "pʰ æ m")]
    b3 = [("and", "ə n"), ("wave", "w ej v"), ("goodbye", "ɡ ʊ d b aj"), ("to", "tʰ ə"),
          ("paula", "pʰ ɑ ɫ ə")]
    B = [("pause", "", 0.51),
         *durations([(w, p.split()) for w, p in b1], ipa_class, rng, {3}),
         ("pause", "", 0.18),
         *durations([(w, p.split()) for w, p in b2], ipa_class, rng, {0}),
         ("pause", "", 0.41),
         *durations([(w, p.split()) for w, p in b3], ipa_class, rng, {4}),
         ("pause", "", 0.46)]
    w, p, x = layout(B, 0.0118)
    write("mfa_move_map_ipa_short_utf16.TextGrid",
          short_textgrid([("words", w), ("phones", p)], x), "utf-16-le", codecs.BOM_UTF16_LE)

    # C: "Bill fought for a warm coat in the fall, but Tom wore <unk> blue."  IPA, long, UTF-8
    # with a BOM; the unknown word is MFA's spn
    c1 = [("bill", "b ɪ ɫ"), ("fought", "f ɔ t"), ("for", "f ɚ"), ("a", "ə"),
          ("warm", "w ɔ ɹ m"), ("coat", "kʰ ow t"), ("in", "ɪ n"), ("the", "ð ə"),
          ("fall", "f ɑ ɫ")]
    c2 = [("but", "b ʌ ʔ"), ("tom", "tʰ ɑː m"), ("wore", "w ɔ ɹ")]
    c3 = [("blue", "b ɫ ʉː")]
    C = [("pause", "", 0.40),
         *durations([(w, p.split()) for w, p in c1], ipa_class, rng, {8}),
         ("pause", "", 0.55),
         *durations([(w, p.split()) for w, p in c2], ipa_class, rng),
         ("<unk>", [("spn", 0.34)]),
         *durations([(w, p.split()) for w, p in c3], ipa_class, rng, {0}),
         ("pause", "", 0.62)]
    w, p, x = layout(C, 0.0351)
    write("mfa_warm_coat_ipa_long_utf8bom.TextGrid",
          long_textgrid([("words", w), ("phones", p)], x), "utf-8", codecs.BOM_UTF8)

    # D: "Pam bought a map of the moon, maybe four or five."  ARPAbet, short, CRLF, sp
    d1 = [("pam", "P AE1 M"), ("bought", "B AO1 T"), ("a", "AH0"), ("map", "M AE1 P"),
          ("of", "AH0 V"), ("the", "DH AH0"), ("moon", "M UW1 N")]
    d2 = [("maybe", "M EY1 B IY0"), ("four", "F AO1 R"), ("or", "AO1 R"), ("five", "F AY1 V")]
    D = [("pause", "sil", 0.44),
         *durations([(w, p.split()) for w, p in d1], arpa_class, rng, {6}),
         ("pause", "sp", 0.09),
         *durations([(w, p.split()) for w, p in d2], arpa_class, rng, {3}),
         ("pause", "", 0.48)]
    w, p, x = layout(D, 0.0266)
    write("mfa_pam_moon_arpa_short_crlf.TextGrid",
          short_textgrid([("words", w), ("phones", p)], x, nl="\r\n"), "utf-8")


# Harvard sentences, list 1, with CMU-dictionary style pronunciations
HARVARD = [
    "the:DH AH0 birch:B ER1 CH canoe:K AH0 N UW1 slid:S L IH1 D on:AA1 N the:DH AH0 "
    "smooth:S M UW1 DH planks:P L AE1 NG K S",
    "glue:G L UW1 the:DH AH0 sheet:SH IY1 T to:T UW1 the:DH AH0 dark:D AA1 R K blue:B L UW1 "
    "background:B AE1 K G R AW2 N D",
    "it's:IH1 T S easy:IY1 Z IY0 to:T UW1 tell:T EH1 L the:DH AH0 depth:D EH1 P TH of:AH1 V "
    "a:AH0 well:W EH1 L",
    "these:DH IY1 Z days:D EY1 Z a:AH0 chicken:CH IH1 K AH0 N leg:L EH1 G is:IH1 Z a:AH0 "
    "rare:R EH1 R dish:D IH1 SH",
    "rice:R AY1 S is:IH1 Z often:AO1 F AH0 N served:S ER1 V D in:IH0 N round:R AW1 N D "
    "bowls:B OW1 L Z",
    "the:DH AH0 juice:JH UW1 S of:AH1 V lemons:L EH1 M AH0 N Z makes:M EY1 K S fine:F AY1 N "
    "punch:P AH1 N CH",
    "the:DH AH0 box:B AA1 K S was:W AA1 Z thrown:TH R OW1 N beside:B IH0 S AY1 D the:DH AH0 "
    "parked:P AA1 R K T truck:T R AH1 K",
    "the:DH AH0 hogs:HH AA1 G Z were:W ER1 fed:F EH1 D chopped:CH AA1 P T corn:K AO1 R N "
    "and:AH0 N D garbage:G AA1 R B IH0 JH",
    "four:F AO1 R hours:AW1 ER0 Z of:AH1 V steady:S T EH1 D IY0 work:W ER1 K faced:F EY1 S T "
    "us:AH1 S",
    "a:AH0 large:L AA1 R JH size:S AY1 Z in:IH0 N stockings:S T AA1 K IH0 NG Z is:IH1 Z "
    "hard:HH AA1 R D to:T AH0 sell:S EH1 L",
]


def parse_sentence(s: str):
    out, word = [], None
    for tok in s.split():
        if ":" in tok:
            word, first = tok.split(":")
            out.append((word, [first]))
        else:
            out[-1][1].append(tok)
    return out


def harvard(target_s: float = 27.0):
    rng = np.random.default_rng(1969)
    pauses = [0.38, 0.52, 0.44, 0.61, 0.47, 0.41, 0.55, 0.43, 0.58]
    items = [("pause", "", 0.36)]
    for k, s in enumerate(HARVARD):
        words = parse_sentence(s)
        ph = durations(words, arpa_class, rng, {len(words) - 1})
        if k == 6:   # a short "sp" pause inside "the box was thrown | beside the parked truck"
            ph.insert(4, ("pause", "sp", 0.12))
        items += ph
        items.append(("pause", "sil" if k == 4 else "", pauses[k] if k < 9 else 0.49))
    speech = sum(d for it in items if it[0] != "pause" for _, d in it[1])
    silence = sum(it[2] for it in items if it[0] == "pause")
    scale = (target_s - 0.04 - silence) / speech
    w, p, x = layout(items, 0.0372, scale)
    write("mfa_harvard_list1_27s.TextGrid", long_textgrid([("words", w), ("phones", p)], x),
          "utf-8")


# --------------------------------------------------------------------------- Live Link CSV

ARKIT = (
    "EyeBlinkLeft EyeLookDownLeft EyeLookInLeft EyeLookOutLeft EyeLookUpLeft EyeSquintLeft "
    "EyeWideLeft EyeBlinkRight EyeLookDownRight EyeLookInRight EyeLookOutRight EyeLookUpRight "
    "EyeSquintRight EyeWideRight JawForward JawRight JawLeft JawOpen MouthClose MouthFunnel "
    "MouthPucker MouthRight MouthLeft MouthSmileLeft MouthSmileRight MouthFrownLeft "
    "MouthFrownRight MouthDimpleLeft MouthDimpleRight MouthStretchLeft MouthStretchRight "
    "MouthRollLower MouthRollUpper MouthShrugLower MouthShrugUpper MouthPressLeft "
    "MouthPressRight MouthLowerDownLeft MouthLowerDownRight MouthUpperUpLeft MouthUpperUpRight "
    "BrowDownLeft BrowDownRight BrowInnerUp BrowOuterUpLeft BrowOuterUpRight CheekPuff "
    "CheekSquintLeft CheekSquintRight NoseSneerLeft NoseSneerRight TongueOut").split()
EXTRA = ("HeadYaw HeadPitch HeadRoll LeftEyeYaw LeftEyePitch LeftEyeRoll RightEyeYaw "
         "RightEyePitch RightEyeRoll").split()

#: a real capture's resting values (this speaker, lips closed, jaw slightly dropped)
REST = {"JawOpen": 0.062, "MouthClose": 0.058, "MouthFunnel": 0.11, "MouthPucker": 0.27,
        "MouthRollLower": 0.14, "MouthRollUpper": 0.07, "MouthShrugLower": 0.24,
        "MouthShrugUpper": 0.16, "MouthPressLeft": 0.12, "MouthPressRight": 0.13,
        "MouthLowerDownLeft": 0.03, "MouthLowerDownRight": 0.035, "MouthUpperUpLeft": 0.04,
        "MouthUpperUpRight": 0.05, "MouthStretchLeft": 0.07, "MouthStretchRight": 0.06,
        "MouthDimpleLeft": 0.09, "MouthDimpleRight": 0.08, "MouthSmileLeft": 0.02,
        "MouthSmileRight": 0.03, "MouthFrownLeft": 0.05, "MouthFrownRight": 0.04,
        "MouthLeft": 0.02, "MouthRight": 0.01, "JawForward": 0.03, "CheekSquintLeft": 0.06,
        "CheekSquintRight": 0.07, "EyeSquintLeft": 0.17, "EyeSquintRight": 0.15,
        "BrowDownLeft": 0.04, "BrowDownRight": 0.05, "BrowInnerUp": 0.09,
        "EyeLookDownLeft": 0.18, "EyeLookDownRight": 0.18, "EyeLookInLeft": 0.03,
        "EyeLookOutRight": 0.03, "NoseSneerLeft": 0.05, "NoseSneerRight": 0.06}

#: segments of the capture: (kind, frames); "seal" = a bilabial hold, lips pressed shut with
#: the jaw part open (MouthClose ≈ JawOpen); vowels open the lips
SCRIPT = [("rest", 42), ("seal", 16), ("open", 15), ("seal", 14), ("open", 13), ("seal", 15),
          ("spread", 12), ("seal", 13), ("rounded", 15), ("seal", 14), ("open", 14),
          ("seal", 12), ("rounded", 14), ("seal", 14), ("open", 13), ("seal", 13),
          ("spread", 11), ("rest", 69)]

VOWELS = {"open": {"JawOpen": 0.38, "MouthLowerDownLeft": 0.22, "MouthLowerDownRight": 0.24,
                   "MouthUpperUpLeft": 0.12, "MouthUpperUpRight": 0.13, "MouthClose": 0.04},
          "spread": {"JawOpen": 0.16, "MouthStretchLeft": 0.28, "MouthStretchRight": 0.26,
                     "MouthSmileLeft": 0.18, "MouthSmileRight": 0.2, "MouthClose": 0.03,
                     "MouthLowerDownLeft": 0.12, "MouthLowerDownRight": 0.12},
          "rounded": {"JawOpen": 0.2, "MouthFunnel": 0.42, "MouthPucker": 0.58,
                      "MouthClose": 0.05, "MouthLowerDownLeft": 0.06}}


def livelink(n_frames: int = 328):
    rng = np.random.default_rng(60)
    col = {n: k for k, n in enumerate(ARKIT)}
    rest = np.zeros(len(ARKIT))
    for k, v in REST.items():
        rest[col[k]] = v
    targets, kinds = [], []
    for kind, n in SCRIPT:
        for _ in range(n):
            kinds.append(kind)
    assert len(kinds) == n_frames + 1, len(kinds)   # one frame is dropped below
    w = np.tile(rest, (len(kinds), 1))
    # targets per segment, then smoothed like a tracker's output (the seal values are set after
    # smoothing: ARKit's MouthClose follows JawOpen through a hold)
    seg_start = 0
    for kind, n in SCRIPT:
        sl = slice(seg_start, seg_start + n)
        if kind in VOWELS:
            for k, v in VOWELS[kind].items():
                w[sl, col[k]] = v * rng.uniform(0.85, 1.15)
        elif kind == "seal":
            jaw = rng.uniform(0.11, 0.2)
            w[sl, col["JawOpen"]] = jaw
            w[sl, col["MouthPressLeft"]] = rng.uniform(0.25, 0.4)
            w[sl, col["MouthPressRight"]] = rng.uniform(0.25, 0.4)
            w[sl, col["MouthRollLower"]] = rng.uniform(0.15, 0.3)
        seg_start += n
    kernel = np.array([1, 2, 3, 2, 1], dtype=np.float64)
    kernel /= kernel.sum()
    smooth = np.stack([np.convolve(np.pad(w[:, j], 2, mode="edge"), kernel, mode="valid")
                       for j in range(w.shape[1])], 1)
    kinds = np.array(kinds)
    jaw = smooth[:, col["JawOpen"]]
    seal = kinds == "seal"
    rest_frames = kinds == "rest"
    # inside a hold, MouthClose follows JawOpen within a few per cent (lips pressed shut); at
    # rest the lips are closed as well (MouthClose ≈ JawOpen at a jaw of about 0.06)
    ratio = np.where(seal, rng.uniform(0.95, 1.08, len(kinds)),
                     np.where(rest_frames, rng.uniform(0.97, 1.12, len(kinds)), 0.0))
    close = smooth[:, col["MouthClose"]]
    smooth[:, col["MouthClose"]] = np.where(seal | rest_frames, ratio * jaw, close)
    # the first and last frames of each hold are transitions: MouthClose lags
    edges = np.flatnonzero(np.diff(seal.astype(int)) != 0)
    for e in edges:
        for f in (e, e + 1):
            smooth[f, col["MouthClose"]] = 0.7 * jaw[f]
    # blinks, gaze and tracker noise
    for b in (30, 150, 262):
        for j, v in zip(range(b, b + 6), (0.3, 0.8, 0.97, 0.95, 0.6, 0.2)):
            smooth[j, col["EyeBlinkLeft"]] = v
            smooth[j, col["EyeBlinkRight"]] = v * 0.96
    smooth += rng.normal(0, 0.004, smooth.shape)
    smooth = np.clip(smooth, 0.0, 1.0)
    smooth[:, col["TongueOut"]] = 0.0
    smooth[:, col["CheekPuff"]] = np.clip(rng.normal(0.03, 0.004, len(kinds)), 0, 1)
    # rotations (radians): slow head drift, gaze
    t = np.arange(len(kinds)) / 60
    rot = np.stack([0.03 * np.sin(0.7 * t), -0.05 + 0.02 * np.sin(0.4 * t + 1),
                    0.01 * np.sin(0.3 * t), 0.04 + 0.01 * np.sin(1.1 * t),
                    0.08 + 0.01 * np.cos(0.9 * t), 0 * t, 0.05 + 0.01 * np.sin(1.1 * t),
                    0.08 + 0.01 * np.cos(0.9 * t), 0 * t], 1)
    # one frame dropped by the tracker (its timecode is skipped)
    drop = 205
    keep = np.r_[0:drop, drop + 1:len(kinds)]
    # timecode: 60 fps from 14:07:31:52, with sub-frame jitter of a few thousandths
    start = (14 * 3600 + 7 * 60 + 31) * 60 + 52
    lines = [",".join(["Timecode", "BlendShapeCount", *ARKIT, *EXTRA])]
    for f in keep:
        n = start + int(f)
        ff, s = n % 60, n // 60
        sub = 0.482 + 0.006 * np.sin(f / 17.0) + rng.uniform(-0.002, 0.002)
        tc = f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}:{ff:02d}.{int(sub * 1000):03d}"
        vals = [f"{v:.8f}".rstrip("0").rstrip(".") if v else "0" for v in smooth[f]]
        rots = [f"{v:.6f}" for v in rot[f]]
        lines.append(",".join([tc, "61", *vals, *rots]))
    (HERE / "livelink_capture_328.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    sealed = (smooth[keep, col["JawOpen"]] > 0.03) & \
        (smooth[keep, col["MouthClose"]] >= 0.9 * smooth[keep, col["JawOpen"]])
    return int(sealed.sum())


if __name__ == "__main__":
    sentences()
    harvard()
    print("Live Link capture: sealed frames (MouthClose >= 0.9 JawOpen, JawOpen > 0.03):",
          livelink())
