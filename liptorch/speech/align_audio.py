"""Recordings for the aligner: read, mixed to mono, resampled to 16 kHz and checked.

:func:`read_recording` reads WAV (8/16/24/32-bit integer, 32/64-bit float), FLAC and OGG through
soundfile, mono or any number of channels (averaged), at any rate (resampled to the acoustic
model's 16 kHz with :func:`scipy.signal.resample_poly`), and refuses with a one-line
:class:`~liptorch.speech.errors.AudioError` what cannot be aligned: an unreadable file, a
recording shorter than 0.2 s, silence (the loudest 10 ms below −60 dBFS), clipping (more than
0.1 % of the samples in runs of three or more at the recording's peak, when the peak is at full
scale) and a steady sound (tone, hum or noise: the 10 ms frame levels of the recording span less
than 10 dB between their 10th and 95th percentiles, where the speech tried spans 23–38 dB).

Shapes: M samples, F 10 ms frames.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import AudioError

#: the acoustic model's sample rate (Hz) and frame step (s)
MODEL_RATE = 16000
FRAME_S = 0.01
#: the shortest recording aligned (s)
MIN_DURATION_S = 0.2
#: the loudest 10 ms frame of a silent recording is below this (dBFS)
SILENCE_DBFS = -60.0
#: a recording is clipped when more than this share of its samples sit at its peak in runs of ≥ 3
CLIPPED_SHARE = 0.001
#: a recording whose frame levels span less than this (dB, 10th to 95th percentile) is steady
STEADY_SPAN_DB = 10.0


@dataclass(frozen=True)
class Recording:
    """A recording ready to align: ``samples (M,)`` float64 mono at :data:`MODEL_RATE`, in
    [−1, 1]; ``duration_s`` the file's own length (frames / rate), ``rate`` and ``channels`` the
    file's, ``path`` where it came from ("" for samples given in memory)."""

    samples: np.ndarray
    duration_s: float
    rate: int
    channels: int
    path: str = ""

    def pcm16(self) -> bytes:
        """The samples as 16-bit little-endian PCM with a deterministic ±1 LSB dither, so that
        digital silence (exact zeros) has a finite log energy for the model's features."""
        dither = np.random.default_rng(0).uniform(-1.0, 1.0, len(self.samples))
        x = np.clip(np.rint(self.samples * 32767.0 + dither), -32768, 32767)
        return x.astype("<i2").tobytes()

    def frame_db(self) -> np.ndarray:
        """(F,) float64: the level (dBFS, RMS) of each 10 ms frame; frame k starts at k · 10 ms."""
        return frame_db(self.samples, MODEL_RATE)


def frame_db(samples: np.ndarray, rate: int, step_s: float = FRAME_S) -> np.ndarray:
    """samples (M,) → (F,) float64 RMS level of each ``step_s`` frame in dBFS (floor −120)."""
    n = max(int(round(step_s * rate)), 1)
    frames = len(samples) // n
    if frames == 0:
        return np.full(1, -120.0)
    x = np.asarray(samples[:frames * n], np.float64).reshape(frames, n)
    rms = np.sqrt(np.mean(x * x, axis=1))
    return 20.0 * np.log10(np.maximum(rms, 1e-6))


def _read(path: Path) -> tuple[np.ndarray, int, str]:
    """(M, C) float64 samples, rate, subtype (soundfile's, e.g. PCM_16, FLOAT)."""
    import soundfile

    try:
        info = soundfile.info(str(path))
        data, rate = soundfile.read(str(path), dtype="float64", always_2d=True)
    except (RuntimeError, soundfile.LibsndfileError, TypeError, ValueError) as exc:
        raise AudioError(f"audio: expected a WAV, FLAC or OGG file soundfile can read, got "
                         f"{str(path)!r} ({' '.join(str(exc).split())})") from None
    return data, int(rate), str(info.subtype)


