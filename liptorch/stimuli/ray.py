"""The Ray engine of :func:`liptorch.stimuli.make.make_stimuli` (``liptorch stimuli --engine
ray``): a manifest's rows rendered as Ray tasks, on a cluster (``ray start --head`` elsewhere,
``RaySettings.address``) or on a local Ray runtime, with the serial engine's videos, index.csv
and resume.

Ray is an optional extra (``pip install liptorch[ray]``); it is imported only when this engine
runs, and without it the run fails with one ConfigError naming the extra.

What runs where
---------------
The **driver** (the process that calls :func:`run_ray`) does all the bookkeeping the serial
engine does, with the same code (:class:`liptorch.stimuli.run.Run`): it checks every row,
computes its inputs checksum, skips the rows that are done, and writes index.csv.  Each row to
make becomes one task.  Its inputs (frames file, speaker, motion model, coeffs, transcript and
blend partner, the WAV or dub track, a viseme table file) travel through Ray's **object
store**: the driver reads each distinct input file once per run and ``ray.put`` s its bytes
once, however many rows use it, and passes the references.  A **worker** (:mod:`liptorch.stimuli.ray_worker`) writes the bytes into
a private temporary folder (``liptorch-ray-<pid>-<row>-*`` in its temp dir, removed when the
task ends), renders the row there with the serial engine's step (:func:`~liptorch.stimuli.run.render_row`: the same
animation, camera, conditions and encoder settings) and returns the finished video's bytes.
No filesystem is shared: a worker never opens a path of the driver.  The driver writes each
returned video atomically (:func:`liptorch.io.outputs.write_bytes_atomic`), hashes it and
rewrites index.csv after every row, exactly as the serial engine does, so the content hashes
and the resume semantics are the same: a Ray run followed by a serial run (or the other way
round) skips every row.  The video's sha256 equals the serial engine's on machines with the
same encoder build and CPU count (x264 is deterministic for a given thread count); resume does
not depend on it (it compares the file with the recorded sha256 and the inputs checksum).

Rows are made in parallel, ``workers`` at a time (default: every CPU of the runtime), and
finish in any order; ``on_row`` is called as each finishes, and a row's progress (its frames)
is reported once, when it is done.  A transcript row's animation is made on the worker that
renders the row (the serial engine's sharing of one animation between the rows that show it
is per process; each task animates its own).

Faults
------
* A worker process that dies mid-row (SIGKILL, out of memory, a lost node) has its task
  retried by Ray, ``max_retries`` times; when the retries are exhausted the row fails alone
  with the reason (``worker died (3 attempts): WorkerCrashedError ...``) in the index.
* A row that fails on bad input (a LiptorchError or OSError in the row: a malformed TextGrid,
  an unreadable frames file) is not retried: the worker returns the one-line reason and the row
  fails alone as in the serial engine.  Other exceptions are bugs: they stop the run, as in the
  serial engine.
* A **lost cluster** (a task ends with ``LocalRayletDiedError``: the raylet of the driver's node
  died, on a one-node cluster the head's; or the GCS reports the driver's node dead, or no node
  alive, checked every few seconds while no row finishes) stops the run at once: the running
  and waiting rows are cancelled and left ``not-run`` in index.csv (not failed as "worker
  died"), and :class:`ClusterLostError` says in one line what happened and how many rows were
  made, failed and not run.  Ray's connection is then left as it is: its teardown after a dead
  raylet ends the process (``liptorch stimuli`` prints the line and exits 2 itself).
* Ctrl-C (KeyboardInterrupt, or :class:`liptorch.io.outputs.Terminated`) in the driver cancels
  the remaining tasks (``ray.cancel(force=True)``: a running row's worker process is killed, since
  an interrupt inside a worker can land in the middle of an import and leave that process broken
  for the rows it would take next; its temporary folder goes with the next task on its node), leaves
  index.csv consistent with the folder (a video written but not yet indexed is removed) and
  re-raises.

Headless OpenGL on the workers: :mod:`liptorch.stimuli.egl`.
"""
from __future__ import annotations

import hashlib
import logging
import os
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..errors import ConfigError, LiptorchError
from ..io.outputs import write_bytes_atomic
from .ray_worker import render_task, task_spec
from .run import Job, Run, exc_text

log = logging.getLogger(__name__)

__all__ = ["ClusterLostError", "RaySettings", "RayStats", "run_ray"]

_INSTALL = "pip install liptorch[ray]"
#: how long Ctrl-C waits for the cancelled rows' workers to be gone (returns as soon as they are)
_CANCEL_WAIT_S = 15.0
#: how often the driver checks that the cluster is still there while no row finishes
_HEALTH_CHECK_S = 5.0


