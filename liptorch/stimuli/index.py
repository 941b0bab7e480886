"""``DIR/index.csv``: what a stimulus-set run made, one row per manifest row.

Outputs: ``DIR/<name>.mp4`` per row, and ``DIR/index.csv`` with the columns
``name,file,condition,duration_s,frames,fps,audio_offset_ms,sha256,status,error,inputs_sha256,
gl_renderer,node``:
``file`` the video's name relative to DIR, ``duration_s`` = frames / fps, ``frames`` the video's
frame count (:attr:`IndexRow.frame_count`), ``fps`` as ``num/den``, ``sha256`` of the video,
``status`` one of :data:`STATUSES`:

* ``ok``: the video is in the folder with that sha256;
* ``error``: the row failed alone; ``error`` holds its one-line message (starting with the
  manifest line) and the other fields are empty;
* ``not-run``: the row was not made in this run, because the run was stopped (Ctrl-C,
  SIGTERM, a killed driver) or its Ray cluster was lost before the row finished; ``error``
  says why.  A re-run (either engine) makes it.

``inputs_sha256`` a checksum of the row's fields, the render settings and the bytes of every
input file (for transcript rows also the transcript columns, the bytes of the transcript and
of its blend partner, and the speak settings: a changed TextGrid re-makes the row),
``gl_renderer`` the ``GL_RENDERER`` of the OpenGL context that rendered the row (a GPU's name,
or ``llvmpipe ...``: a silent fall-back to software rendering is visible) and ``node`` where it
was rendered (the host name; with ``engine="ray"`` also the Ray node id).  An index.csv of the
older layout (without the last two columns) is still read, so it resumes.

index.csv is written when the run starts (every manifest row with its status: the old index's
row, or ``not-run``) and rewritten atomically after every row (:func:`write_index`: a
temporary renamed onto it, with SIGINT/SIGTERM held back for the few milliseconds that takes,
so a signal never leaves it half written or missing).
"""
from __future__ import annotations

import csv
import hashlib
import io
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from ..errors import ConfigError
from ..io.outputs import TMP_PREFIX, OutputPathError, signals_deferred
from ..io.text import read_text
from .manifest import ManifestRow, read_manifest

log = logging.getLogger(__name__)

__all__ = ["INDEX_COLUMNS", "INDEX_COLUMNS_V1", "NOT_RUN_PENDING", "STATUSES", "IndexRow",
           "current_rows", "read_index", "sha256_file", "write_index", "write_start_index"]


INDEX_COLUMNS = ("name", "file", "condition", "duration_s", "frames", "fps", "audio_offset_ms",
                 "sha256", "status", "error", "inputs_sha256", "gl_renderer", "node")

#: the header of index files written before ``gl_renderer`` and ``node`` (read as well, so
#: they still resume; their rows get the two columns empty)
INDEX_COLUMNS_V1 = INDEX_COLUMNS[:11]

#: the values of the ``status`` column
STATUSES = ("ok", "error", "not-run")

#: the ``error`` of a ``not-run`` row while the run is going (or after it was killed outright)
NOT_RUN_PENDING = "not made yet: the run was stopped before this row finished (or is running)"


@dataclass
class IndexRow:
    """One row of ``index.csv`` (see the module docstring); numbers as their CSV text.  The
    fields are the columns in order; ``frame_count`` is the ``frames`` column."""

    name: str
    file: str = ""
    condition: str = ""
    duration_s: str = ""
    frame_count: str = ""
    fps: str = ""
    audio_offset_ms: str = ""
    sha256: str = ""
    status: str = ""
    error: str = ""
    inputs_sha256: str = ""
    gl_renderer: str = ""
    node: str = ""

    def as_list(self) -> list[str]:
        """The row's values in :data:`INDEX_COLUMNS` order."""
        return [self.name, self.file, self.condition, self.duration_s, self.frame_count,
                self.fps, self.audio_offset_ms, self.sha256, self.status, self.error,
                self.inputs_sha256, self.gl_renderer, self.node]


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
    if not rows or tuple(rows[0]) not in (INDEX_COLUMNS, INDEX_COLUMNS_V1):
        log.info("index %s has another header: every row will be made again", p)
        return {}
    out = {}
    for rec in rows[1:]:
        if len(rec) == len(rows[0]):
            out[rec[0]] = IndexRow(*rec)
    return out


def write_index(path: Path, rows: Sequence[IndexRow]) -> None:
    """Write ``rows`` to ``path`` atomically (a hidden temporary beside it, renamed onto it).

    SIGINT/SIGTERM are held back while it writes (a signal that arrives is delivered right
    after), and unlike :func:`liptorch.io.outputs.atomic_path` it also completes once a signal
    was noted: the index written while a run is being interrupted is the one that must land.
    OutputPathError (one line) when the folder is not writable."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(INDEX_COLUMNS)
    for r in rows:
        w.writerow(r.as_list())
    data = buf.getvalue().encode()
    path = Path(path)
    with signals_deferred():
        tmp_dir = None
        try:
            tmp_dir = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{os.getpid()}-",
                                            dir=path.parent))
            tmp = tmp_dir / path.name
            tmp.write_bytes(data)
            os.replace(tmp, path)
        except OSError as exc:
            raise OutputPathError(f"{path}: could not write the index "
                                  f"({exc.strerror or exc})") from None
        finally:
            if tmp_dir is not None:
                shutil.rmtree(tmp_dir, ignore_errors=True)


def sha256_file(path: Path) -> str:
    """The sha256 (hex) of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def current_rows(rows: Sequence[ManifestRow], done: dict[str, IndexRow],
                 old: dict[str, IndexRow], reason: str) -> list[IndexRow]:
    """The index of a run as it stands, one row per manifest name in manifest order: the row's
    result in this run (``done``), else its ``ok`` row of the old index (the video is in the
    folder), else ``not-run`` with ``reason``."""
    out, seen = [], set()
    for r in rows:
        if r.name in seen:
            continue
        seen.add(r.name)
        if r.name in done:
            out.append(done[r.name])
        elif r.name in old and old[r.name].status == "ok":
            out.append(old[r.name])
        else:
            out.append(IndexRow(name=r.name, condition=r.condition, status="not-run",
                                error=reason))
    return out


def write_start_index(manifest: str | os.PathLike, out_dir: str | os.PathLike,
                      reason: str = NOT_RUN_PENDING) -> bool:
    """Write ``out_dir/index.csv`` as a run would when it starts (the old index's ``ok`` rows,
    every other manifest row ``not-run``), for a command stopped before its run began.  Returns
    whether it was written (False, quietly, when the manifest or the folder is unusable)."""
    from ..errors import LiptorchError

    out = Path(out_dir)
    with signals_deferred():
        try:
            rows = read_manifest(manifest)
            out.mkdir(parents=True, exist_ok=True)
            path = out / "index.csv"
            write_index(path, current_rows(rows, {}, read_index(path), reason))
        except (LiptorchError, OSError) as exc:
            log.info("no index written in %s: %s", out, exc)
            return False
    return True
