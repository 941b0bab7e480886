"""A synthetic voice for a phone transcript: a crude but time-exact stand-in for a recording.

liptorch ships no recorded voice, yet a demo stimulus needs sound exactly where its phones are.
:func:`synthesize_voice` makes that sound from the transcript alone (a
:class:`~liptorch.speech.transcripts.Transcript`, e.g. a TextGrid as the Montreal Forced Aligner
writes it): a small source-filter formant synthesiser in the manner of Klatt (1980, "Software
for a cascade/parallel formant synthesizer", JASA 67), in numpy/scipy.  It is intelligible only
with goodwill; what it gets right is *timing*: every phone sounds inside its own interval.

* **Voicing**: a Rosenberg glottal pulse train (opening 40 %, closing 16 % of the period),
  differentiated (lip radiation), at a declining F0 (``f0_start_hz`` at the first phone to
  ``f0_end_hz`` at the last; a rise of ``accent_hz`` over every primary-stressed vowel, ARPAbet
  stress 1), through a cascade of five resonators (F1-F3 per phone, F4 3300 Hz, F5 4500 Hz)
  whose parameters are updated every 5 ms, like Klatt's.  Formants move linearly between the
  phones' targets (vowel formants of men from Peterson & Barney 1952, diphthongs from their
  first to their second vowel, consonants at their place's locus).
* **Noise** (deterministic for ``seed``): fricatives as band-passed noise of their place
  (/f v/ and /θ ð/ weak and broad, /s z/ 3.5-7.5 kHz, /ʃ ʒ/ 1.8-5.5 kHz; voiced ones with
  voicing), /h/ and the aspiration of /p t k/ before a vowel (30-45 ms at the start of the next
  phone) as broad noise.
* **Stops**: a closure that is silent, except the first 12 ms of a voiced stop's (a short voice
  bar: voicing dies out as the closed mouth fills), then a burst of the place's noise in the
  stop's last 10 ms, so the sound is released where the transcript ends the stop (which is
  where :func:`liptorch.speaking.utterance.speak` unseals the lips).  Affricates close for 45 % of
  the phone and release into /ʃ/ noise.  Nasals and liquids are voiced murmurs, flaps a dip of
  the voicing, the glottal stop and silence are silent.
* Amplitudes change with 8 ms raised-cosine ramps centred on the phone boundaries; the output is
  scaled to a peak of ``peak``.

Phones: ARPAbet (its own table below), MFA's IPA and SAMPA through the ARPAbet sound of the
same symbol, and anything else a phone set knows through its viseme class
(:func:`liptorch.speech.phonesets.visemes`, which also names an unknown phone, its time and
line).  Samples before the transcript's ``xmin`` are silent; the signal lasts ``xmax``
(N = round(xmax · rate) samples, sample i at i / rate), so a video of the same transcript and
its voice have the same length.

Shapes: N samples.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

log = logging.getLogger(__name__)

#: the longest transcript voiced (seconds): longer ones want a recording
MAX_SECONDS = 600.0
#: parameter update interval of the resonators, s (Klatt's 5 ms)
BLOCK_S = 0.005
#: amplitude ramps at phone boundaries, s (centred on the boundary)
RAMP_S = 0.008
#: a stop's release burst: its last this many seconds (at most 30 % of the stop)
BURST_S = 0.010
#: a voiced stop's voice bar: the first this many seconds of its closure
VOICE_BAR_S = 0.012
#: the fixed upper formants (Hz, bandwidth Hz)
UPPER_FORMANTS = ((3300.0, 250.0), (4500.0, 300.0))


@dataclass
class VoiceSettings:
    """How :func:`synthesize_voice` speaks.

    ``rate``: samples/s (16 000 to 96 000); ``f0_start_hz``, ``f0_end_hz``: the declining pitch
    from the first to the last phone (50-400 Hz); ``accent_hz``: the pitch rise over every
    primary-stressed vowel (0-100 Hz); ``peak``: the largest sample's magnitude (0, 1];
    ``seed``: the noise source's seed.
    """

    rate: int = 16000
    f0_start_hz: float = 125.0
    f0_end_hz: float = 90.0
    accent_hz: float = 20.0
    peak: float = 0.5
    seed: int = 0

    def __post_init__(self):
        from ..settings import check_float, check_int

        self.rate = check_int("rate", self.rate, 16000, 96000)
        self.f0_start_hz = check_float("f0_start_hz", self.f0_start_hz, 50.0, 400.0)
        self.f0_end_hz = check_float("f0_end_hz", self.f0_end_hz, 50.0, 400.0)
        self.accent_hz = check_float("accent_hz", self.accent_hz, 0.0, 100.0)
        self.peak = check_float("peak", self.peak, 0.0, 1.0, lo_open=True)
        self.seed = check_int("seed", self.seed, 0, 2**63 - 1)


@dataclass(frozen=True)
class Sound:
    """How one phone sounds: ``manner`` (vowel, glide, nasal, stop, affricate, fricative,
    aspirate, flap, glottal), ``voiced``, ``formants``: one (F1, F2, F3) Hz target, or two for a
    diphthong (onset, offset), or None (takes its neighbours'), ``place``: the noise band and
    locus of a consonant (labial, dental, alveolar, postalveolar, velar)."""

    manner: str
    voiced: bool
    formants: tuple | None = None
    place: str | None = None


#: consonant loci (F1, F2, F3) Hz: where the formants point during a consonant of a place
LOCI = {"labial": (250.0, 900.0, 2200.0), "dental": (300.0, 1400.0, 2600.0),
        "alveolar": (300.0, 1700.0, 2600.0), "postalveolar": (300.0, 1900.0, 2500.0),
        "velar": (300.0, 2000.0, 2500.0)}
#: noise bands (low, high) Hz of frication and bursts; "breath" for /h/ and aspiration
BANDS = {"labial": (1000.0, 7000.0), "dental": (1500.0, 7500.0), "alveolar": (3500.0, 7500.0),
         "postalveolar": (1800.0, 5500.0), "velar": (1200.0, 3500.0), "breath": (400.0, 5000.0)}
#: frication level (noise RMS relative to a vowel's peak) of each fricative place
FRICATION = {"labial": 0.03, "dental": 0.025, "alveolar": 0.12, "postalveolar": 0.12}
#: burst peak of each stop place (voiceless; voiced ones half of it)
BURST = {"labial": 0.15, "dental": 0.2, "alveolar": 0.3, "postalveolar": 0.3, "velar": 0.25}
#: aspiration after a voiceless stop of each place, s (voice onset time)
VOT_S = {"labial": 0.030, "dental": 0.035, "alveolar": 0.040, "postalveolar": 0.040, "velar": 0.045}
ASPIRATION = 0.06
BREATH = 0.05

_V = "vowel"


def _vowel(f1, f2, f3, g1=None, g2=None, g3=None) -> Sound:
    return Sound(_V, True, ((f1, f2, f3),) if g1 is None else ((f1, f2, f3), (g1, g2, g3)))


#: ARPAbet (stress digits stripped; ``ah0`` is the schwa ``ax``) → its sound
ARPABET_SOUNDS: dict[str, Sound] = {
    "iy": _vowel(270, 2290, 3010), "ih": _vowel(390, 1990, 2550), "eh": _vowel(530, 1840, 2480),
    "ae": _vowel(660, 1720, 2410), "aa": _vowel(730, 1090, 2440), "ah": _vowel(640, 1190, 2390),
    "ao": _vowel(570, 840, 2410), "uh": _vowel(440, 1020, 2240), "uw": _vowel(300, 870, 2240),
    "er": _vowel(490, 1350, 1690), "axr": _vowel(490, 1350, 1690), "ax": _vowel(500, 1500, 2500),
    "axh": _vowel(500, 1500, 2500), "ix": _vowel(400, 1700, 2500), "ux": _vowel(350, 1600, 2300),
    "ey": _vowel(480, 1900, 2550, 330, 2250, 2900), "ay": _vowel(730, 1090, 2440, 350, 2100, 2700),
    "aw": _vowel(730, 1090, 2440, 420, 900, 2300), "ow": _vowel(540, 960, 2400, 360, 820, 2300),
    "oy": _vowel(570, 840, 2410, 350, 2100, 2700),
    "w": Sound("glide", True, ((300, 610, 2200),)), "wh": Sound("glide", True, ((300, 610, 2200),)),
    "y": Sound("glide", True, ((260, 2070, 3020),)), "l": Sound("glide", True, ((360, 1100, 2700),)),
    "el": Sound("glide", True, ((360, 1100, 2700),)), "r": Sound("glide", True, ((310, 1060, 1380),)),
    "m": Sound("nasal", True, ((270, 1000, 2200),), "labial"),
    "em": Sound("nasal", True, ((270, 1000, 2200),), "labial"),
    "n": Sound("nasal", True, ((270, 1600, 2600),), "alveolar"),
    "en": Sound("nasal", True, ((270, 1600, 2600),), "alveolar"),
    "nx": Sound("nasal", True, ((270, 1600, 2600),), "alveolar"),
    "ng": Sound("nasal", True, ((270, 2000, 2700),), "velar"),
    "p": Sound("stop", False, None, "labial"), "b": Sound("stop", True, None, "labial"),
    "t": Sound("stop", False, None, "alveolar"), "d": Sound("stop", True, None, "alveolar"),
    "k": Sound("stop", False, None, "velar"), "g": Sound("stop", True, None, "velar"),
    "dx": Sound("flap", True, None, "alveolar"), "q": Sound("glottal", False),
    "ch": Sound("affricate", False, None, "postalveolar"),
    "jh": Sound("affricate", True, None, "postalveolar"),
    "f": Sound("fricative", False, None, "labial"), "v": Sound("fricative", True, None, "labial"),
    "th": Sound("fricative", False, None, "dental"), "dh": Sound("fricative", True, None, "dental"),
    "s": Sound("fricative", False, None, "alveolar"), "z": Sound("fricative", True, None, "alveolar"),
    "sh": Sound("fricative", False, None, "postalveolar"),
    "zh": Sound("fricative", True, None, "postalveolar"),
    "hh": Sound("aspirate", False),
}

#: IPA (as MFA writes it, after :func:`~liptorch.speech.phonesets.normalise_ipa`) → ARPAbet
IPA_TO_ARPABET = {
    "p": "p", "b": "b", "t": "t", "d": "d", "k": "k", "ɡ": "g", "c": "k", "ɟ": "g", "m": "m",
    "n": "n", "ɲ": "n", "ŋ": "ng", "f": "f", "v": "v", "θ": "th", "ð": "dh", "s": "s", "z": "z",
    "ʃ": "sh", "ʒ": "zh", "h": "hh", "ç": "hh", "tʃ": "ch", "dʒ": "jh", "l": "l", "ɫ": "l",
    "ʎ": "l", "ɹ": "r", "r": "r", "w": "w", "j": "y", "ɾ": "dx", "ʔ": "q", "i": "iy", "ɪ": "ih",
    "e": "ey", "ej": "ey", "eɪ": "ey", "ɛ": "eh", "æ": "ae", "a": "aa", "ɑ": "aa", "ɒ": "aa",
    "ɔ": "ao", "o": "ow", "ow": "ow", "oʊ": "ow", "əʊ": "ow", "ʊ": "uh", "u": "uw", "ʉ": "uw",
    "ə": "ax", "ɚ": "er", "ɝ": "er", "ɜ": "er", "ʌ": "ah", "aj": "ay", "aɪ": "ay", "aw": "aw",
    "aʊ": "aw", "ɔj": "oy", "ɔɪ": "oy",
}

#: SAMPA (length marks removed) → ARPAbet
SAMPA_TO_ARPABET = {
    "p": "p", "b": "b", "t": "t", "d": "d", "k": "k", "g": "g", "m": "m", "n": "n", "N": "ng",
    "f": "f", "v": "v", "T": "th", "D": "dh", "s": "s", "z": "z", "S": "sh", "Z": "zh", "h": "hh",
    "tS": "ch", "dZ": "jh", "l": "l", "r": "r", "w": "w", "j": "y", "4": "dx", "?": "q",
    "i": "iy", "I": "ih", "e": "ey", "E": "eh", "{": "ae", "a": "aa", "A": "aa", "Q": "aa",
    "O": "ao", "o": "ow", "U": "uh", "u": "uw", "@": "ax", "3": "er", "V": "ah", "eI": "ey",
    "aI": "ay", "aU": "aw", "@U": "ow", "OI": "oy",
}

#: the sound of a phone no table above has: its viseme class's (ARPAbet) representative
CLASS_SOUNDS = {"bilabial": "b", "labiodental": "f", "rounded": "uw", "open": "aa", "mid": "ax",
                "spread": "iy", "dental": "th", "alveolar": "d", "postalveolar": "sh",
                "velar": "g", "rest": "q"}


def phone_sound(label: str, phoneset: str, cls: str) -> tuple[Sound | None, int | None]:
    """``(sound, stress)`` of one phone: its :class:`Sound` (None for silence) and its ARPAbet
    stress digit (None without one); ``cls`` is its viseme class (used when no table has it)."""
    from .phonesets import SILENCE, normalise_ipa, strip_stress

    if cls == SILENCE:
        return None, None
    s = label.strip()
    stress = int(s[-1]) if phoneset == "arpabet" and s[-1:] in ("0", "1", "2") else None
    if phoneset == "arpabet":
        key = "ax" if s.casefold() == "ah0" else strip_stress(s)
    elif phoneset == "ipa":
        key = IPA_TO_ARPABET.get(normalise_ipa(s)[0])
    else:
        key = SAMPA_TO_ARPABET.get(s.replace(":", "").replace('"', "").replace("%", ""))
    sound = ARPABET_SOUNDS.get(key) if key is not None else None
    if sound is None:
        sound = ARPABET_SOUNDS[CLASS_SOUNDS[cls]]
    return sound, stress


# --------------------------------------------------------------------------- the signal

def _band_noise(noise: np.ndarray, band: tuple[float, float], rate: int) -> np.ndarray:
    """Unit-RMS noise in ``band`` (Hz): a 4th-order Butterworth band-pass of white noise."""
    from scipy.signal import butter, sosfilt

    sos = butter(4, band, btype="bandpass", fs=rate, output="sos")
    out = sosfilt(sos, noise)
    return out / max(float(np.sqrt(np.mean(out ** 2))), 1e-12)


def _smooth(x: np.ndarray, rate: int) -> np.ndarray:
    """Raised-cosine ramps of :data:`RAMP_S` centred on every step of ``x``."""
    n = max(int(round(RAMP_S * rate)), 1)
    if len(x) < n:  # shorter than one ramp: nothing to smooth within it
        return x.copy()
    w = np.hanning(n + 2)[1:-1]
    return np.convolve(x, w / w.sum(), mode="same")


def _glottal(f0: np.ndarray, rate: int) -> np.ndarray:
    """The differentiated Rosenberg glottal flow at the per-sample pitch ``f0`` (N,) Hz."""
    phase = np.cumsum(f0 / rate) % 1.0
    rise, fall = 0.40, 0.16
    g = np.where(phase < rise, 0.5 * (1.0 - np.cos(np.pi * phase / rise)),
                 np.where(phase < rise + fall, np.cos(0.5 * np.pi * (phase - rise) / fall), 0.0))
    return np.diff(g, prepend=0.0)


def _cascade(x: np.ndarray, formants: np.ndarray, rate: int) -> np.ndarray:
    """``x`` (N,) through the resonator cascade; ``formants`` (n_blocks, 3, 2) (F, bandwidth) Hz,
    one row per :data:`BLOCK_S` block (Klatt's difference equation, unity gain at 0 Hz)."""
    from scipy.signal import lfilter

    step = max(int(round(BLOCK_S * rate)), 1)
    fixed = np.asarray(UPPER_FORMANTS)
    out = np.empty_like(x)
    state = np.zeros((3 + len(fixed), 2))
    for b, start in enumerate(range(0, len(x), step)):
        y = x[start:start + step]
        for k, (f, bw) in enumerate(np.concatenate([formants[min(b, len(formants) - 1)], fixed])):
            c = -math.exp(-2.0 * math.pi * bw / rate)
            bb = 2.0 * math.exp(-math.pi * bw / rate) * math.cos(2.0 * math.pi * f / rate)
            y, state[k] = lfilter([1.0 - bb - c], [1.0, -bb, -c], y, zi=state[k])
        out[start:start + step] = y
    return out


def synthesize_voice(transcript, settings: VoiceSettings | None = None) -> np.ndarray:
    """The voice of ``transcript`` (a :class:`~liptorch.speech.transcripts.Transcript`):
    (N,) float32 samples in [-peak, peak], N = round(xmax · rate).  Deterministic (same
    transcript and settings, same samples).  See the module docstring."""
    from .phonesets import detect_phoneset, visemes
    from .transcripts import Transcript

    s = VoiceSettings() if settings is None else settings
    if not isinstance(s, VoiceSettings):
        raise ConfigError(f"settings: expected VoiceSettings, got {type(s).__name__}")
    if not isinstance(transcript, Transcript):
        raise ConfigError(f"transcript: expected a Transcript, got {type(transcript).__name__}")
    if not 0 < transcript.xmax <= MAX_SECONDS:
        raise ConfigError(f"transcript: expected at most {MAX_SECONDS:g} s to voice, got "
                          f"{transcript.xmax:g} s ({transcript.source}; use a recording)")
    rate = s.rate
    phoneset = detect_phoneset(transcript)
    classes = visemes(transcript, phoneset)  # an unknown phone: one line naming it
    phones = [(p, *phone_sound(p.label, phoneset, c)) for p, c in zip(transcript.phones, classes)]
    n = max(int(round(transcript.xmax * rate)), 1)
    tracks = _source_tracks(phones, rate, n)
    spoken = [p for p, sound, _ in phones if sound is not None]
    f0 = _pitch(spoken, tracks["accents"], s, rate, n)
    formants = _formant_tracks(tracks["anchors"], rate, n)
    out = _mix(tracks, f0, formants, s, rate, n)
    log.info("voice: %d phones (%s), %.2f s at %d Hz", len(spoken), phoneset, n / rate, rate)
    return out.astype(np.float32)


def _source_tracks(phones: list, rate: int, n: int) -> dict:
    """Per-sample source amplitudes of ``phones`` ((phone, sound, stress) triples): ``av``
    (voicing), ``breath`` (/h/ and aspiration), ``fric`` and ``bursts`` per place (N,), the
    formant ``anchors`` (t, F1, F2, F3, B1, B2, B3) and the ``accents`` (start_s, end_s) of
    primary-stressed vowels."""
    def idx(t: float) -> int:
        return min(max(int(round(t * rate)), 0), n)

    av = np.zeros(n)      # voicing amplitude
    breath = np.zeros(n)  # /h/ and aspiration noise
    fric = {k: np.zeros(n) for k in BANDS if k != "breath"}
    bursts = {k: np.zeros(n) for k in BANDS if k != "breath"}
    anchors = []          # (t, F1, F2, F3, B1, B2, B3)
    accents = []          # (start_s, end_s) of primary-stressed vowels
    for i, (p, sound, stress) in enumerate(phones):
        a, b = idx(p.start_s), idx(p.end_s)
        if sound is None or b <= a:
            continue
        dur = p.end_s - p.start_s
        m = sound.manner
        bw = (120.0, 250.0, 300.0) if m == "nasal" else (80.0, 100.0, 150.0)
        if sound.formants is not None:
            if len(sound.formants) == 1:
                anchors.append((p.centre_s, *sound.formants[0], *bw))
            else:
                anchors.append((p.start_s + 0.3 * dur, *sound.formants[0], *bw))
                anchors.append((p.start_s + 0.8 * dur, *sound.formants[1], *bw))
        elif sound.place is not None:
            anchors.append((p.centre_s, *LOCI[sound.place], *bw))
        # aspiration of a preceding voiceless stop (its voice onset time) before this sonorant
        onset = a
        prev = phones[i - 1][1] if i > 0 else None
        if (prev is not None and prev.manner == "stop" and not prev.voiced
                and m in (_V, "glide")):
            onset = idx(p.start_s + min(VOT_S[prev.place], 0.4 * dur))
            breath[a:onset] = ASPIRATION
        if m in (_V, "glide", "nasal", "flap"):
            level = {"glide": 0.7, "nasal": 0.5, "flap": 0.5}.get(m, 1.0)
            if m == _V and (stress == 0 or stress is None and sound is ARPABET_SOUNDS["ax"]):
                level = 0.75
            av[onset:b] = level
            if m == _V and stress == 1:
                accents.append((p.start_s, p.end_s))
        elif m == "fricative":
            lvl = FRICATION[sound.place]
            fric[sound.place][a:b] = 0.5 * lvl if sound.voiced else lvl
            if sound.voiced:
                av[a:b] = 0.4
        elif m == "aspirate":
            breath[a:b] = BREATH
        elif m in ("stop", "affricate"):
            release = (p.start_s + 0.45 * dur if m == "affricate"
                       else p.end_s - min(BURST_S, 0.3 * dur))
            r = idx(release)
            if sound.voiced:
                av[a:min(idx(p.start_s + VOICE_BAR_S), r)] = 0.15
                if m == "affricate":
                    av[r:b] = 0.4
            peak = BURST[sound.place] * (0.5 if sound.voiced else 1.0)
            t = np.arange(b - r) / rate
            bursts[sound.place][r:b] = np.maximum(bursts[sound.place][r:b],
                                                  peak * np.exp(-t / 0.004))
            if m == "affricate":
                fric["postalveolar"][r:b] = FRICATION["postalveolar"] * (0.5 if sound.voiced else 1.0)
        # glottal stop: silent
    return {"av": av, "breath": breath, "fric": fric, "bursts": bursts, "anchors": anchors,
            "accents": accents}


def _pitch(spoken: list, accents: list, s: VoiceSettings, rate: int, n: int) -> np.ndarray:
    """(N,) f0 in Hz: declining over the speech, a rise over each primary-stressed vowel."""
    t = np.arange(n) / rate
    if spoken:
        t0, t1 = spoken[0].start_s, spoken[-1].end_s
        f0 = np.interp(t, [t0, t1], [s.f0_start_hz, s.f0_end_hz])
    else:
        f0 = np.full(n, s.f0_start_hz)
    for a_s, b_s in accents:
        inside = (t >= a_s) & (t < b_s)
        f0[inside] += s.accent_hz * np.sin(np.pi * (t[inside] - a_s) / (b_s - a_s))
    return f0


def _formant_tracks(anchors: list, rate: int, n: int) -> np.ndarray:
    """(blocks, 3, 2) formant frequencies and bandwidths, one row per BLOCK_S block."""
    step = max(int(round(BLOCK_S * rate)), 1)
    centres = (np.arange(0, max(n, 1), step) + 0.5 * step) / rate
    if anchors:
        an = np.asarray(sorted(anchors))
        cols = [np.interp(centres, an[:, 0], an[:, k]) for k in range(1, 7)]
    else:
        cols = [np.full(len(centres), v) for v in (500.0, 1500.0, 2500.0, 80.0, 100.0, 150.0)]
    return np.stack([np.stack(cols[:3], -1), np.stack(cols[3:], -1)], -1)  # (blocks, 3, 2)



def _mix(tracks: dict, f0: np.ndarray, formants: np.ndarray, s: VoiceSettings, rate: int,
         n: int) -> np.ndarray:
    """The voiced cascade plus frication, bursts and breath noise, scaled to ``s.peak``."""
    av, breath, fric, bursts = tracks["av"], tracks["breath"], tracks["fric"], tracks["bursts"]
    voiced = _cascade(_smooth(av, rate) * _glottal(f0, rate), formants, rate)
    ref = np.abs(voiced[av > 0.9])
    scale = float(np.percentile(ref, 99)) if ref.size else float(np.abs(voiced).max(initial=0.0))
    out = voiced / scale if scale > 0 else voiced
    rng = np.random.default_rng(s.seed)
    white = rng.standard_normal(n)
    for place in fric:
        env = _smooth(fric[place], rate)
        if bursts[place].any() or env.any():
            out = out + (env + bursts[place]) * _band_noise(white, BANDS[place], rate)
    if breath.any():
        out = out + _smooth(breath, rate) * _band_noise(rng.standard_normal(n), BANDS["breath"], rate)
    top = float(np.abs(out).max(initial=0.0))
    if top > 0:
        out = out * (s.peak / top)
    return out


__all__ = ["ARPABET_SOUNDS", "IPA_TO_ARPABET", "MAX_SECONDS", "SAMPA_TO_ARPABET", "Sound",
           "VoiceSettings", "phone_sound", "synthesize_voice"]
