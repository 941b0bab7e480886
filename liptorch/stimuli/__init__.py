"""Stimulus sets for audio-visual speech perception studies: one video per manifest row
(``liptorch stimuli manifest.csv -o DIR``), with an index that resumes.

One job per module: :mod:`~liptorch.stimuli.manifest` (the CSV that says what to make),
:mod:`~liptorch.stimuli.index` (``index.csv``: what was made), :mod:`~liptorch.stimuli.plan`
(a row checked and turned into its inputs, and the inputs checksum),
:mod:`~liptorch.stimuli.cache` (what a run reads once), :mod:`~liptorch.stimuli.run` (the
bookkeeping of a run and the rendering step of a row, shared by both engines),
:mod:`~liptorch.stimuli.serial` and :mod:`~liptorch.stimuli.ray` (the engines),
:mod:`~liptorch.stimuli.make` (:func:`make_stimuli`), :mod:`~liptorch.stimuli.one_video`
(one video from a frames file: :func:`render_video`) and :mod:`~liptorch.stimuli.egl` (a Ray
worker's OpenGL device).

The names below are loaded on first use (PEP 562), so ``import liptorch.stimuli`` is cheap.
"""
from __future__ import annotations

from ..exports import lazy_exports

_EXPORTS = {"ENGINES": ".make", "make_stimuli": ".make",
            "INDEX_COLUMNS": ".index", "IndexRow": ".index", "read_index": ".index",
            "MANIFEST_COLUMNS": ".manifest", "TRANSCRIPT_COLUMNS": ".manifest",
            "ManifestRow": ".manifest", "parse_condition": ".manifest",
            "read_manifest": ".manifest", "RaySettings": ".ray", "StimuliResult": ".run",
            "StimuliSettings": ".run", "VideoResult": ".one_video", "VideoSettings": ".one_video",
            "render_video": ".one_video"}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
