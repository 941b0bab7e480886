"""``liptorch demo`` (``make demo``) end to end, small: the shipped TextGrid at 15 fps, 160x120
videos; and the synthesised voice it speaks with.

Checks the outputs from the files alone, with measures of their own (the TextGrid read with
praatio, the frames file with numpy, the videos decoded with PyAV): the videos last the
TextGrid and carry its voice; the lips are sealed at the middle of every /p b m/ and open at the
open vowels; the voice is silent in the closures of /p b/ and loud in the vowels, in the WAV and
in the video's audio track, and a voice shifted by 40 ms fails that check.
"""
from __future__ import annotations

import fnmatch
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from liptorch.demo import DemoSettings, demo_textgrid, run_demo

W, H = 160, 120
TILE = (96, 72)
FPS = 15
ROOT = Path(__file__).resolve().parents[1]
SPEECH = ROOT / "tests" / "data" / "speech"


def phones_of(path) -> list[tuple[str, float, float]]:
    """(label, start, end) of the phones tier, read with praatio (not liptorch's reader)."""
    from praatio import textgrid

    tg = textgrid.openTextgrid(str(path), includeEmptyIntervals=True)
    return [(e.label, e.start, e.end) for e in tg.getTier("phones").entries]


PHONES = phones_of(demo_textgrid())
XMAX = PHONES[-1][2]
#: ARPAbet by hand (stress digits stripped)
BILABIAL = {"P", "B", "M"}
OPEN = {"AA", "AE", "AW", "AY"}
VOWELS = OPEN | {"IY", "IH", "EY", "EH", "AH", "AO", "OW", "UH", "UW", "ER", "OY"}


def base(label: str) -> str:
    return label.rstrip("012")


@pytest.fixture(scope="module")
def demo(tmp_path_factory, gl):
    out = tmp_path_factory.mktemp("demo") / "demo.mp4"
    lines = list(run_demo(DemoSettings(output=out, fps=FPS, postures=12, components=4, size=(W, H),
                                       sheet_tile=TILE)))
    return out, lines


def _decode(path):
    import av

    with av.open(str(path)) as c:
        v, a = c.streams.video[0], c.streams.audio[0]
        codecs = (v.codec_context.name, a.codec_context.name)
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    from liptorch.video.audio import read_audio

    samples, rate, start = read_audio(path)
    return codecs, frames, samples.mean(axis=1), rate, start


def rms(x: np.ndarray, rate: int, a: float, b: float, offset: float = 0.0) -> float:
    """RMS of x over [a, b] s (x's sample 0 at ``offset`` s)."""
    i, j = round((a - offset) * rate), round((b - offset) * rate)
    seg = x[max(i, 0):max(j, 0)]
    return float(np.sqrt(np.mean(seg.astype(np.float64) ** 2)))


def voice_timing(x: np.ndarray, rate: int, offset: float = 0.0) -> tuple[float, float]:
    """(loudest /p b/ closure, quietest vowel): RMS over the middle third of each /p b/ phone
    (its closure: the release burst is at its end) and of each vowel."""
    closures = [rms(x, rate, a + (b - a) / 3, b - (b - a) / 3, offset)
                for lab, a, b in PHONES if base(lab) in ("P", "B")]
    vowels = [rms(x, rate, a + (b - a) / 3, b - (b - a) / 3, offset)
              for lab, a, b in PHONES if base(lab) in VOWELS]
    assert len(closures) == 3 and len(vowels) == 7  # the sentence as shipped
    return max(closures), min(vowels)


#: silent closure / loud vowel bounds (peak 0.5; measured: closures ≤ 4e-5 in the WAV, 3e-4 in
#: the video's AAC track, vowels ≥ 0.048 in both). Probe: the voice shifted by +20 / -20 ms
#: puts 0.0051 / 0.014 into the closures, by ±40 ms 0.066 (fail; ±40 ms is asserted in
#: test_voice_is_silent_in_closures_and_loud_in_vowels).
CLOSURE_MAX, VOWEL_MIN = 0.005, 0.03


