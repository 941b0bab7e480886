"""Stimulus videos for audio-visual speech perception studies: one video per frames file
(:func:`render_video`) and batches from a manifest (:func:`make_stimuli`).

Timing
------
Video frame ``j`` is shown at ``j / fps`` s (:mod:`liptorch.video.writer`).  With the file's own rate
(``VideoSettings.fps`` None) video frame ``j`` is animation frame ``j``.  With another rate the
animation is **resampled by nearest time**: video frame ``j`` (at ``t_j = j / fps`` after the
first frame) shows the animation frame ``k`` whose ``time[k] − time[0]`` is nearest to ``t_j``
(the earlier one on a tie), for ``j = 0 .. round(T · fps / fps_file) − 1`` (the same duration;
frames are repeated or dropped, never interpolated, so every shown mouth is a real model
frame).  The audio's sample 0 plays at ``audio_offset_ms`` after video frame 0 (positive: the
audio lags), exactly as :class:`liptorch.video.writer.VideoWriter` lays it out.

Manifest (``liptorch stimuli manifest.csv -o DIR``)
---------------------------------------------------
A CSV file whose header is these eight columns, in this order::

    name,frames,speaker,motion,coeffs,audio,condition,camera

optionally followed by any of the **transcript columns** ``transcript``, ``tier``, ``blend`` (in
any order, each once), e.g. ``name,frames,speaker,motion,coeffs,audio,condition,camera,
transcript,tier,blend``.  A manifest with the eight columns alone works as it always has (its
rows' ``inputs_sha256`` are unchanged, so an existing ``index.csv`` still resumes).  One row per
video.  Paths are relative to the manifest's folder.

* ``name``: the output is ``DIR/<name>.mp4``; letters, digits, ``._-`` only, unique.
* the **visual track**, exactly one of three ways:

  - ``frames``: a ``liptorch-frames/1`` file (:mod:`liptorch.speaking.framesfile`);
  - ``speaker`` (a speaker ``.pt``) + ``motion`` (a ``liptorch-motion/1`` ``.npz``) + ``coeffs``
    (a coefficient ``.npz``/``.csv``, :func:`liptorch.motion.sequences.load_coeffs`): the lips
    are animated on the fly with :class:`liptorch.animation.animator.LipAnimator` (with the
    texture the speaker file carries, if any);
  - ``speaker`` + ``motion`` + ``transcript`` (a Praat ``.TextGrid`` or an MBROLA ``.pho``):
    the lips are spoken from the transcript as ``liptorch speak`` does
    (:func:`liptorch.speaking.utterance.speak`, with :attr:`StimuliSettings.speak`: 60 fps,
    bilabials and long silences sealed), lasting the transcript's ``xmax``.  ``tier`` picks the
    TextGrid's tier (empty: ``phones``/``phone``/``segments``, else the only interval tier).

* ``blend`` (transcript rows only): ``<transcript B>:<w>`` with w in [0, 1], e.g.
  ``da.TextGrid:0.25``: a **visual continuum** step, the coefficient tracks of ``transcript``
  (token A) and B blended as (1 − w)·A + w·B on A's time (B aligned phone by phone when both
  have as many non-silence phones, else linearly in time) with every closure's strength
  following w (A's bilabials sealed at w = 0, fading to B's own aperture at w = 1):
  :func:`liptorch.speaking.utterance.speak_continuum`, :mod:`liptorch.speech.continuum`.  The
  video lasts A, whose WAV the row's ``audio`` (or ``dub:``) gives.  ``tier`` applies to both.
* ``text`` + ``recording`` (instead of ``transcript``): the words and the WAV that says them
  (empty ``recording``: the row's ``audio``; it may differ from ``audio``: a dub plays another
  token over this token's lips), aligned once per distinct recording and words
  (:mod:`liptorch.speech.align_rows`; ``StimuliSettings.dictionary`` / ``stimuli
  --dictionary`` for words the CMU dictionary lacks) into ``DIR/alignments/*.TextGrid``, which
  the row then speaks as its ``transcript`` (its bytes are in ``inputs_sha256``).
* ``audio``: a WAV file (any rate, mono or stereo).  Required unless ``condition`` is
  ``video-only`` or ``dub:...``; when given it must exist.
* ``condition``:

  - ``av``: the animation with its audio, in sync;
  - ``audio-only``: the audio with a **static face**: animation frame 0 (the rest posture before
    the utterance) held for the whole duration; same camera, size and lighting as ``av``, so
    conditions differ in the motion only.  (Not a black frame: a black screen changes the
    luminance and the attention of the viewer between conditions.)
  - ``video-only``: the animation with no audio track;
  - ``offset:<ms>``: the audio lags the video by ``<ms>`` milliseconds (negative: leads);
  - ``dub:<wav>``: the animation with another WAV (path relative to the manifest) instead of the
    row's audio, starting in sync (McGurk stimuli: visual /ga/ with audio /ba/; with a
    transcript row: the visual track from one token's TextGrid, the audio another token's WAV,
    the video lasting the TextGrid).
* ``camera``: ``front``, ``three-quarter``, ``profile``, or empty for the run's default.

Outputs: ``DIR/<name>.mp4`` per row, and ``DIR/index.csv`` with the columns
``name,file,condition,duration_s,frames,fps,audio_offset_ms,sha256,status,error,inputs_sha256,
gl_renderer,node``:
``file`` the video's name relative to DIR, ``duration_s`` = frames / fps, ``fps`` as
``num/den``, ``sha256`` of the video, ``status`` ``ok`` or ``error`` (then ``error`` holds the
row's one-line message and the other fields are empty), ``inputs_sha256`` a checksum of the
row's fields, the render settings and the bytes of every input file (for transcript rows also
the transcript columns, the bytes of the transcript and of its blend partner, and the speak
settings: a changed TextGrid re-makes the row), ``gl_renderer`` the ``GL_RENDERER`` of the
OpenGL context that rendered the row (a GPU's name, or ``llvmpipe ...``: a silent fall-back to
software rendering is visible) and ``node`` where it was rendered (the host name; with
``engine="ray"`` also the Ray node id).  An index.csv of the older layout (without the last two
columns) is still read, so it resumes.  index.csv is rewritten
atomically after every row.  A row is **skipped** (reported as done) when index.csv says
``ok``, its video exists, the video's sha256 equals the recorded one and the inputs checksum is
unchanged, so a stopped run resumes where it stopped and a changed row or input is re-made.
A bad row (missing audio, unknown condition, bad frames file, a malformed TextGrid, an
unknown phone, a blend weight outside [0, 1], ...) fails alone with its one-line error, which
starts with the row's CSV line (``line 4: transcript: ...``) and names the column and the
value; the other rows are still made.  Within a run every speaker, motion model and transcript
is read once, and a transcript row's animation is made once however many rows (conditions,
dubs, cameras) show it.  An older video of a row that now fails is
deleted, so no stale stimulus sits beside an ``error`` entry.
"""
from __future__ import annotations