@dataclass
class RaySettings:
    """How the Ray engine runs.

    address: ``HOST:PORT`` of a running cluster's head (``ray start --head --port PORT``), or
    ``auto``; None starts a local Ray runtime for the run (and stops it afterwards).  A Ray
    runtime already initialised in this process (``ray.init`` by the caller) is used as it is.
    workers: rows rendered at once (the local runtime gets as many CPUs); None: the local
    runtime gets every CPU, on a cluster every row is submitted and Ray schedules them.
    max_retries: how often a row whose worker died is tried again (then it fails alone).
    gpus_per_row: the GPUs a row's task asks Ray for (0: CPU-only; on GPU nodes e.g. 0.25, so
    four rows share a GPU, each mapped to its EGL device).
    """

    address: str | None = None
    workers: int | None = None
    max_retries: int = 2
    gpus_per_row: float = 0.0

    def __post_init__(self) -> None:
        if self.address is not None:
            a = self.address
            host, sep, port = a.rpartition(":") if isinstance(a, str) else ("", "", "")
            ok = isinstance(a, str) and (a == "auto" or a.startswith("ray://") or (
                sep and host and port.isdigit() and 0 < int(port) < 65536))
            if not ok:
                raise ConfigError(f"address: expected HOST:PORT of a Ray head (or auto, or "
                                  f"ray://HOST:PORT), got {a!r}")
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(
                self.workers, int) or self.workers < 1):
            raise ConfigError(f"workers: expected a whole number >= 1 (or None), got "
                              f"{self.workers!r}")
        if (isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int)
                or self.max_retries < 0):
            raise ConfigError(f"max_retries: expected a whole number >= 0, got "
                              f"{self.max_retries!r}")
        g = self.gpus_per_row
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not 0 <= g <= 64:
            raise ConfigError(f"gpus_per_row: expected a number of GPUs in [0, 64], got {g!r}")


@dataclass
class RayStats:
    """What a Ray run moved: ``put_bytes`` (inputs into the object store, each file once),
    ``put_files``, ``video_bytes`` (finished videos back to the driver), ``tasks`` submitted,
    and ``driver_s``: the driver's own time per finished row, summed (fetching the result,
    writing and hashing the video, rewriting index.csv: what bounds the rows/s one driver can
    take in)."""

    put_bytes: int = 0
    put_files: int = 0
    video_bytes: int = 0
    tasks: int = 0
    driver_s: float = 0.0


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ConfigError(f"engine: ray is not installed (install the extra: {_INSTALL}), "
                          f"got ImportError: {exc}") from None
    return ray


# --------------------------------------------------------------------------------------------
# the driver
# --------------------------------------------------------------------------------------------

class ClusterLostError(LiptorchError):
    """The Ray cluster of a run was lost (the driver's raylet died, no node is left): one line
    saying what happened and how many rows were made, failed and not run; index.csv lists
    every row (the unfinished ones ``not-run``), so running again resumes."""


def _worker_died(ray) -> tuple[type[BaseException], ...]:
    """Ray's errors that mean the task's worker (or node) was lost, not that the row is bad."""
    e = ray.exceptions
    return (e.WorkerCrashedError, e.NodeDiedError, e.OutOfMemoryError, e.ObjectLostError,
            e.OwnerDiedError, e.LocalRayletDiedError)


def _prepare_jobs(run: Run, on_row) -> list[Job]:
    """Check every row, compute its checksum, record the bad and the skipped ones: the jobs to
    make."""
    jobs: list[Job] = []
    busy: set[str] = set()
    for row in run.rows:  # checks, checksums and skips here; the rest becomes tasks
        try:
            job = run.prepare(row)
        except (LiptorchError, OSError) as exc:
            entry = run.failed_entry(row, exc_text(exc), remove_stale=row.name not in busy)
            run.record(row, entry, "error")
            if on_row is not None:
                on_row(entry, "error")
            continue
        if job.skip is not None:
            run.record(row, job.skip, "skipped")
            if on_row is not None:
                on_row(job.skip, "skipped")
        else:
            jobs.append(job)
            busy.add(row.name)
    return jobs