def test_shipped_textgrid_is_an_mfa_style_sentence():
    """Words + phones tiers, ARPAbet with stress digits, /p b m/, /f v/, rounded and open vowels,
    ≥ 400 ms of silence at both ends, about 11 phones/s; package data in pyproject."""
    from praatio import textgrid

    path = demo_textgrid()
    tg = textgrid.openTextgrid(str(path), includeEmptyIntervals=True)
    assert list(tg.tierNames) == ["words", "phones"]
    words = [e.label for e in tg.getTier("words").entries if e.label]
    assert " ".join(words) == "pop may move five wooden boats"
    labels = {base(lab) for lab, _, _ in PHONES}
    assert {"P", "B", "M", "F", "V", "UW", "W", "OW", "AA"} <= labels
    assert PHONES[0][0] == "" and PHONES[0][2] - PHONES[0][1] >= 0.4
    assert PHONES[-1][0] == "" and PHONES[-1][2] - PHONES[-1][1] >= 0.4
    speech = [p for p in PHONES if p[0]]
    rate = len(speech) / (speech[-1][2] - speech[0][1])
    assert 10 <= rate <= 14, rate
    assert all(re.fullmatch(r"[A-Z]{1,2}[012]?", lab) for lab, _, _ in speech)
    # an installed wheel carries it: pyproject's package data matches its path
    tomllib = pytest.importorskip("tomllib")  # Python ≥ 3.11
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    rel = path.relative_to(ROOT / "liptorch").as_posix()
    globs = cfg["tool"]["setuptools"]["package-data"]["liptorch"]
    assert any(fnmatch.fnmatch(rel, g) for g in globs), (rel, globs)


@pytest.mark.slow
def test_demo_video_lasts_the_textgrid_with_its_voice(demo):
    out, lines = demo
    assert lines[-1].startswith("done in")
    n_frames = math.ceil(XMAX * FPS - 1e-9)  # the animation lasts the TextGrid's xmax
    prev = None
    for path in (out, out.with_name("demo_profile.mp4")):
        (vcodec, acodec), frames, audio, rate, start = _decode(path)
        assert (vcodec, acodec) == ("h264", "aac")
        assert len(frames) == n_frames and frames[0].shape == (H, W, 3)
        assert abs(start + len(audio) / rate - n_frames / FPS) < 0.03  # the audio lasts the video
        # the voice in the video's audio track is where the phones are (AAC adds a little noise)
        closure, vowel = voice_timing(audio, rate, start)
        assert closure < CLOSURE_MAX and vowel > VOWEL_MIN, (closure, vowel)
        stack = np.stack(frames).astype(int)
        bg = np.asarray([round(c * 255) for c in (0.22, 0.22, 0.25)])
        face = (np.abs(stack - bg).max(-1) > 12).mean((1, 2))
        assert (face > 0.3).all(), face  # not blank: mostly face in every frame
        moving = np.abs(stack - stack[:1]).max(-1)
        assert (moving > 8).sum((1, 2)).max() > 40  # the mouth moves (beyond H.264 noise)
        if prev is not None:
            assert np.abs(prev - stack[0]).mean() > 5  # front and profile are different views
        prev = stack[0]


def middle_gap_mm(npz) -> np.ndarray:
    """(T,) lip gap from a frames file's arrays: over the middle third of the mouth (by the
    visible lip's extent along the axis-perpendicular side direction), the upper lip's lowest
    visible vertex minus the lower lip's highest, along the axis direction."""
    lips = npz["lips"].astype(np.float64)                      # (T, V, 3)
    origin, up, front = npz["axis"]
    side = np.cross(up, front)
    vis = npz["region"] == 0
    upper = npz["lip"] == 0
    rel = lips - origin
    h, s = rel @ up, rel @ side                                 # (T, V)
    lo = np.where(vis, s, np.inf).min(1, keepdims=True)
    hi = np.where(vis, s, -np.inf).max(1, keepdims=True)
    mid = vis & (s > lo + (hi - lo) / 3) & (s < hi - (hi - lo) / 3)
    return np.where(mid & upper, h, np.inf).min(1) - np.where(mid & ~upper, h, -np.inf).max(1)


def middle_frame(a: float, b: float) -> int:
    return math.floor(0.5 * (a + b) * FPS + 0.5)  # the frame nearest the phone's middle


