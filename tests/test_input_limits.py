"""Each stated limit of the sequence inputs, probed on both sides of its boundary (a looser
limit fails the "refused" half, a tighter one the "accepted" half)."""
from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest

from liptorch.errors import ConfigError, FrameInputError
from liptorch.motion.sequences import TIME_FPS_TOL, load_coeffs
from liptorch.io.postureset import MOUTH_WIDTH_MM, check_mouth_width

from conftest import require_ict
from helpers.fuzz_rig import rig, rewrite  # noqa: F401  (the module fixture)


@pytest.mark.parametrize("off, ok", [(0.5 * TIME_FPS_TOL, True), (2 * TIME_FPS_TOL, False)])
def test_time_fps_tolerance(tmp_path, off, ok):
    t = np.arange(20) / (25 * (1 + off))
    np.savez(tmp_path / "s.npz", coeffs=np.zeros((20, 3), np.float32), fps=25, time=t)
    if ok:
        assert load_coeffs(tmp_path / "s.npz", 3).fps == 25
    else:
        with pytest.raises(FrameInputError, match="disagree with fps 25"):
            load_coeffs(tmp_path / "s.npz", 3)


@pytest.mark.parametrize("width, ok", [(MOUTH_WIDTH_MM[0] * 0.99, False),
                                       (MOUTH_WIDTH_MM[0] * 1.01, True),
                                       (MOUTH_WIDTH_MM[1] * 0.99, True),
                                       (MOUTH_WIDTH_MM[1] * 1.01, False)])
def test_mouth_width_limits(width, ok):
    verts = np.array([[[0.0, 0, 0], [width, 0, 0]]], np.float32)
    if ok:
        check_mouth_width("src", "verts", verts, np.array([0, 1]))
    else:
        with pytest.raises(FrameInputError, match="mouth .* mm wide"):
            check_mouth_width("src", "verts", verts, np.array([0, 1]))


@pytest.mark.parametrize("rms, ok", [(99.0, True), (101.0, False)])
def test_component_rms_limit(rig, tmp_path, rms, ok):  # noqa: F811
    from liptorch.motion.pca import MAX_COMPONENT_RMS_MM, load_motion

    good = rig["dir"] / "motion.npz"
    n_v = load_motion(good).n_vertices
    var = (rms / 100.0 * MAX_COMPONENT_RMS_MM) ** 2 * n_v
    path = rewrite(good, tmp_path / "m.npz", explained_variance=lambda v: np.full_like(v, var))
    if ok:
        load_motion(path)
    else:
        with pytest.raises(FrameInputError, match="explained_variance"):
            load_motion(path)


@pytest.mark.parametrize("scale, ok", [(0.99, True), (1.01, False)])
def test_frames_coordinate_limit(rig, scale, ok):  # noqa: F811
    from liptorch.speaking.framesfile import MAX_COORD_MM, load_frames, validate_frames

    ff = load_frames(rig["dir"] / "frames.npz")
    lips = ff.lips.copy()
    lips[2, 5, 1] = scale * MAX_COORD_MM
    if ok:
        validate_frames(dataclasses.replace(ff, lips=lips))
    else:
        with pytest.raises(FrameInputError, match="lips has a coordinate"):
            validate_frames(dataclasses.replace(ff, lips=lips))


@pytest.mark.parametrize("rate, ok", [(3999, False), (4000, True)])
def test_audio_rate_limit(tmp_path, rate, ok):
    from liptorch.video.audio import load_audio

    n = 400
    path = tmp_path / "a.wav"
    fmt = struct.pack("<HHIIHH", 1, 1, rate, rate * 2, 2, 16)
    body = b"fmt " + struct.pack("<I", 16) + fmt + b"data" + struct.pack("<I", 2 * n) + b"\0" * (2 * n)
    path.write_bytes(b"RIFF" + struct.pack("<I", 4 + len(body)) + b"WAVE" + body)
    if ok:
        data, got = load_audio(str(path))
        assert got == rate and data.shape == (n, 1)
    else:
        with pytest.raises(ConfigError, match="4000 to 384000 Hz, got 3999"):
            load_audio(str(path))


def test_posture_count_limit():
    from liptorch.sources.ict import ICTModel
    from liptorch.io.postureset import MAX_POSTURES_BYTES
    from liptorch.motion.postures import ict_postures

    model = ICTModel.from_npz(require_ict())
    limit = MAX_POSTURES_BYTES // (12 * model.n_vertices)
    with pytest.raises(ConfigError, match=f"at most {limit} postures"):
        ict_postures(model, 0, limit + 1)
