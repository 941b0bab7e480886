"""``liptorch render`` and ``liptorch stimuli`` end to end on a small ICT frames file (160x120,
6 frames): audio at an offset, PNG sequences, nearest-time resampling, render errors, manifest
rows that fail alone, and resuming.  Without a working EGL/OSMesa backend the tests are skipped,
except under ``CI=true`` where they fail.
"""
from __future__ import annotations

import dataclasses
import hashlib
from fractions import Fraction

import numpy as np
import pytest

from liptorch.cli import main
from liptorch.errors import RenderError

from helpers.ict_frames import JAW, OPEN, build_ict_frames

from conftest import read_index, write_manifest

FPS = 25
N = len(JAW)
RATE = 16000


@pytest.fixture(scope="module")
def data(tmp_path_factory, gl):
    """frames.npz, speaker.pt, motion.npz, coeffs.npz and two WAVs in one folder."""
    import soundfile

    from liptorch.speaking.framesfile import save_frames
    from liptorch.motion.pca import save_motion
    from liptorch.fitting.speaker import save_speaker
    from liptorch.video.testsignal import synthetic_audio

    d = tmp_path_factory.mktemp("stim")
    ict = build_ict_frames()
    save_frames(ict["ff"], d / "frames.npz")
    save_speaker(d / "speaker.pt", ict["speaker"])
    save_motion(ict["motion"], d / "motion.npz")
    np.savez(d / "coeffs.npz", coeffs=ict["coeffs"].numpy(), fps=np.array(FPS))
    dur = N / FPS
    soundfile.write(d / "a.wav", synthetic_audio([(0.02, 0.08)], dur, RATE, seed=1), RATE)
    soundfile.write(d / "b.wav", synthetic_audio([(0.14, 0.2)], dur, RATE, seed=2), RATE)
    return {"dir": d, "ff": ict["ff"]}


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _no_temp_files(*dirs):
    for d in dirs:
        left = [p.name for p in d.iterdir() if ".tmp-" in p.name]
        assert not left, left


def _decode_frames(path):
    import av

    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(c.streams.video[0])]


def _onset_s(path, thresh=0.1):
    from liptorch.video.audio import read_audio

    samples, rate, start = read_audio(path)
    hit = np.flatnonzero(np.abs(samples).max(axis=1) > thresh)
    return start + hit[0] / rate


# ---- liptorch render -------------------------------------------------------------------------

