"""Audio for stimulus videos: sound-file / sample loading with its limits, resampling, codec facts,
and decoding a written file's audio track back (timing rules: :mod:`liptorch.video.writer`)."""
from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, RenderError

log = logging.getLogger(__name__)

__all__ = ["AAC_FRAME_SAMPLES", "AAC_PRIMING_SAMPLES", "AAC_RATES", "AUDIO_RATES_HZ",
           "MAX_AUDIO_OFFSET_MS", "PRIMING_SAMPLES", "check_rate", "load_audio", "read_audio",
           "resample_audio", "wav_declared_frames"]


#: Priming (encoder delay) samples of FFmpeg's AAC encoder (and of most AAC-LC encoders).
AAC_PRIMING_SAMPLES = 1024


#: Priming samples per audio codec (FFmpeg's name -> samples before the first real one).
PRIMING_SAMPLES = {"aac": AAC_PRIMING_SAMPLES}


#: Sample rates AAC encodes as they are; other rates are resampled to 48 kHz.
AAC_RATES = (96000, 88200, 64000, 48000, 44100, 32000, 24000, 22050, 16000, 12000, 11025, 8000)


#: Audio samples per encoded frame (the AAC frame size).
AAC_FRAME_SAMPLES = 1024


#: Sample rates accepted from a sound file or a (samples, rate) pair.
AUDIO_RATES_HZ = (4000, 384000)


#: Longest audio offset accepted (either sign), ms: one hour.
MAX_AUDIO_OFFSET_MS = 3_600_000.0


def check_rate(rate: Any, what: str) -> int:
    """``rate`` as an int when it is a sample rate within :data:`AUDIO_RATES_HZ`, else ConfigError."""
    lo, hi = AUDIO_RATES_HZ
    if isinstance(rate, bool) or not isinstance(rate, (int, np.integer)) or not lo <= rate <= hi:
        raise ConfigError(f"audio: expected a sample rate of {lo} to {hi} Hz, got {rate!r} "
                          f"({what})")
    return int(rate)


def wav_declared_frames(path: Path) -> tuple[int, int] | None:
    """``(declared, present)`` sample frames of a RIFF/WAVE file's ``data`` chunk: what its
    header claims and what the file holds; None for another format or an unreadable header."""
    try:
        with open(path, "rb") as f:
            head = f.read(12)
            if len(head) < 12 or head[:4] not in (b"RIFF", b"RIFX") or head[8:12] != b"WAVE":
                return None
            order = "little" if head[:4] == b"RIFF" else "big"
            size = Path(path).stat().st_size
            align = None
            while True:
                ch = f.read(8)
                if len(ch) < 8:
                    return None
                cid, n = ch[:4], int.from_bytes(ch[4:], order)
                if cid == b"fmt ":
                    fmt = f.read(n + (n & 1))
                    align = int.from_bytes(fmt[12:14], order)
                elif cid == b"data":
                    if not align:
                        return None
                    return n // align, max(0, size - f.tell()) // align
                else:
                    f.seek(n + (n & 1), 1)
    except OSError:
        return None


def _pad_truncated(path: Path, data: np.ndarray, budget: int | None, rate: int) -> np.ndarray:
    """``data`` padded with silence to what a truncated WAV's header declares (at most
    ``budget`` frames when given), with a warning; unchanged for a complete file."""
    sizes = wav_declared_frames(path)
    if sizes is None or sizes[0] <= sizes[1]:
        return data
    declared, present = sizes
    want = declared if budget is None else min(declared, budget)
    log.warning("audio: %s is truncated: its header declares %d samples (%.3f s), the file holds "
                "%d; the missing %.3f s are padded with silence", path, declared,
                declared / rate, present, (declared - present) / rate)
    if want <= len(data):
        return data
    return np.concatenate([data, np.zeros((want - len(data), data.shape[1]), data.dtype)])


