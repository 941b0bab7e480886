"""Errors of the speech stage: one-line :class:`TranscriptError` s (a :class:`LiptorchError`).

The CLI prints ``error: <message>`` and exits with status 2, as for every ``LiptorchError``.
"""
from __future__ import annotations

from ..errors import LiptorchError


class TranscriptError(LiptorchError, ValueError):
    """A transcript (TextGrid, .pho), its phones or a speech setting is malformed."""


__all__ = ["LiptorchError", "TranscriptError"]
