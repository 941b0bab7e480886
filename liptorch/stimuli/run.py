"""One stimulus-set run, whatever renders its rows: the bookkeeping (:class:`Run`: the
manifest, the old and the new index, what was made, skipped, failed or not run) and the one
rendering step of a row (:func:`render_row`).  Both engines (:mod:`liptorch.stimuli.serial`,
:mod:`liptorch.stimuli.ray`) use this module, so the index semantics are the same.

A row is **skipped** (reported as done) when index.csv says ``ok``, its video exists, the
video's sha256 equals the recorded one and the inputs checksum is unchanged, so a stopped run
resumes where it stopped and a changed row or input is re-made.  A bad row (missing audio,
unknown condition, bad frames file, a malformed TextGrid, an unknown phone, a blend weight
outside [0, 1], ...) fails alone with its one-line error, which starts with the row's CSV line
(``line 4: transcript: ...``) and names the column and the value; the other rows are still
made.  Within a run every speaker, motion model and transcript is read once, and a transcript
row's animation is made once however many rows (conditions, dubs, cameras) show it
(:class:`~liptorch.stimuli.cache.RowCache`).  An older video of a row that now fails is
deleted, so no stale stimulus sits beside an ``error`` entry.

Every row has a status at every moment
--------------------------------------
index.csv is written as soon as the run starts, with every manifest row: its ``ok`` entry of
the old index (the video is in the folder), or ``not-run``.  After each row it is rewritten with the row's ``ok`` or ``error``.  A
run that is stopped (Ctrl-C, SIGTERM, its Ray cluster lost) leaves the rows it did not finish
as ``not-run`` with the reason, and a video that was written but not yet indexed is removed,
so at any point **index.csv exists and lists exactly the finished videos in the folder**.
Killed outright (SIGKILL), the last index written still holds: its ``ok`` rows are in the
folder (a video renamed into place after it may stay beside a ``not-run`` row, and is made
again by the next run).

Reported points (INFO, logger ``liptorch.stimuli.run``; ``liptorch -v stimuli`` prints them),
in this order: ``started: N manifest rows, index DIR/index.csv written``; per row
``row NAME: rendering`` (serial) or ``row NAME: submitted`` (Ray), then
``row NAME: made|skipped|error, index rewritten``.
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from ..errors import ConfigError, LiptorchError
from ..io.outputs import check_output_dir, check_output_file, signals_deferred
from .cache import RowCache
from .index import (NOT_RUN_PENDING, IndexRow, current_rows, read_index, sha256_file,
                    write_index)
from .manifest import ManifestRow, read_manifest, valid_name
from .one_video import VideoSettings, output_frame_map, render_video
from .plan import RowPlan, inputs_sha256, plan_row

log = logging.getLogger(__name__)

__all__ = ["Job", "Run", "StimuliResult", "StimuliSettings", "exc_text",
           "render_row", "row_video"]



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
        if self.dictionary is not None and not isinstance(self.dictionary, (str, os.PathLike)):
            raise ConfigError(f"dictionary: expected a CMUdict file path or None, got "
                              f"{type(self.dictionary).__name__}")


@dataclass
class StimuliResult:
    """``rows``: the index rows in manifest order; ``made``, ``skipped``, ``failed``: names;
    ``not_run``: names of rows left ``not-run`` (a run stopped by its lost cluster)."""

    rows: list[IndexRow]
    made: list[str]
    skipped: list[str]
    failed: list[str]
    index_path: Path
    not_run: list[str] = field(default_factory=list)


def exc_text(exc: LiptorchError | OSError) -> str:
    """A row's failure as one line (without the manifest line, which :meth:`Run.failed_entry`
    adds): a LiptorchError's message, or ``OSError-type: message`` on one line."""
    if isinstance(exc, LiptorchError):
        return str(exc)
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def row_video(plan: RowPlan, video: VideoSettings) -> VideoSettings:
    """The row's :class:`VideoSettings`: the run's template with the row's camera, audio,
    offset and (audio-only) static frame."""
    return replace(video, camera=plan.camera,
                   audio=None if plan.audio is None else str(plan.audio),
                   audio_offset_ms=plan.offset_ms if plan.kind == "offset" else 0.0,
                   png_dir=None, static_frame=0 if plan.kind == "audio-only" else None)


def render_row(plan: RowPlan, cache: RowCache, video: VideoSettings, target: Path, name: str,
               progress_factory: Callable[[str, int], Any] | None = None):
    """Animate (or load) the row's frames and render them to ``target``: the
    :class:`~liptorch.stimuli.one_video.VideoResult`.  The one rendering step of both engines
    (the Ray engine runs it on a worker, on copies of the inputs)."""
    ff = cache.frames(plan)
    vs = row_video(plan, video)
    fps_out = vs.fps if vs.fps is not None else ff.fps
    n_out = len(output_frame_map(ff.time, ff.fps, fps_out))
    bar = progress_factory(name, n_out) if progress_factory else None
    try:
        return render_video(ff, target, vs, progress=bar)
    finally:
        if bar is not None and hasattr(bar, "close"):
            bar.close()


@dataclass
class Job:
    """A valid row of a run: its plan, inputs checksum, output path and, when it is already
    done (index.csv, video and inputs unchanged), its index row (``skip``)."""

    row: ManifestRow
    plan: RowPlan
    inputs_sha256: str
    target: Path
    skip: IndexRow | None = None


