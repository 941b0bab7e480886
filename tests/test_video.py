"""liptorch.video.writer: frame timing, audio sync (AAC priming, offsets), MOV/PCM, atomic output."""
from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import soundfile

from liptorch.errors import ConfigError, RenderError
from liptorch.io.rates import parse_fps
from liptorch.video.audio import read_audio
from liptorch.video.png import write_png_sequence
from liptorch.video.probing import probe
from liptorch.video.writer import VideoWriter
from liptorch.video.testsignal import synthetic_audio

W, H = 64, 48


def frame_img(k: int) -> np.ndarray:
    """A frame whose grey level encodes k (robust to H.264 at crf 18)."""
    return np.full((H, W, 3), (k * 9) % 250, dtype=np.uint8)


def click_wav(path: Path, rate: int, clicks_s, duration_s: float, channels: int = 1) -> Path:
    x = synthetic_audio([(t, t + 0.001) for t in clicks_s], duration_s, rate=rate, kind="click",
                        amplitude=0.9)
    if channels == 2:
        x = np.stack([x, 0.5 * x], axis=1)
    soundfile.write(str(path), x, rate)
    return path


def click_time(path: Path) -> float:
    samples, rate, start = read_audio(path)
    return start + int(np.argmax(np.abs(samples[:, 0]))) / rate


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# ---- fps -------------------------------------------------------------------------------------

def test_parse_fps():
    assert parse_fps(25) == 25
    assert parse_fps("30000/1001") == Fraction(30000, 1001)
    assert parse_fps(Fraction(60)) == 60
    assert parse_fps(30.0) == 30
    assert parse_fps(29.97) == Fraction(30000, 1001)  # the one rule of liptorch.io.rates
    for bad in ("abc", "30/0", 0, -5, True, None, 1001):
        with pytest.raises(ConfigError, match="fps"):
            parse_fps(bad)


# ---- video timing ----------------------------------------------------------------------------

@pytest.mark.parametrize("fps", [Fraction(30000, 1001), 25])
def test_frames_fps_duration(tmp_path, fps):
    import av

    n = 37
    out = tmp_path / "v.mp4"
    with VideoWriter(out, fps=fps) as w:
        for k in range(n):
            w.write(frame_img(k))
        assert w.frames_written == n
    info = probe(out)
    assert info["frames"] == n
    assert info["fps"] == Fraction(fps) and isinstance(info["fps"], Fraction)
    assert info["duration_s"] == pytest.approx(float(n / Fraction(fps)), abs=1e-6)
    assert info["first_frame_s"] == 0.0
    assert not info["has_audio"]
    assert (info["width"], info["height"], info["video_codec"]) == (W, H, "h264")
    # every frame shown at exactly k / fps, in order, with its own content
    with av.open(str(out)) as c:
        frames = list(c.decode(video=0))
    assert len(frames) == n
    for k, f in enumerate(frames):
        assert f.pts * f.time_base == Fraction(k) / Fraction(fps)
        assert abs(f.to_ndarray(format="rgb24").mean() - frame_img(k).mean()) < 3
    assert leftovers(tmp_path) == ["v.mp4"]


# ---- audio sync ------------------------------------------------------------------------------

@pytest.mark.parametrize("offset_ms", [0.0, 120.0, -80.0])
def test_audio_offset_mp4(tmp_path, offset_ms):
    fps = Fraction(30000, 1001)
    n = 45
    rate = 44100
    t15 = float(15 / fps)          # the click is at frame 15's time in the WAV
    wav = click_wav(tmp_path / "a.wav", rate, [t15], 2.0)
    out = tmp_path / "s.mp4"
    with VideoWriter(out, fps=fps, audio=wav, audio_offset_ms=offset_ms) as w:
        for k in range(n):
            w.write(frame_img(k))
    info = probe(out)
    assert info["frames"] == n and info["fps"] == fps
    assert info["has_audio"] and info["audio_codec"] == "aac" and info["audio_rate"] == rate
    assert info["audio_priming_samples"] == 1024
    assert info["audio_start_s"] == pytest.approx(max(offset_ms, 0.0) / 1000, abs=1e-3)
    # decoded: the click sits offset_ms after frame 15's presentation time
    assert click_time(out) - t15 == pytest.approx(offset_ms / 1000, abs=1e-3)
    # video length rules: the audio track ends with the last frame
    samples, r, start = read_audio(out)
    video_end = float(n / fps)
    assert start + len(samples) / r >= video_end - 1e-3
    assert start + len(samples) / r < video_end + 2048 / r   # + AAC end padding at most