@pytest.mark.slow
def test_cli_render_audio_offset_and_pngs(data, tmp_path, capsys):
    from liptorch.video.probing import probe

    out = tmp_path / "out.mp4"
    pngs = tmp_path / "pngs"
    rc = main(["render", str(data["dir"] / "frames.npz"), "-o", str(out), "--audio",
               str(data["dir"] / "a.wav"), "--audio-offset-ms", "120", "--size", "160x120",
               "--camera", "three-quarter", "--png-dir", str(pngs)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert f"{N} frames at {FPS} fps" in printed and "+120 ms" in printed
    info = probe(out)
    assert info["frames"] == N and info["fps"] == FPS
    assert (info["width"], info["height"]) == (160, 120)
    assert info["has_audio"] and info["audio_codec"] == "aac"
    assert abs(info["audio_start_s"] - 0.120) < 0.001
    assert abs(_onset_s(out) - (0.120 + 0.02)) < 0.003   # the burst itself moved by the offset
    files = sorted(p.name for p in pngs.iterdir())
    assert files == [f"frame_{k:06d}.png" for k in range(N)]
    _no_temp_files(tmp_path, pngs)
    # the PNGs are the video's frames (up to H.264 loss)
    from PIL import Image

    png = np.asarray(Image.open(pngs / f"frame_{OPEN:06d}.png")).astype(int)
    vid = _decode_frames(out)[OPEN].astype(int)
    assert np.abs(png - vid).mean() < 6


@pytest.mark.slow
def test_cli_render_mov_resampled_and_negative_offset(data, tmp_path):
    from liptorch.video.probing import probe

    out = tmp_path / "out.mov"
    rc = main(["render", str(data["dir"] / "frames.npz"), "-o", str(out), "--audio",
               str(data["dir"] / "b.wav"), "--audio-offset-ms", "-40", "--size", "160x120",
               "--fps", "50"])
    assert rc == 0
    info = probe(out)
    assert info["frames"] == 2 * N and info["fps"] == 50
    assert info["audio_codec"] == "pcm_s16le" and abs(info["audio_start_s"]) < 0.001
    assert abs(_onset_s(out) - (0.14 - 0.04)) < 0.001
    frames = _decode_frames(out)
    # nearest time at twice the rate: every animation frame is shown twice
    for j in range(0, 2 * N, 2):
        assert np.abs(frames[j].astype(int) - frames[j + 1].astype(int)).mean() < 0.5


def test_output_frame_map():
    from liptorch.stimuli.one_video import output_frame_map

    t = np.arange(6) / 25
    np.testing.assert_array_equal(output_frame_map(t, Fraction(25), Fraction(25)), np.arange(6))
    np.testing.assert_array_equal(output_frame_map(t, Fraction(25), Fraction(50)),
                                  [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5])
    t30 = np.arange(30) / 30
    m = output_frame_map(t30, Fraction(30), Fraction(25))
    assert len(m) == 25
    np.testing.assert_array_equal(m, np.round(np.arange(25) / 25 * 30 - 1e-9).astype(int))
    ntsc = np.arange(300) * 1001 / 30000
    m = output_frame_map(ntsc, Fraction(30000, 1001), Fraction(30))
    assert len(m) == 300 and np.abs(np.arange(300) / 30 - ntsc[m]).max() <= 0.5 / 30


@pytest.mark.slow
def test_render_error_names_the_frame_and_leaves_nothing(data, tmp_path, capsys):
    from liptorch.stimuli.one_video import VideoSettings, render_video

    ff = data["ff"]
    lips = ff.lips.copy()
    lips[2, 5] = np.nan
    bad = dataclasses.replace(ff, lips=lips)  # bypasses validation, as a corrupted buffer would
    out = tmp_path / "bad.mp4"
    with pytest.raises(RenderError, match=r"frame 2\).*NaN"):
        render_video(bad, out, VideoSettings(width=160, height=120,
                                             png_dir=tmp_path / "pngs"))
    assert not out.exists() and not (tmp_path / "pngs").exists()
    _no_temp_files(tmp_path)
    # a broken frames file on the command line: one line, exit status 2
    (tmp_path / "junk.npz").write_bytes(b"junk")
    capsys.readouterr()
    assert main(["render", str(tmp_path / "junk.npz"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: frames file") and err.count("\n") == 1
    assert not out.exists()


# ---- liptorch stimuli ------------------------------------------------------------------------

ROWS = [
    # name, frames, speaker, motion, coeffs, audio, condition, camera
    ("av", "frames.npz", "", "", "", "a.wav", "av", "front"),
    ("lead40", "frames.npz", "", "", "", "a.wav", "offset:-40", "three-quarter"),
    ("silent", "frames.npz", "", "", "", "", "video-only", ""),
    ("still", "frames.npz", "", "", "", "a.wav", "audio-only", "front"),
    ("mcgurk", "frames.npz", "", "", "", "a.wav", "dub:b.wav", "profile"),
    ("fly", "", "speaker.pt", "motion.npz", "coeffs.npz", "a.wav", "offset:80", ""),
    ("noaudio", "frames.npz", "", "", "", "missing.wav", "av", ""),
    ("badcond", "frames.npz", "", "", "", "a.wav", "mcgurk", ""),
    ("badframes", "junk.npz", "", "", "", "a.wav", "av", ""),
]
GOOD = ["av", "lead40", "silent", "still", "mcgurk", "fly"]
BAD = {"noaudio": "audio: expected an existing file, got 'missing.wav'",
       "badcond": "condition: expected av, audio-only, video-only, offset:<ms> or dub:<wav>, "
                  "got 'mcgurk'",
       "badframes": "not a readable npz"}


def _manifest(folder, rows=ROWS, name="manifest.csv"):
    return write_manifest(folder / name, rows)


@pytest.mark.slow
def test_stimuli_manifest_bad_rows_fail_alone_and_rerun_skips(data, tmp_path, capsys):
    import socket

    from liptorch.render.backend import backend_info
    from liptorch.video.probing import probe

    d = data["dir"]
    (d / "junk.npz").write_bytes(b"junk")
    manifest = _manifest(d)
    out = tmp_path / "out"
    rc = main(["stimuli", str(manifest), "-o", str(out), "--size", "160x120"])
    assert rc == 2
    cap = capsys.readouterr()
    lines = cap.out.splitlines()
    for name, msg in BAD.items():  # each failed row on stdout; stderr has the run's one error
        hits = [ln for ln in lines if ln.startswith(f"failed {name}: ")]
        assert len(hits) == 1 and msg in hits[0], (name, lines)
    err = cap.err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "3 of 9 rows failed" in err[0]
    idx = read_index(out)
    assert list(idx) == [r[0] for r in ROWS]
    assert list(next(iter(idx.values()))) == ["name", "file", "condition", "duration_s",
                                              "frames", "fps", "audio_offset_ms", "sha256",
                                              "status", "error", "inputs_sha256",
                                              "gl_renderer", "node"]
    for name in GOOD:
        row = idx[name]
        video = out / f"{name}.mp4"
        assert row["status"] == "ok" and row["file"] == f"{name}.mp4" and row["error"] == ""
        assert row["gl_renderer"] == backend_info().renderer and row["node"] == socket.gethostname()
        assert row["sha256"] == _sha(video)
        assert row["frames"] == str(N) and row["fps"] == "25/1"
        assert float(row["duration_s"]) == pytest.approx(N / FPS)
        info = probe(video)
        assert info["frames"] == N and (info["width"], info["height"]) == (160, 120)
    for name, msg in BAD.items():
        assert idx[name]["status"] == "error" and msg in idx[name]["error"]
        assert "\n" not in idx[name]["error"] and not (out / f"{name}.mp4").exists()
    # conditions
    assert not probe(out / "silent.mp4")["has_audio"] and idx["silent"]["audio_offset_ms"] == ""
    assert idx["lead40"]["audio_offset_ms"] == "-40"
    assert _onset_s(out / "lead40.mp4") < 0.003  # 40 ms cut off: the burst is under way at 0
    assert abs(probe(out / "fly.mp4")["audio_start_s"] - 0.080) < 0.001
    assert abs(_onset_s(out / "mcgurk.mp4") - 0.14) < 0.003  # b.wav's burst, not a.wav's
    assert abs(_onset_s(out / "av.mp4") - 0.02) < 0.003
    av_frames, still = _decode_frames(out / "av.mp4"), _decode_frames(out / "still.mp4")
    assert np.abs(av_frames[OPEN].astype(int) - av_frames[0].astype(int)).mean() > 1.0
    assert all(np.abs(f.astype(int) - still[0].astype(int)).mean() < 0.5 for f in still)
    assert np.abs(still[0].astype(int) - av_frames[0].astype(int)).mean() < 1.0
    # the on-the-fly row animates the same lips as the frames file
    fly = _decode_frames(out / "fly.mp4")
    assert np.abs(fly[OPEN].astype(int) - av_frames[OPEN].astype(int)).mean() < 3
    _no_temp_files(out)

    # re-run: the finished rows are skipped, untouched; the bad ones fail again
    stamps = {n: (out / f"{n}.mp4").stat().st_mtime_ns for n in GOOD}
    assert main(["stimuli", str(manifest), "-o", str(out), "--size", "160x120"]) == 2
    printed = capsys.readouterr().out
    assert printed.count("skipped ") == len(GOOD)
    assert {n: (out / f"{n}.mp4").stat().st_mtime_ns for n in GOOD} == stamps
    # a damaged video is made again, and so is a row whose input changed
    with open(out / "av.mp4", "ab") as f:
        f.write(b"x")
    rows = [r for r in ROWS if r[0] in GOOD]
    rows[1] = ("lead40", "frames.npz", "", "", "", "b.wav", "offset:-40", "three-quarter")
    manifest2 = _manifest(d, rows, "manifest2.csv")
    assert main(["stimuli", str(manifest2), "-o", str(out), "--size", "160x120"]) == 0
    printed = capsys.readouterr().out
    assert "made av.mp4" in printed and "made lead40.mp4" in printed
    assert printed.count("skipped ") == len(GOOD) - 2
    idx = read_index(out)
    assert list(idx) == GOOD and all(r["status"] == "ok" for r in idx.values())
    assert idx["av"]["sha256"] == _sha(out / "av.mp4")


@pytest.mark.slow
def test_stopped_run_resumes(data, tmp_path, monkeypatch):
    import liptorch.stimuli as stimulus
    import liptorch.stimuli.run as stimuli_run

    d = data["dir"]
    rows = [(f"r{i}", "frames.npz", "", "", "", "a.wav", "av", "") for i in range(3)]
    manifest = _manifest(tmp_path, [(n, str(d / f), "", "", "", str(d / a), c, cam)
                                    for n, f, _, _, _, a, c, cam in rows])
    out = tmp_path / "out"
    settings = stimulus.StimuliSettings(video=stimulus.VideoSettings(width=160, height=120))
    real = stimuli_run.render_video
    calls = []

    def stop_on_third(ff, path, vs, progress=None):
        calls.append(path.name)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(ff, path, vs, progress)

    monkeypatch.setattr(stimuli_run, "render_video", stop_on_third)
    with pytest.raises(KeyboardInterrupt):
        stimulus.make_stimuli(manifest, out, settings)
    idx = read_index(out)  # every row has a status: the one interrupted is not-run
    assert {n: r["status"] for n, r in idx.items()} == {"r0": "ok", "r1": "ok", "r2": "not-run"}
    assert idx["r2"]["error"] == "interrupted before this row finished"
    assert not (out / "r2.mp4").exists()
    _no_temp_files(out)
    monkeypatch.setattr(stimuli_run, "render_video", real)
    res = stimulus.make_stimuli(manifest, out, settings)
    assert res.skipped == ["r0", "r1"] and res.made == ["r2"] and not res.failed
    assert list(read_index(out)) == ["r0", "r1", "r2"]


@pytest.mark.slow
@pytest.mark.parametrize("where", ["after the rename", "inside the index write"])
def test_interrupt_between_stimulus_and_index(data, tmp_path, monkeypatch, where):
    """Ctrl-C after a row's .mp4 is renamed into place but before the index lists it (the race
    CI's SIGINT test hit): the folder and the index agree afterwards, and a resume makes the row."""
    import liptorch.stimuli as stimulus
    import liptorch.stimuli.run as stimuli_run

    d = data["dir"]
    manifest = _manifest(tmp_path, [(f"r{i}", str(d / "frames.npz"), "", "", "", str(d / "a.wav"),
                                     "av", "") for i in range(3)])
    out = tmp_path / "out"
    settings = stimulus.StimuliSettings(video=stimulus.VideoSettings(width=160, height=120))
    real_render, real_index = stimuli_run.render_video, stimuli_run.write_index
    calls = []

    def render(ff, path, vs, progress=None):
        res = real_render(ff, path, vs, progress)
        calls.append(path.name)
        if len(calls) == 2 and where == "after the rename":
            raise KeyboardInterrupt
        return res

    def write_index(path, rows):
        if (len(calls) == 2 and where == "inside the index write"
                and sum(r.status == "ok" for r in rows) == 2):
            calls.append("stop")
            raise KeyboardInterrupt
        return real_index(path, rows)

    monkeypatch.setattr(stimuli_run, "render_video", render)
    monkeypatch.setattr(stimuli_run, "write_index", write_index)
    with pytest.raises(KeyboardInterrupt):
        stimulus.make_stimuli(manifest, out, settings)
    kept = ["r0"] if where == "after the rename" else ["r0", "r1"]  # r1 finished: it stays
    idx = read_index(out)
    assert [n for n, r in idx.items() if r["status"] == "ok"] == kept
    assert all(idx[n]["sha256"] == _sha(out / f"{n}.mp4") for n in kept)
    assert list(idx) == ["r0", "r1", "r2"]  # the rest are not-run
    assert all(r["status"] == "not-run" for n, r in idx.items() if n not in kept)
    assert sorted(p.name for p in out.glob("*.mp4")) == [f"{n}.mp4" for n in kept]
    _no_temp_files(out)
    monkeypatch.setattr(stimuli_run, "render_video", real_render)
    monkeypatch.setattr(stimuli_run, "write_index", real_index)
    res = stimulus.make_stimuli(manifest, out, settings)
    assert res.skipped == kept and res.made == ["r1", "r2"][len(kept) - 1:] and not res.failed
