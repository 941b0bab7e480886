"""``liptorch demo`` (``make demo``) end to end, small: one syllable at 10 fps, 160x120 videos.

Checks the outputs, not that they exist: the videos decode as H.264 with an AAC track of the
right length, show a face (not a blank frame) whose mouth moves, the contact sheet has its grid
of close-ups (closed and open mouth differ), contact.json matches the frames and the intermediate
files load.
"""
from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from liptorch.demo import DemoSettings, run_demo

W, H = 160, 120
TILE = (96, 72)
FPS = 10
SYLLABLES = "ba"  # 1 syllable: 2 × 0.3 s rest + 0.4 s = 1.0 s → 10 frames


@pytest.fixture(scope="module")
def demo(tmp_path_factory, gl):
    out = tmp_path_factory.mktemp("demo") / "demo.mp4"
    lines = list(run_demo(DemoSettings(output=out, syllables=SYLLABLES, fps=FPS, postures=12, components=4,
                                       size=(W, H), sheet_tile=TILE)))
    return out, lines


def _decode(path):
    import av

    with av.open(str(path)) as c:
        v, a = c.streams.video[0], c.streams.audio[0]
        codecs = (v.codec_context.name, a.codec_context.name)
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    with av.open(str(path)) as c:
        samples = sum(f.samples for f in c.decode(audio=0))
        rate = c.streams.audio[0].rate
    return codecs, frames, samples, rate


def test_demo_videos(demo):
    out, lines = demo
    assert lines[-1].startswith("done in")
    n_frames = math.ceil((0.6 + 0.4 * len(SYLLABLES.split())) * FPS)
    prev = None
    for path in (out, out.with_name("demo_profile.mp4")):
        (vcodec, acodec), frames, samples, rate = _decode(path)
        assert (vcodec, acodec) == ("h264", "aac")
        assert len(frames) == n_frames and frames[0].shape == (H, W, 3)
        assert abs(samples / rate - n_frames / FPS) < 0.05  # the audio lasts as long as the video
        stack = np.stack(frames).astype(int)
        # not blank: most of the image is face, not the background, in every frame
        bg = np.asarray([round(c * 255) for c in (0.22, 0.22, 0.25)])
        face = (np.abs(stack - bg).max(-1) > 12).mean((1, 2))
        assert (face > 0.3).all(), face
        # the mouth moves: some frame (the vowel) differs from the first (at rest) by more than
        # the H.264 noise (measured: 1344 pixels front, 118 profile)
        moving = np.abs(stack - stack[:1]).max(-1)
        assert (moving > 8).sum((1, 2)).max() > 40
        if prev is not None:
            assert np.abs(prev - stack[0]).mean() > 5  # front and profile are different views
        prev = stack[0]


def test_demo_contact_sheet_and_report(demo):
    from PIL import Image

    out, _ = demo
    work = out.parent / "demo"
    sheet = np.asarray(Image.open(out.with_name("demo_contact_sheet.png")).convert("RGB")).astype(int)
    n_tiles = 2 * len(SYLLABLES.split())  # each syllable's closure and its release
    cols, rows = 4, math.ceil(n_tiles / 4)
    assert sheet.shape == (rows * TILE[1], cols * TILE[0], 3)
    tiles = [sheet[(i // cols) * TILE[1]:(i // cols + 1) * TILE[1], (i % cols) * TILE[0]:(i % cols + 1) * TILE[0]]
             for i in range(rows * cols)]
    for t in tiles[:n_tiles]:
        assert t.std() > 10  # a rendered close-up
    for t in tiles[n_tiles:]:
        assert (t == 255).all()  # the rest of the grid stays white
    closed, opened = tiles[0], tiles[1]
    assert np.abs(closed - opened).max(-1).mean() > 3  # the mouth opens between them

    rep = json.loads((work / "contact.json").read_text())
    from liptorch.media.framesfile import load_frames

    ff = load_frames(work / "frames.npz")
    assert rep["frames"] == ff.n_frames == math.ceil((0.6 + 0.4 * len(SYLLABLES.split())) * FPS)
    assert 1 <= rep["contact_frames"] <= rep["flagged"]["frames"] < rep["frames"]  # /b/ presses the lips
    assert rep["corrected_frames"] >= rep["contact_frames"]
    assert rep["max_penetration_after_mm"] <= 0.1 < rep["max_penetration_before_mm"] < 5.0
    assert rep["backend"] in ("native", "torch") and rep["groups"] == 4
    assert ff.fps == FPS and np.allclose(ff.time, np.arange(ff.n_frames) / FPS)

    from liptorch.io.meshes import read_lip_ply
    from liptorch.fitting.speaker import load_speaker

    sp = load_speaker(work / "speaker.pt")
    assert sp.report["covered_sections"] == 62 and sp.report["residual_rms_mm_median"] < 0.3
    assert read_lip_ply(work / "lips.ply")["verts"].shape == (992, 3)
    assert np.asarray(Image.open(work / "fit.png")).shape[:2] == (675, 990)
    import soundfile

    audio, rate = soundfile.read(work / "audio.wav")
    assert len(audio) / rate == pytest.approx(ff.n_frames / FPS, abs=1 / rate) and np.abs(audio).max() > 0.05


def test_demo_settings_reach_the_cli(tmp_path, capsys):
    """A bad setting from the command line is a one-line error, before anything is written."""
    from liptorch.cli import main

    assert main(["demo", "-o", str(tmp_path / "demo.avi")]) == 2
    err = capsys.readouterr().err
    assert re.match(r"error: (-o|output): expected .*\.mp4 or \.mov", err) and err.count("\n") == 1, err
    assert not list(tmp_path.iterdir())