def test_audio_gap_silence_mode(tmp_path):
    wav = click_wav(tmp_path / "a.wav", 48000, [0.3], 1.0)
    out = tmp_path / "g.mp4"
    with VideoWriter(out, fps=30, audio=wav, audio_offset_ms=120, audio_gap="silence") as w:
        for k in range(30):
            w.write(frame_img(k))
    info = probe(out)
    assert info["audio_start_s"] == pytest.approx(0.0, abs=1e-6)   # exact silence from t = 0
    assert click_time(out) == pytest.approx(0.42, abs=1e-3)


def test_mov_pcm_sample_exact(tmp_path):
    rate = 22050
    wav = click_wav(tmp_path / "a.wav", rate, [0.5], 1.0, channels=2)
    out = tmp_path / "p.mov"
    with VideoWriter(out, fps=25, audio=wav, audio_offset_ms=120) as w:
        for k in range(40):                       # 1.6 s of video, 1.0 s of audio: padded
            w.write(frame_img(k))
    info = probe(out)
    assert info["audio_codec"] == "pcm_s16le" and info["audio_priming_samples"] == 0
    assert info["audio_channels"] == 2 and info["audio_rate"] == rate
    assert info["audio_start_s"] == pytest.approx(0.12, abs=0.5 / rate)
    samples, r, start = read_audio(out)
    assert start == pytest.approx(0.12, abs=0.5 / rate)
    assert int(np.argmax(np.abs(samples[:, 0]))) == round(0.5 * rate)
    assert len(samples) == round(1.6 * rate) - round(0.12 * rate)   # padded to the video end
    assert np.abs(samples[round(1.0 * rate) + 10:]).max() == 0.0    # ... with exact silence
    np.testing.assert_allclose(samples[round(0.5 * rate), 1], 0.45, atol=1e-3)


def test_audio_trimmed_at_video_end(tmp_path):
    rate = 16000
    wav = click_wav(tmp_path / "a.wav", rate, [0.2], 3.0)
    out = tmp_path / "t.mov"
    with VideoWriter(out, fps=30, audio=wav, audio_offset_ms=-80) as w:
        for k in range(30):
            w.write(frame_img(k))
    samples, r, start = read_audio(out)
    assert start == 0.0 and len(samples) == rate           # exactly the 1 s of video
    assert int(np.argmax(np.abs(samples[:, 0]))) == round(0.12 * rate)


def test_audio_resampled_for_aac_and_array_input(tmp_path):
    rate = 37800                                     # not an AAC rate -> 48 kHz
    x = synthetic_audio([(0.4, 0.401)], 1.0, rate=rate, kind="click", amplitude=0.9)
    x = np.stack([x, -x], axis=1)                    # stereo through AAC
    out = tmp_path / "r.mp4"
    with VideoWriter(out, fps=30, audio=(x, rate), audio_offset_ms=33.3) as w:
        for k in range(30):
            w.write(frame_img(k))
    info = probe(out)
    assert info["audio_rate"] == 48000 and info["audio_channels"] == 2
    assert info["audio_start_s"] == pytest.approx(0.0333, abs=1e-3)
    assert click_time(out) == pytest.approx(0.4333, abs=1e-3)


# ---- failure modes: no finished-looking file -------------------------------------------------

def test_exception_inside_writer_leaves_no_file(tmp_path):
    out = tmp_path / "x.mp4"
    with pytest.raises(KeyError):
        with VideoWriter(out, fps=30) as w:
            for k in range(5):
                w.write(frame_img(k))
            raise KeyError("render crashed")
    assert leftovers(tmp_path) == []


