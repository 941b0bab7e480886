"""Motion: posture sets, the PCA motion model, input coefficient sequences and ARKit to ICT.

Its names load lazily (each imports its module when first used).
"""
from __future__ import annotations

from ..exports import lazy_exports

_EXPORTS = {
    "MOTION_FORMAT": ".pca",
    "MotionModel": ".pca",
    "fit_motion": ".pca",
    "load_motion": ".pca",
    "save_motion": ".pca",
    "ict_postures": ".postures",
    "posture_weights": ".postures",
    "FrameSequence": ".sequences",
    "STANDARD_FPS": ".sequences",
    "load_coeffs": ".sequences",
    "arkit_sequence": ".arkit",
    "load_arkit_csv": ".arkit",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
