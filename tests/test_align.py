"""`liptorch align`: forced alignment with PocketSphinx on a real recording (an eSpeak NG token,
tests/data/align/, with its reference alignment checked by hand), words missing from the
dictionary, words that are not what the recording says, bad recordings, input formats, text."""
import difflib
from pathlib import Path

import numpy as np
import pytest
import soundfile

from liptorch.cli import main

DATA = Path(__file__).parent / "data" / "align"
TOKEN = DATA / "bob_espeak.wav"
REFERENCE = DATA / "bob_espeak.TextGrid"
TEXT = "Bob will fetch the map from the boat, and we may buy five fish."


def _phones(path):
    from liptorch.speech.transcripts import read_textgrid

    return [(p.label.rstrip("012"), p.start_s, p.end_s) for p in read_textgrid(path, "phones").phones
            if p.label]


def _compare(hyp, ref):
    """found share of the reference's phones, boundary errors (s) of the matched ones."""
    sm = difflib.SequenceMatcher(a=[p for p, _, _ in ref], b=[p for p, _, _ in hyp], autojunk=False)
    err, found = [], 0
    for blk in sm.get_matching_blocks():
        for k in range(blk.size):
            r, h = ref[blk.a + k], hyp[blk.b + k]
            found += 1
            err += [abs(h[1] - r[1]), abs(h[2] - r[2])]
    return found / len(ref), np.asarray(err)


def _one_line_error(capsys, argv, *needles):
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    for n in needles:
        assert n in err, err
    return err


