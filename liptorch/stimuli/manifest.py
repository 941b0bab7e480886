"""Stimulus-set manifests: the CSV that says which videos to make, read into
:class:`ManifestRow` s.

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

Bad rows are not refused here: :func:`read_manifest` refuses only a bad header or an unreadable
file; a row's contents are checked when the row is planned (:mod:`liptorch.stimuli.plan`), so a
bad row fails alone.
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from ..io.text import read_text
from ..render.cameras import CAMERAS  # the cameras a row's ``camera`` column may name

__all__ = ["CAMERAS", "COLUMN_FIELDS", "MANIFEST_COLUMNS", "NAME_PATTERN", "TRANSCRIPT_COLUMNS",
           "ManifestRow", "parse_condition", "read_manifest", "valid_name"]


MANIFEST_COLUMNS = ("name", "frames", "speaker", "motion", "coeffs", "audio", "condition",
                    "camera")

#: the optional columns after MANIFEST_COLUMNS (any of them, in any order)
TRANSCRIPT_COLUMNS = ("transcript", "tier", "blend", "text", "recording")

#: the :class:`ManifestRow` field of each CSV column whose Python name differs from it
COLUMN_FIELDS = {"frames": "frames_path"}


#: what a row's ``name`` may be: letters, digits and ``._-``, not starting with ``.``/``-``/``_``
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


def valid_name(name: str) -> bool:
    """Whether ``name`` is a usable row name (:data:`NAME_PATTERN`: the video is
    ``DIR/<name>.mp4``)."""
    return bool(NAME_PATTERN.match(name))


@dataclass
class ManifestRow:
    """One manifest row as written (strings; empty = not given) and its 1-based CSV line.

    ``frames_path`` is the ``frames`` column (a frames file's path); ``problem`` a row-level
    defect found while reading (too many columns), reported when the row is planned."""

    name: str
    frames_path: str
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
    keys = [COLUMN_FIELDS.get(c, c) for c in header]
    rows = []
    for line, rec in enumerate(records, start=2):
        if not rec or all(not c.strip() for c in rec):
            continue
        vals = [c.strip() for c in rec]
        problem = ""
        if len(vals) > len(header):
            problem = f"expected {len(header)} columns ({','.join(header)}), got {len(vals)}"
        vals = (vals + [""] * len(header))[:len(header)]
        rows.append(ManifestRow(**dict(zip(keys, vals)), line=line, problem=problem))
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
