"""The small ICT rig of the sequence-input tests: postures, motion model, speakers, a coefficient
sequence, a frames file and a WAV in one folder (the module fixture ``rig``), and npz rewriting."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import analytic_contours_doc, require_ict

T, P, FPS = 6, 4, 25


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    import soundfile
    import torch

    from liptorch.geometry.contours import contours_from_dict
    from liptorch.motion.arkit import arkit_to_coeffs
    from liptorch.speaking.framesfile import build_frames, save_frames
    from liptorch.sources.ict import ICTModel, ict_contours
    from liptorch.geometry.model import LipConfig, default_params
    from liptorch.motion.pca import fit_motion, save_motion
    from liptorch.io.postureset import save_postures
    from liptorch.motion.postures import ict_postures
    from liptorch.fitting.speaker import Speaker, save_speaker
    from liptorch.video.testsignal import synthetic_audio

    d = tmp_path_factory.mktemp("fuzz")
    model = ICTModel.from_npz(require_ict())
    ps = ict_postures(model, 3, 12)
    save_postures(ps, d / "postures.npz")
    motion = fit_motion(ps, P)
    save_motion(motion, d / "motion.npz")
    cfg = LipConfig()
    speaker = Speaker(contours_from_dict(ict_contours(model, ps.neutral.astype(np.float64))), cfg,
                      default_params(cfg), default_params(cfg), {})
    save_speaker(d / "speaker.pt", speaker)
    synthetic = Speaker(contours_from_dict(analytic_contours_doc()), cfg, default_params(cfg),
                        default_params(cfg), {})
    save_speaker(d / "synthetic.pt", synthetic)
    w = torch.zeros(T, len(motion.expression_names))
    w[:, motion.expression_names.index("jawOpen")] = torch.linspace(0, 0.4, T)
    coeffs = arkit_to_coeffs(motion, w).float().numpy()
    np.savez(d / "seq.npz", coeffs=coeffs, fps=np.array(FPS))
    save_frames(build_frames(speaker, motion, coeffs, FPS), d / "frames.npz")
    soundfile.write(d / "a.wav", synthetic_audio([(0.02, 0.08)], T / FPS, 16000), 16000)
    return {"dir": d, "coeffs": coeffs, "sd": motion.explained_variance.double().sqrt().numpy()}


def write_npz(path, **arrays):
    """``arrays`` into an .npz at ``path`` (through an open file: no suffix added)."""
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def npz_arrays(path):
    """Every array of an .npz, read into memory."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def rewrite(good: Path, out: Path, **changes) -> Path:
    """A copy of the .npz ``good`` at ``out`` with ``changes`` (a callable maps the old array)."""
    a = npz_arrays(good)
    for k, v in changes.items():
        a[k] = v(a[k]) if callable(v) else v
    return write_npz(out, **a)