def load_audio(audio: Any, max_seconds: float | None = None) -> tuple[np.ndarray, int]:
    """(N, C) float32 samples in [-1, 1] and the rate, from a WAV path or (samples, rate).

    With ``max_seconds`` only that much of a sound file is read (the rest would be trimmed).
    A WAV **truncated** mid-data (its header declares more samples than the file holds) is
    read with a warning, and the missing samples are **padded with silence** up to the length
    the header declares, so the track keeps its declared duration."""
    if isinstance(audio, (str, os.PathLike)):
        import soundfile

        path = Path(audio)
        if not path.is_file():
            raise ConfigError(f"audio: expected an existing sound file, got {str(path)!r}")
        try:
            info = soundfile.info(str(path))
            rate = check_rate(info.samplerate, str(path))
            if info.channels not in (1, 2):
                raise ConfigError(f"audio: expected a mono or stereo sound file, got "
                                  f"{info.channels} channels ({str(path)!r})")
            frames = -1
            if max_seconds is not None:
                frames = max(1, min(int(math.ceil(max_seconds * rate)) + 1, max(info.frames, 1)))
            data, rate2 = soundfile.read(str(path), frames=frames, dtype="float32",
                                         always_2d=True)
            data = _pad_truncated(path, data, None if max_seconds is None else
                                  int(math.ceil(max_seconds * rate)) + 1, rate)
        except (RuntimeError, ValueError, TypeError, OSError, EOFError,
                soundfile.LibsndfileError) as exc:
            raise ConfigError(f"audio: could not read {str(path)!r}: "
                              f"{' '.join(str(exc).split())[:200]}") from None
        rate = check_rate(rate2, str(path))
    elif isinstance(audio, tuple) and len(audio) == 2:
        data, rate = audio
        data = np.asarray(data)
        if data.dtype.kind not in "f":
            raise ConfigError(f"audio: expected float samples in [-1, 1], got dtype {data.dtype}")
        data = data.astype(np.float32)
        if data.ndim == 1:
            data = data[:, None]
        rate = check_rate(rate, "samples")
        if max_seconds is not None:
            data = data[:max(1, int(math.ceil(max_seconds * rate)) + 1)]
    else:
        raise ConfigError(f"audio: expected a WAV path or a (samples, rate) tuple, got "
                          f"{type(audio).__name__}")
    if data.ndim != 2 or data.shape[1] not in (1, 2):
        raise ConfigError(f"audio: expected mono or stereo samples (N,) or (N, 1|2), got shape "
                          f"{data.shape}")
    if data.shape[0] == 0:
        raise ConfigError("audio: expected at least one sample, got an empty signal")
    if not np.all(np.isfinite(data)):
        raise ConfigError("audio: expected finite samples, got NaN/inf")
    return np.ascontiguousarray(data), int(rate)


def resample_audio(data: np.ndarray, rate: int, new_rate: int) -> np.ndarray:
    """(N, C) float32 ``data`` at ``rate`` Hz resampled to ``new_rate`` Hz.  Zero-phase polyphase resampling (no time shift: sample 0 stays at t = 0)."""
    from scipy.signal import resample_poly

    g = math.gcd(rate, new_rate)
    out = resample_poly(data, new_rate // g, rate // g, axis=0)
    return np.ascontiguousarray(out.astype(np.float32))


def read_audio(path: str | os.PathLike) -> tuple[np.ndarray, int, float]:
    """Decode the first audio stream: ((N, C) float32 samples, rate, time of samples[0] in s).

    The decoder applies the container's edit list / skip-samples, so ``start + i / rate`` is when
    sample i is presented (priming output included when the track starts late).
    """
    import av

    p = Path(path)
    try:
        with av.open(str(p)) as c:
            if not c.streams.audio:
                raise RenderError(f"path: {str(p)!r} has no audio stream")
            a = c.streams.audio[0]
            chunks, start = [], None
            for frame in c.decode(a):
                if start is None:
                    start = float(frame.pts * frame.time_base)
                arr = frame.to_ndarray()
                if frame.format.is_planar:
                    arr = arr.T
                else:
                    arr = arr.reshape(-1, len(frame.layout.channels))
                if arr.dtype.kind in "iu":
                    arr = arr.astype(np.float32) / float(np.iinfo(arr.dtype).max)
                chunks.append(arr.astype(np.float32))
            rate = a.codec_context.sample_rate
    except av.error.FFmpegError as exc:
        raise RenderError(f"path: could not decode audio of {str(p)!r}: {exc}") from exc
    if not chunks:
        raise RenderError(f"path: {str(p)!r} has an empty audio stream")
    return np.concatenate(chunks), rate, float(start)