def read_recording(path: str | os.PathLike) -> Recording:
    """Read and check ``path`` (see the module doc) → a :class:`Recording` at 16 kHz mono."""
    p = Path(path)
    if not p.is_file():
        raise AudioError(f"audio: expected an existing sound file, got {str(path)!r}")
    data, rate, subtype = _read(p)
    return recording_from_samples(data, rate, str(path), float_input=subtype in ("FLOAT", "DOUBLE"))


def recording_from_samples(data: np.ndarray, rate: int, path: str = "",
                           float_input: bool = True) -> Recording:
    """``data (M,)`` or ``(M, C)`` samples at ``rate`` Hz → a checked :class:`Recording`.

    ``float_input``: the samples were stored as floats (they may exceed ±1 without clipping:
    they are then scaled down to a peak of 1)."""
    x = np.asarray(data, np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[1] < 1:
        raise AudioError(f"audio: expected (samples,) or (samples, channels), got shape {x.shape}")
    if rate <= 0:
        raise AudioError(f"audio: expected a positive sample rate, got {rate}")
    name = path or "<samples>"
    duration = len(x) / float(rate)
    if duration < MIN_DURATION_S:
        raise AudioError(f"audio: expected at least {MIN_DURATION_S} s of speech, got "
                         f"{duration:.3f} s in {name}")
    if not np.all(np.isfinite(x)):
        raise AudioError(f"audio: expected finite samples, got NaN or infinity in {name}")
    _check_clipping(x, name, float_input)
    mono = x.mean(axis=1)
    peak = float(np.max(np.abs(mono)))
    if peak > 1.0:
        mono = mono / peak
    if rate != MODEL_RATE:
        from scipy.signal import resample_poly

        g = math.gcd(MODEL_RATE, int(rate))
        mono = np.clip(resample_poly(mono, MODEL_RATE // g, int(rate) // g), -1.0, 1.0)
    _check_level(mono, name)
    return Recording(mono, duration, int(rate), x.shape[1], str(path))


def _check_clipping(x: np.ndarray, name: str, float_input: bool) -> None:
    """Refuse a recording whose peak is at full scale and held in runs (flat-topped waves)."""
    a = np.abs(x)
    peak = float(a.max())
    if peak < 0.99 or (float_input and peak > 1.0 + 1e-6):
        return  # below full scale, or a float file with headroom above ±1: not clipped
    at = a >= peak * 0.999
    runs = at[2:] & at[1:-1] & at[:-2]  # three samples in a row at the peak
    held = np.zeros_like(at)
    held[2:] |= runs
    held[1:-1] |= runs
    held[:-2] |= runs
    share = float(held.sum()) / held.size
    if share > CLIPPED_SHARE:
        raise AudioError(f"audio: expected an unclipped recording, got {100 * share:.2f} % of "
                         f"the samples of {name} held at full scale (record it again with less "
                         f"gain)")


def _check_level(mono: np.ndarray, name: str) -> None:
    """Refuse silence and steady sounds (tones, hum, noise) from the 10 ms frame levels."""
    db = frame_db(mono, MODEL_RATE)
    loudest = float(db.max())
    if loudest < SILENCE_DBFS:
        raise AudioError(f"audio: expected speech, got silence in {name} (its loudest 10 ms is "
                         f"{loudest:.0f} dBFS)")
    span = float(np.percentile(db, 95) - np.percentile(db, 10))
    if span < STEADY_SPAN_DB:
        raise AudioError(f"audio: expected speech, got a steady sound in {name} (its 10 ms levels "
                         f"span {span:.1f} dB, speech spans 20 dB or more): a tone, hum or noise?")


__all__ = ["CLIPPED_SHARE", "FRAME_S", "MIN_DURATION_S", "MODEL_RATE", "Recording",
           "SILENCE_DBFS", "STEADY_SPAN_DB", "frame_db", "read_recording",
           "recording_from_samples"]