import csv
import hashlib
import io
import logging
import math
import os
import re
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable, Sequence

from ..errors import ConfigError, LiptorchError
from ..io.outputs import write_text_atomic, check_output_dir, check_output_file
from ..io.text import read_text
from ..speaking.framesfile import FramesFile, build_frames, load_frames
from .stimulus import CAMERAS, VideoSettings, output_frame_map, render_video

log = logging.getLogger(__name__)

__all__ = ["ENGINES", "INDEX_COLUMNS", "MANIFEST_COLUMNS", "TRANSCRIPT_COLUMNS", "IndexRow", "ManifestRow", "StimuliResult", "StimuliSettings", "make_stimuli", "parse_condition", "read_index", "read_manifest"]


MANIFEST_COLUMNS = ("name", "frames", "speaker", "motion", "coeffs", "audio", "condition",
                    "camera")

#: the optional columns after MANIFEST_COLUMNS (any of them, in any order)
TRANSCRIPT_COLUMNS = ("transcript", "tier", "blend", "text", "recording")


INDEX_COLUMNS = ("name", "file", "condition", "duration_s", "frames", "fps", "audio_offset_ms",
                 "sha256", "status", "error", "inputs_sha256", "gl_renderer", "node")

#: the header of index files written before ``gl_renderer`` and ``node`` (read as well, so
#: they still resume; their rows get the two columns empty)
_INDEX_COLUMNS_V1 = INDEX_COLUMNS[:11]


