"""Reading a written video back: the container's timing facts (frames, rate, first frame and first
audio sample presentation times), as the tests check the writer's timing rules with."""
from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Any

from ..errors import ConfigError, RenderError
from .audio import PRIMING_SAMPLES

__all__ = ["probe"]


def probe(path: str | os.PathLike) -> dict:
    """Timing facts of a video file, read from the container (no guessing from the file name).

    Returns a dict with: ``frames`` (int, video packets), ``fps`` (Fraction), ``duration_s``
    (video stream duration), ``first_frame_s`` (presentation time of frame 0), ``width``,
    ``height``, ``video_codec``, ``has_audio``, and when there is audio ``audio_codec``,
    ``audio_rate``, ``audio_channels``, ``audio_priming_samples`` and ``audio_start_s``: the
    presentation time of the first *real* audio sample = first packet pts (after the demuxer
    applied the edit list) + the codec's priming samples (1024 for AAC, 0 for PCM).
    """
    import av

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"path: expected an existing video file, got {str(p)!r}")
    info: dict[str, Any] = {"path": str(p)}
    try:
        with av.open(str(p)) as c:
            if not c.streams.video:
                raise RenderError(f"path: {str(p)!r} has no video stream")
            vs = c.streams.video[0]
            info.update(width=vs.codec_context.width, height=vs.codec_context.height,
                        video_codec=vs.codec_context.name,
                        fps=Fraction(vs.average_rate) if vs.average_rate else
                        Fraction(vs.guessed_rate))
            first_pts = None
            n = 0
            for pkt in c.demux(vs):
                if pkt.size == 0:
                    continue
                n += 1
                if pkt.pts is not None and (first_pts is None or pkt.pts < first_pts):
                    first_pts = pkt.pts
            info["frames"] = n
            tb = vs.time_base
            info["first_frame_s"] = float(first_pts * tb) if first_pts is not None else None
            info["duration_s"] = (float(vs.duration * tb) if vs.duration
                                  else float(n / info["fps"]))
        with av.open(str(p)) as c:
            info["has_audio"] = bool(c.streams.audio)
            if c.streams.audio:
                a = c.streams.audio[0]
                name = a.codec_context.name
                priming = PRIMING_SAMPLES.get(name, 0)
                info.update(audio_codec=name, audio_rate=a.codec_context.sample_rate,
                            audio_channels=a.codec_context.channels,
                            audio_priming_samples=priming)
                first = None
                for pkt in c.demux(a):
                    if pkt.size and pkt.pts is not None:
                        first = pkt.pts
                        break
                info["audio_start_s"] = (None if first is None else
                                         float(first * a.time_base) + priming / info["audio_rate"])
                info["audio_duration_s"] = float(a.duration * a.time_base) if a.duration else None
    except av.error.FFmpegError as exc:
        raise RenderError(f"path: could not read {str(p)!r}: {exc}") from exc
    return info

