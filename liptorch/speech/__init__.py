"""The speech stage: transcripts (Praat TextGrid, MBROLA .pho), phone sets and visemes,
Cohen & Massaro coarticulation and per-frame lip-closure requests, on a frame grid.

Modules: :mod:`.transcripts`, :mod:`.phonesets`, :mod:`.coarticulation`, :mod:`.grid`.
"""
from .errors import TranscriptError

__all__ = ["TranscriptError"]