_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


# --------------------------------------------------------------------------------------------
# manifests
# --------------------------------------------------------------------------------------------

@dataclass
class ManifestRow:
    """One manifest row as written (strings; empty = not given) and its 1-based CSV line."""

    name: str
    frames: str
    speaker: str
    motion: str
    coeffs: str
    audio: str
    condition: str
    camera: str
    transcript: str = ""
    tier: str = ""
    blend: str = ""
    text: str = ""
    recording: str = ""
    line: int = 0
    problem: str = ""

    @property
    def uses_transcript_columns(self) -> bool:
        return bool(self.transcript or self.tier or self.blend or self.text or self.recording)


@dataclass
class IndexRow:
    """One row of ``index.csv`` (see the module docstring); numbers as their CSV text."""

    name: str
    file: str = ""
    condition: str = ""
    duration_s: str = ""
    frames: str = ""
    fps: str = ""
    audio_offset_ms: str = ""
    sha256: str = ""
    status: str = ""
    error: str = ""
    inputs_sha256: str = ""
    gl_renderer: str = ""
    node: str = ""

    def as_list(self) -> list[str]:
        return [getattr(self, c) for c in INDEX_COLUMNS]


@dataclass
class StimuliSettings:
    """Settings of a manifest run: ``video`` is the template :class:`VideoSettings` of every
    row (its camera is the default for rows with an empty camera; audio, offset, png_dir and
    static_frame are set per row); ``speak`` the
    :class:`~liptorch.speaking.utterance.SpeakSettings` of transcript rows (frame rate, rest,
    viseme table, the synthetic speaker's seed)."""

    video: VideoSettings = field(default_factory=VideoSettings)
    speak: Any = None
    dictionary: str | os.PathLike | None = None  # text rows' extra pronunciations (align)

    def __post_init__(self) -> None:
        from ..speaking.utterance import SpeakSettings

        if not isinstance(self.video, VideoSettings):
            raise ConfigError(f"video: expected a VideoSettings, got {type(self.video).__name__}")
        if self.speak is None:
            self.speak = SpeakSettings()
        if not isinstance(self.speak, SpeakSettings):
            raise ConfigError(f"speak: expected a SpeakSettings, got {type(self.speak).__name__}")


@dataclass
class StimuliResult:
    """``rows``: the index rows in manifest order; ``made``, ``skipped``, ``failed``: names."""

    rows: list[IndexRow]
    made: list[str]
    skipped: list[str]
    failed: list[str]
    index_path: Path


def _header_text() -> str:
    return (f"{','.join(MANIFEST_COLUMNS)} (optionally followed by any of "
            f"{', '.join(TRANSCRIPT_COLUMNS)})")


