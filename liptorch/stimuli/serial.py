"""The serial engine of :func:`liptorch.stimuli.make.make_stimuli`: one row after another in
this process, sharing what a run reads once (:class:`~liptorch.stimuli.cache.RowCache`)."""
from __future__ import annotations

import logging
from typing import Any, Callable

from ..errors import LiptorchError
from ..io.outputs import signals_deferred
from .cache import RowCache
from .index import IndexRow, sha256_file
from .run import Run, exc_text, gl_renderer, hostname, render_row

log = logging.getLogger(__name__)

__all__ = ["run_serial"]


def run_serial(run: Run, on_row: Callable[[IndexRow, str], None] | None = None,
               progress_factory: Callable[[str, int], Any] | None = None) -> None:
    """Make ``run``'s rows here, in manifest order (``on_row`` and ``progress_factory`` as in
    :func:`~liptorch.stimuli.make.make_stimuli`).  Ctrl-C/SIGTERM (or a bug) stops it with
    index.csv and the folder agreeing (:meth:`Run.interrupted`) and propagates."""
    cache = RowCache(run.s.speak, run.uses)
    host = hostname()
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
                    log.info("row %s: rendering", row.name)
                    res = render_row(plan, cache, run.s.video, job.target, row.name,
                                     progress_factory)
                    entry = run.made_entry(job, res, sha256_file(job.target), gl_renderer(),
                                           host)
                    what = "made"
            except (LiptorchError, OSError) as exc:  # a bad row fails alone, with its reason
                entry = run.failed_entry(row, exc_text(exc))
            finally:
                if plan is not None:
                    cache.done(plan.key)
            with signals_deferred():  # recorded, or not at all (then settled below)
                run.record(row, entry, what)
                finished = True
        finally:
            if not finished:  # interrupted (Ctrl-C, SIGTERM): the index and the folder agree
                run.interrupted(row.name, "interrupted before this row finished")
        if on_row is not None:
            on_row(entry, what)