def run_ray(run: Run, settings: RaySettings | None,
            on_row: Callable[[Any, str], None] | None = None,
            progress_factory: Callable[[str, int], Any] | None = None,
            stats: RayStats | None = None) -> None:
    """Make ``run``'s rows as Ray tasks (the module docstring); ``stats`` (optional) is filled
    with the object-store traffic.  ClusterLostError when the cluster is lost mid-run."""
    rs = settings if settings is not None else RaySettings()
    if not isinstance(rs, RaySettings):
        raise ConfigError(f"ray: expected a RaySettings, got {type(rs).__name__}")
    stats = stats if stats is not None else RayStats()
    ray = _import_ray()
    jobs = _prepare_jobs(run, on_row)
    if not jobs:
        return
    started = False
    if not ray.is_initialized():
        kw: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING,
                              "log_to_driver": False}
        if rs.address is None:
            kw["num_cpus"] = rs.workers or os.cpu_count() or 1
        ray.init(address=rs.address, **kw)
        started = True
    driver = _Driver(ray, run, rs, on_row, progress_factory, stats)
    try:
        driver.drive(jobs)
    finally:
        if started and not driver.lost:
            ray.shutdown()
        elif driver.lost:  # Ray's disconnect from a dead raylet ends the process (exit 1)
            import atexit

            atexit.unregister(ray.shutdown)
            log.info("left the lost Ray runtime connected (ray.shutdown would end the process)")


class _Driver:
    """The driver's loop of one run: submit up to ``workers`` rows, collect each as it
    finishes, and on Ctrl-C or a lost cluster stop the rest with the index consistent."""

    def __init__(self, ray, run: Run, rs: RaySettings, on_row, progress_factory,
                 stats: RayStats):
        self.ray, self.run, self.rs, self.stats = ray, run, rs, stats
        self.on_row, self.progress_factory = on_row, progress_factory
        self.task = ray.remote(render_task).options(
            num_cpus=1, num_gpus=rs.gpus_per_row, max_retries=rs.max_retries,
            retry_exceptions=False, name="liptorch-stimulus")
        self.refs: dict[str, Any] = {}  # input file -> its object in the store (one put each)
        self.pending: dict[Any, Job] = {}
        self.inputs: dict[Any, list[Path]] = {}  # a pending task's input files (driver paths)
        self.died = _worker_died(ray)
        self.where = _cluster_name(ray, rs)
        self.node_id, self.on_head = _driver_node(ray)
        self.lost = False

    def submit(self, job: Job) -> None:
        spec, files = task_spec(job, self.run.s)
        args = []
        for p in files:
            key = str(p.resolve())
            if key not in self.refs:
                data = p.read_bytes()
                self.refs[key] = self.ray.put(data)
                self.stats.put_bytes += len(data)
                self.stats.put_files += 1
            args.append(self.refs[key])
        self.stats.tasks += 1
        ref = self.task.remote(spec, *args, gpu=self.rs.gpus_per_row > 0)
        self.pending[ref] = job
        self.inputs[ref] = files
        log.info("row %s: submitted", job.row.name)

    def report(self, entry, what: str, frames: int = 0) -> None:
        if frames and self.progress_factory is not None:
            bar = self.progress_factory(entry.name, frames)
            bar(frames)
            if hasattr(bar, "close"):
                bar.close()
        if self.on_row is not None:
            self.on_row(entry, what)

    def drive(self, jobs: list[Job]) -> None:
        queue = deque(jobs)
        limit = self.rs.workers or len(jobs)
        finished = False
        current: str | None = None
        try:
            while queue or self.pending:
                while queue and len(self.pending) < limit:
                    job = queue.popleft()
                    try:
                        self.submit(job)
                    except (LiptorchError, OSError) as exc:  # an input gone since its check
                        entry = self.run.failed_entry(job.row, exc_text(exc))
                        self.run.record(job.row, entry, "error")
                        self.report(entry, "error")
                if not self.pending:
                    continue
                ready, _ = self.ray.wait(list(self.pending), num_returns=1,
                                         timeout=_HEALTH_CHECK_S)
                if not ready:
                    self.check_cluster(None)
                    continue
                job = self.pending.pop(ready[0])
                current = job.row.name
                t0 = time.perf_counter()
                entry, what, frames = self.collect(job, ready[0], self.inputs.pop(ready[0]))
                self.run.record(job.row, entry, what)
                self.stats.driver_s += time.perf_counter() - t0
                current = None
                self.report(entry, what, frames)
            finished = True
        finally:
            if not finished:  # Ctrl-C, SIGTERM, a lost cluster, a bug: the index and folder agree
                self.stop(current, len(queue))

    def stop(self, current: str | None, waiting: int) -> None:
        """Cancel the running rows (their workers killed) and write the index: the rows not
        finished are ``not-run``."""
        for ref in self.pending:
            try:
                self.ray.cancel(ref, force=True)
            except Exception as exc:  # noqa: BLE001 - a lost cluster refuses cancels
                log.info("could not cancel a row's task: %s", exc)
        log.info("cancelled %d running and %d waiting rows", len(self.pending), waiting)
        try:  # a moment for the cancelled workers to be killed
            if self.pending and not self.lost:
                self.ray.wait(list(self.pending), num_returns=len(self.pending),
                              timeout=_CANCEL_WAIT_S)
        except KeyboardInterrupt:  # a second Ctrl-C: stop waiting
            pass
        names = [current] + [j.row.name for j in self.pending.values()]
        self.run.interrupted([n for n in names if n is not None],
                             None if self.lost else "interrupted before this row finished")

    def check_cluster(self, exc: BaseException | None) -> None:
        """Raise ClusterLostError when the cluster is gone for this driver (``exc``: the Ray
        error a task ended with, None for a periodic check while rows run)."""
        why = _lost_why(self.ray, exc, self.node_id, self.on_head)
        if why is None:
            return
        reason = f"the Ray cluster at {self.where} was lost ({why})"
        self.lost = True
        self.run.not_run_reason = f"{reason} before this row finished"
        made, failed = len(self.run.made), len(self.run.failed)
        not_run = len(self.run.not_run())
        skipped = f", {len(self.run.skipped)} skipped" if self.run.skipped else ""
        raise ClusterLostError(f"{reason}; {made} made{skipped}, {failed} failed, {not_run} not "
                               f"run; run again to resume")

    def collect(self, job: Job, ref, files: list[Path]) -> tuple[Any, str, int]:
        """A finished task's row: (index row, what, frames)."""
        try:
            out = self.ray.get(ref)
        except self.died as exc:
            self.pending[ref] = job  # still unfinished, should the cluster be gone
            self.check_cluster(exc)
            del self.pending[ref]
            attempts = self.rs.max_retries + 1
            why = " ".join(str(exc).split())[:200]
            reason = (f"worker died ({attempts} attempt{'s' if attempts != 1 else ''}): "
                      f"{type(exc).__name__}: {why}")
            return self.run.failed_entry(job.row, reason), "error", 0
        if out["status"] != "ok":
            text = out["error"]
            for k, p in enumerate(files):
                text = text.replace(f"\x00{k}\x00", str(p))
            return self.run.failed_entry(job.row, text, node=out["node"]), "error", 0
        data = out["video"]
        self.stats.video_bytes += len(data)
        try:
            write_bytes_atomic(job.target, data)
        except (LiptorchError, OSError) as exc:
            return self.run.failed_entry(job.row, exc_text(exc)), "error", 0
        res = out["result"]
        entry = self.run.made_entry(job, res, hashlib.sha256(data).hexdigest(),
                                    out["gl_renderer"], out["node"])
        return entry, "made", res.frames