def read_manifest(path: str | os.PathLike) -> list[ManifestRow]:
    """Parse a manifest CSV (header :data:`MANIFEST_COLUMNS`, optionally followed by any of
    :data:`TRANSCRIPT_COLUMNS`).  A bad header or an unreadable file is a ConfigError (the whole
    run fails); row contents are checked per row."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"manifest: expected an existing CSV file, got {str(p)!r}")
    text = read_text(p, f"manifest {p}", ConfigError)
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
        records = list(reader)
    except StopIteration:
        raise ConfigError(f"manifest {p}: expected the header {_header_text()}, got an empty "
                          f"file") from None
    except csv.Error as exc:
        raise ConfigError(f"manifest {p}: not readable as CSV (line {reader.line_num}: "
                          f"{exc})") from None
    header = [h.strip() for h in header]
    extra = header[len(MANIFEST_COLUMNS):]
    if (tuple(header[:len(MANIFEST_COLUMNS)]) != MANIFEST_COLUMNS
            or any(c not in TRANSCRIPT_COLUMNS for c in extra) or len(set(extra)) != len(extra)):
        raise ConfigError(f"manifest {p}: expected the header {_header_text()}, got "
                          f"{','.join(header)}")
    rows = []
    for line, rec in enumerate(records, start=2):
        if not rec or all(not c.strip() for c in rec):
            continue
        vals = [c.strip() for c in rec]
        problem = ""
        if len(vals) > len(header):
            problem = f"expected {len(header)} columns ({','.join(header)}), got {len(vals)}"
        vals = (vals + [""] * len(header))[:len(header)]
        rows.append(ManifestRow(**dict(zip(header, vals)), line=line, problem=problem))
    return rows


def parse_condition(text: str) -> tuple[str, float | None, str | None]:
    """``(kind, offset_ms, dub_path)`` of a condition string; ConfigError when unknown."""
    c = text.strip()
    if c in ("av", "audio-only", "video-only"):
        return c, None, None
    if c.startswith("offset:"):
        v = c[len("offset:"):].strip()
        try:
            ms = float(v)
        except ValueError:
            ms = float("nan")
        if not math.isfinite(ms):
            raise ConfigError(f"condition: expected offset:<ms> with a finite number of "
                              f"milliseconds, got {text!r}")
        return "offset", ms, None
    if c.startswith("dub:"):
        wav = c[len("dub:"):].strip()
        if not wav:
            raise ConfigError(f"condition: expected dub:<wav file>, got {text!r}")
        return "dub", None, wav
    raise ConfigError(f"condition: expected av, audio-only, video-only, offset:<ms> or "
                      f"dub:<wav>, got {text!r}")


def read_index(path: str | os.PathLike) -> dict[str, IndexRow]:
    """The rows of an existing ``index.csv`` by name (empty when missing or of another
    layout: then every row is made again)."""
    p = Path(path)
    if not p.is_file():
        return {}
    try:
        rows = list(csv.reader(io.StringIO(read_text(p, f"index {p}", ConfigError),
                                           newline="")))
    except (ConfigError, csv.Error) as exc:
        log.info("index %s unreadable (%s): every row will be made again", p, exc)
        return {}
    if not rows or tuple(rows[0]) not in (INDEX_COLUMNS, _INDEX_COLUMNS_V1):
        log.info("index %s has another header: every row will be made again", p)
        return {}
    out = {}
    for rec in rows[1:]:
        if len(rec) == len(rows[0]):
            out[rec[0]] = IndexRow(*rec)
    return out



def _settle_interrupted(name: str, out: Path, done: dict, old: dict) -> None:
    """After an interruption inside row ``name``: its ``.mp4``, when it is not the file the
    index records (made this run but not yet indexed), is removed, and so is its stale index
    row, so that the index written next lists exactly the finished stimuli in the folder."""
    if not _NAME.match(name):
        return
    target = out / f"{name}.mp4"
    if not target.is_file():
        return
    known = done.get(name) or old.get(name)
    if known is not None and known.status == "ok" and known.sha256 == _sha256_file(target):
        return
    target.unlink()
    old.pop(name, None)
    log.info("interrupted: removed %s, finished but not yet in the index", target)

def _write_index(path: Path, rows: Sequence[IndexRow]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(INDEX_COLUMNS)
    for r in rows:
        w.writerow(r.as_list())
    write_text_atomic(path, buf.getvalue())


def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class _Plan:
    """A row turned into what to do (``visual``: ``frames``, ``coeffs`` or ``transcript``)."""

    frames: Path | None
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
        return ("frames" if self.frames is not None else
                "transcript" if self.transcript is not None else "coeffs")

    @property
    def key(self) -> tuple | None:
        """What a transcript row's animation depends on (rows with one key share it)."""
        if self.transcript is None:
            return None
        return (str(self.speaker), str(self.motion), str(self.transcript), self.tier,
                None if self.blend is None else str(self.blend), self.weight)