class Run:
    """The bookkeeping of one manifest run, whatever renders its rows: the manifest, the old
    and the new index, what was made, skipped and failed (both engines share it, so the index
    semantics are the same).  Creating it writes index.csv (the module docstring)."""

    def __init__(self, manifest, out_dir, settings: StimuliSettings | None):
        self.s = settings if settings is not None else StimuliSettings()
        self.man = Path(manifest)
        self.out = check_output_dir(out_dir, arg="out_dir")
        self.index_path = check_output_file(self.out / "index.csv", arg="out_dir: index.csv")
        self.done: dict[str, IndexRow] = {}
        self.made: list[str] = []
        self.skipped: list[str] = []
        self.failed: list[str] = []
        self.not_run_reason = NOT_RUN_PENDING
        self._seen: set[str] = set()
        with signals_deferred():  # a signal lands once the first index is there
            self.rows = read_manifest(self.man)
            try:
                self.out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ConfigError(f"out_dir: cannot create {self.out} "
                                  f"({exc.strerror or exc})") from None
            self.old = read_index(self.index_path)
            self.names = [r.name for r in self.rows]
            self.write_index()
        log.info("started: %d manifest rows, index %s written", len(self.rows), self.index_path)
        from ..speech.align_rows import resolve_text_rows  # text rows: aligned (interruptible)

        self.rows = resolve_text_rows(self.rows, self.man.parent, self.out, self.s.dictionary)
        self.uses: dict[tuple, int] = {}
        for row in self.rows:  # how many rows show each transcript animation (bad rows fail later)
            try:
                key = plan_row(row, self.man.parent, self.s.video.camera).key
            except LiptorchError:
                key = None
            if key is not None:
                self.uses[key] = self.uses.get(key, 0) + 1

    def entries(self) -> list[IndexRow]:
        """The index as it stands, one row per manifest name in order: this run's result, else
        the old index's ``ok`` row (its video is in the folder), else ``not-run`` with
        :attr:`not_run_reason`."""
        return current_rows(self.rows, self.done, self.old, self.not_run_reason)

    def write_index(self) -> None:
        """Rewrite index.csv with :meth:`entries` (atomically, signals held back)."""
        write_index(self.index_path, self.entries())

    def not_run(self) -> list[str]:
        """Names of the rows that are ``not-run`` in the index now."""
        return [r.name for r in self.entries() if r.status == "not-run"]

    def prepare(self, row: ManifestRow) -> Job:
        """Check the row and whether it is done already (LiptorchError/OSError: a bad row)."""
        if not valid_name(row.name):
            raise ConfigError(f"name: expected letters, digits and ._- (a file name), got "
                              f"{row.name!r}")
        if row.name in self._seen:
            raise ConfigError(f"name: expected unique names, got {row.name!r} twice")
        self._seen.add(row.name)
        plan = plan_row(row, self.man.parent, self.s.video.camera)
        target = self.out / f"{row.name}.mp4"
        inputs = inputs_sha256(row, plan, self.s.video, self.s.speak if plan.key else None)
        job = Job(row, plan, inputs, target)
        prev = self.old.get(row.name)
        if (prev is not None and prev.status == "ok" and prev.inputs_sha256 == inputs
                and target.is_file() and prev.sha256 == sha256_file(target)):
            job.skip = prev
        return job

    def made_entry(self, job: Job, res, sha256: str, gl_renderer: str, node: str) -> IndexRow:
        """The index row of a video just put at ``job.target`` (``res``: its VideoResult)."""
        return IndexRow(
            name=job.row.name, file=job.target.name, condition=job.row.condition,
            duration_s=f"{res.duration_s:.6f}", frame_count=str(res.frames),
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
            if (remove_stale and valid_name(row.name) and row.name not in self.done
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
        log.info("row %s: %s, index rewritten", row.name, what)

    def settle(self, name: str) -> None:
        """After an interruption inside row ``name``: its ``.mp4``, when it is not the file the
        index records (made this run but not yet indexed), is removed, and so is its stale
        index row, so that the index written next lists exactly the finished stimuli in the
        folder."""
        if not valid_name(name):
            return
        target = self.out / f"{name}.mp4"
        if not target.is_file():
            return
        known = self.done.get(name) or self.old.get(name)
        if known is not None and known.status == "ok" and known.sha256 == sha256_file(target):
            return
        target.unlink()
        self.old.pop(name, None)
        log.info("interrupted: removed %s, finished but not yet in the index", target)

    def interrupted(self, names, reason: str | None = None) -> None:
        """The run stops (Ctrl-C, SIGTERM, its cluster lost) inside the rows ``names`` (a name,
        several, or None between rows): their unindexed videos are removed and the index
        written now lists exactly the finished stimuli in the folder, every other row
        ``not-run`` with ``reason``."""
        with signals_deferred():  # a second Ctrl-C waits until the index is consistent
            if reason is not None:
                self.not_run_reason = reason
            for name in [names] if isinstance(names, str) else (names or ()):
                self.settle(name)
            self.write_index()

    def result(self) -> StimuliResult:
        self.write_index()
        ordered = [self.done[n] for n in dict.fromkeys(self.names) if n in self.done]
        return StimuliResult(rows=ordered, made=self.made, skipped=self.skipped,
                             failed=self.failed, index_path=self.index_path,
                             not_run=[n for n in dict.fromkeys(self.names) if n not in self.done])


def gl_renderer() -> str:
    """``GL_RENDERER`` of this process's OpenGL context ('' before one was made)."""
    from ..render.backend import backend_info

    info = backend_info()
    return "" if info is None else info.renderer


def hostname() -> str:
    """This machine's host name (the ``node`` column of the serial engine)."""
    import socket

    return socket.gethostname()
