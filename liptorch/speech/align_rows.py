"""Stimulus manifest rows that give a recording and its words instead of a transcript.

A ``liptorch stimuli`` row may give ``text`` (the words) and ``recording`` (the WAV they are
said in; empty: the row's ``audio``) instead of ``transcript``. :func:`resolve_text_rows` turns
every such row into a transcript row: the recording and words are aligned
(:func:`liptorch.speech.align.align`, with the run's extra dictionary) and the alignment written
as a TextGrid in ``<out_dir>/alignments/``, named after the recording and a checksum of what the
alignment depends on (the recording's bytes, the words, the dictionary's bytes), so

* each distinct recording + words is aligned once per run, however many rows (conditions,
  dubs, cameras) use it, and a later run reuses the TextGrid already made;
* the row's ``transcript`` is that TextGrid, so the row's ``inputs_sha256`` covers the
  alignment's bytes (a changed recording, words or dictionary re-makes the row);
* a row whose words cannot be aligned (missing from the dictionary, not what the recording
  says, a bad recording) fails alone, with the aligner's one-line message.
"""
from __future__ import annotations

import hashlib
import logging
import os
import re
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

from .errors import AlignmentError, AudioError

log = logging.getLogger(__name__)

#: the folder of the alignments, inside the run's output folder
ALIGNMENTS_DIR = "alignments"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _resolve(base: Path, value: str) -> Path:
    p = Path(value)
    return p if p.is_absolute() else base / p


class RowAligner:
    """Alignments of (recording, words) made once, written to ``folder`` as TextGrids;
    ``dictionary``: the run's extra pronunciations file (or None)."""

    def __init__(self, folder: str | os.PathLike, dictionary: str | os.PathLike | None = None):
        self.folder = Path(folder)
        self.dictionary = None if dictionary is None else Path(dictionary)
        self._dict_sha = "" if self.dictionary is None else self._dictionary_sha()
        self._made: dict[str, Path] = {}

    def _dictionary_sha(self) -> str:
        if not self.dictionary.is_file():
            raise AlignmentError(f"dictionary: expected an existing CMUdict-style file, got "
                                 f"{str(self.dictionary)!r}")
        return _sha256(self.dictionary)

    def key(self, recording: Path, text: str) -> str:
        """The checksum of what the alignment depends on."""
        from .align_text import normalise_words

        words = " ".join(normalise_words(text))
        h = hashlib.sha256("\x1f".join([_sha256(recording), words, self._dict_sha]).encode())
        return h.hexdigest()

    def textgrid(self, recording: Path, text: str) -> Path:
        """The TextGrid of ``recording`` aligned with ``text`` (made now, or earlier)."""
        from .align import align

        key = self.key(recording, text)
        if key in self._made:
            return self._made[key]
        stem = re.sub(r"[^A-Za-z0-9._-]", "_", recording.stem)[:40] or "recording"
        path = self.folder / f"{stem}-{key[:16]}.TextGrid"
        if not path.is_file():
            self.folder.mkdir(parents=True, exist_ok=True)
            align(recording, text, self.dictionary).write(path)
            log.info("aligned %s with %r -> %s", recording, text, path)
        self._made[key] = path
        return path


def _row_problem(row: Any, base: Path) -> tuple[str, Path | None]:
    """("", recording) for a usable text row, else (the one-line problem, None)."""
    if row.transcript:
        return (f"text: expected a transcript or text (one source of the phones), got "
                f"transcript {row.transcript!r} and text {row.text!r}"), None
    value = row.recording or row.audio
    if not value:
        return "recording: expected the WAV the text says (or the row's audio), got none", None
    p = _resolve(base, value)
    if not p.is_file():
        col = "recording" if row.recording else "audio"
        return f"{col}: expected an existing file, got {value!r} (looked for {p})", None
    return "", p


def resolve_text_rows(rows: Sequence, base: str | os.PathLike, out_dir: str | os.PathLike,
                      dictionary: str | os.PathLike | None = None) -> list:
    """Manifest rows (dataclasses with ``text``, ``recording``, ``transcript``, ``audio``,
    ``problem``) with every ``text`` row's ``transcript`` set to its alignment's TextGrid, or
    its ``problem`` to why it cannot be aligned; other rows unchanged. ``base``: the manifest's
    folder (relative paths); the TextGrids go to ``out_dir/alignments``."""
    rows = list(rows)
    if not any(getattr(r, "text", "") or getattr(r, "recording", "") for r in rows):
        return rows
    aligner = RowAligner(Path(out_dir) / ALIGNMENTS_DIR, dictionary)
    out = []
    for row in rows:
        if row.problem or not (row.text or row.recording):
            out.append(row)
            continue
        if not row.text:
            out.append(replace(row, problem=f"recording: expected it with text (the words it "
                                            f"says), got recording {row.recording!r} and no text"))
            continue
        problem, recording = _row_problem(row, Path(base))
        if not problem:
            try:
                row = replace(row, transcript=str(aligner.textgrid(recording, row.text)))
            except (AlignmentError, AudioError) as exc:
                problem = str(exc)
        out.append(replace(row, problem=problem) if problem else row)
    return out


__all__ = ["ALIGNMENTS_DIR", "RowAligner", "resolve_text_rows"]