def test_token_aligned_within_tolerance_of_its_reference(tmp_path, capsys):
    """The TextGrid has MFA's layout (words + phones tiers, xmax = the recording's length,
    silences empty) and its phones lie on the hand-checked reference: ≥ 95 % of the reference's
    phones found, ≥ 80 % of their boundaries within 20 ms, ≥ 90 % within 50 ms (measured: 37 of
    38, 90.5 % and 95.9 %)."""
    from liptorch.speech.transcripts import read_textgrid

    out = tmp_path / "bob.TextGrid"
    assert main(["align", str(TOKEN), "--text", TEXT, "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    text = out.read_text(encoding="utf-8")
    assert text.startswith('File type = "ooTextFile"') and 'name = "words"' in text
    words = read_textgrid(out, "words")
    assert words.xmax == pytest.approx(soundfile.info(str(TOKEN)).duration, abs=1e-9)
    assert [p.label for p in words.phones if p.label] == ["bob", "will", "fetch", "the", "map", "from",
                                                          "the", "boat", "and", "we", "may", "buy",
                                                          "five", "fish"]
    assert words.phones[0].label == "" and words.phones[-1].label == ""  # silences: empty
    found, err = _compare(_phones(out), _phones(REFERENCE))
    assert found >= 0.95
    assert np.mean(err <= 0.020) >= 0.80 and np.mean(err <= 0.050) >= 0.90, np.round(err, 3)


def test_words_missing_from_the_dictionary_are_all_named(tmp_path, capsys):
    out = tmp_path / "x.TextGrid"
    _one_line_error(capsys, ["align", str(TOKEN), "--text", "Bob yknow will fetch the zorblat map",
                             "-o", str(out)], "yknow", "zorblat", "--dictionary", "Y AH N OW")
    assert not out.exists()
    # given with --dictionary (stress digits kept in the phones tier), the word is aligned
    extra = tmp_path / "extra.dict"
    extra.write_text(";;; my words\nbobbo B AA1 B\n")
    assert main(["align", str(TOKEN), "--text", TEXT.replace("Bob", "Bobbo"), "--dictionary",
                 str(extra), "-o", str(out)]) == 0
    first = [p for p in _phones(out)][:3]
    from liptorch.speech.transcripts import read_textgrid

    labels = [p.label for p in read_textgrid(out, "phones").phones if p.label]
    assert labels[:3] == ["B", "AA1", "B"] and [p for p, _, _ in first] == ["B", "AA", "B"]
    bad = tmp_path / "bad.dict"
    bad.write_text("bobbo B QX B\n")
    _one_line_error(capsys, ["align", str(TOKEN), "--text", "bobbo", "--dictionary", str(bad), "-o",
                             str(out)], "line 1", "QX")


@pytest.mark.parametrize("text", ["Bob will fetch the map",            # the second half missing
                                  "the map from the boat and we may buy five fish",  # the first
                                  "Bob fetch map the and may five",  # every other word
                                  "A large size in stockings is hard to sell."])     # another
def test_words_not_said_are_refused_and_force_warns(tmp_path, capsys, text):
    out = tmp_path / "x.TextGrid"
    _one_line_error(capsys, ["align", str(TOKEN), "--text", text, "-o", str(out)], "text:")
    assert not out.exists()


def test_force_writes_with_a_warning_naming_the_stretch(tmp_path, capsys):
    import re

    out = tmp_path / "x.TextGrid"
    err = _one_line_error(capsys, ["align", str(TOKEN), "--text", "Bob will fetch the map", "-o",
                                   str(out)], "implausible", "--force")
    assert re.search(r"\d+\.\d\d-\d+\.\d\d s", err)
    assert main(["align", str(TOKEN), "--text", "Bob will fetch the map", "--force", "-o",
                 str(out)]) == 0
    warn = capsys.readouterr().err
    assert out.exists() and "implausible" in warn and re.search(r"\d+\.\d\d-\d+\.\d\d s", warn)
    assert main(["align", str(TOKEN), "--text", TEXT, "-o", str(tmp_path / "ok.TextGrid")]) == 0
    assert "implausible" not in capsys.readouterr().err  # the right words: no warning


def _speech(rate=16000):
    x, r = soundfile.read(str(TOKEN), dtype="float64")
    assert r == rate
    return x


@pytest.mark.parametrize("kind, needle", [
    ("silence", "silence"), ("short", "at least 0.2 s"), ("clipped", "clipped"),
    ("tone", "steady sound"), ("noise", "steady sound"), ("text", "soundfile can read"),
    ("missing", "existing sound file")])
def test_bad_recordings_are_one_line_errors(tmp_path, capsys, kind, needle):
    rate, n = 16000, 32000
    t = np.arange(n) / rate
    path = tmp_path / f"{kind}.wav"
    if kind == "silence":
        soundfile.write(str(path), np.zeros(n), rate, subtype="PCM_16")
    elif kind == "short":
        soundfile.write(str(path), _speech()[8000:9600], rate, subtype="PCM_16")
    elif kind == "clipped":
        soundfile.write(str(path), np.clip(_speech() * 8, -1, 1), rate, subtype="PCM_16")
    elif kind == "tone":
        soundfile.write(str(path), 0.3 * np.sin(2 * np.pi * 440 * t), rate, subtype="PCM_16")
    elif kind == "noise":
        soundfile.write(str(path), np.random.default_rng(0).normal(0, 0.1, n), rate, subtype="PCM_16")
    elif kind == "text":
        path.write_text("not a recording\n")
    out = tmp_path / "x.TextGrid"
    _one_line_error(capsys, ["align", str(path), "--text", "Bob will fetch the map", "-o", str(out)],
                    "audio:", needle)
    assert not out.exists()


@pytest.mark.parametrize("rate, channels, subtype, fmt", [
    (44100, 2, "PCM_24", "WAV"), (48000, 1, "FLOAT", "WAV"), (22050, 1, "PCM_U8", "WAV"),
    (8000, 1, "PCM_32", "WAV"), (32000, 2, "PCM_16", "FLAC"), (16000, 1, "VORBIS", "OGG")])
def test_input_formats_align_alike(tmp_path, rate, channels, subtype, fmt):
    """Stereo, 44.1/48/22.05/32 kHz, 8/24/32-bit integer and float WAV, FLAC and OGG: the same
    words, xmax the file's length, phones within 20 ms of the 16 kHz mono file's for ≥ 80 % of the
    boundaries (8 kHz: the telephone band, ≥ 60 %)."""
    from math import gcd

    from scipy.signal import resample_poly

    from liptorch.speech.align import align

    x = _speech()
    g = gcd(rate, 16000)
    y = resample_poly(x, rate // g, 16000 // g) * 0.9
    if channels == 2:
        y = np.stack([y, 0.8 * y], axis=1)
    path = tmp_path / f"t.{fmt.lower()}"
    soundfile.write(str(path), y, rate, subtype=subtype, format=fmt)
    got = align(path, TEXT)
    base = align(TOKEN, TEXT)
    assert got.xmax == pytest.approx(soundfile.info(str(path)).duration, abs=1e-9)
    assert [w.label for w in got.words] == [w.label for w in base.words]
    hyp = [(p.label, p.start, p.end) for p in got.phones]
    found, err = _compare(hyp, [(p.label, p.start, p.end) for p in base.phones])
    assert found >= 0.95 and np.mean(err <= 0.020) >= (0.6 if rate == 8000 else 0.8)


def test_text_is_normalised_as_typed_and_numbers_refused():
    from liptorch.speech.align_text import normalise_words
    from liptorch.speech.errors import AlignmentError

    assert normalise_words("Don't break the glass!") == ["don't", "break", "the", "glass"]
    assert normalise_words("\u201cAn X-ray,\u201d she said \u2014 DON\u2019T\u2026 (twice).") == [
        "an", "x-ray", "she", "said", "don't", "twice"]
    assert normalise_words("'Tis well-known -- 'quoted'") == ["tis", "well-known", "quoted"]
    with pytest.raises(AlignmentError, match=r"'42', '3rd'.*forty-two"):
        normalise_words("I have 42 cats, the 3rd is 42")
    with pytest.raises(AlignmentError, match="at least one word"):
        normalise_words(" ?! ")


def test_hyphenated_word_not_in_the_dictionary_is_its_parts():
    from liptorch.speech.align_text import Lexicon

    lex = Lexicon({"bob": "B AA B", "map": "M AE P"}.get)
    assert lex.pronunciations("bob-map")[0].phones == ("B", "AA", "B", "M", "AE", "P")
    assert lex.pronunciations("bob-zzz") == []


def test_speak_refuses_alignment_arguments_out_of_place(tmp_path, capsys):
    base = ["speak", "s.pt", "m.npz", "-o", str(tmp_path / "f.npz")]
    _one_line_error(capsys, base + ["--text", "Bob"], "--audio")
    tg = Path(__file__).parent / "data" / "speech" / "bob_may_fool.TextGrid"
    _one_line_error(capsys, base + ["--textgrid", str(tg), "--dictionary", "x.dict"], "--dictionary")
    _one_line_error(capsys, base + ["--text", "Bob", "--textgrid", str(tg)], "not allowed")


@pytest.mark.slow
def test_speak_audio_text_aligns_speaks_and_renders(tmp_path, capsys):
    """`speak --audio token.wav --text "…"` aligns and speaks in one step (frames lasting the
    recording, the alignment written with --textgrid-out and in the report); `render --audio`
    then gives a video of the recording's length with its audio."""
    import json

    from conftest import ict_cli_speaker
    from liptorch.speaking.framesfile import load_frames
    from liptorch.video.probing import probe
    from liptorch.speech.transcripts import read_textgrid

    d = ict_cli_speaker(tmp_path)
    out, tg, rep = tmp_path / "f.npz", tmp_path / "a.TextGrid", tmp_path / "s.json"
    assert main(["speak", str(d / "speaker.pt"), str(d / "motion.npz"), "--audio", str(TOKEN),
                 "--text", TEXT, "--textgrid-out", str(tg), "--fps", "25", "-o", str(out),
                 "--report", str(rep)]) == 0
    duration = soundfile.info(str(TOKEN)).duration
    ff = load_frames(out)
    assert ff.n_frames == int(np.ceil(duration * 25 - 1e-9))
    doc = json.loads(rep.read_text())
    assert doc["audio"] == str(TOKEN) and doc["alignment"]["words"] == 14
    phones = read_textgrid(tg).phones
    assert doc["phoneset"] == "arpabet" and doc["phones"] == len(phones)
    labials = [c for c in doc["closures"] if c["kind"] == "bilabial"]
    # bob, map, from, boat, may, buy: 8 of /p b m/, each sealed at its middle
    bilabial = [p for p in phones if p.label in ("P", "B", "M")]
    assert len(labials) == len(bilabial) == 8
    for c, p in zip(labials, bilabial):  # spoken from exactly the alignment --textgrid-out holds
        assert (c["start_s"], c["end_s"]) == pytest.approx((p.start_s, p.end_s), abs=1e-6)
        assert c["gap_mm"] <= 0.5
    video = tmp_path / "v.mp4"
    assert main(["render", str(out), "--audio", str(TOKEN), "--size", "64x48", "--no-antialias",
                 "-o", str(video)]) == 0
    info = probe(video)
    assert info["has_audio"] and abs(info["duration_s"] - duration) <= 1 / 25 + 1e-6


def test_text_file_and_its_errors(tmp_path, capsys):
    """--text-file reads UTF-8 (a BOM, CRLF line ends, curly apostrophes); a missing file and
    bytes that are not UTF-8 are one line each."""
    words = tmp_path / "words.txt"
    words.write_bytes("\ufeffBob will fetch the map\r\nfrom the boat, and we may buy five fish.\r\n"
                      .encode("utf-8"))
    out = tmp_path / "w.TextGrid"
    assert main(["align", str(TOKEN), "--text-file", str(words), "-o", str(out)]) == 0
    from liptorch.speech.transcripts import read_textgrid

    assert len([p for p in read_textgrid(out, "words").phones if p.label]) == 14
    _one_line_error(capsys, ["align", str(TOKEN), "--text-file", str(tmp_path / "no.txt"), "-o",
                             str(out)], "--text-file", "no.txt")
    words.write_bytes(b"Bob \xff will")
    _one_line_error(capsys, ["align", str(TOKEN), "--text-file", str(words), "-o", str(out)],
                    "--text-file", "UTF-8")
