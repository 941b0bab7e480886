"""The video stage: stimulus video files (H.264 MP4 with AAC, MOV with PCM) with sample-exact
audio offsets, PNG sequences, and reading a written file back.

Modules: :mod:`.writer` (:class:`VideoWriter`), :mod:`.audio` (loading, resampling, decoding a
file's audio), :mod:`.png` (PNG sequences), :mod:`.probe` (a file's timing facts),
:mod:`.testsignal` (synthetic bursts for checking audio/video sync).

::

    with VideoWriter("out.mp4", fps="30000/1001", audio="speech.wav") as w:
        for img in frames:                 # (H, W, 3) uint8 RGB
            w.write(img)
    probe("out.mp4")["audio_start_s"]      # 0.0

Names load lazily (PyAV is imported by the writer, not by this package).
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "VideoWriter": "writer",
    "load_audio": "audio", "read_audio": "audio", "AAC_PRIMING_SAMPLES": "audio",
    "MAX_AUDIO_OFFSET_MS": "audio",
    "write_png_sequence": "png",
    "probe": "probe",
    "synthetic_audio": "testsignal",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
