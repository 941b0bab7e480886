"""Stimuli from transcripts (issue 11, item 3): manifest rows that speak a TextGrid instead of
replaying coefficients, McGurk sets in one manifest (visual /ba/ from its TextGrid, ``dub:`` a
/ga/ WAV), visual continua that blend two TextGrids' tracks (/ba/ → /da/), bad transcript rows
that fail alone, and old eight-column manifests that resume as before.

The speaker is the small ICT one of test_compose (default lip parameters, 8 motion components
fitted to 30 ICT postures, so its motion model has the ICT expression modes the viseme targets
need); the tokens are tests/data/speech/{ba,da,ga}.TextGrid (MFA long format, ARPAbet), and the
videos 160×120.
"""
from __future__ import annotations

import csv
import hashlib
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from liptorch.cli import main

from helpers.ict_frames import build_ict_frames
from helpers.measure import gap_mid

from conftest import read_index, write_manifest

SPEECH = Path(__file__).parent / "data" / "speech"
RATE = 16000
FPS = 20   # the manifest test's speech rate: few frames to render
STEPS = (0.0, 0.25, 0.5, 0.75, 1.0)
BA_MID_S = 0.35   # the middle of /b/ in ba.TextGrid (0.30-0.40 s)
HEADER = ["name", "frames", "speaker", "motion", "coeffs", "audio", "condition", "camera",
          "transcript", "tier", "blend"]


@pytest.fixture(scope="module")
def rig():
    ict = build_ict_frames()
    return {"speaker": ict["speaker"], "motion": ict["motion"]}


@pytest.fixture(scope="module")
def files(tmp_path_factory, rig):
    """speaker.pt, motion.npz, the three TextGrids (copies: tests change them) and their WAVs,
    each a noise burst at its own time, so a video's audio tells which WAV it carries."""
    import soundfile

    from liptorch.fitting.speaker import save_speaker
    from liptorch.video.testsignal import synthetic_audio
    from liptorch.motion.pca import save_motion

    d = tmp_path_factory.mktemp("stim_tg")
    save_speaker(d / "speaker.pt", rig["speaker"])
    save_motion(rig["motion"], d / "motion.npz")
    for name, burst, dur in (("ba", (0.30, 0.45), 0.9), ("da", (0.10, 0.2), 0.8),
                             ("ga", (0.55, 0.7), 0.85)):
        shutil.copy(SPEECH / f"{name}.TextGrid", d / f"{name}.TextGrid")
        soundfile.write(d / f"{name}.wav", synthetic_audio([burst], dur, RATE, seed=len(name)),
                        RATE)
    return d


def _step_gaps(utts, frame):
    return [float(gap_mid(u.lips, u.frames)[frame]) for u in utts]


# ---- the continuum itself (no rendering) -----------------------------------------------------

@pytest.mark.slow
def test_continuum_ba_da_opens_monotonically(rig):
    """/ba/ → /da/ in 5 steps: the aperture at /b/'s middle (measured on the lips alone) goes
    from sealed to the /da/ opening, rising at every step; w = 0 is exactly `speak` of /ba/;
    every step lasts /ba/; nothing penetrates."""
    from liptorch.speaking.utterance import SpeakSettings, speak, speak_continuum
    from liptorch.speech.transcripts import read_transcript

    ba, da = (read_transcript(SPEECH / f"{n}.TextGrid") for n in ("ba", "da"))
    st = SpeakSettings(fps=60)
    steps = speak_continuum(rig["speaker"], rig["motion"], [(ba, da, w) for w in STEPS], st)
    (plain,) = speak(rig["speaker"], rig["motion"], [ba], st)
    mid = round(BA_MID_S * 60)
    gaps = _step_gaps(steps, mid)
    # measured: -0.63, -0.01, 0.90, 2.32, 3.83 mm.  Probe: with the closure left at full
    # strength for w <= 0.5 (a threshold instead of the scaled closure) the first three steps
    # are all sealed and the 0.4 mm rise per step fails.
    assert gaps[0] <= 0.5 and gaps[-1] >= 3.0, gaps
    assert all(b - a >= 0.4 for a, b in zip(gaps, gaps[1:])), gaps
    assert [u.frames.n_frames for u in steps] == [math.ceil(0.9 * 60)] * 5
    np.testing.assert_allclose(steps[0].lips, plain.lips, atol=1e-5)
    assert [c["gap_mm"] for c in steps[0].report["closures"]] == pytest.approx(
        [c["gap_mm"] for c in plain.report["closures"]], abs=1e-4)
    assert all(u.report["max_penetration_mm"] <= 0.1 for u in steps)
    # the strength of /b/'s closure follows w, and the report says so
    assert [u.report["closures"][1]["strength"] for u in steps] == pytest.approx(
        [1 - w for w in STEPS])
    assert all(u.report["continuum"]["alignment"] == "phones" for u in steps)
    # the open vowel stays open all along
    vowel = round(0.51 * 60)
    assert min(_step_gaps(steps, vowel)) > 3.0


