"""Fitting a speaker: scan IO, fit targets, the parameter fit, fit plots and the speaker file.

Its names load lazily (each imports its module when first used).
"""
from __future__ import annotations

from ..exports import lazy_exports

_EXPORTS = {
    "load_scan": ".scanio",
    "read_mesh": ".scanio",
    "TargetSettings": ".targets",
    "Targets": ".targets",
    "extract_targets": ".targets",
    "FitResult": ".fit",
    "FitSettings": ".fit",
    "fit_speaker": ".fit",
    "Speaker": ".speaker",
    "load_speaker": ".speaker",
    "save_speaker": ".speaker",
    "plot_fit": ".plot",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
