"""The speech stage: transcripts (Praat TextGrid, MBROLA .pho), phone sets and visemes,
Cohen & Massaro coarticulation and per-frame lip-closure requests, on a frame grid.

Modules: :mod:`.transcripts` (reading), :mod:`.phonesets` (phone → viseme class),
:mod:`.coarticulation` (trajectories and closure requests), :mod:`.grid` (frame times).

::

    t = read_transcript("utt.TextGrid")                  # Transcript: phones, xmin, xmax
    classes = visemes(t)                                 # phone set detected per file
    grid = FrameGrid.for_duration(t.xmax, 25)            # T = ceil(xmax · fps) frames
    centres, classes = segments(t, classes)
    F = blend(centres, classes, targets, torch.from_numpy(grid.times()))  # (T, P)
    r = requests(t, 25, classes)                         # r.count closures, r.sealed (T,)
"""
from .coarticulation import (ClosureRequests, CoarticulationSettings, Dominance, blend,
                             dominance, requests, segments)
from .errors import TranscriptError
from .grid import FrameGrid, frame_count
from .phonesets import CLASSES, SILENCE, VISEMES, detect_phoneset, visemes
from .transcripts import Phone, Transcript, read_pho, read_textgrid, read_transcript

__all__ = ["CLASSES", "ClosureRequests", "CoarticulationSettings", "Dominance", "FrameGrid",
           "Phone", "SILENCE", "Transcript", "TranscriptError", "VISEMES", "blend",
           "detect_phoneset", "dominance", "frame_count", "read_pho", "read_textgrid",
           "read_transcript", "requests", "segments", "visemes"]