@pytest.mark.slow
def test_continuum_da_ba_closes_on_the_partners_bilabial(rig):
    """/da/ → /ba/ (A has no bilabial, B has): B's /b/ request lands on A's /d/ (warped), with
    strength w, so the lips there close step by step and are sealed at w = 1."""
    from liptorch.speaking.utterance import SpeakSettings, speak_continuum
    from liptorch.speech.transcripts import read_transcript

    ba, da = (read_transcript(SPEECH / f"{n}.TextGrid") for n in ("ba", "da"))
    steps = speak_continuum(rig["speaker"], rig["motion"], [(da, ba, w) for w in (0, .5, 1)],
                            SpeakSettings(fps=60))
    d_mid = round(0.29 * 60)      # /d/ 0.25-0.33 s in da.TextGrid
    rows = [[c for c in u.report["partner_closures"] if c["kind"] == "bilabial"] for u in steps]
    assert all(len(r) == 1 and abs(r[0]["middle_frame"] - d_mid) <= 1 for r in rows), rows
    assert [r[0]["strength"] for r in rows] == pytest.approx([0, .5, 1])
    gaps = _step_gaps(steps, d_mid)
    # measured 3.70, 0.88, -0.63 mm (probe: B's requests left out, the strengths are 0 and the
    # last step stays open)
    assert gaps[0] > 3.0 and gaps[0] - gaps[1] > 1.0 and gaps[2] <= 0.5, gaps
    assert [len(u.lips) for u in steps] == [math.ceil(0.8 * 60)] * 3


@pytest.mark.slow
def test_continuum_time_base(rig):
    """B is put on A's time phone by phone (/d/'s start onto /b/'s, /d/'s end onto /b/'s),
    or linearly when the non-silence phone counts differ."""
    from liptorch.speech.continuum import blend_tracks
    from liptorch.speech.track import utterance_tracks
    from liptorch.speech.transcripts import read_transcript

    ba, da, bob = (read_transcript(SPEECH / f"{n}.TextGrid")
                   for n in ("ba", "da", "mfa_arpa_long"))
    fps = 60
    t_ba, t_da, t_bob = utterance_tracks([ba, da, bob], rig["motion"], fps).tracks
    full = blend_tracks(t_ba, ba, t_da, da, 1.0)
    c, d = full.coeffs.double(), t_da.coeffs.double()
    # /b/ starts at 0.30 s (A frame 18), /d/ at 0.25 s (B frame 15)
    np.testing.assert_allclose(c[18], d[15], atol=1e-9)
    # /b/ ends at 0.40 s (A frame 24), /d/ at 0.33 s = B frame 19.8
    np.testing.assert_allclose(c[24], 0.2 * d[19] + 0.8 * d[20], atol=1e-9)
    # halfway between: A 0.35 s is B 0.29 s (B frame 17.4)
    np.testing.assert_allclose(c[21], 0.6 * d[17] + 0.4 * d[18], atol=1e-9)
    half = blend_tracks(t_ba, ba, t_da, da, 0.5)
    np.testing.assert_allclose(half.coeffs.double(), 0.5 * t_ba.coeffs.double() + 0.5 * c,
                               atol=1e-6)
    assert full.report["alignment"] == "phones" and len(full.time) == len(t_ba.time)
    # 5 speech phones against 2: linear in time, B's 0.8 s onto A's 1.2 s
    lin = blend_tracks(t_bob, bob, t_da, da, 1.0)
    assert lin.report["alignment"] == "time" and len(lin.time) == math.ceil(1.2 * fps)
    b_time = 36 / fps * 0.8 / 1.2   # A frame 36 (0.6 s) is B 0.4 s = B frame 24
    np.testing.assert_allclose(lin.coeffs[36].double(), d[round(b_time * fps)], atol=1e-9)
    # B's closure requests (/da/ has one: its leading silence) land on A's grid, stretched
    (r,) = t_da.requests.closures
    assert r.kind == "silence" and r.first_frame == 0
    np.testing.assert_array_equal(np.flatnonzero(lin.sealed_b),
                                  np.arange(math.floor(r.last_frame * 1.2 / 0.8 + 1e-9) + 1))