def _parse_blend(text: str) -> tuple[str, float]:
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


def _plan(row: ManifestRow, base: Path, default_camera: Any) -> _Plan:
    """Validate one row (ConfigError / FrameInputError with a one-line message)."""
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
    via_frames = bool(row.frames)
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
    frames = path("frames", row.frames)
    speaker = path("speaker", row.speaker)
    motion = path("motion", row.motion)
    coeffs = path("coeffs", row.coeffs)
    transcript = path("transcript", row.transcript)
    blend, weight = None, None
    if row.blend:
        other, weight = _parse_blend(row.blend)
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
    return _Plan(frames, speaker, motion, coeffs, audio, kind,
                 0.0 if offset is None else offset, camera, inputs, transcript,
                 row.tier or None, blend, weight)


def _speak_text(speak) -> str:
    """The speak settings as text for the inputs checksum: every field of the
    :class:`~liptorch.speaking.utterance.SpeakSettings` (a field added later counts too), a viseme
    table file by its bytes."""
    import json

    parts = []
    for f in fields(speak):
        v = getattr(speak, f.name)
        if f.name == "visemes" and isinstance(v, (str, os.PathLike)):
            v = "file:" + _sha256_file(Path(v))
        elif isinstance(v, dict):
            v = json.dumps(v, sort_keys=True, default=str)
        parts.append(f"{f.name}={v!r}")
    return "\x1d".join(parts)


def _inputs_hash(row: ManifestRow, plan: _Plan, video: VideoSettings, speak=None) -> str:
    h = hashlib.sha256()
    fields_ = [row.name, row.frames, row.speaker, row.motion, row.coeffs, row.audio,
               row.condition, str(plan.camera), f"{video.width}x{video.height}",
               str(video.fps), video.framing, str(video.antialias), str(video.crf),
               video.preset, str(video.elevation_deg)]
    if row.uses_transcript_columns:  # rows of an eight-column manifest keep their old checksum
        fields_ += [row.transcript, row.tier, row.blend,
                    "" if speak is None else _speak_text(speak)]
        if row.text or row.recording:  # the TextGrid (transcript) of their alignment: an input
            fields_ += [row.text, row.recording]
    h.update("\x1f".join(fields_).encode())
    for p in plan.inputs:
        h.update(b"\x1e" + _sha256_file(p).encode())
    return h.hexdigest()