def test_errors_leave_no_file(tmp_path):
    wav = click_wav(tmp_path / "a.wav", 16000, [0.1], 0.5)
    with pytest.raises(RenderError, match="no frames"):
        with VideoWriter(tmp_path / "empty.mp4", fps=30):
            pass
    with pytest.raises(ConfigError, match="audio_offset_ms"):
        with VideoWriter(tmp_path / "late.mp4", fps=30, audio=wav, audio_offset_ms=2000) as w:
            for k in range(10):
                w.write(frame_img(k))
    with pytest.raises(ConfigError, match="even"):
        with VideoWriter(tmp_path / "odd.mp4", fps=30) as w:
            w.write(np.zeros((47, 64, 3), np.uint8))
    with pytest.raises(ConfigError, match="like frame 0"):
        with VideoWriter(tmp_path / "size.mp4", fps=30) as w:
            w.write(frame_img(0))
            w.write(np.zeros((32, 32, 3), np.uint8))
    with pytest.raises(ConfigError, match="uint8"):
        with VideoWriter(tmp_path / "dtype.mp4", fps=30) as w:
            w.write(np.zeros((H, W, 3), np.float32))
    assert leftovers(tmp_path) == ["a.wav"]
    with pytest.raises(ConfigError, match="path"):
        VideoWriter(tmp_path / "x.avi", fps=30)
    with pytest.raises(ConfigError, match="audio"):
        VideoWriter(tmp_path / "x.mp4", fps=30, audio=tmp_path / "missing.wav")
    with pytest.raises(ConfigError, match="audio_gap"):
        VideoWriter(tmp_path / "x.mp4", fps=30, audio=wav, audio_gap="pad")
    with pytest.raises(ConfigError, match="stereo"):
        VideoWriter(tmp_path / "x.mp4", fps=30, audio=(np.zeros((100, 3), np.float32), 16000))
    assert leftovers(tmp_path) == ["a.wav"]


# ---- PNG sequences ---------------------------------------------------------------------------

def test_png_sequence(tmp_path):
    from PIL import Image

    out = tmp_path / "seq"
    paths = write_png_sequence((frame_img(k) for k in range(5)), out)
    assert [p.name for p in paths] == [f"frame_{k:06d}.png" for k in range(5)]
    assert leftovers(out) == [p.name for p in paths]
    assert np.array_equal(np.asarray(Image.open(paths[3])), frame_img(3))
    with pytest.raises(ConfigError, match="out_dir"):
        write_png_sequence([frame_img(0)], out)
    write_png_sequence((frame_img(k) for k in range(2)), out, overwrite=True)
    assert leftovers(out) == ["frame_000000.png", "frame_000001.png"]   # no stale tail
    with pytest.raises(ConfigError, match=r"frames\[1\]"):
        write_png_sequence([frame_img(0), np.zeros((4, 4))], tmp_path / "bad")


# ---- synthetic audio -------------------------------------------------------------------------

def test_synthetic_audio():
    x = synthetic_audio([(0.1, 0.2), (0.5, 0.55)], 1.0, rate=16000)
    assert x.shape == (16000,) and x.dtype == np.float32
    nz = np.nonzero(x)[0]
    assert nz.min() >= 1600 and nz.max() < 8800
    assert np.all(x[3200:8000] == 0) and np.abs(x[1700:3100]).max() > 0.3
    assert np.array_equal(x, synthetic_audio([(0.1, 0.2), (0.5, 0.55)], 1.0, rate=16000))
    tone = synthetic_audio([(0.0, 0.5)], 0.5, rate=8000, kind="tone", freq_hz=500, ramp_ms=0)
    assert tone[0] == 0.0 and np.abs(tone).max() == pytest.approx(0.5, abs=1e-3)
    hard = synthetic_audio([(0.25, 0.3)], 1.0, rate=1000, ramp_ms=0)
    assert hard[249] == 0 and hard[250] != 0
    with pytest.raises(ConfigError, match=r"bursts_s\[0\]"):
        synthetic_audio([(0.5, 0.4)], 1.0)
    with pytest.raises(ConfigError, match="kind"):
        synthetic_audio([], 1.0, kind="chirp")


def test_failed_constructor_cleans_up(tmp_path, caplog):
    """A VideoWriter whose constructor fails leaves no temporary and no half-made object that
    warns or raises AttributeError when collected."""
    import gc
    import logging

    from liptorch.errors import LiptorchError

    (tmp_path / "afile").write_bytes(b"x")
    bad_wav = tmp_path / "bad.wav"
    bad_wav.write_bytes(np.random.default_rng(0).bytes(500))
    cases = [dict(path=tmp_path / "afile" / "v.mp4"), dict(path=tmp_path / "v.mp4", audio=str(bad_wav)),
             dict(path=tmp_path / "v.mp4", audio_offset_ms=float("nan")),
             dict(path=tmp_path / "v.mp4", fps="1e-9")]
    with caplog.at_level(logging.WARNING, logger="liptorch.video.writer"):
        for kw in cases:
            path = kw.pop("path")
            with pytest.raises(LiptorchError):
                VideoWriter(path, **kw)
            gc.collect()
    assert not caplog.records
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "bad.wav"]
