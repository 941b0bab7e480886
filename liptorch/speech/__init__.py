"""The speech stage: transcripts (Praat TextGrid, MBROLA .pho), phone sets and visemes,
Cohen & Massaro coarticulation and per-frame lip-closure requests, on a frame grid.

Modules: :mod:`.transcripts` (reading), :mod:`.phonesets` (phone → viseme class),
:mod:`.coarticulation` (trajectories and closure requests), :mod:`.grid` (frame times),
:mod:`.voice` (a synthetic voice for a transcript), :mod:`.align` (a recording and its words
aligned: a words and a phones tier).  Names load lazily.

::

    t = read_transcript("utt.TextGrid")                  # Transcript: phones, xmin, xmax
    classes = viseme_classes(t)                          # phone set detected per file
    grid = FrameGrid.for_duration(t.xmax, 25)            # T = ceil(xmax · fps) frames
    centres, classes = segments(t, classes)
    F = blend(centres, classes, targets, torch.from_numpy(grid.times()))  # (T, P)
    r = requests(t, 25, classes)                         # r.count closures, r.sealed (T,)
"""
from ..exports import lazy_exports

_EXPORTS = {
    **dict.fromkeys(["ClosureRequests", "CoarticulationSettings", "Dominance", "blend", "dominance",
                     "requests", "segments"], ".coarticulation"),
    "TranscriptError": ".errors", "AlignmentError": ".errors", "AudioError": ".errors",
    **dict.fromkeys(["AlignSettings", "Alignment", "align_recording"], ".align"),
    "read_recording": ".align_audio",
    "FrameGrid": ".grid", "frame_count": ".grid",
    **dict.fromkeys(["CLASSES", "SILENCE", "VISEMES", "detect_phoneset", "viseme_classes"], ".phonesets"),
    **dict.fromkeys(["Phone", "Transcript", "read_pho", "read_textgrid", "read_transcript"],
                    ".transcripts"),
    "VoiceSettings": ".voice", "synthesize_voice": ".voice",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
