"""The video stage: stimulus video files (H.264 MP4 with AAC, MOV with PCM) with sample-exact
audio offsets, PNG sequences, and reading a written file back.

Modules: :mod:`.writer` (:class:`VideoWriter`), :mod:`.audio` (loading, resampling, decoding a
file's audio), :mod:`.png` (PNG sequences), :mod:`.probing` (a file's timing facts),
:mod:`.testsignal` (synthetic bursts for checking audio/video sync).

::

    with VideoWriter("out.mp4", fps="30000/1001", audio="speech.wav") as w:
        for img in frames:                 # (H, W, 3) uint8 RGB
            w.write(img)
    probe("out.mp4")["audio_start_s"]      # 0.0

Names load lazily (PyAV is imported by the writer, not by this package).
"""
from __future__ import annotations

from ..exports import lazy_exports

_EXPORTS = {
    "VideoWriter": ".writer",
    "AAC_PRIMING_SAMPLES": ".audio",
    "MAX_AUDIO_OFFSET_MS": ".audio",
    "load_audio": ".audio",
    "read_audio": ".audio",
    "write_png_sequence": ".png",
    "probe": ".probing",
    "synthetic_audio": ".testsignal",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
