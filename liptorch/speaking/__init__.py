"""The speaking stage: speech + animation -> a frames file (above animation and speech, below render).

Modules: :mod:`.utterance` (:func:`speak`, :func:`speak_continuum`: transcript -> per-frame lips),
:mod:`.framesfile` (the ``liptorch-frames/1`` file: build, validate, save, load).

Its names load lazily (each imports its module, and torch, when first used).
"""
from __future__ import annotations

from ..exports import lazy_exports

_EXPORTS = {
    "SpeakSettings": ".utterance",
    "Utterance": ".utterance",
    "speak": ".utterance",
    "speak_continuum": ".utterance",
    "speak_files": ".utterance",
    "FRAMES_FORMAT": ".framesfile",
    "FramesFile": ".framesfile",
    "build_frames": ".framesfile",
    "load_frames": ".framesfile",
    "save_frames": ".framesfile",
    "subset_frames": ".framesfile",
    "validate_frames": ".framesfile",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