class _RowCache:
    """What a run reads and animates once: speakers, motion models and their animators, the
    transcripts, and each transcript row's frames, kept while later rows still need them
    (``uses``: how many rows of the run have each :attr:`_Plan.key`)."""

    def __init__(self, speak, uses: dict):
        self.speak = speak
        self.uses = dict(uses)
        self._speakers: dict[str, Any] = {}
        self._motions: dict[str, Any] = {}
        self._animators: dict[tuple, Any] = {}
        self._transcripts: dict[tuple, Any] = {}
        self._frames: dict[tuple, FramesFile] = {}

    def speaker(self, p: Path):
        from ..fitting.speaker import load_speaker

        if str(p) not in self._speakers:
            self._speakers[str(p)] = load_speaker(p)
        return self._speakers[str(p)]

    def motion(self, p: Path):
        from ..motion.pca import load_motion

        if str(p) not in self._motions:
            self._motions[str(p)] = load_motion(p)
        return self._motions[str(p)]

    def transcript(self, col: str, p: Path, tier: str | None):
        """The transcript of column ``col``, read and its phones checked once (ConfigError
        naming the column)."""
        from ..speech.errors import TranscriptError
        from ..speech.phonesets import detect_phoneset, visemes
        from ..speech.transcripts import read_transcript
        from ..speech.visemes import as_table

        key = (str(p), tier)
        if key not in self._transcripts:
            try:
                t = read_transcript(p, tier)
                visemes(t, self.speak.phoneset or detect_phoneset(t),
                        as_table(self.speak.visemes).mapping())
            except TranscriptError as exc:
                raise ConfigError(f"{col}: {exc}") from None
            self._transcripts[key] = t
        return self._transcripts[key]

    def _animator(self, plan: _Plan, speaker, motion):
        from ..animation.animator import LipAnimator

        key = (str(plan.speaker), str(plan.motion))
        if key not in self._animators:
            self._animators[key] = LipAnimator.from_speaker(speaker, motion)
        return self._animators[key]

    def frames(self, plan: _Plan) -> FramesFile:
        if plan.frames is not None:
            return load_frames(plan.frames)
        speaker, motion = self.speaker(plan.speaker), self.motion(plan.motion)
        if plan.transcript is None:
            from ..motion.sequences import load_coeffs

            seq = load_coeffs(plan.coeffs, motion.n_components)
            return build_frames(speaker, motion, seq.coeffs, seq.fps, seq.time)
        key = plan.key
        if key in self._frames:
            log.info("%s: the animation made for an earlier row", plan.transcript)
            return self._frames[key]
        from ..speaking import utterance

        a = self.transcript("transcript", plan.transcript, plan.tier)
        animator = self._animator(plan, speaker, motion)
        if plan.blend is None:
            (utt,) = utterance.speak(speaker, motion, [a], self.speak, animator=animator)
        else:
            b = self.transcript("blend", plan.blend, plan.tier)
            (utt,) = utterance.speak_continuum(speaker, motion, [(a, b, plan.weight)],
                                               self.speak, animator=animator)
        if self.uses.get(key, 0) > 1:
            self._frames[key] = utt.frames
        return utt.frames

    def done(self, key: tuple | None) -> None:
        """A row of ``key`` is finished: forget its frames once no later row needs them."""
        if key is None or key not in self.uses:
            return
        self.uses[key] -= 1
        if self.uses[key] <= 0:
            self._frames.pop(key, None)


def _exc_text(exc: LiptorchError | OSError) -> str:
    """A row's failure as one line (without the manifest line, which the driver adds)."""
    if isinstance(exc, LiptorchError):
        return str(exc)
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def _row_video(plan: _Plan, video: VideoSettings) -> VideoSettings:
    """The row's :class:`VideoSettings`: the run's template with the row's camera, audio,
    offset and (audio-only) static frame."""
    return replace(video, camera=plan.camera,
                   audio=None if plan.audio is None else str(plan.audio),
                   audio_offset_ms=plan.offset_ms if plan.kind == "offset" else 0.0,
                   png_dir=None, static_frame=0 if plan.kind == "audio-only" else None)


def _render_row(plan: _Plan, cache: _RowCache, video: VideoSettings, target: Path, name: str,
                progress_factory: Callable[[str, int], Any] | None = None):
    """Animate (or load) the row's frames and render them to ``target``: the
    :class:`~liptorch.media.stimulus.VideoResult`.  The one rendering step of both engines
    (the Ray engine runs it on a worker, on copies of the inputs)."""
    ff = cache.frames(plan)
    vs = _row_video(plan, video)
    fps_out = vs.fps if vs.fps is not None else ff.fps
    n_out = len(output_frame_map(ff.time, ff.fps, fps_out))
    bar = progress_factory(name, n_out) if progress_factory else None
    try:
        return render_video(ff, target, vs, progress=bar)
    finally:
        if bar is not None and hasattr(bar, "close"):
            bar.close()


def _gl_renderer() -> str:
    """``GL_RENDERER`` of this process's OpenGL context ('' before one was made)."""
    from ..render.backend import backend_info

    info = backend_info()
    return "" if info is None else info.renderer


def _hostname() -> str:
    import socket

    return socket.gethostname()