@pytest.mark.slow
def test_demo_bilabials_sealed_and_open_vowels_open(demo):
    out, _ = demo
    work = out.parent / "demo"
    with np.load(work / "frames.npz") as z:
        gap = middle_gap_mm(z)
        assert len(z["lips"]) == math.ceil(XMAX * FPS - 1e-9)
    bil = [middle_frame(a, b) for lab, a, b in PHONES if base(lab) in BILABIAL]
    opn = [middle_frame(a, b) for lab, a, b in PHONES if base(lab) in OPEN]
    assert len(bil) == 5 and len(opn) == 2
    # measured: bilabials -0.34 ... -0.41 mm, open vowels 9.7 / 8.3 mm, rest (frame 0) -0.35 mm.
    # Probes: no seals (speak's seal mask all False) leaves the bilabials at +0.15 ... +1.15 mm
    # and the rest at 3.4 mm (fails); the synthetic open target at opening 2 mm gives 2.2 / 2.6
    # mm (fails; ≥ 3 mm is the acceptance bound)
    assert (gap[bil] <= 0.5).all(), gap[bil]
    assert (gap[opn] >= 3.0).all(), gap[opn]
    assert gap[0] <= 0.5  # the leading silence rests sealed

    rep = json.loads((work / "speak.json").read_text())
    assert rep["source"] == str(demo_textgrid()) and rep["phoneset"] == "arpabet"
    assert rep["phones"] == len(PHONES) and rep["frames"] == len(gap)
    assert [c["label"] for c in rep["closures"] if c["kind"] == "bilabial"] == [
        lab for lab, _, _ in PHONES if base(lab) in BILABIAL]
    assert all(c["gap_mm"] <= 0.5 for c in rep["closures"])
    assert rep["max_penetration_mm"] <= 0.1
    assert rep["audio"]["synthesised"] and rep["audio"]["duration_s"] == pytest.approx(XMAX)


