"""A stimulus set from a manifest: :func:`make_stimuli`, the entry point of both engines
(``liptorch stimuli``)."""
from __future__ import annotations

import os
from typing import Any, Callable

from ..errors import ConfigError
from .index import IndexRow
from .run import Run, StimuliResult, StimuliSettings
from .serial import run_serial

__all__ = ["ENGINES", "make_stimuli"]

ENGINES = ("serial", "ray")


def make_stimuli(manifest: str | os.PathLike, out_dir: str | os.PathLike,
                 settings: StimuliSettings | None = None,
                 on_row: Callable[[IndexRow, str], None] | None = None,
                 progress_factory: Callable[[str, int], Any] | None = None,
                 engine: str = "serial", ray: Any = None,
                 on_start: Callable[[Run], None] | None = None) -> StimuliResult:
    """Make every row of ``manifest`` into ``out_dir`` (:mod:`liptorch.stimuli`).

    ``on_row(index_row, what)`` is called after each row with ``what`` in ``made``,
    ``skipped``, ``error``.  ``progress_factory(name, total_frames)`` (optional) returns a
    per-row progress callable ``(n) -> None`` (and may have a ``close()``).  ``on_start(run)``
    (optional) is called once index.csv is first written (:class:`~liptorch.stimuli.run.Run`:
    ``len(run.rows)`` rows).  Returns a :class:`StimuliResult`; rows that failed are in
    ``failed`` (the run itself does not raise for them).

    ``engine``: ``"serial"`` (the default: one row after another in this process) or ``"ray"``
    (rows as Ray tasks, :mod:`liptorch.stimuli.ray`, with ``ray`` a
    :class:`~liptorch.stimuli.ray.RaySettings`, None for its defaults): the same videos,
    index and resume; there ``on_row`` follows the order the rows finish in and a row's
    progress is reported once, when it is done.  A Ray run whose cluster is lost raises
    :class:`~liptorch.stimuli.ray.ClusterLostError` (one line: what happened, how many rows
    were made, failed and not run) after writing the index (the rows not finished are
    ``not-run``).
    """
    if engine not in ENGINES:
        raise ConfigError(f"engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    if ray is not None and engine != "ray":
        raise ConfigError(f"ray: expected it with engine='ray', got engine={engine!r}")
    run = Run(manifest, out_dir, settings)
    if on_start is not None:
        on_start(run)
    if engine == "ray":
        from .ray import run_ray

        run_ray(run, ray, on_row, progress_factory)
    else:
        run_serial(run, on_row, progress_factory)
    return run.result()