def _cluster_name(ray, rs: RaySettings) -> str:
    """How the message names the cluster: the address given, else the GCS address."""
    if rs.address not in (None, "auto"):
        return rs.address
    try:
        return ray.get_runtime_context().gcs_address or "(local runtime)"
    except Exception:  # noqa: BLE001 - only a name for a message
        return "(local runtime)"


def _driver_node(ray) -> tuple[str, bool]:
    """This driver's Ray node id and whether that node is the cluster's head."""
    try:
        me = ray.get_runtime_context().get_node_id()
        head = any(n.get("NodeID") == me and "node:__internal_head__" in n.get("Resources", {})
                   for n in ray.nodes())
    except Exception:  # noqa: BLE001 - then the messages say "the driver's raylet"
        return "", False
    return me, head


def _lost_why(ray, exc: BaseException | None, node_id: str, on_head: bool) -> str | None:
    """Why the cluster is gone for this driver, or None while it is usable: its own raylet
    died (a task failed with LocalRayletDiedError, or the GCS marks its node dead), or no node
    is alive."""
    raylet = "head raylet died" if on_head else "the raylet of the driver's node died"
    if exc is not None and isinstance(exc, ray.exceptions.LocalRayletDiedError):
        return raylet
    try:
        nodes = ray.nodes()
    except Exception as err:  # noqa: BLE001 - the GCS itself is unreachable
        return f"its head cannot be reached: {type(err).__name__}"
    if node_id and any(n.get("NodeID") == node_id and not n.get("Alive") for n in nodes):
        return raylet
    if not any(n.get("Alive") for n in nodes):
        return "no node is alive"
    return None