@dataclass
class _Job:
    """A valid row of a run: its plan, inputs checksum, output path and, when it is already
    done (index.csv, video and inputs unchanged), its index row (``skip``)."""

    row: ManifestRow
    plan: _Plan
    inputs_sha256: str
    target: Path
    skip: IndexRow | None = None


class _Run:
    """The bookkeeping of one manifest run, whatever renders its rows: the manifest, the old
    and the new index, what was made, skipped and failed (both engines share it, so the index
    semantics are the same)."""

    def __init__(self, manifest, out_dir, settings: StimuliSettings | None):
        self.s = settings if settings is not None else StimuliSettings()
        self.man = Path(manifest)
        self.out = check_output_dir(out_dir, arg="out_dir")
        self.index_path = check_output_file(self.out / "index.csv", arg="out_dir: index.csv")
        self.rows = read_manifest(self.man)
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"out_dir: cannot create {self.out} "
                              f"({exc.strerror or exc})") from None
        from ..speech.align_rows import resolve_text_rows

        self.rows = resolve_text_rows(self.rows, self.man.parent, self.out, self.s.dictionary)
        self.old = read_index(self.index_path)
        self.names = [r.name for r in self.rows]
        self.done: dict[str, IndexRow] = {}
        self.made: list[str] = []
        self.skipped: list[str] = []
        self.failed: list[str] = []
        self._seen: set[str] = set()
        self.uses: dict[tuple, int] = {}
        for row in self.rows:  # how many rows show each transcript animation (bad rows fail later)
            try:
                key = _plan(row, self.man.parent, self.s.video.camera).key
            except LiptorchError:
                key = None
            if key is not None:
                self.uses[key] = self.uses.get(key, 0) + 1

    def write_index(self) -> None:
        current = []
        for n in dict.fromkeys(self.names):
            if n in self.done:
                current.append(self.done[n])
            elif n in self.old:
                current.append(self.old[n])
        _write_index(self.index_path, current)

    def prepare(self, row: ManifestRow) -> _Job:
        """Check the row and whether it is done already (LiptorchError/OSError: a bad row)."""
        if not _NAME.match(row.name):
            raise ConfigError(f"name: expected letters, digits and ._- (a file name), got "
                              f"{row.name!r}")
        if row.name in self._seen:
            raise ConfigError(f"name: expected unique names, got {row.name!r} twice")
        self._seen.add(row.name)
        plan = _plan(row, self.man.parent, self.s.video.camera)
        target = self.out / f"{row.name}.mp4"
        inputs = _inputs_hash(row, plan, self.s.video, self.s.speak if plan.key else None)
        job = _Job(row, plan, inputs, target)
        prev = self.old.get(row.name)
        if (prev is not None and prev.status == "ok" and prev.inputs_sha256 == inputs
                and target.is_file() and prev.sha256 == _sha256_file(target)):
            job.skip = prev
        return job

    def made_entry(self, job: _Job, res, sha256: str, gl_renderer: str, node: str) -> IndexRow:
        """The index row of a video just put at ``job.target`` (``res``: its VideoResult)."""
        return IndexRow(
            name=job.row.name, file=job.target.name, condition=job.row.condition,
            duration_s=f"{res.duration_s:.6f}", frames=str(res.frames),
            fps=f"{res.fps.numerator}/{res.fps.denominator}",
            audio_offset_ms="" if res.audio_offset_ms is None else f"{res.audio_offset_ms:g}",
            sha256=sha256, status="ok", error="", inputs_sha256=job.inputs_sha256,
            gl_renderer=gl_renderer, node=node)

    def failed_entry(self, row: ManifestRow, reason: str, remove_stale: bool = True,
                     node: str = "") -> IndexRow:
        """The index row of a failed row; its older video is deleted (``remove_stale``)."""
        reason = f"manifest line {row.line}: {reason}"
        log.info("row %s failed: %s", row.name, reason)
        stale = self.out / f"{row.name}.mp4"
        try:
            if (remove_stale and _NAME.match(row.name) and row.name not in self.done
                    and stale.is_file()):
                stale.unlink()  # never leave an old stimulus behind a row that now fails
                log.info("removed the old %s of the failed row", stale)
        except OSError as err:
            log.info("could not remove the old %s of the failed row: %s", stale, err)
        return IndexRow(name=row.name, condition=row.condition, status="error", error=reason,
                        node=node)

    def record(self, row: ManifestRow, entry: IndexRow, what: str) -> None:
        """Note the row's outcome (``made``, ``skipped``, ``error``) and rewrite index.csv."""
        if what == "error":
            self.failed.append(row.name)
            if row.name not in self.done:  # a duplicate name must not hide the first row's result
                self.done[row.name] = entry
        else:
            (self.made if what == "made" else self.skipped).append(row.name)
            self.done[row.name] = entry
        self.write_index()

    def interrupted(self, name: str | None) -> None:
        """Ctrl-C/SIGTERM (inside row ``name``, or between rows for None): the index written
        now lists exactly the finished stimuli in the folder."""
        if name is not None:
            _settle_interrupted(name, self.out, self.done, self.old)
        self.write_index()

    def result(self) -> StimuliResult:
        self.write_index()
        ordered = [self.done[n] for n in dict.fromkeys(self.names) if n in self.done]
        return StimuliResult(rows=ordered, made=self.made, skipped=self.skipped,
                             failed=self.failed, index_path=self.index_path)


