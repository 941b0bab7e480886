"""Errors of the speech stage: one-line :class:`TranscriptError` s (a :class:`LiptorchError`).

The CLI prints ``error: <message>`` and exits with status 2, as for every ``LiptorchError``.
"""
from __future__ import annotations

from ..errors import LiptorchError


class TranscriptError(LiptorchError, ValueError):
    """A transcript (TextGrid, .pho), its phones or a speech setting is malformed."""


class AudioError(LiptorchError, ValueError):
    """A recording cannot be aligned: unreadable, too short, silent, clipped or not speech."""


class AlignmentError(LiptorchError, ValueError):
    """Words cannot be aligned with a recording: missing from the dictionary, or not what the
    recording says (an implausible alignment)."""


__all__ = ["AlignmentError", "AudioError", "LiptorchError", "TranscriptError"]
