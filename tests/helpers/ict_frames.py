"""A small frames file of the fixture's ICT speaker over a jawOpen ramp (the composition, junction
and stimuli tests)."""
from __future__ import annotations

import numpy as np

from conftest import require_ict

JAW = (0.0, 0.15, 0.35, 0.5, 0.25, 0.0)  # jawOpen per frame: closed, opening, open, closing
OPEN, CLOSED = 3, 0


def build_ict_frames(jaw=JAW, fps=25, identity=3, postures=30, components=8, smooth=True):
    """A small FramesFile of an ICT speaker (no texture) and the pieces it was made from;
    ``smooth=False``: the outer contours along mesh edges (the face cut along whole triangles)."""
    import torch

    from liptorch.geometry.contour_smoothing import ContourSmoothing

    from liptorch.geometry.contours import contours_from_dict
    from liptorch.motion.arkit import arkit_to_coeffs
    from liptorch.speaking.framesfile import build_frames
    from liptorch.sources.ict import ICTModel, ict_contours
    from liptorch.geometry.model import LipConfig, default_params
    from liptorch.motion.pca import fit_motion
    from liptorch.motion.postures import ict_postures
    from liptorch.fitting.speaker import Speaker

    model = ICTModel.from_npz(require_ict())
    smoothing = ContourSmoothing(enabled=smooth)
    ps = ict_postures(model, identity, postures, smoothing=smoothing)
    motion = fit_motion(ps, components)
    contours = contours_from_dict(ict_contours(model, ps.neutral.astype(np.float64), smoothing))
    cfg = LipConfig()
    speaker = Speaker(contours, cfg, default_params(cfg), default_params(cfg), {})
    w = torch.zeros(len(jaw), len(motion.expression_names))
    w[:, motion.expression_names.index("jawOpen")] = torch.tensor(jaw)
    coeffs = arkit_to_coeffs(motion, w).float()
    ff = build_frames(speaker, motion, coeffs, fps)
    return {"ff": ff, "model": model, "motion": motion, "speaker": speaker, "coeffs": coeffs}