ENGINES = ("serial", "ray")


def make_stimuli(manifest: str | os.PathLike, out_dir: str | os.PathLike,
                 settings: StimuliSettings | None = None,
                 on_row: Callable[[IndexRow, str], None] | None = None,
                 progress_factory: Callable[[str, int], Any] | None = None,
                 engine: str = "serial", ray: Any = None) -> StimuliResult:
    """Make every row of ``manifest`` into ``out_dir`` (see the module docstring).

    ``on_row(index_row, what)`` is called after each row with ``what`` in ``made``,
    ``skipped``, ``error``.  ``progress_factory(name, total_frames)`` (optional) returns a
    per-row progress callable ``(n) -> None`` (and may have a ``close()``).  Returns a
    :class:`StimuliResult`; rows that failed are in ``failed`` (the run itself does not raise
    for them).

    ``engine``: ``"serial"`` (the default: one row after another in this process) or ``"ray"``
    (rows as Ray tasks, :mod:`liptorch.media.ray_engine`, with ``ray`` a
    :class:`~liptorch.media.ray_engine.RaySettings`, None for its defaults): the same videos,
    index and resume; there ``on_row`` follows the order the rows finish in and a row's
    progress is reported once, when it is done.
    """
    if engine not in ENGINES:
        raise ConfigError(f"engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    if ray is not None and engine != "ray":
        raise ConfigError(f"ray: expected it with engine='ray', got engine={engine!r}")
    run = _Run(manifest, out_dir, settings)
    if engine == "ray":
        from .ray_engine import run_ray

        run_ray(run, ray, on_row, progress_factory)
        return run.result()
    cache = _RowCache(run.s.speak, run.uses)
    host = _hostname()
    for row in run.rows:
        finished = False
        try:
            what = "error"
            plan = None
            try:
                job = run.prepare(row)
                plan = job.plan
                if job.skip is not None:
                    entry, what = job.skip, "skipped"
                else:
                    res = _render_row(plan, cache, run.s.video, job.target, row.name,
                                      progress_factory)
                    entry = run.made_entry(job, res, _sha256_file(job.target), _gl_renderer(),
                                           host)
                    what = "made"
            except (LiptorchError, OSError) as exc:  # a bad row fails alone, with its reason
                entry = run.failed_entry(row, _exc_text(exc))
            finally:
                if plan is not None:
                    cache.done(plan.key)
            run.record(row, entry, what)
            finished = True
        finally:
            if not finished:  # interrupted (Ctrl-C, SIGTERM): the index and the folder agree
                run.interrupted(row.name)
        if on_row is not None:
            on_row(entry, what)
    return run.result()
