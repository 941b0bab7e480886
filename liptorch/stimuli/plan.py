"""Planning a stimulus-set row: a :class:`~liptorch.stimuli.manifest.ManifestRow` checked and
turned into a :class:`RowPlan` (its input files, condition, camera), and the row's inputs
checksum (:func:`inputs_sha256`), which decides whether a finished row is made again.
"""
from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError
from .index import sha256_file
from .manifest import CAMERAS, ManifestRow, parse_condition

if TYPE_CHECKING:
    from .one_video import VideoSettings

__all__ = ["RowPlan", "inputs_sha256", "parse_blend", "plan_row", "speak_text"]


@dataclass
class RowPlan:
    """A manifest row turned into what to do: its input files as paths (``frames_path`` the
    frames file), the condition's ``kind`` and offset, the camera, every input file
    (``inputs``, for the checksum) and, for transcript rows, the tier and the blend partner
    and weight.  ``visual``: ``frames``, ``coeffs`` or ``transcript``."""

    frames_path: Path | None
    speaker: Path | None
    motion: Path | None
    coeffs: Path | None
    audio: Path | None
    kind: str
    offset_ms: float
    camera: Any
    inputs: list[Path]
    transcript: Path | None = None
    tier: str | None = None
    blend: Path | None = None
    weight: float | None = None

    @property
    def visual(self) -> str:
        return ("frames" if self.frames_path is not None else
                "transcript" if self.transcript is not None else "coeffs")

    @property
    def key(self) -> tuple | None:
        """What a transcript row's animation depends on (rows with one key share it)."""
        if self.transcript is None:
            return None
        return (str(self.speaker), str(self.motion), str(self.transcript), self.tier,
                None if self.blend is None else str(self.blend), self.weight)


def parse_blend(text: str) -> tuple[str, float]:
    """``<transcript>:<w>`` → (path text, w in [0, 1]); ConfigError naming the value."""
    other, sep, wtext = text.rpartition(":")
    try:
        w = float(wtext) if sep and other.strip() else math.nan
    except ValueError:
        w = math.nan
    if not (math.isfinite(w) and 0.0 <= w <= 1.0):
        raise ConfigError(f"blend: expected <transcript>:<weight in [0, 1]> (e.g. "
                          f"da.TextGrid:0.25), got {text!r}")
    return other.strip(), w


def plan_row(row: ManifestRow, base: Path, default_camera: Any) -> RowPlan:
    """Validate one row and turn it into a :class:`RowPlan` (ConfigError with a one-line
    message naming the column; paths relative to ``base``, the manifest's folder)."""
    if row.problem:
        raise ConfigError(row.problem)

    def path(col: str, value: str) -> Path | None:
        if not value:
            return None
        p = Path(value)
        p = p if p.is_absolute() else base / p
        if not p.is_file():
            raise ConfigError(f"{col}: expected an existing file, got {value!r} "
                              f"(looked for {p})")
        return p

    kind, offset, dub = parse_condition(row.condition)
    via_frames = bool(row.frames_path)
    via_speaker = any((row.speaker, row.motion, row.coeffs, row.transcript))
    if via_frames == via_speaker:
        raise ConfigError("frames: expected either a frames file or speaker+motion+coeffs (or "
                          "speaker+motion+transcript), got " + ("both" if via_frames else "neither"))
    if row.coeffs and row.transcript:
        raise ConfigError(f"transcript: expected coeffs or a transcript (one visual track), got "
                          f"coeffs {row.coeffs!r} and transcript {row.transcript!r}")
    if via_speaker:
        need = ("speaker", "motion", "transcript" if row.transcript else "coeffs")
        missing = [c for c in need if not getattr(row, c)]
        if missing:
            raise ConfigError(f"{missing[0]}: expected {', '.join(need[:2])} and {need[2]} "
                              f"together, got {missing[0]} empty")
    for col in ("tier", "blend"):
        if getattr(row, col) and not row.transcript:
            raise ConfigError(f"{col}: expected it with a transcript, got {col} "
                              f"{getattr(row, col)!r} and no transcript")
    frames = path("frames", row.frames_path)
    speaker = path("speaker", row.speaker)
    motion = path("motion", row.motion)
    coeffs = path("coeffs", row.coeffs)
    transcript = path("transcript", row.transcript)
    blend, weight = None, None
    if row.blend:
        other, weight = parse_blend(row.blend)
        blend = path("blend", other)
    audio = path("audio", row.audio)
    if kind == "dub":
        audio = path("condition", dub)
    elif kind in ("av", "audio-only", "offset") and audio is None:
        raise ConfigError(f"audio: expected a WAV file for condition {row.condition!r}, got none")
    if kind == "video-only":
        audio = None
    camera = row.camera or default_camera
    if row.camera and row.camera not in CAMERAS:
        raise ConfigError(f"camera: expected one of {', '.join(CAMERAS)} (or empty), got "
                          f"{row.camera!r}")
    inputs = [p for p in (frames, speaker, motion, coeffs, transcript, blend, audio)
              if p is not None]
    return RowPlan(frames, speaker, motion, coeffs, audio, kind,
                 0.0 if offset is None else offset, camera, inputs, transcript,
                 row.tier or None, blend, weight)


def speak_text(speak) -> str:
    """The speak settings as text for the inputs checksum: every field of the
    :class:`~liptorch.speaking.utterance.SpeakSettings` (a field added later counts too), a viseme
    table file by its bytes."""
    import json

    parts = []
    for f in fields(speak):
        v = getattr(speak, f.name)
        if f.name == "visemes" and isinstance(v, (str, os.PathLike)):
            v = "file:" + sha256_file(Path(v))
        elif isinstance(v, dict):
            v = json.dumps(v, sort_keys=True, default=str)
        parts.append(f"{f.name}={v!r}")
    return "\x1d".join(parts)


def inputs_sha256(row: ManifestRow, plan: RowPlan, video: VideoSettings, speak=None) -> str:
    """The row's inputs checksum (``inputs_sha256`` in index.csv, :mod:`liptorch.stimuli.index`):
    its fields, the render settings, the speak settings of transcript rows and the bytes of every
    input file."""
    h = hashlib.sha256()
    fields_ = [row.name, row.frames_path, row.speaker, row.motion, row.coeffs, row.audio,
               row.condition, str(plan.camera), f"{video.width}x{video.height}",
               str(video.fps), video.framing, str(video.antialias), str(video.crf),
               video.preset, str(video.elevation_deg)]
    if row.uses_transcript_columns:  # rows of an eight-column manifest keep their old checksum
        fields_ += [row.transcript, row.tier, row.blend,
                    "" if speak is None else speak_text(speak)]
        if row.text or row.recording:  # the TextGrid (transcript) of their alignment: an input
            fields_ += [row.text, row.recording]
    h.update("\x1f".join(fields_).encode())
    for p in plan.inputs:
        h.update(b"\x1e" + sha256_file(p).encode())
    return h.hexdigest()