# ---- manifests -------------------------------------------------------------------------------

def _write_manifest(path, rows, header=HEADER):
    return write_manifest(path, rows, header)


def _onset_s(path, thresh=0.1):
    from liptorch.video.audio import read_audio

    samples, rate, start = read_audio(path)
    return start + np.flatnonzero(np.abs(samples).max(axis=1) > thresh)[0] / rate


def _decode(path):
    import av

    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24").astype(int) for f in c.decode(c.streams.video[0])]


def _row(name, transcript="", audio="ba.wav", condition="av", tier="", blend="", frames="",
         coeffs=""):
    spk = "" if frames else "speaker.pt"
    mot = "" if frames else "motion.npz"
    return [name, frames, spk, mot, coeffs, audio, condition, "", transcript, tier, blend]


@pytest.mark.slow
def test_mcgurk_and_continuum_manifest(files, gl, tmp_path, capsys, monkeypatch):
    """One manifest: /ba/ from its TextGrid with its own audio and dubbed with /ga/'s WAV (the
    video has /ga/'s audio and lasts the /ba/ TextGrid), a /ba/→/da/ continuum, and bad rows
    that fail alone with one line naming the row, the column and the value.  /ba/'s TextGrid
    is read and animated once for all its rows; a re-run skips everything, and a changed
    TextGrid re-makes exactly the rows that use it."""
    import liptorch.speaking.utterance as utterance
    import liptorch.speech.transcripts as transcripts
    from liptorch.video.probing import probe

    d = files
    bad_tg = d / "unclosed.TextGrid"
    shutil.copy(SPEECH / "unclosed_quote.TextGrid", bad_tg)
    shutil.copy(SPEECH / "hello.pho", d / "hello.pho")
    (d / "qq.TextGrid").write_text((d / "ba.TextGrid").read_text().replace('"B"', '"QQ9"'))
    # the `speak` CLI's frames file of /ba/, shown through a plain frames row
    assert main(["speak", str(d / "speaker.pt"), str(d / "motion.npz"), "--textgrid",
                 str(d / "ba.TextGrid"), "--fps", str(FPS), "-o", str(d / "ba_frames.npz")]) == 0
    rows = [
        _row("ba_av", "ba.TextGrid"),
        _row("mcgurk", "ba.TextGrid", condition="dub:ga.wav"),
        _row("ref", frames="ba_frames.npz"),
        *[_row(f"ba_da_{k}", "ba.TextGrid", condition="video-only", tier="phones",
               blend=f"da.TextGrid:{w:g}")
          for k, w in enumerate((0.0, 1.0))],
        _row("bad_tg", "unclosed.TextGrid"),
        _row("bad_phone", "qq.TextGrid"),
        _row("bad_weight", "ba.TextGrid", blend="da.TextGrid:1.5"),
        _row("bad_both", "ba.TextGrid", coeffs="ba.wav"),
        _row("bad_tier", "ba.TextGrid", tier="syllables"),
        _row("bad_pho_tier", "hello.pho", tier="phones"),
        _row("bad_partner", "ba.TextGrid", blend="db.TextGrid:0.5"),
    ]
    manifest = _write_manifest(d / "manifest.csv", rows)
    bad = {"bad_tg": (7, "transcript: ", "unclosed.TextGrid: line 22: unclosed quote"),
           "bad_phone": (8, "transcript: ", "unknown arpabet phone 'QQ9' at 0.300-0.400 s"),
           "bad_weight": (9, "blend: ", "'da.TextGrid:1.5'"),
           "bad_both": (10, "transcript: ", "coeffs 'ba.wav' and transcript 'ba.TextGrid'"),
           "bad_tier": (11, "transcript: ", "tier='syllables'"),
           "bad_pho_tier": (12, "transcript: ", "hello.pho: tier='phones': a .pho file has no "
                                                "tiers"),
           "bad_partner": (13, "blend: ", "expected an existing file, got 'db.TextGrid'")}
    reads, spoken, blended = [], [], []
    real_read, real_speak, real_cont = (transcripts.read_transcript, utterance.speak,
                                        utterance.speak_continuum)
    monkeypatch.setattr(transcripts, "read_transcript",
                        lambda p, tier=None: reads.append((Path(p).name, tier))
                        or real_read(p, tier))
    monkeypatch.setattr(utterance, "speak", lambda s, m, trs, *a, **k: spoken.extend(
        Path(t.source).name for t in trs) or real_speak(s, m, trs, *a, **k))
    monkeypatch.setattr(utterance, "speak_continuum", lambda s, m, st, *a, **k: blended.extend(
        st) or real_cont(s, m, st, *a, **k))
    out = tmp_path / "out"
    argv = ["stimuli", str(manifest), "-o", str(out), "--size", "160x120", "--speech-fps",
            str(FPS)]
    capsys.readouterr()
    assert main(argv) == 2
    cap = capsys.readouterr()
    assert "7 of 12 rows failed" in cap.err and cap.err.count("\n") == 1
    idx = read_index(out)
    for name, (line, col, what) in bad.items():
        err = idx[name]["error"]
        assert idx[name]["status"] == "error" and not (out / f"{name}.mp4").exists()
        assert err.startswith(f"manifest line {line}: {col}") and what in err, err
        assert "\n" not in err
        printed = [ln for ln in cap.out.splitlines() if ln.startswith(f"failed {name}: ")]
        assert len(printed) == 1 and what in printed[0]
    good = [r[0] for r in rows if not r[0].startswith("bad")]
    assert all(idx[n]["status"] == "ok" for n in good)
    # every (transcript, tier) read once, /ba/ spoken once for its two plain rows
    assert len(reads) == len(set(reads)) and {("ba.TextGrid", None), ("ba.TextGrid", "phones"),
                                              ("da.TextGrid", "phones")} <= set(reads)
    assert spoken == ["ba.TextGrid"] and len(blended) == 2
    # McGurk: /ga/'s audio (its burst at 0.55 s, /ba/'s is at 0.30 s), the /ba/ TextGrid's
    # length: the fewest whole frames that last its xmax, 0.9 s (18 at 20 fps)
    n = math.ceil(0.9 * FPS)
    for name in ("ba_av", "mcgurk", "ba_da_0"):
        info = probe(out / f"{name}.mp4")
        assert info["frames"] == n and info["fps"] == FPS, (name, info)
        assert idx[name]["frames"] == str(n)
        assert 0.9 <= float(idx[name]["duration_s"]) < 0.9 + 1 / FPS
    assert abs(_onset_s(out / "mcgurk.mp4") - 0.55) < 0.02  # AAC smears onsets by ~6 ms
    assert abs(_onset_s(out / "ba_av.mp4") - 0.30) < 0.02
    assert not probe(out / "ba_da_1.mp4")["has_audio"]
    # the transcript row shows exactly what `speak` + a frames row shows (probe: the row spoken
    # with rest="open" differs), the continuum's w = 0 is exactly /ba/, and w = 1 differs at
    # /b/'s middle (open lips; probe: the weight ignored) but not at the start (rest, sealed)
    v_av, v_ref = _decode(out / "ba_av.mp4"), _decode(out / "ref.mp4")
    v0, v1 = _decode(out / "ba_da_0.mp4"), _decode(out / "ba_da_1.mp4")
    mid = round(BA_MID_S * FPS)
    assert len(v_av) == len(v_ref) and all(np.array_equal(a, b) for a, b in zip(v_av, v_ref))
    assert all(np.array_equal(a, b) for a, b in zip(v_av, v0))  # w = 0 is (1 - 0)·A + 0·B
    assert np.abs(v1[mid] - v0[mid]).mean() > 1.0 and np.abs(v1[2] - v0[2]).mean() < 0.5

    # a re-run skips every good row; a changed partner TextGrid re-makes only the blend rows,
    # a changed /ba/ TextGrid every row that speaks it
    assert main(argv) == 2
    assert capsys.readouterr().out.count("skipped ") == len(good)
    da = d / "da.TextGrid"
    da.write_text(da.read_text().replace("xmax = 0.33 ", "xmax = 0.34 ").replace(
        "xmin = 0.33 ", "xmin = 0.34 "))
    assert main(argv) == 2
    printed = capsys.readouterr().out
    assert all(f"made ba_da_{k}.mp4" in printed for k in range(2))
    assert all(f"skipped {n}:" in printed for n in ("ba_av", "mcgurk", "ref"))
    ba = d / "ba.TextGrid"
    ba.write_text(ba.read_text().replace('name = "words"', 'name = "word"'))
    few = _write_manifest(d / "few.csv", [r for r in rows if r[0] in ("ba_av", "ref")])
    assert main(["stimuli", str(few), *argv[2:]]) == 0
    printed = capsys.readouterr().out
    assert "made ba_av.mp4" in printed and "skipped ref:" in printed