@pytest.mark.slow
def test_demo_contact_sheet_and_files(demo):
    from PIL import Image

    out, _ = demo
    work = out.parent / "demo"
    sheet = np.asarray(Image.open(out.with_name("demo_contact_sheet.png")).convert("RGB")).astype(int)
    # one close-up per run of bilabial / labiodental / rounded / open phones: P AA P(M) M UW V(F)
    # AY V W(UH) B OW, by hand from the TextGrid
    n_tiles, cols = 11, 4
    rows = math.ceil(n_tiles / cols)
    assert sheet.shape == (rows * TILE[1], cols * TILE[0], 3)
    tiles = [sheet[(i // cols) * TILE[1]:(i // cols + 1) * TILE[1], (i % cols) * TILE[0]:(i % cols + 1) * TILE[0]]
             for i in range(rows * cols)]
    for t in tiles[:n_tiles]:
        assert t.std() > 10  # a rendered close-up
    for t in tiles[n_tiles:]:  # the rest of the grid: the renders' background, one flat colour
        assert (t == tiles[0][0, 0]).all()
    closed, opened = tiles[0], tiles[1]  # /P/ and /AA/
    assert np.abs(closed - opened).max(-1).mean() > 3

    from liptorch.fitting.speaker import load_speaker
    from liptorch.io.meshes import read_lip_ply
    from liptorch.motion.pca import load_motion

    sp = load_speaker(work / "speaker.pt")
    assert sp.report["covered_sections"] == 62 and sp.report["residual_rms_mm_median"] < 0.3
    assert read_lip_ply(work / "lips.ply")["verts"].shape == (992, 3)
    assert np.asarray(Image.open(work / "fit.png")).shape[:2] == (675, 990)
    assert load_motion(work / "motion.npz").n_components == 4
    import soundfile

    audio, rate = soundfile.read(work / "audio.wav")
    assert len(audio) == round(XMAX * rate)
    closure, vowel = voice_timing(audio, rate)
    assert closure < CLOSURE_MAX and vowel > VOWEL_MIN


# --------------------------------------------------------------------------- the voice

@pytest.fixture(scope="module")
def voice():
    from liptorch.speech.voice import VoiceSettings, synthesize_voice
    from liptorch.speech.transcripts import read_transcript

    tr = read_transcript(demo_textgrid())
    return synthesize_voice(tr, VoiceSettings()), 16000, tr


def test_voice_is_deterministic(voice):
    from liptorch.speech.voice import VoiceSettings, synthesize_voice

    x, rate, tr = voice
    assert x.dtype == np.float32 and x.shape == (round(tr.xmax * rate),)
    assert np.array_equal(x, synthesize_voice(tr, VoiceSettings()))
    other = synthesize_voice(tr, VoiceSettings(seed=1))  # another noise, the same voicing
    assert not np.array_equal(x, other) and np.abs(x - other).max() < 0.5
    assert np.abs(x).max() == pytest.approx(0.5, abs=1e-6)


def test_voice_is_silent_in_closures_and_loud_in_vowels(voice):
    x, rate, _ = voice
    closure, vowel = voice_timing(x, rate)
    assert closure < CLOSURE_MAX and vowel > VOWEL_MIN, (closure, vowel)
    # the probe: the same voice 40 ms late or early is no longer where its phones are
    for shift_ms in (40, -40):
        c, v = voice_timing(np.roll(x, round(shift_ms * rate / 1000)), rate)
        assert c >= CLOSURE_MAX or v <= VOWEL_MIN, (shift_ms, c, v)
    # the leading and trailing silences are silent
    assert rms(x, rate, 0.0, PHONES[0][2] - 0.01) < 1e-4
    assert rms(x, rate, PHONES[-1][1] + 0.02, XMAX) < 1e-4


def _centroid_hz(x, rate, a, b) -> float:
    seg = x[round(a * rate):round(b * rate)].astype(np.float64)
    spec = np.abs(np.fft.rfft(seg * np.hanning(len(seg)))) ** 2
    f = np.fft.rfftfreq(len(seg), 1 / rate)
    return float((spec * f).sum() / spec.sum())


def _f0_hz(x, rate, a, b) -> float:
    """Pitch by autocorrelation over 60-300 Hz."""
    seg = x[round(a * rate):round(b * rate)].astype(np.float64)
    seg = seg - seg.mean()
    ac = np.correlate(seg, seg, "full")[len(seg) - 1:]
    lo, hi = rate // 300, rate // 60
    return rate / (lo + int(np.argmax(ac[lo:hi])))


def test_voice_sounds_like_its_phones(voice):
    """/s/ is high-frequency noise, the vowels low (voiced, formants below 3 kHz), /f/ weaker
    than /s/, /m/ a murmur quieter than the vowels; the pitch declines from the first vowel to
    the last (125 → 90 Hz by default, + a 20 Hz accent)."""
    x, rate, _ = voice
    seg = {base(lab): (a, b) for lab, a, b in PHONES if lab}  # last occurrence of each
    mid = {k: (a + (b - a) / 4, b - (b - a) / 4) for k, (a, b) in seg.items()}
    assert _centroid_hz(x, rate, *mid["S"]) > 4000
    assert _centroid_hz(x, rate, *mid["AA"]) < 1500
    assert rms(x, rate, *mid["F"]) < 0.5 * rms(x, rate, *mid["S"])
    assert rms(x, rate, *mid["M"]) < 0.6 * rms(x, rate, *mid["AA"])
    first, last = _f0_hz(x, rate, *mid["AA"]), _f0_hz(x, rate, *mid["OW"])
    assert 105 < first < 160 and 80 < last < 120 and first > last + 10, (first, last)


VOWELS_OF = {"mfa_ipa_short.TextGrid": {"ʌ", "ɚ", "ʉː"}, "hello.pho": {"@", "@U", "Q"},
             "bob_may_fool.TextGrid": {"AA1", "EY1", "UW1", "OW1"}}


@pytest.mark.parametrize("name", sorted(VOWELS_OF))
def test_voice_of_other_phone_sets(name):
    """MFA's IPA and SAMPA (.pho) transcripts are voiced too: they last their xmax, their vowels
    are loud and their leading silence silent."""
    from liptorch.speech.voice import synthesize_voice
    from liptorch.speech.transcripts import read_transcript

    tr = read_transcript(SPEECH / name)
    x = synthesize_voice(tr)
    assert x.shape == (round(tr.xmax * 16000),) and np.isfinite(x).all()
    assert np.abs(x).max() == pytest.approx(0.5, abs=1e-6)
    vowels = [p for p in tr.phones if p.label in VOWELS_OF[name]]
    assert len(vowels) >= 2, tr.labels
    for p in vowels:
        assert rms(x, 16000, p.start_s + p.duration_s / 3, p.end_s - p.duration_s / 3) > VOWEL_MIN
    first = tr.phones[0]
    assert first.label in ("", "_") and rms(x, 16000, 0.0, first.end_s - 0.01) < 1e-4


def test_voice_refuses_what_it_cannot_voice(tmp_path):
    from liptorch.errors import LiptorchError
    from liptorch.speech.voice import synthesize_voice
    from liptorch.speech.transcripts import Phone, Transcript

    bad = Transcript((Phone("B", 0.0, 0.1, 3), Phone("XQ1", 0.1, 0.3, 4)), 0.0, 0.3, "x.TextGrid")
    with pytest.raises(LiptorchError) as e:
        synthesize_voice(bad)
    assert "'XQ1'" in str(e.value) and "line 4" in str(e.value) and "\n" not in str(e.value)
    long = Transcript((Phone("AA1", 0.0, 700.0, 1),), 0.0, 700.0, "long.TextGrid")
    with pytest.raises(LiptorchError, match=r"transcript: expected at most 600 s to voice, got 700 s"):
        synthesize_voice(long)
    with pytest.raises(LiptorchError, match=r"settings: expected VoiceSettings, got dict"):
        synthesize_voice(bad, {"rate": 16000})


# --------------------------------------------------------------------------- other transcripts, the CLI

@pytest.mark.slow
def test_demo_speaks_another_textgrid_with_its_recording(tmp_path):
    """``textgrid`` + ``audio``: that transcript is spoken and the recording is used as it is
    (no audio.wav is synthesised); the report names both."""
    from liptorch.io.wav import write_wav
    from liptorch.video.testsignal import synthetic_audio

    wav = write_wav(tmp_path / "rec.wav", synthetic_audio([(0.3, 0.4)], 2.3), 16000)
    out = tmp_path / "o" / "demo.mp4"
    lines = list(run_demo(DemoSettings(output=out, textgrid=SPEECH / "bob_may_fool.TextGrid", audio=wav,
                                       fps=FPS, postures=12, components=4, render=False)))
    assert "rendering skipped" in lines[-1]
    work = out.parent / "demo"
    rep = json.loads((work / "speak.json").read_text())
    assert rep["source"].endswith("bob_may_fool.TextGrid") and rep["frames"] == math.ceil(2.3 * FPS)
    assert rep["audio"] == {"path": str(wav), "rate": 16000, "duration_s": pytest.approx(2.3),
                            "synthesised": False}
    assert not (work / "audio.wav").exists()
    with np.load(work / "frames.npz") as z:
        gap = middle_gap_mm(z)
    bob = phones_of(SPEECH / "bob_may_fool.TextGrid")
    assert all(gap[middle_frame(a, b)] <= 0.5 for lab, a, b in bob if base(lab) in BILABIAL)


@pytest.mark.parametrize("args, pattern", [
    (["-o", "{tmp}/demo.avi"], r"error: -o: expected .*\.mp4 or \.mov"),
    (["--textgrid", "{tmp}/none.TextGrid"], r"error: --textgrid: expected an existing TextGrid"),
    (["--textgrid", str(SPEECH / "truncated.TextGrid")], r"error: .*truncated\.TextGrid: truncated"),
    (["--textgrid", str(SPEECH / "bob_may_fool.TextGrid"), "--tier", "syllables"],
     r"error: .*bob_may_fool\.TextGrid.*syllables"),
    (["--tier", "phones"], r"error: --tier: expected it with --textgrid"),
    (["--audio", __file__], r"error: --audio: expected a readable sound file"),
    (["--fps", "0"], r"error: --fps: expected"),
])
def test_demo_cli_refuses_bad_input_before_any_work(tmp_path, capsys, args, pattern):
    """A bad argument or transcript is one line, status 2, and nothing is written."""
    from liptorch.cli import main

    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "-o" not in args:
        args += ["-o", str(tmp_path / "out" / "demo.mp4")]
    assert main(["demo", *args]) == 2
    err = capsys.readouterr().err
    assert re.match(pattern, err) and err.count("\n") == 1, err
    assert not list(tmp_path.iterdir())


def test_write_wav_round_trip_and_refusals(tmp_path, voice):
    """The WAV writer keeps the samples to 16-bit precision and refuses what is not audio,
    leaving no file."""
    import soundfile

    from liptorch.errors import ConfigError
    from liptorch.io.wav import write_wav

    x, rate, _ = voice
    path = write_wav(tmp_path / "v.wav", x, rate)
    back, r = soundfile.read(path, dtype="float32")
    assert r == rate and back.shape == x.shape and np.abs(back - x).max() <= 1.0 / 32768
    assert soundfile.info(str(path)).subtype == "PCM_16"
    for bad, words in [((x * 1000).astype(np.int16), "int16"), (np.array([0.1, np.nan], np.float32), "finite"),
                       (np.zeros(0, np.float32), "(0,)")]:
        with pytest.raises(ConfigError, match="samples: expected") as e:
            write_wav(tmp_path / "bad.wav", bad, rate)
        assert words in str(e.value)
    with pytest.raises(ConfigError, match="rate: expected"):
        write_wav(tmp_path / "bad.wav", x, 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.wav"]