def test_old_manifest_resumes_unchanged(tmp_path):
    """An index.csv written before transcript rows existed still resumes: an eight-column
    manifest's rows keep their inputs checksum (so nothing is re-made), and so do the same rows
    under a header with the transcript columns left empty.  The inputs are arbitrary bytes: a
    row that were re-made would fail on them."""
    from liptorch.stimuli import StimuliSettings, VideoSettings, make_stimuli

    (tmp_path / "frames.npz").write_bytes(b"old frames bytes\n")
    (tmp_path / "a.wav").write_bytes(b"old wav bytes\n")
    (tmp_path / "b.wav").write_bytes(b"old dub bytes\n")
    out = tmp_path / "out"
    out.mkdir()
    # the checksums the code before this change wrote for these rows at 160x120
    golden = {"av": "9e7cfca3461481c07fb25fc9db34f56537b30f9f4a008abcbbcd5bcdeabadbf3",
              "mcg": "67129962568b779aba9440240eb237fd7e987588d11141f5c5ea19a15ac84de7"}
    rows = [["av", "frames.npz", "", "", "", "a.wav", "av", "front"],
            ["mcg", "frames.npz", "", "", "", "a.wav", "dub:b.wav", ""]]
    index = [["name", "file", "condition", "duration_s", "frames", "fps", "audio_offset_ms",
              "sha256", "status", "error", "inputs_sha256"]]
    for name, *_, cond, _cam in rows:
        (out / f"{name}.mp4").write_bytes(f"video {name}".encode())
        sha = hashlib.sha256(f"video {name}".encode()).hexdigest()
        index.append([name, f"{name}.mp4", cond, "0.240000", "6", "25/1", "0", sha, "ok", "",
                      golden[name]])
    with open(out / "index.csv", "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(index)
    settings = StimuliSettings(video=VideoSettings(width=160, height=120))
    old = _write_manifest(tmp_path / "old.csv", rows, HEADER[:8])
    res = make_stimuli(old, out, settings)
    assert res.skipped == ["av", "mcg"] and not res.made and not res.failed
    wide = _write_manifest(tmp_path / "wide.csv", [r + ["", "", ""] for r in rows])
    res = make_stimuli(wide, out, settings)
    assert res.skipped == ["av", "mcg"] and not res.made and not res.failed
    assert [r.inputs_sha256 for r in res.rows] == [golden["av"], golden["mcg"]]


def test_manifest_header_errors(tmp_path):
    """Transcript columns after the eight, in any order, once each; anything else is the
    run's one error naming the header."""
    from liptorch.errors import ConfigError
    from liptorch.stimuli.manifest import read_manifest

    ok = _write_manifest(tmp_path / "ok.csv", [["r", "f.npz", "", "", "", "", "video-only", "",
                                                "x.TextGrid", "phones"]],
                         HEADER[:8] + ["blend", "transcript", "tier"])
    (r,) = read_manifest(ok)
    assert (r.blend, r.transcript, r.tier) == ("x.TextGrid", "phones", "")
    for header in (HEADER[:8] + ["textgrid"], HEADER[:8] + ["tier", "tier"],
                   ["transcript"] + HEADER[:8]):
        bad = _write_manifest(tmp_path / "bad.csv", [], header)
        with pytest.raises(ConfigError, match=r"expected the header name,frames,.*camera "
                                              r"\(optionally followed by any of transcript, "
                                              r"tier, blend, text, recording\), got "
                                              + ",".join(header)):
            read_manifest(bad)


@pytest.mark.slow
def test_cli_speech_options_refused(files, tmp_path, capsys):
    """The transcript rows' options are checked before any row: one line, nothing written."""
    manifest = _write_manifest(tmp_path / "m.csv", [_row("r", "ba.TextGrid")])
    out = tmp_path / "out"
    for args, what in ((["--speech-fps", "0"], "--speech-fps: "),
                       (["--synth-seed", "-1"], "--synth-seed: "),
                       (["--visemes", str(tmp_path / "none.json")], "--visemes: ")):
        capsys.readouterr()
        assert main(["stimuli", str(manifest), "-o", str(out), *args]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {what}") and err.count("\n") == 1, err
        assert not out.exists()


@pytest.mark.slow
def test_speak_settings_are_in_the_inputs_checksum(files, tmp_path, monkeypatch):
    """A transcript row is made again when a speak setting changes (frame rate, rest, viseme
    table) and skipped when nothing does.  The encoder is replaced by a stand-in that records
    the frames file it is given (the skip logic is what is tested here, not the video)."""
    import json

    import liptorch.stimuli as stimuli
    import liptorch.stimuli.run as stimuli_run
    from liptorch.stimuli.one_video import VideoResult
    from liptorch.speaking.utterance import SpeakSettings

    given = []

    def fake_render(ff, path, vs, progress=None):
        given.append((ff.n_frames, float(ff.fps)))
        path.write_bytes(f"{ff.n_frames} frames".encode())
        return VideoResult(path, ff.n_frames, ff.fps, ff.n_frames / float(ff.fps), None,
                           ff.n_frames, 0.0, 0.0, [])

    monkeypatch.setattr(stimuli_run, "render_video", fake_render)
    manifest = _write_manifest(files / "one.csv", [_row("r", "ba.TextGrid",
                                                        condition="video-only")])
    table = tmp_path / "visemes.json"
    table.write_text(json.dumps({"phones": {"AA1": "mid"}}))
    out = tmp_path / "out"
    video = stimuli.VideoSettings(width=160, height=120)
    runs = [SpeakSettings(fps=20), SpeakSettings(fps=20), SpeakSettings(fps=25),
            SpeakSettings(fps=25, rest="open"), SpeakSettings(fps=25, rest="open", visemes=table),
            SpeakSettings(fps=25, rest="open", visemes=table)]
    made = []
    for i, sp in enumerate(runs):
        if i == 5:
            table.write_text(json.dumps({"phones": {"AA1": "open"}}))  # same path, new bytes
        res = stimuli.make_stimuli(manifest, out, stimuli.StimuliSettings(video=video, speak=sp))
        assert not res.failed, res.rows
        made.append(bool(res.made))
    assert made == [True, False, True, True, True, True]
    assert given[0] == (18, 20.0) and given[1] == (23, 25.0)
